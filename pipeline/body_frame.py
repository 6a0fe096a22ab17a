"""The body frame: where a person stands and faces, and their pose relative to that, for any joint set.

A world pose is split into where the person stands and which way they face (the *root*:
floor position ``(x, z)`` and heading, radians about +y, 0 facing +x) and the *body-frame
pose*: the joints relative to that root, forward +x, up +y, the person's left -z, heights
kept absolute (so feet stay on the floor). The single-person PCA/HMM model the body-frame
pose; the tracker searches root and PCA coefficients; the friend is generated in the real
person's body frame and placed back with the real person's root.

Root and heading by joint set:

- root: midpoint of the hips if the set has ``left_hip``/``right_hip``, else ``pelvis``,
  ``torso``, ``neck`` (the first present), projected on the floor;
- heading: perpendicular to the left→right line across the shoulders (and hips where present).
"""

from __future__ import annotations

import numpy as np

from . import skeleton


def _index(joints: tuple[str, ...], name: str) -> int | None:
    return joints.index(name) if name in joints else None


def root_position(positions: np.ndarray, joints: tuple[str, ...] = skeleton.JOINTS) -> np.ndarray:
    """Floor position of the root: ``(..., J, 3)`` → ``(..., 2)`` as ``(x, z)``, metres."""
    lh, rh = _index(joints, "left_hip"), _index(joints, "right_hip")
    if lh is not None and rh is not None:
        root = 0.5 * (positions[..., lh, :] + positions[..., rh, :])
    else:
        name = next((n for n in ("pelvis", "torso", "neck") if n in joints), None)
        if name is None:
            raise ValueError(f"no root joint (hips, pelvis, torso or neck) among {joints}")
        root = positions[..., joints.index(name), :]
    return root[..., [0, 2]]


def heading(positions: np.ndarray, joints: tuple[str, ...] = skeleton.JOINTS) -> np.ndarray:
    """Facing angle about +y (0 faces +x), radians: ``(..., J, 3)`` → ``(...)``."""
    across = np.zeros(positions.shape[:-2] + (3,))
    found = False
    for part in ("shoulder", "hip"):
        left, right = _index(joints, f"left_{part}"), _index(joints, f"right_{part}")
        if left is not None and right is not None:
            across = across + positions[..., right, :] - positions[..., left, :]
            found = True
    if not found:
        raise ValueError(f"no left/right shoulders or hips among {joints} to find the facing direction")
    # forward = up x across  ->  (across_z, 0, -across_x); angle of (fx, -fz) about +y.
    return np.arctan2(across[..., 0], across[..., 2])


def to_body_frame(positions: np.ndarray, joints: tuple[str, ...] = skeleton.JOINTS):
    """Split world poses into body-frame poses and roots.

    ``positions``: ``(..., J, 3)`` → ``(local (..., J, 3), root (..., 2), heading (...))``.
    """
    root = root_position(positions, joints)
    angle = heading(positions, joints)
    return skeleton.to_local(positions, root, angle), root, angle


def from_body_frame(local: np.ndarray, root: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`to_body_frame`: ``(..., J, 3)`` body-frame poses placed at ``root``, ``angle``."""
    return skeleton.to_world(local, root, angle)


def relative_to(positions: np.ndarray, reference: np.ndarray, joints: tuple[str, ...] = skeleton.JOINTS) -> np.ndarray:
    """Express ``positions`` (``(..., J, 3)``, e.g. person B) in the body frame of ``reference`` (person A)."""
    root = root_position(reference, joints)
    return skeleton.to_local(positions, root, heading(reference, joints))


def floor_heading(direction: np.ndarray) -> np.ndarray:
    """The heading (radians about +y, 0 faces +x) of facing along floor directions ``(..., 2)``
    given as ``(x, z)``: forward is ``(cos h, 0, −sin h)``. Returns ``(...)``."""
    direction = np.asarray(direction, float)
    return np.arctan2(-direction[..., 1], direction[..., 0])


def wrap_angle(angle):
    """Angles in radians mapped to ``(-π, π]`` (arrays elementwise; a float for a float)."""
    return np.angle(np.exp(1j * np.asarray(angle, float)))
