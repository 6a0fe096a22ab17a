"""Contact: where and when the two people touch, learnt from training pairs, and the friend
made to touch the person when its chosen frames do.

Learning (:meth:`ContactModel.fit`), per action, from the training pairs in the world:

- a **site** of person B is one of B's joints, or (canonical body only) one of B's cones, whose
  *surface* is what A touches (the synthesised push: A's palms on B's chest);
- a **contact pair** ``(A joint, B site)`` is kept when it is in contact — a joint within
  :data:`JOINT_CONTACT_M` of the joint, or within :data:`SURFACE_CONTACT_M` of the cone's
  surface — on at least :data:`MIN_FRAMES` training frames and at least :data:`MIN_SHARE` as
  often as the most frequent pair (handshake: the gripping hands; pull: A's hand on B's wrist;
  push: A's wrists on B's trunk cones; the real data: the hands it shows meeting);
- per training frame of B and pair, whether in contact (``in_contact_``), and a **weight**
  ``weights_`` that is 1 there and eases in before and out after over ``blend_s`` seconds
  (raised cosine), so a correction driven by it starts and ends smoothly;
- per pair the **offset** of B's site from A's joint during contact, in A's reference frame
  (joints; its length capped at ``max_gap``), or the mean surface gap (cones), and the
  **meeting point**: where B's site is during contact in A's body frame, which the trellis's
  phase features measure A's hand against (:func:`phase_features`).

Correcting (:class:`ContactCorrector`), frame by frame, vectorised over frames and causal (each
frame uses only its own poses and weights, so the online window gives the offline result):

1. for a pair whose B site is a wrist, the wrist goes ``weight`` of the way to A's joint plus
   the offset, by two-bone IK of B's arm (:func:`pipeline.two_bone.two_bone_ik`: the frame's own
   upper-arm and forearm lengths kept, the elbow bent towards where it was); only when the
   target is beyond :data:`REACH` of the arm, B's upper body (every joint above the hips)
   leans towards it, forwards or back about the hip line (so the trunk keeps its bone
   lengths), by at most :data:`MAX_LEAN_DEG`. For a cone site, the
   upper body leans so that the surface comes ``weight`` of the way to the learnt gap from A's
   hand. Hips, knees and ankles are never moved by contact, so planted feet stay planted;
2. interpenetration: where a cone of B passes more than :data:`PENETRATION_MARGIN_M` into a
   cone of A (pairs of cones at the contact joints excepted), B moves back horizontally along
   the separating direction until it does not (:data:`RESOLVE_PASSES` passes).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from .. import body_frame, cones, skeleton
from ..errors import InputError
from ..two_bone import two_bone_ik

JOINT_CONTACT_M = 0.10
SURFACE_CONTACT_M = 0.05
MIN_FRAMES = 3
MIN_SHARE = 0.2
#: Fraction of the arm's length the IK reaches before the upper body leans.
REACH = 0.97
MAX_LEAN_DEG = 25.0
#: Shortest lever (pivot to moved point) a lean is computed with, metres.
MIN_LEVER_M = 0.3
PENETRATION_MARGIN_M = 0.005
RESOLVE_PASSES = 3
#: Joints contact never moves (the legs): planted feet stay planted.
LEG_JOINTS = ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")


def site_names(joints, n_sites: int) -> list[str]:
    """Names of the B sites: the joints, then the cones (``cone:NAME``) of the canonical body."""
    names = list(joints)
    if tuple(joints) == skeleton.JOINTS:
        names += [f"cone:{s.name}" for s in skeleton.SEGMENTS]
    return names[:n_sites]


def site_distances(a: np.ndarray, b: np.ndarray, pairs: np.ndarray, joints, stature_b: float) -> np.ndarray:
    """Distance of each pair's A joint to its B site: ``(T, J, 3)`` twice, ``(P, 2)`` → ``(T, P)``
    metres (a joint site: joint to joint; a cone site: joint to the cone's surface, negative
    inside)."""
    n_joints = len(joints)
    out = np.empty((len(a), len(pairs)))
    for p, (joint, site) in enumerate(np.asarray(pairs, np.intp).reshape(-1, 2)):
        if site < n_joints:
            out[:, p] = np.linalg.norm(a[:, joint] - b[:, site], axis=-1)
        else:
            out[:, p] = cones.surface_distance(a[:, joint], b, site - n_joints, joints, stature_b)
    return out


def _sites(joints) -> int:
    return len(joints) + (len(skeleton.SEGMENTS) if tuple(joints) == skeleton.JOINTS else 0)


def _contact(distances: np.ndarray, pairs: np.ndarray, n_joints: int) -> np.ndarray:
    threshold = np.where(pairs[:, 1] < n_joints, JOINT_CONTACT_M, SURFACE_CONTACT_M)
    return np.abs(distances) <= threshold


def contact_flags(a: np.ndarray, b: np.ndarray, pairs: np.ndarray, joints, stature_b: float) -> np.ndarray:
    """``(T, P)`` bool: frames where each pair is in contact (the thresholds of the module)."""
    return _contact(site_distances(a, b, pairs, joints, stature_b), np.asarray(pairs).reshape(-1, 2), len(joints))


def eased(flags: np.ndarray, blend_frames: int) -> np.ndarray:
    """Contact flags of one take ``(T, P)`` → weights ``(T, P)``: 1 in contact, easing to 0 over
    ``blend_frames`` frames before and after (``(1 + cos(pi k / n)) / 2`` at ``k`` frames away)."""
    weights = flags.astype(float)
    if blend_frames <= 0 or flags.size == 0:
        return weights
    for p in range(flags.shape[1]):
        if not flags[:, p].any():
            continue
        k = distance_transform_edt(~flags[:, p])
        weights[:, p] = np.where(k < blend_frames, 0.5 * (1.0 + np.cos(np.pi * np.minimum(k, blend_frames) / blend_frames)), 0.0)
    return weights


def _rotate_y(vectors: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Body-frame vectors ``(T, 3)`` turned by ``heading`` ``(T,)`` about +y (as :func:`skeleton.to_world`)."""
    c, s = np.cos(heading), np.sin(heading)
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1)


