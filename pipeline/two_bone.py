"""Analytic two-bone inverse kinematics: the one limb solver every layer uses.

The synthesiser (:mod:`pipeline.mocap.ik`) builds arms and legs with it, and the friend's
contact correction (:mod:`pipeline.models.contact`) moves the friend's hand onto the person's
with it. Vectorised over any leading dimensions.
"""

from __future__ import annotations

import numpy as np


def two_bone_ik(root: np.ndarray, target: np.ndarray, upper, lower, pole: np.ndarray):
    """Analytic two-bone inverse kinematics.

    Parameters
    ----------
    root, target : ``(..., 3)`` positions of the limb's root (shoulder, hip) and of the goal for
        its end (wrist, ankle).
    upper, lower : bone lengths, metres: floats, or ``(...)`` arrays (one limb a frame).
    pole : ``(..., 3)`` direction the middle joint (elbow, knee) bends towards; only its part
        perpendicular to root → target matters.

    Returns
    -------
    ``(middle, end, extension)``: ``(..., 3)`` joint positions with ``|middle - root| = upper``
    and ``|end - middle| = lower`` exactly, and ``(...)`` the root-to-target distance over
    ``upper + lower``. ``end`` equals ``target`` where the target is within reach; otherwise it
    lies on the line towards the target at the longest reach.
    """
    upper, lower = np.asarray(upper, float), np.asarray(lower, float)
    reach = target - root
    distance = np.linalg.norm(reach, axis=-1)
    axis = reach / np.maximum(distance, 1e-9)[..., None]
    d = np.clip(distance, np.abs(upper - lower) + 1e-6, (upper + lower) * (1.0 - 1e-7))
    bend = pole - np.sum(pole * axis, axis=-1, keepdims=True) * axis
    bend /= np.maximum(np.linalg.norm(bend, axis=-1, keepdims=True), 1e-9)
    along = (upper**2 - lower**2 + d**2) / (2.0 * d)
    across = np.sqrt(np.maximum(upper**2 - along**2, 0.0))
    middle = root + along[..., None] * axis + across[..., None] * bend
    end = root + d[..., None] * axis
    return middle, end, distance / (upper + lower)
