"""The model bundle: everything learnt for one action, trained, saved and used in one place.

Training follows the paper's steps (§4.1), for ONE action:

1. **PCA of person A** — A's body-frame pose (:func:`pipeline.body_frame.to_body_frame`,
   flattened to ``3J``), keeping 95% of the eigen-energy → ``pca_a``.
2. **Single-person HMM** on those coefficients — the tracker's model of dynamics → ``hmm``.
   Its state count is chosen by BIC over 20, 25, ..., 40 (:func:`select_n_states`) unless given.
3. **PCA of the two-person data** — both people in A's frame. The dual HMM needs one
   observation vector for A and a separate one for B, so the two-person vector ``[A, B]`` is
   reduced block by block: A's block by ``pca_a`` (the same data as step 1, so the same
   directions), B's block (B in A's reference frame, flattened, see below) by its own PCA →
   ``pca_b``. Each block keeps 95% of its energy, so the pair keeps at least 95% of the
   two-person energy; one PCA over the concatenated vector would mix A and B in every
   component and leave no A-only observation for the dual HMM to be driven by.
4. **Dual HMM** on (A coefficients, B coefficients) → ``dual``: Baum–Welch on A from a random
   start, B's Gaussians from B's frames under A's state posteriors.
5. **Trellis** over the training frames → generation: D4 compares the input's A features
   (A's PCA coefficients, plus their frame-to-frame change when ``a_velocity``) with the A
   frame paired with each candidate; the candidates' B frames are B in A's reference frame.

B is expressed in A's *reference frame*: A's root and A's heading low-passed over about a
second (:func:`smooth_heading`), rather than A's instantaneous shoulder line, which turns by
10-30 degrees as A reaches out (and jitters with a depth sensor) and would swing B about at a
metre's distance. Where each training pair happened to stand is not told by A's motion, so
B's frames are normalised to the action's typical standing offset (:class:`TrainingParameters`;
scaling each B to the partners' mean stature was tried and dropped: no lower error, worse
contact). These choices, and the
trellis weights, were chosen by cross-validation on training data (docs/models.md).

Generation places the friend back in the world with A's root and reference heading per frame.

The bundle file is one ``.npz`` loaded with ``allow_pickle=False``: the models' arrays (their
``to_arrays``), the training frames, and a JSON metadata string ``meta.json`` (format name,
version, joints, fps, action, state count, components kept, creation time, source, training
parameters, A's stature and B's placement relative to A).
"""

from __future__ import annotations

import io
import json
import time
from collections import deque
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .. import body_frame, cones, skeleton
from ..errors import InputError
from ..motion import Interaction
from ..npzfile import read_npz
from .contact import ContactCorrector, ContactModel, phase_features
from .dual_hmm import DualHMM
from .hmm import GaussianHMM, select_n_states
from .online import OnlineTrellis
from .pca import PCA
from .trellis import METHODS, TrellisGenerator

FORMAT = "vfriend-model-bundle"
VERSION = 1
#: The paper's range of state counts ("between 20 and 40, chosen experimentally").
STATE_CANDIDATES = tuple(range(20, 41, 5))