class ContactModel:
    """What was learnt about contact for one action (see the module docstring).

    Parameters
    ----------
    blend_s : seconds over which contact weights ease in and out.
    max_gap : longest offset of B's joint from A's kept (metres): gripping hands' joint centres
        sit a few centimetres apart, and the friend's goes to that, not to a mean stretched by
        frames at the edge of contact.

    Attributes (after :meth:`fit`)
    ------------------------------
    pairs_ : ``(P, 2)`` int, ``(A joint, B site)``: site ``< J`` is a joint, ``J + k`` cone ``k``
        of :func:`pipeline.cones.segments_for`. ``P`` may be 0 (no contact in the data).
    in_contact_ : ``(N, P)`` bool per training frame; weights_ : ``(N, P)`` in [0, 1].
    offsets_ : ``(P, 3)`` B's site minus A's joint in A's reference frame, metres (cones: the
        first component is the mean surface gap, the rest 0).
    meeting_ : ``(P, 3)`` B's site during contact in A's body frame, metres.
    """

    def __init__(self, blend_s: float = 0.2, max_gap: float = 0.03):
        if not np.isfinite(blend_s) or blend_s < 0:
            raise InputError("blend_s", f"expected a non-negative number of seconds, got {blend_s!r}")
        if not np.isfinite(max_gap) or max_gap < 0:
            raise InputError("max_gap", f"expected a non-negative distance in metres, got {max_gap!r}")
        self.blend_s = float(blend_s)
        self.max_gap = float(max_gap)

    @property
    def n_pairs(self) -> int:
        return len(self.pairs_)

    def fit(self, a_takes: list[np.ndarray], b_takes: list[np.ndarray], headings: list[np.ndarray],
            joints, fps: float) -> "ContactModel":
        """Learn from training takes in the world: ``a_takes``, ``b_takes`` ``[(T_k, J, 3)]``,
        ``headings`` ``[(T_k,)]`` A's reference heading (radians), ``joints``, ``fps``."""
        joints = tuple(joints)
        if not (len(a_takes) == len(b_takes) == len(headings)) or not a_takes:
            raise InputError("a_takes", "expected as many A takes, B takes and headings, at least one")
        n_joints, n_sites = len(joints), _sites(joints)
        every = np.array([(j, s) for j in range(n_joints) for s in range(n_sites)], np.intp)
        statures = [cones.stature_of(b, joints) for b in b_takes]
        flags_all = [contact_flags(a, b, every, joints, st) for a, b, st in zip(a_takes, b_takes, statures)]
        counts = np.sum([f.sum(axis=0) for f in flags_all], axis=0)
        keep = (counts >= MIN_FRAMES) & (counts >= MIN_SHARE * counts.max()) if counts.max() > 0 else counts > 0
        # A cone ending at a B joint that is already a site of the same A joint says the same.
        start, end, _ = cones.segments_for(joints)
        for j, site in every[keep]:
            if site >= n_joints:
                ends = (start[site - n_joints], end[site - n_joints])
                if any(keep[j * n_sites + k] for k in ends):
                    keep[j * n_sites + site] = False
        self.pairs_ = every[keep]
        blend = int(round(self.blend_s * fps))
        flags = [f[:, keep] for f in flags_all]
        self.in_contact_ = np.concatenate(flags) if flags else np.zeros((0, 0), bool)
        self.weights_ = np.concatenate([eased(f, blend) for f in flags])
        offsets, meeting = np.zeros((self.n_pairs, 3)), np.zeros((self.n_pairs, 3))
        for p, (joint, site) in enumerate(self.pairs_):
            rel, at, gaps = [], [], []
            for a, b, h, f, st in zip(a_takes, b_takes, headings, flags, statures):
                on = f[:, p]
                if not on.any():
                    continue
                local_a = body_frame.to_body_frame(a[on], joints)[0]
                if site < n_joints:
                    rel.append(_rotate_y(b[on, site] - a[on, joint], -h[on]))
                    at.append(body_frame.relative_to(b[on], a[on], joints)[:, site])
                else:
                    gaps.append(site_distances(a[on], b[on], self.pairs_[p : p + 1], joints, st)[:, 0])
                    at.append(local_a[:, joint])  # where A's hand is on the surface
            if site < n_joints:
                offset = np.concatenate(rel).mean(axis=0)
                length = np.linalg.norm(offset)
                offsets[p] = offset * min(1.0, self.max_gap / length) if length > 0 else offset
            else:
                offsets[p, 0] = float(np.clip(np.concatenate(gaps).mean(), 0.0, self.max_gap))
            meeting[p] = np.concatenate(at).mean(axis=0)
        self.offsets_, self.meeting_ = offsets, meeting
        self.joints_ = joints
        return self

    def names(self) -> list[str]:
        """``["A joint -> B site", ...]`` for the metadata."""
        sites = site_names(self.joints_, _sites(self.joints_))
        return [f"{self.joints_[j]} -> {sites[s]}" for j, s in self.pairs_]

    # ------------------------------------------------------------------ the file

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}.pairs": self.pairs_, f"{prefix}.in_contact": self.in_contact_,
                f"{prefix}.weights": self.weights_, f"{prefix}.offsets": self.offsets_,
                f"{prefix}.meeting": self.meeting_}

    @classmethod
    def from_arrays(cls, arrays: dict, prefix: str, joints, meta: dict) -> "ContactModel":
        model = cls(blend_s=float(meta["blend_s"]), max_gap=float(meta["max_gap"]))
        model.pairs_ = np.asarray(arrays[f"{prefix}.pairs"], np.intp).reshape(-1, 2)
        model.in_contact_ = np.asarray(arrays[f"{prefix}.in_contact"], bool)
        model.weights_ = np.asarray(arrays[f"{prefix}.weights"], float)
        model.offsets_ = np.asarray(arrays[f"{prefix}.offsets"], float).reshape(-1, 3)
        model.meeting_ = np.asarray(arrays[f"{prefix}.meeting"], float).reshape(-1, 3)
        model.joints_ = tuple(joints)
        n_sites = _sites(joints)
        if (model.pairs_.size and (model.pairs_[:, 0].max() >= len(joints) or model.pairs_[:, 1].max() >= n_sites)) \
                or model.weights_.shape[1:] != (len(model.pairs_),) or model.offsets_.shape[0] != len(model.pairs_):
            raise InputError(prefix, f"contact arrays do not match {len(joints)} joints and {len(model.pairs_)} pairs")
        return model

    def metadata(self) -> dict:
        return {"blend_s": self.blend_s, "max_gap": self.max_gap, "pairs": self.names()}


