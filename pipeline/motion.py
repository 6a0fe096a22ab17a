"""Motion and interaction containers shared by readers, models, vision and the service.

A :class:`Motion` is ``(T, J, 3)`` joint positions in metres, right-handed, y up, with joint
names and a frame rate. An :class:`Interaction` is two motions of equal length in one world
frame: ``a`` the real person, ``b`` the partner, plus an action label.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError


@dataclass
class Motion:
    """One person's motion.

    Attributes
    ----------
    positions : ``(T, J, 3)`` float array, metres, y up.
    joints : ``J`` joint names (the canonical body uses :data:`pipeline.skeleton.JOINTS`).
    fps : frames per second.
    name : a human-readable identifier (file stem, take name).
    """

    positions: np.ndarray
    joints: tuple[str, ...]
    fps: float
    name: str = ""

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=float)
        self.joints = tuple(self.joints)
        if self.positions.ndim != 3 or self.positions.shape[2] != 3:
            raise InputError(self.name or "motion", f"positions must have shape (T, J, 3), got {self.positions.shape}")
        if self.positions.shape[1] != len(self.joints):
            raise InputError(
                self.name or "motion",
                f"{self.positions.shape[1]} joints in positions but {len(self.joints)} joint names",
            )
        if not np.isfinite(self.positions).all():
            raise InputError(self.name or "motion", "positions contain NaN or infinite values")
        if not self.fps > 0:
            raise InputError(self.name or "motion", f"fps must be positive, got {self.fps}")

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps

    def joint(self, name: str) -> np.ndarray:
        """``(T, 3)`` trajectory of one joint."""
        return self.positions[:, self.joints.index(name)]

    def slice(self, start: int, stop: int) -> "Motion":
        return Motion(self.positions[start:stop], self.joints, self.fps, self.name)


@dataclass
class Interaction:
    """Two people's motions of equal length in one world frame.

    ``a`` is the person the service will see (the real person), ``b`` the partner it learns to
    generate. ``label`` names the action (``handshake``, ``push``, ``shaking``, ...).
    ``meta`` holds free-form JSON-serialisable facts (seed, pair, recording, source file).
    """

    a: Motion
    b: Motion
    label: str
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.a.frames != self.b.frames:
            raise InputError(
                self.name or "interaction",
                f"the two people have different lengths ({self.a.frames} and {self.b.frames} frames)",
            )
        if self.a.joints != self.b.joints:
            raise InputError(self.name or "interaction", "the two people have different joint sets")
        if abs(self.a.fps - self.b.fps) > 1e-6:
            raise InputError(self.name or "interaction", f"the two people have different fps ({self.a.fps}, {self.b.fps})")

    @property
    def frames(self) -> int:
        return self.a.frames

    @property
    def fps(self) -> float:
        return self.a.fps

    @property
    def joints(self) -> tuple[str, ...]:
        return self.a.joints