@dataclass(frozen=True)
class TrainingParameters:
    """How a bundle was trained (stored in its metadata).

    energy : eigen-energy kept by both PCAs.
    covariance_type : ``"full"`` or ``"diag"`` Gaussians of the HMMs.
    n_iter : Baum–Welch iterations of the HMMs.
    a_velocity : add the change of A's PCA coefficients per frame to the trellis's A
        features (D4), so that reaching out and withdrawing through the same pose differ.
    velocity_frames : that change measured over the last ``velocity_frames`` frames (a
        causal difference divided by the frames spanned; fewer at the start of a take).
    heading_smoothing_s : time constant (seconds) of the causal low-pass filter on A's heading
        that defines the frame B is expressed and placed in (0: A's raw per-frame heading).
    normalise_placement : replace each training take's mean standing offset of B (in A's
        frame) by the action's mean, keeping the motion about it.
    n_candidates, n_carried, continuity_weight, velocity_weight, timeline_weight,
        blend_frames : the trellis's (see :class:`pipeline.models.trellis.TrellisGenerator`).
    contact : learn where and when the pairs touch (:class:`pipeline.models.contact.ContactModel`)
        and make the generated friend touch the person, and not pass into them, accordingly.
    phase_features : add the interaction's phase to D4 — per contact pair, the distance from
        A's joint to where B's site meets it and its change per frame
        (:func:`pipeline.models.contact.phase_features`) — so the friend reaches out as A does.
        Off by default: on the synthesised test seeds it made the handshake's contact start
        1.3 s off instead of 0.13 s (docs/models.md).
    contact_blend_s : seconds over which a contact eases in and out.

    The trellis defaults (64 nearest candidates plus the successors of the 8 best paths, a
    seam priced at 10 ordinary frame steps, A's velocity over 1 frame) were selected by
    leave-one-pair-out over hhi-butepage pairs 1-3 among 72 settings (docs/models.md): the
    best dozen lie within 3.5 mm of each other there, and this one, 0.3 mm from the best,
    makes about one seam a second where most of the others make 2-6.
    """

    energy: float = 0.95
    covariance_type: str = "full"
    n_iter: int = 50
    a_velocity: bool = True
    velocity_frames: int = 1
    heading_smoothing_s: float = 1.0
    normalise_placement: bool = True
    n_candidates: int = 64
    n_carried: int = 8
    continuity_weight: float = 1.0
    velocity_weight: float = 1.0
    timeline_weight: float = 10.0
    blend_frames: int = 8
    contact: bool = True
    phase_features: bool = False
    contact_blend_s: float = 0.2

    def trellis(self, method: str) -> TrellisGenerator:
        return TrellisGenerator(
            method=method,
            n_candidates=self.n_candidates,
            n_carried=self.n_carried,
            continuity_weight=self.continuity_weight,
            velocity_weight=self.velocity_weight,
            timeline_weight=self.timeline_weight,
            blend_frames=self.blend_frames,
        )


def smooth_heading(heading: np.ndarray, fps: float, time_constant_s: float) -> np.ndarray:
    """Causal low-pass filter of a heading track: ``(T,)`` radians → ``(T,)`` radians (continuous,
    not wrapped).

    A one-pole filter on the circle, ``s_t = s_{t-1} + alpha wrap(h_t - s_{t-1})``,
    ``alpha = 1 - exp(-1 / (tau fps))``, started at ``s_0 = h_0``: each step turns the
    filtered heading the short way towards the new one. (Filtering the unwrapped heading instead
    goes wrong when the heading jumps by about half a turn and back — a tracker's front/back
    flip: unwrapping may count the two jumps as one full turn, and the filter then chases that
    turn for seconds, carrying the friend once around the person.) ``time_constant_s = 0``
    returns the unwrapped heading. Causal, so a stream (:class:`OnlineFriend`) gets the same
    values.
    """
    heading = np.asarray(heading, float)
    if len(heading) == 0:
        return heading.copy()
    alpha = 1.0 - np.exp(-1.0 / (time_constant_s * fps)) if time_constant_s > 0 else 1.0
    smoothed = np.empty(len(heading))
    s = smoothed[0] = heading[0]
    for t in range(1, len(heading)):  # a recurrence through wrap(): not a linear filter
        s += alpha * float(body_frame.wrap_angle(heading[t] - s))
        smoothed[t] = s
    return smoothed