def phase_features(a_local: np.ndarray, model: ContactModel, lengths) -> np.ndarray:
    """The interaction's phase for the trellis's D4: ``(T, J, 3)`` A in its body frame →
    ``(T, 2P)``: per contact pair the distance from A's joint to the meeting point (where B's
    site is during contact, metres) and its change per frame (the closing speed, negative while
    A's hand approaches; causal, zero at each take's first frame, ``lengths``)."""
    lengths = np.asarray(lengths, np.int64)
    distance = np.linalg.norm(a_local[:, model.pairs_[:, 0]] - model.meeting_, axis=-1)  # (T, P)
    change = np.zeros_like(distance)
    change[1:] = distance[1:] - distance[:-1]
    change[np.cumsum(lengths)[:-1]] = 0.0
    return np.hstack([distance, change])


def checked_cone_pairs(pairs, joints) -> np.ndarray:
    """``(S, S)`` bool over (A's cone, B's cone), :func:`pipeline.cones.segments_for`: the pairs
    that must not overlap — all but those where A's cone ends at a contact pair's A joint and B's
    cone ends at (or is) its B site."""
    start, end, _ = cones.segments_for(joints)
    n_joints = len(tuple(joints))
    allowed = np.ones((len(start), len(start)), bool)
    for joint, site in np.asarray(pairs, np.intp).reshape(-1, 2):
        at_a = (start == joint) | (end == joint)
        at_b = (start == site) | (end == site) if site < n_joints else np.arange(len(start)) == site - n_joints
        allowed &= ~(at_a[:, None] & at_b[None, :])
    return allowed


