"""Pinhole camera: intrinsics, extrinsics, projection, and its JSON file.

World: metres, right-handed, y up, floor y = 0. Camera coordinates follow OpenCV: x right,
y down, z forward (into the scene). A world point ``X`` maps to camera coordinates
``R @ X + t`` and to pixels ``(fx * x / z + cx, fy * y / z + cy)``.

JSON file (``camera.json``)::

    {"width": 320, "height": 240,
     "fx": 277.1, "fy": 277.1, "cx": 160.0, "cy": 120.0,
     "rotation": [[...], [...], [...]],      # 3x3 world -> camera
     "translation": [tx, ty, tz]}            # metres

The default camera (:meth:`Camera.default`): 60° horizontal field of view, the optical centre
at the image centre, standing at ``(0, 1.5, 4.5)`` — 1.5 m above the floor, 4.5 m in front
of the origin on +z — looking at ``(0, 1.0, 0)``. A person of 1.8 m standing within ±1.5 m
of the origin is then fully in view, and two people facing each other along x appear side by
side.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

DEFAULT_EYE = (0.0, 1.5, 4.5)
DEFAULT_TARGET = (0.0, 1.0, 0.0)
DEFAULT_FOV_DEG = 60.0


def focal_from_fov(fov_deg: float, width: int) -> float:
    """Focal length, pixels, of a pinhole ``width`` pixels wide with a horizontal field of view of ``fov_deg``."""
    return 0.5 * width / math.tan(math.radians(fov_deg) / 2.0)


def fov_from_focal(focal: float, width: int) -> float:
    """Horizontal field of view, degrees, of a pinhole ``width`` pixels wide with focal length ``focal`` pixels."""
    return math.degrees(2.0 * math.atan(0.5 * width / focal))


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 1.0, 0.0])) -> np.ndarray:
    """World→camera rotation ``(3, 3)`` for a camera at ``eye`` looking at ``target`` (OpenCV axes)."""
    forward = np.asarray(target, float) - np.asarray(eye, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


@dataclass
class Camera:
    """A pinhole camera with no lens distortion.

    Attributes
    ----------
    width, height : image size in pixels.
    fx, fy, cx, cy : focal lengths and principal point, pixels.
    rotation : ``(3, 3)`` world→camera rotation.
    translation : ``(3,)`` world→camera translation, metres.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        self.rotation = np.asarray(self.rotation, dtype=float).reshape(3, 3)
        self.translation = np.asarray(self.translation, dtype=float).reshape(3)

    @classmethod
    def default(cls, width: int = 320, height: int = 240, fov_deg: float = DEFAULT_FOV_DEG,
                eye=DEFAULT_EYE, target=DEFAULT_TARGET) -> "Camera":
        """The documented default camera for an image of ``width`` × ``height`` pixels."""
        f = focal_from_fov(fov_deg, width)
        rotation = look_at(np.asarray(eye, float), np.asarray(target, float))
        translation = -rotation @ np.asarray(eye, float)
        return cls(width, height, f, f, width / 2, height / 2, rotation, translation)

    @property
    def position(self) -> np.ndarray:
        """Camera centre in world coordinates, ``(3,)`` metres."""
        return -self.rotation.T @ self.translation

    @property
    def intrinsics(self) -> np.ndarray:
        """``(3, 3)`` matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` → camera coordinates ``(..., 3)``."""
        return np.asarray(points, float) @ self.rotation.T + self.translation

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points ``(..., 3)`` → pixels ``(..., 2)`` and depth ``(...)`` (metres along the optical axis).

        Points behind the camera get depth ≤ 0; their pixel coordinates are meaningless.
        """
        cam = self.to_camera(points)
        z = cam[..., 2]
        safe = np.where(np.abs(z) < 1e-9, 1e-9, z)
        uv = np.stack([self.fx * cam[..., 0] / safe + self.cx, self.fy * cam[..., 1] / safe + self.cy], axis=-1)
        return uv, z

    def back_project_floor(self, uv: np.ndarray, floor_y: float = 0.0) -> np.ndarray:
        """Pixels ``(..., 2)`` → the world points ``(..., 3)`` where their rays meet the plane y = ``floor_y``."""
        uv = np.asarray(uv, float)
        rays_cam = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy, np.ones(uv.shape[:-1])], -1)
        rays = rays_cam @ self.rotation  # camera -> world direction (R^T d)
        origin = self.position
        s = (floor_y - origin[1]) / np.where(np.abs(rays[..., 1]) < 1e-12, 1e-12, rays[..., 1])
        return origin + s[..., None] * rays

    def scaled(self, width: int, height: int) -> "Camera":
        """The same camera for an image resized to ``width`` × ``height``."""
        sx, sy = width / self.width, height / self.height
        return Camera(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.rotation, self.translation)

    def to_dict(self) -> dict:
        return {
            "width": int(self.width), "height": int(self.height),
            "fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy),
            "rotation": self.rotation.tolist(), "translation": self.translation.tolist(),
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_dict(cls, data: dict, source: str = "camera") -> "Camera":
        """Build from the JSON layout in the module docstring; raises :class:`InputError` naming the bad field."""
        if not isinstance(data, dict):
            raise InputError(source, "expected a JSON object with width, height, fx, fy, cx, cy, rotation, translation")
        values = {}
        for key in ("width", "height"):
            v = data.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= 16384:
                raise InputError(source, f"field '{key}' must be an integer from 1 to 16384, got {v!r}")
            values[key] = v
        for key in ("fx", "fy", "cx", "cy"):
            v = data.get(key)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(source, f"field '{key}' must be a finite number, got {v!r}")
            values[key] = float(v)
        if values["fx"] <= 0 or values["fy"] <= 0:
            raise InputError(source, "fields 'fx' and 'fy' must be positive focal lengths in pixels")
        try:
            rotation = np.asarray(data.get("rotation"), dtype=float).reshape(3, 3)
        except (TypeError, ValueError):
            raise InputError(source, "field 'rotation' must be a 3x3 array of numbers") from None
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
            raise InputError(source, "field 'rotation' must be a proper rotation matrix (orthonormal, det +1)")
        try:
            translation = np.asarray(data.get("translation"), dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise InputError(source, "field 'translation' must be 3 numbers (metres)") from None
        if not np.isfinite(translation).all():
            raise InputError(source, "field 'translation' must be finite")
        return cls(rotation=rotation, translation=translation, **values)

    @classmethod
    def load(cls, path: str | Path) -> "Camera":
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(path, "camera file not found") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(path, f"not a JSON camera file ({exc})") from None
        return cls.from_dict(data, str(path))