class ModelBundle:
    """One action's models and training frames.

    Two frames of reference are used, both attached to person A:

    - A's *body frame* (:func:`pipeline.body_frame.to_body_frame`: A's root and
      per-frame heading) for A's own pose: the PCA, the HMMs and the trellis's D4 see A there,
      as the tracker does;
    - A's *reference frame* (A's root and A's heading low-passed with time constant
      ``heading_smoothing_s``, :func:`smooth_heading`) for B: B is learnt and generated in it
      and placed back in the world by it. A's shoulder line turns by 10-30 degrees when A
      reaches out or when the depth sensor jitters, and at a metre's distance a frame turning
      with it would swing B sideways by 15-50 cm; the partner stands where A generally faces.

    Attributes
    ----------
    action : the action label (``handshake``, ``shaking``, ...).
    joints : the ``J`` joint names every pose uses.
    fps : frame rate of the training data (and of the input generation expects).
    pca_a : :class:`PCA` of A's flattened body-frame pose ``(3J,) → (Ka,)``.
    hmm : :class:`GaussianHMM` on A's PCA coefficients — the tracker's dynamics.
    pca_b : :class:`PCA` of B's flattened pose in A's reference frame ``(3J,) → (Kb,)``.
    dual : :class:`DualHMM` on (A coefficients ``(Ka,)``, B coefficients ``(Kb,)``).
    a_poses : ``(N, J, 3)`` A's training poses in A's body frame, metres.
    b_poses : ``(N, J, 3)`` B's training poses in A's reference frame, metres (row ``i``
        paired with ``a_poses[i]``; each take's standing offset normalised when
        ``normalise_placement``).
    lengths : ``(n_takes,)`` frames per training take, summing to ``N``.
    parameters : :class:`TrainingParameters`.
    contact : :class:`pipeline.models.contact.ContactModel` learnt from the training pairs (its
        ``weights_`` row ``i`` belongs to training frame ``i``), or None (bundles from before
        contact was learnt, or ``parameters.contact`` off): the friend is then not corrected.
    info : the rest of the metadata: ``stature`` (A's stature in metres, ``{"mean", "std",
        "per_take"}``, or None for joint sets other than the canonical 14), ``b_root_offset``
        (B's mean floor position ``(x, z)`` in A's reference frame, metres: x ahead of A, z to
        A's right), ``b_heading_offset`` (B's mean heading relative to A's, radians),
        ``seed``, ``source``, ``created``, ``takes``, ``frames``, ``train_seconds``.
    """

    def __init__(self, action: str, joints, fps: float, pca_a: PCA, hmm: GaussianHMM, pca_b: PCA,
                 dual: DualHMM, a_poses: np.ndarray, b_poses: np.ndarray, lengths: np.ndarray,
                 parameters: TrainingParameters, info: dict, contact: ContactModel | None = None):
        self.action = action
        self.joints = tuple(joints)
        self.fps = float(fps)
        self.pca_a, self.hmm, self.pca_b, self.dual = pca_a, hmm, pca_b, dual
        self.a_poses = np.asarray(a_poses, float)
        self.b_poses = np.asarray(b_poses, float)
        self.lengths = np.asarray(lengths, dtype=np.int64)
        self.parameters = parameters
        self.info = dict(info)
        self.contact = contact
        self._generators: dict[str, TrellisGenerator] = {}
        self._pose_index: cKDTree | None = None

    @property
    def n_states(self) -> int:
        return int(self.hmm.n_states)

    @property
    def stature(self) -> float | None:
        """Person A's mean stature over the training takes, metres (``info["stature"]["mean"]``;
        None for joint sets without head and ankles)."""
        mean = (self.info.get("stature") or {}).get("mean")
        return None if mean is None else float(mean)

    # ------------------------------------------------------------------ features

    def a_coefficients(self, a_local: np.ndarray) -> np.ndarray:
        """A's body-frame poses ``(T, J, 3)`` → PCA coefficients ``(T, Ka)``."""
        return self.pca_a.transform(a_local.reshape(len(a_local), -1))

    def a_features(self, a_local: np.ndarray, lengths=None) -> np.ndarray:
        """The trellis's A features of body-frame poses ``(T, J, 3)``: ``(T, Ka)`` or ``(T, 2 Ka)``.

        PCA coefficients, followed (``a_velocity``) by their backward difference per frame,
        zero at the first frame of each take (``lengths``, default one take) — causal, so
        online generation sees the same features as offline.
        """
        z = self.a_coefficients(a_local)
        lengths = np.asarray(lengths if lengths is not None else [len(z)], dtype=np.int64)
        parts = [z]
        if self.parameters.a_velocity:
            t = np.arange(len(z))
            take_start = np.repeat(np.cumsum(lengths) - lengths, lengths)
            back = np.maximum(t - self.parameters.velocity_frames, take_start)
            span = t - back
            parts.append((z - z[back]) / np.maximum(span, 1)[:, None])
        if self.uses_phase:
            parts.append(phase_features(a_local, self.contact, lengths))
        return np.hstack(parts) if len(parts) > 1 else z

    @property
    def uses_phase(self) -> bool:
        """Whether D4 sees the interaction's phase (``phase_features`` and contact pairs learnt)."""
        return bool(self.parameters.phase_features and self.contact is not None and self.contact.n_pairs)

    def corrector(self) -> ContactCorrector | None:
        """The contact and interpenetration correction of generated friends, or None without a
        contact model."""
        if self.contact is None or not self.parameters.contact:
            return None
        return ContactCorrector(self.contact, self.joints, self.stature or cones.DEFAULT_STATURE,
                                cones.stature_of(self.b_poses, self.joints))

    def contact_weights(self, rows) -> np.ndarray:
        """``(T,)`` chosen training rows → ``(T, P)`` their contact weights."""
        return self.contact.weights_[np.asarray(rows, np.intp)]

    def reference_frame(self, a_motion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A's reference frame per frame: world ``(T, J, 3)`` → ``(root (T, 2), heading (T,))``."""
        root = body_frame.root_position(a_motion, self.joints)
        heading = smooth_heading(body_frame.heading(a_motion, self.joints), self.fps,
                                 self.parameters.heading_smoothing_s)
        return root, heading

    def generator(self, method: str = "viterbi") -> TrellisGenerator:
        """The trellis over the training frames for ``method`` (built once, then reused)."""
        if method not in METHODS:
            raise InputError("method", f"expected one of {METHODS}, got {method!r}")
        if method not in self._generators:
            n = len(self.a_poses)
            self._generators[method] = self.parameters.trellis(method).fit(
                self.a_features(self.a_poses, self.lengths), self.b_poses.reshape(n, -1), self.lengths)
        return self._generators[method]

    # ------------------------------------------------------------------ generation

    def _check_motion(self, a_motion, name: str = "a_motion") -> np.ndarray:
        a = np.asarray(a_motion, dtype=float)
        if a.ndim != 3 or a.shape[1:] != (len(self.joints), 3):
            raise InputError(name, f"expected person A's motion of shape (T, {len(self.joints)}, 3) "
                                   f"in the model's joint set, got shape {a.shape}")
        if len(a) == 0 or not np.all(np.isfinite(a)):
            raise InputError(name, "expected at least one frame of finite positions")
        return a

    def _place(self, b_reference: np.ndarray, root: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """B in A's reference frame ``(T, J, 3)`` or ``(T, 3J)`` → world ``(T, J, 3)``, with A's
        ``root`` ``(T, 2)`` and ``heading`` ``(T,)`` (:meth:`reference_frame`)."""
        return body_frame.from_body_frame(b_reference.reshape(len(root), len(self.joints), 3), root, heading)

    def generate(self, a_motion, method: str = "viterbi", lag: int | None = None) -> np.ndarray:
        """The friend for person A's motion.

        a_motion : ``(T, J, 3)`` world poses of A (metres, y up) in the model's joint set, at
            the model's ``fps``.
        method : ``"viterbi"`` or ``"paper"`` (the trellis's search).
        lag : None for offline generation over the whole input; an integer for online
            fixed-lag generation (each frame decided ``lag`` frames after it arrives, as
            :class:`OnlineFriend` does; ``"viterbi"`` only).

        Returns ``(T, J, 3)`` world poses of B.
        """
        a = self._check_motion(a_motion)
        if lag is not None:
            if method != "viterbi":
                raise InputError("method", "online fixed-lag generation needs method='viterbi'")
            online = OnlineFriend(self, lag=lag)
            emitted = [b for pose in a for _, b in online.push(pose)] + [b for _, b in online.flush()]
            return np.stack(emitted)
        a_local = body_frame.to_body_frame(a, self.joints)[0]
        generator = self.generator(method)
        root, heading = self.reference_frame(a)
        b = self._place(generator.generate(self.a_features(a_local)), root, heading)
        corrector = self.corrector()
        if corrector is None:
            return b
        return corrector.correct(a, b, heading, self.contact_weights(generator.indices_))

    def nearest_neighbour(self, a_motion) -> np.ndarray:
        """Baseline: per frame, B's training frame paired with the nearest A pose (Mahalanobis
        distance over A's PCA coefficients). ``(T, J, 3)`` world → ``(T, J, 3)`` world."""
        a = self._check_motion(a_motion)
        if self._pose_index is None:
            self._pose_index = cKDTree(self._whiten_pose(self.a_coefficients(self.a_poses)))
        z = self.a_coefficients(body_frame.to_body_frame(a, self.joints)[0])
        _, rows = self._pose_index.query(self._whiten_pose(z))
        return self._place(self.b_poses[rows], *self.reference_frame(a))

    def _whiten_pose(self, z: np.ndarray) -> np.ndarray:
        # PCA coefficients are uncorrelated over the training frames: dividing by their
        # standard deviations makes Euclidean distance the Mahalanobis distance.
        return z / np.sqrt(np.maximum(self.pca_a.explained_variance_, 1e-12))

    def state_mean(self, a_motion) -> np.ndarray:
        """Baseline: the dual HMM's Viterbi states of A, each replaced by its B mean.
        ``(T, J, 3)`` world → ``(T, J, 3)`` world."""
        a = self._check_motion(a_motion)
        z_a = self.a_coefficients(body_frame.to_body_frame(a, self.joints)[0])
        z_b = self.dual.state_mean_sequence(z_a, [len(a)])
        return self._place(self.pca_b.inverse_transform(z_b), *self.reference_frame(a))

    def mean_pose(self, a_motion) -> np.ndarray:
        """Baseline: B's mean training pose in A's reference frame, held still, placed with A.
        ``(T, J, 3)`` world → ``(T, J, 3)`` world. What a pose error rewards when B cannot be
        predicted: the average."""
        a = self._check_motion(a_motion)
        return self._place(np.broadcast_to(self.b_poses.mean(axis=0), a.shape), *self.reference_frame(a))

    def online(self, lag: int = 10) -> "OnlineFriend":
        """A streaming generator of the friend with decision lag ``lag`` frames."""
        return OnlineFriend(self, lag=lag)

    # ------------------------------------------------------------------ the file

    def metadata(self) -> dict:
        """The JSON metadata stored beside the arrays."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "action": self.action,
            "joints": list(self.joints),
            "fps": self.fps,
            "n_states": self.n_states,
            "components": {"a": int(self.pca_a.n_components_), "b": int(self.pca_b.n_components_)},
            "parameters": asdict(self.parameters),
            **({"contact": self.contact.metadata()} if self.contact is not None else {}),
            **self.info,
        }

    def save(self, path) -> Path:
        """Write the bundle to ``path`` (one ``.npz``; the name is used as given)."""
        path = Path(path)
        arrays = {}
        arrays.update(self.pca_a.to_arrays("pca_a"))
        arrays.update(self.hmm.to_arrays("hmm"))
        arrays.update(self.pca_b.to_arrays("pca_b"))
        arrays.update(self.dual.to_arrays("dual"))
        arrays["frames.a"] = self.a_poses
        arrays["frames.b"] = self.b_poses
        arrays["frames.lengths"] = self.lengths
        if self.contact is not None:
            arrays.update(self.contact.to_arrays("contact"))
        arrays["meta.json"] = np.array(json.dumps(self.metadata()))
        if path.parent and not path.parent.exists():
            raise InputError(path, f"folder {path.parent} does not exist")
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        path.write_bytes(buffer.getvalue())
        return path

    @classmethod
    def load(cls, path) -> "ModelBundle":
        """Read a bundle written by :meth:`save`; InputError naming the file for anything else."""
        path = Path(path)
        arrays = read_npz(path, "model bundle")
        if "meta.json" not in arrays:
            raise InputError(path, "not a model bundle: no meta.json metadata")
        try:
            meta = json.loads(str(arrays.pop("meta.json")))
        except json.JSONDecodeError as exc:
            raise InputError(path, f"corrupt metadata: {exc}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            found = meta.get("format") if isinstance(meta, dict) else None
            raise InputError(path, f"not a model bundle: format {found!r}, expected {FORMAT!r}")
        version = meta.get("version")
        if not isinstance(version, int) or version > VERSION or version < 1:
            raise InputError(path, f"model bundle version {version!r} is not supported: this software reads "
                                   f"version {VERSION} and older; retrain the model or upgrade")
        try:
            stored = _LEGACY_PARAMETERS | meta["parameters"]
            for name in _RETIRED_PARAMETERS:
                stored.pop(name, None)
            parameters = TrainingParameters(**stored)
            joints = tuple(meta["joints"])
            bundle = cls(
                action=str(meta["action"]), joints=joints, fps=float(meta["fps"]),
                pca_a=PCA.from_arrays(arrays, "pca_a"), hmm=GaussianHMM.from_arrays(arrays, "hmm"),
                pca_b=PCA.from_arrays(arrays, "pca_b"), dual=DualHMM.from_arrays(arrays, "dual"),
                a_poses=arrays["frames.a"], b_poses=arrays["frames.b"], lengths=arrays["frames.lengths"],
                parameters=parameters,
                info={k: v for k, v in meta.items() if k not in _OWN_META},
                contact=ContactModel.from_arrays(arrays, "contact", joints, meta["contact"])
                if "contact.pairs" in arrays else None,
            )
        except InputError as exc:
            raise InputError(path, f"corrupt model bundle: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(path, f"corrupt model bundle: missing or malformed {exc}") from None
        n, j = len(bundle.a_poses), len(joints)
        if (bundle.a_poses.shape != (n, j, 3) or bundle.b_poses.shape != (n, j, 3)
                or bundle.lengths.ndim != 1 or int(bundle.lengths.sum()) != n
                or bundle.pca_a.mean_.shape != (3 * j,) or bundle.pca_b.mean_.shape != (3 * j,)):
            raise InputError(path, f"corrupt model bundle: training frames {bundle.a_poses.shape}, "
                                   f"{bundle.b_poses.shape} do not match {j} joints and the stored models")
        return bundle


_OWN_META = {"format", "version", "action", "joints", "fps", "n_states", "components", "parameters", "contact"}
#: Training parameters added after the first bundles were written, with the values that
#: reproduce those bundles' generation (a file that lacks a field was made without it).
_LEGACY_PARAMETERS = {"n_carried": 0, "velocity_frames": 1, "contact": False, "phase_features": False}
#: Training parameters since dropped that files written before still carry: they only changed
#: the training, whose result the file holds, so they are ignored.
_RETIRED_PARAMETERS = ("normalise_stature",)


class OnlineFriend:
    """The friend generated while person A's poses arrive, one at a time.

    Each pushed pose is turned into A's features and reference frame with the same causal
    recurrences as :meth:`ModelBundle.generate` (velocity from the previous frame, heading
    low-passed), fed to an :class:`~pipeline.models.online.OnlineTrellis`, and each decided B
    frame is placed in the world with the reference frame of *its* input frame.

    Parameters
    ----------
    bundle : the trained :class:`ModelBundle`.
    lag : frames between A's pose arriving and B's pose for it being emitted.
    """

    def __init__(self, bundle: ModelBundle, lag: int = 10):
        self.bundle = bundle
        self.lag = lag
        self._trellis = OnlineTrellis(bundle.generator("viterbi"), lag=lag)
        self._corrector = bundle.corrector()
        tau = bundle.parameters.heading_smoothing_s  # the recurrence of smooth_heading, one step at a time
        self._alpha = 1.0 - np.exp(-1.0 / (tau * bundle.fps)) if tau > 0 else 1.0
        self.reset()

    def reset(self) -> None:
        """Forget the stream; the next :meth:`push` is frame 0."""
        self._trellis.reset()
        self._history: deque[np.ndarray] = deque(maxlen=self.bundle.parameters.velocity_frames)
        self._smoothed = 0.0
        self._frames: dict[int, tuple[np.ndarray, float, np.ndarray]] = {}  # t -> (root (2,), heading, A's pose)
        self._phase: np.ndarray | None = None  # the previous frame's phase distances
        self._t = 0

    def push(self, a_pose) -> list[tuple[int, np.ndarray]]:
        """Add A's world pose ``(J, 3)`` of the next frame → ``[(t, B's world pose (J, 3))]``
        for the frames decided now (none during the first ``lag`` frames)."""
        bundle = self.bundle
        pose = bundle._check_motion(np.asarray(a_pose, float)[None], name="a_pose")
        local, root, raw = body_frame.to_body_frame(pose, bundle.joints)
        z = bundle.a_coefficients(local)[0]
        parts = [z]
        if bundle.parameters.a_velocity:
            history = self._history  # the last velocity_frames coefficients, oldest first
            parts.append((z - history[0]) / len(history) if history else np.zeros_like(z))
            history.append(z)
        if bundle.uses_phase:  # phase_features, one frame: distance, and its change since the last frame
            distance = phase_features(local, bundle.contact, [1])[0, : bundle.contact.n_pairs]
            parts.append(np.concatenate([distance, distance - self._phase if self._phase is not None else 0.0 * distance]))
            self._phase = distance
        x = np.concatenate(parts) if len(parts) > 1 else z
        raw = float(raw[0])
        if self._t == 0:
            self._smoothed = raw
        else:  # the recurrence of smooth_heading, one step
            self._smoothed += self._alpha * float(body_frame.wrap_angle(raw - self._smoothed))
        self._frames[self._t] = (root[0], self._smoothed, pose[0])
        self._t += 1
        return self._place(self._trellis.push(x))

    def flush(self) -> list[tuple[int, np.ndarray]]:
        """End of input: every frame not yet emitted, in order; then :meth:`reset`."""
        out = self._place(self._trellis.flush())
        self.reset()
        return out

    def _place(self, decided) -> list[tuple[int, np.ndarray]]:
        out = []
        rows = self._trellis.emitted_rows
        for (t, b_flat), row in zip(decided, rows):
            root, heading, a_pose = self._frames.pop(t)
            local = b_flat.reshape(len(self.bundle.joints), 3)
            b = body_frame.from_body_frame(local, root, heading)
            if self._corrector is not None:
                b = self._corrector.correct(a_pose[None], b[None], np.array([heading]),
                                            self.bundle.contact_weights([row]))[0]
            out.append((t, b))
        return out


# ---------------------------------------------------------------------- training

def _stature(interactions: list[Interaction]) -> dict | None:
    """A's stature per take (metres) where the joint set has a head and ankles, else None."""
    if tuple(interactions[0].joints) != skeleton.JOINTS:
        return None
    per_take = [skeleton.height(it.a.positions) for it in interactions]
    return {"mean": float(np.mean(per_take)), "std": float(np.std(per_take)), "per_take": per_take}


