"""Kinematics of the synthetic body: a rigid trunk placed by forward kinematics, limbs by
analytic two-bone inverse kinematics.

Every bone keeps the length it has in :func:`pipeline.skeleton.rest_pose` for the person's
stature, so bone lengths are exactly constant over a motion: the trunk (head, neck, shoulders,
hips) is one rigid body (all 16 cone segments except the limbs keep their length too), and
each limb is solved from its root (shoulder or hip) to a target (wrist or ankle) with the
middle joint (elbow or knee) bent towards a pole direction (:func:`pipeline.two_bone.two_bone_ik`,
in the base layer because the friend's contact correction uses it too).

All functions are vectorised over frames: inputs ``(T, ...)``, outputs ``(T, ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import skeleton
from ..two_bone import two_bone_ik

I = skeleton.INDEX
SIDES = ("left", "right")
#: Sign of each side along the body-frame lateral axis (+z is the person's right).
SIDE_SIGN = {"left": -1.0, "right": 1.0}
TRUNK_JOINTS = ("head", "neck", "left_shoulder", "right_shoulder", "left_hip", "right_hip")
#: Hip-to-ankle distance of the straightest leg the solver builds, as a fraction of the leg's
#: length: keeps knees off the singular straight pose so their bend direction stays defined.
MAX_LEG_EXTENSION = 0.998


@dataclass(frozen=True)
class Body:
    """Fixed proportions of one person, from stature.

    Attributes
    ----------
    stature : metres.
    trunk : ``(14, 3)`` body-frame offsets (forward +x, up +y, right +z) from the pelvis of the
        trunk joints (head, neck, shoulders, hips); limb joints are zero.
    upper_arm, forearm, thigh, shank : bone lengths, metres.
    """

    stature: float
    trunk: np.ndarray
    upper_arm: float
    forearm: float
    thigh: float
    shank: float

    @classmethod
    def of_stature(cls, stature: float) -> "Body":
        rest = skeleton.rest_pose(stature)
        trunk = np.zeros_like(rest)
        centre = skeleton.pelvis(rest)
        for name in TRUNK_JOINTS:
            trunk[I[name]] = rest[I[name]] - centre

        def length(a: str, b: str) -> float:
            return float(np.linalg.norm(rest[I[a]] - rest[I[b]]))

        return cls(
            stature=float(stature),
            trunk=trunk,
            upper_arm=length("left_shoulder", "left_elbow"),
            forearm=length("left_elbow", "left_wrist"),
            thigh=length("left_hip", "left_knee"),
            shank=length("left_knee", "left_ankle"),
        )

    @property
    def arm(self) -> float:
        """Shoulder-to-wrist length of the straight arm, metres."""
        return self.upper_arm + self.forearm

    @property
    def leg(self) -> float:
        """Hip-to-ankle length of the straight leg, metres."""
        return self.thigh + self.shank

    @property
    def ankle_height(self) -> float:
        """Height of a planted ankle above the floor, metres."""
        return skeleton.ANKLE_HEIGHT * self.stature

    def standing_pelvis_height(self, extension: float = 0.993) -> float:
        """Pelvis height when standing with the feet under the hips and the legs at
        ``extension`` × their length (slightly soft knees)."""
        return self.ankle_height + extension * self.leg


def rotation_z(angle: np.ndarray) -> np.ndarray:
    """``(...)`` radians → ``(..., 3, 3)`` rotations about +z."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    rot = np.zeros(a.shape + (3, 3))
    rot[..., 0, 0], rot[..., 0, 1] = c, -s
    rot[..., 1, 0], rot[..., 1, 1] = s, c
    rot[..., 2, 2] = 1.0
    return rot


def rotation_x(angle: np.ndarray) -> np.ndarray:
    """``(...)`` radians → ``(..., 3, 3)`` rotations about +x."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    rot = np.zeros(a.shape + (3, 3))
    rot[..., 0, 0] = 1.0
    rot[..., 1, 1], rot[..., 1, 2] = c, -s
    rot[..., 2, 1], rot[..., 2, 2] = s, c
    return rot


def trunk_rotation(heading: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` orientation of the trunk: turn by ``heading`` about +y (0 faces +x), lean
    forward by ``pitch`` and to the right by ``roll`` (radians, body frame)."""
    return skeleton.heading_rotation(heading) @ rotation_z(-np.asarray(pitch)) @ rotation_x(roll)


def soft_minimum(values: np.ndarray, softness: float, axis: int = 0) -> np.ndarray:
    """Smooth minimum ``-k log Σ exp(-v / k)`` along ``axis``: never above the true minimum and
    within ``k log n`` of it."""
    low = values.min(axis=axis, keepdims=True)
    total = np.exp(-(values - low) / softness).sum(axis=axis, keepdims=True)
    return np.squeeze(low - softness * np.log(total), axis=axis)


