"""The canonical body of the paper: 14 vertices joined by 16 segments, each a truncated cone.

Plain data shared by the synthesiser, the tracker, the renderer and the models.

Coordinates: metres, right-handed world frame, y up, the floor is the plane y = 0.
A pose is a ``(J, 3)`` array in the order of :data:`JOINTS`; a motion is ``(T, J, 3)``.

Vertex meanings (what a reader maps onto them):

- ``head``: the crown, the top of the head;
- ``neck``: the base of the neck, between the shoulders (C7);
- ``*_shoulder``, ``*_elbow``, ``*_wrist``: joint centres of the arm;
- ``*_hip``: hip joint centres; ``*_knee``; ``*_ankle``: ankle joint centres.

"left" and "right" are the person's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

JOINTS: tuple[str, ...] = (
    "head",
    "neck",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_hip",
    "right_knee",
    "right_ankle",
)
N_JOINTS = len(JOINTS)
INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINTS)}

#: Kinematic tree rooted at the neck, as ``{child: parent}``.
PARENT_OF: dict[str, str | None] = {
    "head": "neck",
    "neck": None,
    "left_shoulder": "neck",
    "left_elbow": "left_shoulder",
    "left_wrist": "left_elbow",
    "right_shoulder": "neck",
    "right_elbow": "right_shoulder",
    "right_wrist": "right_elbow",
    "left_hip": "neck",
    "left_knee": "left_hip",
    "left_ankle": "left_knee",
    "right_hip": "neck",
    "right_knee": "right_hip",
    "right_ankle": "right_knee",
}
#: ``PARENTS[j]`` is the parent vertex index of ``j`` (-1 for the root).
PARENTS: tuple[int, ...] = tuple(-1 if PARENT_OF[n] is None else INDEX[PARENT_OF[n]] for n in JOINTS)


@dataclass(frozen=True)
class Segment:
    """One truncated cone between two vertices.

    ``radius_start`` / ``radius_end`` are the cone radii at ``start`` and ``end`` as fractions
    of body height (multiply by the height in metres).
    """

    name: str
    start: int
    end: int
    radius_start: float
    radius_end: float


def _segment(name: str, start: str, end: str, r0: float, r1: float) -> Segment:
    return Segment(name, INDEX[start], INDEX[end], r0, r1)


#: The 16 segments: the 13 edges of the kinematic tree plus both torso sides and the pelvis.
#: Radii follow average adult anthropometry (fractions of stature).
SEGMENTS: tuple[Segment, ...] = (
    _segment("head", "neck", "head", 0.040, 0.052),
    _segment("left_clavicle", "neck", "left_shoulder", 0.045, 0.038),
    _segment("right_clavicle", "neck", "right_shoulder", 0.045, 0.038),
    _segment("left_upper_arm", "left_shoulder", "left_elbow", 0.030, 0.024),
    _segment("left_forearm", "left_elbow", "left_wrist", 0.023, 0.018),
    _segment("right_upper_arm", "right_shoulder", "right_elbow", 0.030, 0.024),
    _segment("right_forearm", "right_elbow", "right_wrist", 0.023, 0.018),
    _segment("left_trunk", "neck", "left_hip", 0.060, 0.055),
    _segment("right_trunk", "neck", "right_hip", 0.060, 0.055),
    _segment("left_flank", "left_shoulder", "left_hip", 0.040, 0.045),
    _segment("right_flank", "right_shoulder", "right_hip", 0.040, 0.045),
    _segment("pelvis", "left_hip", "right_hip", 0.055, 0.055),
    _segment("left_thigh", "left_hip", "left_knee", 0.045, 0.030),
    _segment("left_shank", "left_knee", "left_ankle", 0.030, 0.020),
    _segment("right_thigh", "right_hip", "right_knee", 0.045, 0.030),
    _segment("right_shank", "right_knee", "right_ankle", 0.030, 0.020),
)
N_SEGMENTS = len(SEGMENTS)
SEGMENT_START = np.array([s.start for s in SEGMENTS], dtype=np.intp)
SEGMENT_END = np.array([s.end for s in SEGMENTS], dtype=np.intp)
#: ``(16, 2)`` cone radii at start and end, fractions of height.
SEGMENT_RADII = np.array([[s.radius_start, s.radius_end] for s in SEGMENTS], dtype=float)

#: Pairs of (left, right) vertex indices, for mirroring.
MIRROR: tuple[int, ...] = tuple(
    INDEX[n.replace("left_", "right_")] if n.startswith("left_")
    else INDEX[n.replace("right_", "left_")] if n.startswith("right_")
    else INDEX[n]
    for n in JOINTS
)

#: Heights of the vertices above the floor for an upright person, as fractions of stature
#: (Drillis & Contini / Winter's segment proportions).
_REST_HEIGHT = {
    "head": 1.000,
    "neck": 0.870,
    "shoulder": 0.818,
    "elbow": 0.630,
    "wrist": 0.485,
    "hip": 0.530,
    "knee": 0.285,
    "ankle": 0.039,
}
SHOULDER_HALF_WIDTH = 0.129  # biacromial breadth / 2, fraction of stature
HIP_HALF_WIDTH = 0.095
#: Ankle height above the floor when standing, as a fraction of stature.
ANKLE_HEIGHT = _REST_HEIGHT["ankle"]
#: Stature over the crown-to-ankle distance of an upright pose.
STATURE_PER_CROWN_TO_ANKLE = 1.0 / (1.0 - ANKLE_HEIGHT)


def rest_pose(height: float = 1.75, root: tuple[float, float] = (0.0, 0.0), heading: float = 0.0) -> np.ndarray:
    """An upright standing pose, arms hanging at the sides.

    Parameters
    ----------
    height : stature in metres.
    root : ``(x, z)`` floor position of the pelvis, metres.
    heading : facing direction, radians about +y; 0 faces +x (the person's left is -z).

    Returns
    -------
    ``(14, 3)`` pose in metres, ankles at :data:`ANKLE_HEIGHT` × height above the floor.
    """
    # Body frame: forward +x, up +y, the person's left is -z.
    local = np.zeros((N_JOINTS, 3))
    for name, i in INDEX.items():
        part = name.split("_")[-1]
        local[i, 1] = _REST_HEIGHT[part] * height
        if name.startswith("left_") or name.startswith("right_"):
            side = -1.0 if name.startswith("left_") else 1.0
            half = HIP_HALF_WIDTH if part in ("hip", "knee", "ankle") else SHOULDER_HALF_WIDTH
            local[i, 2] = side * half * height
    # Arms hang slightly outside the shoulders' vertical line.
    for name in ("elbow", "wrist"):
        for side, sign in (("left", -1.0), ("right", 1.0)):
            local[INDEX[f"{side}_{name}"], 2] += sign * 0.01 * height
    return to_world(local, root, heading)


def heading_rotation(heading: float | np.ndarray) -> np.ndarray:
    """Rotation matrices about +y. ``heading``: scalar or ``(...)`` radians → ``(..., 3, 3)``."""
    h = np.asarray(heading, dtype=float)
    c, s = np.cos(h), np.sin(h)
    rot = np.zeros(h.shape + (3, 3))
    rot[..., 0, 0] = c
    rot[..., 0, 2] = s
    rot[..., 1, 1] = 1.0
    rot[..., 2, 0] = -s
    rot[..., 2, 2] = c
    return rot


def to_world(local: np.ndarray, root: tuple[float, float] | np.ndarray, heading: float | np.ndarray) -> np.ndarray:
    """Place body-frame points (forward +x, up +y) at floor position ``root`` = (x, z) facing ``heading``.

    ``local``: ``(..., J, 3)``; ``root``: ``(2,)`` or ``(..., 2)``; ``heading``: scalar or ``(...)``.
    Rotating +x by ``heading`` about +y gives the facing direction ``(cos h, 0, -sin h)``.
    """
    rot = heading_rotation(heading)
    world = np.einsum("...ij,...kj->...ki", rot, local)
    root = np.asarray(root, dtype=float)
    world[..., 0] += root[..., 0, None]
    world[..., 2] += root[..., 1, None]
    return world


def to_local(world: np.ndarray, root: np.ndarray, heading: float | np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_world`: world points ``(..., J, 3)`` into the body frame at ``root``, ``heading``."""
    root = np.asarray(root, dtype=float)
    shifted = np.array(world, dtype=float, copy=True)
    shifted[..., 0] -= root[..., 0, None]
    shifted[..., 2] -= root[..., 1, None]
    rot = heading_rotation(heading)
    return np.einsum("...ji,...kj->...ki", rot, shifted)


def bone_lengths(motion: np.ndarray, segments: tuple[Segment, ...] = SEGMENTS) -> np.ndarray:
    """Segment lengths in metres: ``(..., J, 3)`` → ``(..., n_segments)``."""
    start = np.array([s.start for s in segments], dtype=np.intp)
    end = np.array([s.end for s in segments], dtype=np.intp)
    return np.linalg.norm(motion[..., end, :] - motion[..., start, :], axis=-1)


def pelvis(motion: np.ndarray) -> np.ndarray:
    """Root (pelvis) position, the midpoint of the hips: ``(..., 14, 3)`` → ``(..., 3)``."""
    return 0.5 * (motion[..., INDEX["left_hip"], :] + motion[..., INDEX["right_hip"], :])


def facing(motion: np.ndarray) -> np.ndarray:
    """Facing direction on the floor, a unit vector ``(..., 3)`` with y = 0.

    Forward is up × (left → right) averaged over shoulders and hips, i.e. perpendicular to the
    line across the body, pointing the way the chest faces.
    """
    across = (
        motion[..., INDEX["right_shoulder"], :] - motion[..., INDEX["left_shoulder"], :]
        + motion[..., INDEX["right_hip"], :] - motion[..., INDEX["left_hip"], :]
    )
    forward = np.stack([across[..., 2], np.zeros_like(across[..., 0]), -across[..., 0]], axis=-1)
    norm = np.linalg.norm(forward, axis=-1, keepdims=True)
    return forward / np.maximum(norm, 1e-9)


def heading_angle(motion: np.ndarray) -> np.ndarray:
    """Facing as an angle about +y (0 faces +x), radians: ``(..., 14, 3)`` → ``(...)``."""
    f = facing(motion)
    return np.arctan2(-f[..., 2], f[..., 0])


def height(motion: np.ndarray) -> float:
    """Stature in metres estimated from a pose or motion: crown above the lower ankle, plus the ankle height.

    Uses the 90th percentile over frames so crouching or stepping frames do not bias it.
    """
    motion = np.asarray(motion, dtype=float).reshape(-1, N_JOINTS, 3)
    ankles = np.minimum(motion[:, INDEX["left_ankle"], 1], motion[:, INDEX["right_ankle"], 1])
    crown_to_ankle = motion[:, INDEX["head"], 1] - ankles
    return float(np.percentile(crown_to_ankle, 90) * STATURE_PER_CROWN_TO_ANKLE)


def cone_radii(stature: float) -> np.ndarray:
    """``(16, 2)`` cone radii in metres for a person of ``stature`` metres."""
    return SEGMENT_RADII * stature


#: Root joints of other joint sets (real data), used when a set has no canonical root.
_OTHER_ROOTS = ("pelvis", "torso", "hips", "spine")


def edges_for(joints: tuple[str, ...] | list[str]) -> tuple[tuple[int, int], ...]:
    """Bone edges ``(parent, child)`` for any joint set whose names follow the canonical ones.

    Each joint is attached to its nearest ancestor (in the canonical tree :data:`PARENT_OF`)
    that the set contains; a joint with none is attached to the set's root (``neck`` if present,
    else one of ``pelvis``/``torso``/``hips``/``spine``). Used to measure bone lengths of the
    canonical body and of real data such as the 8-joint upper body (torso, head, shoulders,
    elbows, wrists).
    """
    index = {name: i for i, name in enumerate(joints)}
    root = next((r for r in ("neck",) + _OTHER_ROOTS if r in index), None)
    edges = []
    for name, child in index.items():
        if name == root:
            continue
        parent = PARENT_OF.get(name)
        while parent is not None and parent not in index:
            parent = PARENT_OF.get(parent)
        if parent is None:
            parent = root
        if parent is not None and parent != name:
            edges.append((index[parent], child))
    return tuple(edges)