def _check(interactions) -> tuple[str, tuple[str, ...], float]:
    if not interactions:
        raise InputError("interactions", "no training takes given")
    labels = sorted({it.label for it in interactions})
    if len(labels) != 1:
        raise InputError("interactions", f"a model is trained for one action, got takes of {labels}; choose one")
    joints, fps = interactions[0].joints, interactions[0].fps
    for it in interactions:
        if it.joints != joints:
            raise InputError(it.name or "interactions", f"joint set {it.joints} differs from {joints}")
        if abs(it.fps - fps) > 1e-6:
            raise InputError(it.name or "interactions", f"fps {it.fps} differs from {fps}")
        if it.frames < 2:
            raise InputError(it.name or "interactions", "a take needs at least 2 frames")
    return labels[0], joints, fps


def _in_reference_frame(take: Interaction, joints, fps: float, time_constant_s: float) -> np.ndarray:
    """B of one take in A's reference frame (A's root, A's low-passed heading): ``(T, J, 3)``."""
    root = body_frame.root_position(take.a.positions, joints)
    heading = smooth_heading(body_frame.heading(take.a.positions, joints), fps, time_constant_s)
    return skeleton.to_local(take.b.positions, root, heading)


def _normalise_placement(b_takes: list[np.ndarray], joints) -> list[np.ndarray]:
    """Shift each take's B (in A's frame) so its mean floor position is the mean over all takes.

    Where a pair happened to stand (10-50 cm apart from pair to pair in the real data) is not
    told by A's motion; the friend stands at the typical offset and keeps each take's motion
    about it (being pushed back, stepping in).
    """
    take_means = [body_frame.root_position(b, joints).mean(axis=0) for b in b_takes]
    overall = np.average(take_means, axis=0, weights=[len(b) for b in b_takes])
    out = []
    for b, mean in zip(b_takes, take_means):
        shifted = b.copy()
        shifted[..., 0] += overall[0] - mean[0]
        shifted[..., 2] += overall[1] - mean[1]
        out.append(shifted)
    return out