def pelvis_height(body: Body, pelvis_xz: np.ndarray, rotation: np.ndarray, ankles: np.ndarray,
                  desired: np.ndarray, softness: float = 0.01) -> np.ndarray:
    """``(T,)`` pelvis height: the ``desired`` height, lowered smoothly where a leg could not
    otherwise reach its ankle target.

    ``pelvis_xz``: ``(T, 2)``; ``rotation``: ``(T, 3, 3)`` trunk orientation; ``ankles``:
    ``(T, 2, 3)`` ankle targets (left, right); ``desired``: ``(T,)`` metres.
    """
    limits = [np.asarray(desired, dtype=float)]
    reach = MAX_LEG_EXTENSION * body.leg
    for k, side in enumerate(SIDES):
        hip = rotation @ body.trunk[I[f"{side}_hip"]]  # (T, 3) offset from the pelvis
        horizontal = np.linalg.norm(pelvis_xz + hip[:, [0, 2]] - ankles[:, k, [0, 2]], axis=-1)
        vertical = np.sqrt(np.maximum(reach**2 - horizontal**2, (0.2 * reach) ** 2))
        limits.append(ankles[:, k, 1] + vertical - hip[:, 1])
    return soft_minimum(np.stack(limits), softness)


def trunk_joints(body: Body, pelvis: np.ndarray, rotation: np.ndarray, nod: np.ndarray) -> np.ndarray:
    """``(T, 14, 3)`` positions with the trunk joints filled (limb joints left at the pelvis).

    ``pelvis``: ``(T, 3)``; ``rotation``: ``(T, 3, 3)``; ``nod``: ``(T,)`` forward tilt of the
    head on the neck, radians.
    """
    joints = pelvis[:, None, :] + np.einsum("tij,kj->tki", rotation, body.trunk)
    neck_to_head = body.trunk[I["head"]] - body.trunk[I["neck"]]
    head = np.einsum("tij,j->ti", rotation @ rotation_z(-np.asarray(nod)), neck_to_head)
    joints[:, I["head"]] = joints[:, I["neck"]] + head
    return joints


def elbow_pole(rotation: np.ndarray, side: str) -> np.ndarray:
    """``(T, 3)`` direction elbows bend towards: back, down and out, in the trunk's frame."""
    local = np.array([-0.4, -1.0, 0.35 * SIDE_SIGN[side]])
    return rotation @ (local / np.linalg.norm(local))


def knee_pole(heading: np.ndarray, side: str) -> np.ndarray:
    """``(T, 3)`` direction knees bend towards: forward, turned slightly out."""
    local = np.array([1.0, 0.0, 0.15 * SIDE_SIGN[side]])
    return skeleton.heading_rotation(heading) @ (local / np.linalg.norm(local))


def solve_limbs(body: Body, joints: np.ndarray, rotation: np.ndarray, heading: np.ndarray,
                wrists: np.ndarray, ankles: np.ndarray) -> tuple[np.ndarray, dict]:
    """Fill elbows, wrists, knees and ankles of trunk poses by two-bone IK.

    ``joints``: ``(T, 14, 3)`` from :func:`trunk_joints`; ``wrists``, ``ankles``: ``(T, 2, 3)``
    targets (left, right); ``heading``: ``(T,)`` radians (the knees' forward).

    Returns the completed ``(T, 14, 3)`` poses and ``{"arm_extension", "leg_extension"}``,
    each ``(T, 2)``: root-to-target distance over limb length (above 1 means out of reach).
    """
    out = joints.copy()
    arm_ext = np.zeros(wrists.shape[:2])
    leg_ext = np.zeros(ankles.shape[:2])
    for k, side in enumerate(SIDES):
        elbow, wrist, arm_ext[:, k] = two_bone_ik(
            joints[:, I[f"{side}_shoulder"]], wrists[:, k], body.upper_arm, body.forearm, elbow_pole(rotation, side))
        knee, ankle, leg_ext[:, k] = two_bone_ik(
            joints[:, I[f"{side}_hip"]], ankles[:, k], body.thigh, body.shank, knee_pole(heading, side))
        out[:, I[f"{side}_elbow"]], out[:, I[f"{side}_wrist"]] = elbow, wrist
        out[:, I[f"{side}_knee"]], out[:, I[f"{side}_ankle"]] = knee, ankle
    return out, {"arm_extension": arm_ext, "leg_extension": leg_ext}