def _rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: unit ``axis`` ``(T, 3)``, ``angle`` ``(T,)`` → ``(T, 3, 3)``."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    return np.stack([
        np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], -1),
        np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], -1),
        np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1),
    ], -2)


class ContactCorrector:
    """Makes the friend touch the person where its chosen frames do (see the module docstring).

    Parameters
    ----------
    model : the fitted :class:`ContactModel`.
    joints : the joint set.
    a_stature, b_stature : statures for the cone radii, metres.
    """

    def __init__(self, model: ContactModel, joints, a_stature: float, b_stature: float):
        self.model = model
        self.joints = tuple(joints)
        self.a_stature, self.b_stature = float(a_stature), float(b_stature)
        index = {n: i for i, n in enumerate(self.joints)}
        if "left_hip" in index and "right_hip" in index:
            self._pivot = (index["left_hip"], index["right_hip"])
        else:
            root = next((n for n in ("pelvis", "torso", "neck") if n in index), self.joints[0])
            self._pivot = (index[root], index[root])
        self._upper = np.array([i for i, n in enumerate(self.joints) if n not in LEG_JOINTS], np.intp)
        n_joints = len(self.joints)
        #: ``(S, S)`` cone pairs (A's, B's) that must not overlap: all but those at contact joints.
        self.checked_pairs = checked_cone_pairs(model.pairs_, self.joints)
        self._arms = {}
        for p, (_, site) in enumerate(model.pairs_):
            name = self.joints[site] if site < n_joints else ""
            side = name.rsplit("_", 1)[0]
            if name.endswith("_wrist") and f"{side}_shoulder" in index and f"{side}_elbow" in index:
                self._arms[p] = (index[f"{side}_shoulder"], index[f"{side}_elbow"], site)

    def correct(self, a: np.ndarray, b: np.ndarray, heading: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``a``, ``b`` ``(T, J, 3)`` world poses, ``heading`` ``(T,)`` A's reference heading,
        ``weights`` ``(T, P)`` contact weights of the chosen frames → corrected ``b`` ``(T, J, 3)``."""
        out = np.array(b, float, copy=True)
        if self.model.n_pairs:
            out = self._touch(a, out, heading, weights)
        return self._separate(a, out)

    def _lean(self, b: np.ndarray, frames: np.ndarray, point: np.ndarray, goal: np.ndarray) -> None:
        """Turn B's upper body on ``frames`` about the pelvis so that ``point`` ``(F, 3)`` comes
        towards ``goal`` ``(F, 3)``: by the angle the move subtends seen from the pelvis (at a
        lever of at least :data:`MIN_LEVER_M`), at most :data:`MAX_LEAN_DEG`."""
        pivot = 0.5 * (b[frames, self._pivot[0]] + b[frames, self._pivot[1]])
        u = point - pivot
        length = np.linalg.norm(u, axis=-1)
        # A point near the pivot cannot be moved by turning about it: measure from the trunk's
        # up direction at a lever of at least MIN_LEVER_M instead.
        short = length < MIN_LEVER_M
        lever_dir = np.where(short[:, None], np.array([0.0, 1.0, 0.0]), u / np.maximum(length, 1e-12)[:, None])
        lever = np.maximum(length, MIN_LEVER_M)
        d = goal - point
        if self._pivot[0] != self._pivot[1]:
            # Turn about the hip line only (a lean forward or back), so that the trunk's
            # neck-to-hip bones keep their lengths: the move's part the turn can make.
            hips = b[frames, self._pivot[1]] - b[frames, self._pivot[0]]
            axis = hips / np.maximum(np.linalg.norm(hips, axis=-1), 1e-12)[:, None]
            tangent = np.cross(axis, lever_dir)
            along = np.sum(d * tangent, -1)
            axis = axis * np.sign(along)[:, None]
            norm = np.abs(along) * np.linalg.norm(tangent, axis=-1)
            angle = np.arctan2(np.abs(along), lever * np.maximum(np.linalg.norm(tangent, axis=-1), 1e-3))
        else:
            d_perp = d - np.sum(d * lever_dir, -1, keepdims=True) * lever_dir
            axis = np.cross(lever_dir, d_perp)
            norm = np.linalg.norm(axis, axis=-1)
            axis = axis / np.maximum(norm, 1e-12)[:, None]
            angle = np.arctan2(np.linalg.norm(d_perp, axis=-1), lever)
        angle = np.minimum(angle, np.radians(MAX_LEAN_DEG))
        angle = np.where(norm > 1e-12, angle, 0.0)
        rotation = _rotation(axis, angle)
        upper = b[frames][:, self._upper] - pivot[:, None]
        b[np.ix_(frames, self._upper)] = pivot[:, None] + np.einsum("fij,fkj->fki", rotation, upper)

    def _touch(self, a, b, heading, weights) -> np.ndarray:
        model = self.model
        self._lean_to_surfaces(a, b, weights)
        for p, (joint, site) in enumerate(model.pairs_):
            frames = np.flatnonzero(weights[:, p] > 0)
            if frames.size == 0 or p not in self._arms:
                continue
            w = weights[frames, p]
            shoulder, elbow, wrist = self._arms[p]
            target = a[frames, joint] + _rotate_y(np.broadcast_to(model.offsets_[p], (frames.size, 3)), heading[frames])
            goal = b[frames, wrist] + w[:, None] * (target - b[frames, wrist])
            upper = np.linalg.norm(b[frames, elbow] - b[frames, shoulder], axis=-1)
            lower = np.linalg.norm(b[frames, wrist] - b[frames, elbow], axis=-1)
            reach = np.linalg.norm(goal - b[frames, shoulder], axis=-1)
            beyond = reach > REACH * (upper + lower)
            if beyond.any():
                # Lean the shoulder towards the goal only as far as the arm falls short.
                sub = frames[beyond]
                excess = (reach[beyond] - REACH * (upper + lower)[beyond]) / np.maximum(reach[beyond], 1e-9)
                aim = b[sub, shoulder] + excess[:, None] * (goal[beyond] - b[sub, shoulder])
                self._lean(b, sub, b[sub, shoulder], aim)
            pole = b[frames, elbow] - b[frames, shoulder]
            b[frames, elbow], b[frames, wrist], _ = two_bone_ik(b[frames, shoulder], goal, upper, lower, pole)
        return b

    def _lean_to_surfaces(self, a, b, weights) -> None:
        """Cone sites (A's hands on B's chest): one lean of B's upper body a frame, moving the
        touched surface points, averaged over the active pairs, ``weight`` of the way to the
        learnt gap from A's joints."""
        n_joints = len(self.joints)
        surface = [p for p, (_, site) in enumerate(self.model.pairs_) if site >= n_joints]
        if not surface:
            return
        frames = np.flatnonzero(np.any(weights[:, surface] > 0, axis=1))
        if frames.size == 0:
            return
        start, end, _ = cones.segments_for(self.joints)
        points, moves, total = np.zeros((frames.size, 3)), np.zeros((frames.size, 3)), np.zeros(frames.size)
        for p in surface:
            joint, site = self.model.pairs_[p]
            w = weights[frames, p]
            segment = site - n_joints
            p0, p1 = b[frames, start[segment]], b[frames, end[segment]]
            hand = a[frames, joint]
            axis = p1 - p0
            s = np.clip(np.sum((hand - p0) * axis, -1) / np.maximum(np.sum(axis * axis, -1), 1e-12), 0.0, 1.0)
            point = p0 + s[:, None] * axis
            gap = cones.surface_distance(hand, b[frames], segment, self.joints, self.b_stature)
            normal = (hand - point) / np.maximum(np.linalg.norm(hand - point, axis=-1), 1e-9)[:, None]
            points += w[:, None] * point
            moves += (w * w * (gap - self.model.offsets_[p, 0]))[:, None] * normal
            total += w
        points /= total[:, None]
        self._lean(b, frames, points, points + moves / total[:, None])

    def overlap(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Deepest overlap per frame among the checked cone pairs: ``(depth (T,), direction (T, 3))``
        metres and the unit direction B moves along to separate."""
        return cones.deepest_overlap(a, b, self.joints, self.checked_pairs, self.a_stature, self.b_stature)

    def _separate(self, a, b) -> np.ndarray:
        for _ in range(RESOLVE_PASSES):
            depth, direction = self.overlap(a, b)
            frames = np.flatnonzero(depth > PENETRATION_MARGIN_M)
            if frames.size == 0:
                break
            flat = direction[frames].copy()
            flat[:, 1] = 0.0
            length = np.linalg.norm(flat, axis=-1)
            # Mostly vertical separating directions: move straight away from A's root instead.
            away = (b[frames].mean(axis=1) - a[frames].mean(axis=1)) * np.array([1.0, 0.0, 1.0])
            away /= np.maximum(np.linalg.norm(away, axis=-1), 1e-9)[:, None]
            flat = np.where((length > 0.3)[:, None], flat / np.maximum(length, 1e-9)[:, None], away)
            along = np.maximum(np.abs(np.sum(flat * direction[frames], -1)), 0.3)
            b[frames] += (flat * ((depth[frames] - 0.5 * PENETRATION_MARGIN_M) / along)[:, None])[:, None, :]
        return b