def train_model(interactions: list[Interaction], n_states: int | None = None, seed: int = 0,
                parameters: TrainingParameters | None = None, source: str = "") -> ModelBundle:
    """Train one action's bundle from two-person takes (see the module docstring for the steps).

    interactions : takes of ONE action, all in one joint set and frame rate (any joint set
        with shoulders, e.g. the canonical 14 or the 8-joint upper body).
    n_states : HMM states; None chooses by BIC among :data:`STATE_CANDIDATES`.
    seed : random seed of the HMMs' initialisation.
    parameters : :class:`TrainingParameters` (default: the documented defaults).
    source : a description of the training data, stored in the metadata.
    """
    started = time.perf_counter()
    parameters = parameters or TrainingParameters()
    action, joints, fps = _check(interactions)
    a_local = np.concatenate([body_frame.to_body_frame(it.a.positions, joints)[0] for it in interactions])
    b_takes = [_in_reference_frame(it, joints, fps, parameters.heading_smoothing_s) for it in interactions]
    if parameters.normalise_placement:
        b_takes = _normalise_placement(b_takes, joints)
    b_local = np.concatenate(b_takes)
    lengths = np.array([it.frames for it in interactions], dtype=np.int64)
    # Always learnt (cheap): the evaluation measures contact with it even where it is not enforced.
    headings = [smooth_heading(body_frame.heading(it.a.positions, joints), fps, parameters.heading_smoothing_s)
                for it in interactions]
    contact = ContactModel(blend_s=parameters.contact_blend_s).fit(
        [it.a.positions for it in interactions], [it.b.positions for it in interactions], headings, joints, fps)
    n = len(a_local)

    # (1) PCA of A, (2) the single-person HMM.
    pca_a = PCA(energy=parameters.energy).fit(a_local.reshape(n, -1))
    z_a = pca_a.transform(a_local.reshape(n, -1))
    if n_states is None:
        n_states, _ = select_n_states(z_a, lengths, candidates=STATE_CANDIDATES, criterion="bic", random_state=seed,
                                      covariance_type=parameters.covariance_type, n_iter=parameters.n_iter)
    n_states = int(n_states)
    if n_states < 1 or n_states > n:
        raise InputError("n_states", f"expected 1 to {n} states (one per training frame at most), got {n_states}")
    hmm = GaussianHMM(n_states=n_states, covariance_type=parameters.covariance_type, n_iter=parameters.n_iter,
                      random_state=seed).fit(z_a, lengths)

    # (3) B's block of the two-person PCA, (4) the dual HMM.
    pca_b = PCA(energy=parameters.energy).fit(b_local.reshape(n, -1))
    z_b = pca_b.transform(b_local.reshape(n, -1))
    dual = DualHMM(n_states=n_states, covariance_type=parameters.covariance_type, n_iter=parameters.n_iter,
                   random_state=seed).fit(z_a, z_b, lengths)

    # Where B stands relative to A (for placing a friend where no A root is available).
    b_root = body_frame.root_position(b_local, joints)
    b_heading = body_frame.heading(b_local, joints)
    info = {
        "stature": _stature(interactions),
        "b_root_offset": b_root.mean(axis=0).tolist(),
        "b_heading_offset": float(np.arctan2(np.sin(b_heading).mean(), np.cos(b_heading).mean())),
        "seed": int(seed),
        "source": source,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "takes": len(interactions),
        "frames": int(n),
    }
    bundle = ModelBundle(action, joints, fps, pca_a, hmm, pca_b, dual, a_local, b_local, lengths, parameters, info,
                         contact=contact)
    bundle.generator("viterbi")  # (5) the trellis over the training frames
    bundle.info["train_seconds"] = round(time.perf_counter() - started, 3)
    return bundle
