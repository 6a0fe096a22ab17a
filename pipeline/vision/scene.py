"""A procedural room to render people into, and per-frame sensor effects.

:func:`procedural_room` ray-casts every pixel of a camera into a box-shaped room — a wooden
floor on the plane y = 0 with planks running toward the back wall, a painted back wall with a
skirting board and a framed picture, side walls and a ceiling — so that the floor's perspective
is exactly the camera's (the body renderer, the floor shadow and the tracker all use the same
camera and floor plane). Each pixel is the mean of 2 × 2 sub-pixel rays (anti-aliased plank
joints). Soft room lighting (brighter near the ceiling light, darker in the corners) is baked in.
There are no people in it.

:func:`apply_sensor_effects` adds what a real camera adds frame by frame: a slow global change of
brightness (a few percent, as daylight or auto-exposure drifts) and Gaussian sensor noise.

Images are ``(H, W, 3)`` uint8 in OpenCV's BGR channel order.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .camera import Camera

#: Room box in world metres: floor y = 0, ceiling, back wall z = BACK_WALL_Z, side walls x = ±SIDE_WALL_X.
CEILING_Y = 2.7
BACK_WALL_Z = -2.6
SIDE_WALL_X = 3.4
SKIRTING_HEIGHT = 0.09
PLANK_WIDTH = 0.16
PLANK_LENGTH = 1.3
#: Periods (seconds) of the two slow sinusoids that make up the lighting drift.
DRIFT_PERIODS_S = (23.0, 7.7)

_FLOOR, _BACK, _LEFT, _RIGHT, _CEILING = range(5)


def _value_noise(rng: np.random.Generator, a: np.ndarray, b: np.ndarray, cells: int = 64) -> np.ndarray:
    """Smooth noise in [-1, 1] at continuous lattice coordinates ``a``, ``b`` (any equal shapes).

    A ``cells × cells`` grid of random values, wrapped, bilinearly interpolated with a smoothstep.
    """
    grid = rng.uniform(-1.0, 1.0, size=(cells, cells))
    a0, b0 = np.floor(a), np.floor(b)
    fa, fb = a - a0, b - b0
    fa, fb = fa * fa * (3 - 2 * fa), fb * fb * (3 - 2 * fb)
    i0, j0 = a0.astype(np.int64) % cells, b0.astype(np.int64) % cells
    i1, j1 = (i0 + 1) % cells, (j0 + 1) % cells
    top = grid[i0, j0] * (1 - fb) + grid[i0, j1] * fb
    bottom = grid[i1, j0] * (1 - fb) + grid[i1, j1] * fb
    return top * (1 - fa) + bottom * fa


def _rays(camera: Camera, supersample: int) -> np.ndarray:
    """World ray directions ``(H·s, W·s, 3)`` through sub-pixel centres (pixel centres at integers)."""
    s = supersample
    offsets = (np.arange(s) + 0.5) / s - 0.5
    u = (np.arange(camera.width)[:, None] + offsets[None, :]).reshape(-1)
    v = (np.arange(camera.height)[:, None] + offsets[None, :]).reshape(-1)
    uu, vv = np.meshgrid(u, v)
    rays_cam = np.stack([(uu - camera.cx) / camera.fx, (vv - camera.cy) / camera.fy, np.ones_like(uu)], -1)
    return rays_cam @ camera.rotation  # camera -> world: R^T d


def _intersect(origin: np.ndarray, rays: np.ndarray, side_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest room surface along each ray: surface ids ``(...)`` and hit points ``(..., 3)``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        candidates = np.stack([
            np.where(rays[..., 1] < 0, (0.0 - origin[1]) / rays[..., 1], np.inf),
            np.where(rays[..., 2] < 0, (BACK_WALL_Z - origin[2]) / rays[..., 2], np.inf),
            np.where(rays[..., 0] < 0, (-side_x - origin[0]) / rays[..., 0], np.inf),
            np.where(rays[..., 0] > 0, (side_x - origin[0]) / rays[..., 0], np.inf),
            np.where(rays[..., 1] > 0, (CEILING_Y - origin[1]) / rays[..., 1], np.inf),
        ], -1)
    candidates = np.where(candidates > 0, candidates, np.inf)
    surface = np.argmin(candidates, axis=-1)
    distance = np.take_along_axis(candidates, surface[..., None], -1)[..., 0]
    distance = np.where(np.isfinite(distance), distance, 50.0)  # a ray out of the open front: far away
    return surface, origin + distance[..., None] * rays


def _floor_colour(rng: np.random.Generator, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Wooden planks (RGB 0-1) at floor points: boards along z, staggered joints, grain, dark gaps."""
    lane = np.floor(x / PLANK_WIDTH)
    lane_offset = rng.uniform(0, PLANK_LENGTH, size=256)[lane.astype(np.int64) % 256]
    along = (z + lane_offset) / PLANK_LENGTH
    board = np.floor(along)
    board_id = (lane.astype(np.int64) % 256, board.astype(np.int64) % 64)
    tone = rng.uniform(0.86, 1.08, size=(256, 64))[board_id]
    warmth = rng.uniform(-0.03, 0.03, size=(256, 64))[board_id]
    wood = np.array([0.58, 0.44, 0.32]) * rng.uniform(0.9, 1.1)
    grain = 0.06 * _value_noise(rng, x / PLANK_WIDTH * 6.0, z * 1.5) + 0.03 * _value_noise(rng, x * 40.0, z * 4.0)
    colour = wood * (tone + grain)[..., None]
    colour[..., 0] += warmth
    # Gaps between lanes and between boards: thin dark lines (anti-aliased by the supersampling).
    across = np.abs(x / PLANK_WIDTH - np.round(x / PLANK_WIDTH)) * PLANK_WIDTH
    end = np.abs(along - np.round(along)) * PLANK_LENGTH
    gap = (across < 0.005) | (end < 0.005)
    colour[gap] *= 0.45
    return colour


def _wall_colour(rng: np.random.Generator, a: np.ndarray, y: np.ndarray, paint: np.ndarray) -> np.ndarray:
    """Painted plaster (RGB 0-1) at wall coordinates ``a`` (along the wall) and ``y`` (height), metres."""
    blotch = 0.035 * _value_noise(rng, a * 0.9, y * 0.9) + 0.012 * _value_noise(rng, a * 12.0, y * 12.0)
    colour = paint * (1.0 + blotch)[..., None]
    skirting = y < SKIRTING_HEIGHT
    colour[skirting] = np.array([0.90, 0.89, 0.86])
    colour[(y >= SKIRTING_HEIGHT) & (y < SKIRTING_HEIGHT + 0.008)] *= 0.8  # the skirting's top edge
    return colour


def _picture(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, colour: np.ndarray) -> None:
    """Paint a framed picture onto back-wall points in place."""
    width, height = 0.9, 0.62
    left = rng.uniform(-2.4, -1.5) if rng.random() < 0.5 else rng.uniform(0.6, 1.5)
    bottom = rng.uniform(1.25, 1.45)
    inside = (x > left) & (x < left + width) & (y > bottom) & (y < bottom + height)
    frame = inside & ~((x > left + 0.05) & (x < left + width - 0.05) & (y > bottom + 0.05) & (y < bottom + height - 0.05))
    fx = (x - left) / width
    fy = (y - bottom) / height
    sky = np.array([0.55, 0.68, 0.80]) * (1 - 0.3 * fy[..., None])
    hills = np.array([0.36, 0.52, 0.30]) * (0.9 + 0.1 * fx[..., None])
    horizon = 0.45 + 0.12 * np.sin(fx * 5.0 + rng.uniform(0, 6))
    art = np.where((fy < horizon)[..., None], hills, sky)
    colour[inside] = art[inside]
    colour[frame] = np.array([0.25, 0.17, 0.11])


def procedural_room(camera: Camera, seed: int = 0, supersample: int = 2) -> np.ndarray:
    """An empty room seen through ``camera``: ``(H, W, 3)`` uint8 BGR.

    The room is a box (floor y = 0, back wall z = :data:`BACK_WALL_Z`, side walls
    x = ±:data:`SIDE_WALL_X`, widened to keep the camera inside, ceiling y = :data:`CEILING_Y`)
    around the origin, where the people stand. ``seed`` varies the paint, the wood, the planks'
    layout and the picture; the geometry stays the same.
    """
    if supersample < 1:
        raise InputError("supersample", f"must be at least 1, got {supersample}")
    rng = np.random.default_rng(seed)
    origin = camera.position
    side_x = max(SIDE_WALL_X, abs(origin[0]) + 0.5)
    rays = _rays(camera, supersample)
    surface, hit = _intersect(origin, rays, side_x)
    x, y, z = hit[..., 0], hit[..., 1], hit[..., 2]

    paint = np.array([0.80, 0.77, 0.70]) * rng.uniform(0.92, 1.05) + rng.uniform(-0.04, 0.04, size=3)
    colour = np.empty(hit.shape)
    floor = surface == _FLOOR
    colour[floor] = _floor_colour(rng, x[floor], z[floor])
    back = surface == _BACK
    colour[back] = _wall_colour(rng, x[back], y[back], paint)
    sides = (surface == _LEFT) | (surface == _RIGHT)
    colour[sides] = _wall_colour(rng, z[sides], y[sides], paint) * 0.93
    ceiling = surface == _CEILING
    colour[ceiling] = np.array([0.92, 0.92, 0.90])
    back_colour = colour[back]
    _picture(rng, x[back], y[back], back_colour)
    colour[back] = back_colour

    # Baked lighting: a ceiling light above the room's centre, darker corners (ambient occlusion).
    lamp = np.array([0.3, CEILING_Y, 0.6])
    falloff = 0.78 + 0.32 * np.exp(-np.sum((hit - lamp) ** 2, axis=-1) / (2 * 2.6**2))
    to_edge = np.minimum.reduce([
        np.where(floor | ceiling, z - BACK_WALL_Z, np.inf),
        np.where(floor | ceiling | back, side_x - np.abs(x), np.inf),
        np.where(back | sides, y, np.inf),
        np.where(back | sides, CEILING_Y - y, np.inf),
    ])
    occlusion = 1.0 - 0.22 * np.exp(-np.maximum(to_edge, 0.0) / 0.22)
    colour *= (falloff * occlusion)[..., None]

    s = supersample
    colour = colour.reshape(camera.height, s, camera.width, s, 3).mean(axis=(1, 3))
    bgr = np.clip(colour[..., ::-1] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(bgr)


def lighting_gain(t: float, drift: float) -> float:
    """Global brightness factor at time ``t`` seconds: ``1`` at t = 0, within ``1 ± drift``, slowly varying."""
    p1, p2 = DRIFT_PERIODS_S
    wave = 0.7 * np.sin(2 * np.pi * t / p1) + 0.3 * np.sin(2 * np.pi * t / p2)
    return float(1.0 + drift * wave)


#: Frames of the empty room a rendered clip comes with, to learn the background from.
EMPTY_ROOM_FRAMES = 30


def empty_room_frames(background: np.ndarray, fps: float, rng: np.random.Generator,
                      count: int = EMPTY_ROOM_FRAMES) -> np.ndarray:
    """The empty room through the sensor at the times just before a clip starts (−1/fps,
    −2/fps, …), as a camera recording the empty room first would: ``(count, H, W, 3)`` uint8."""
    return np.stack([apply_sensor_effects(background, -(i + 1) / fps, rng) for i in range(count)])


def apply_sensor_effects(frame: np.ndarray, t: float, rng: np.random.Generator, drift: float = 0.03,
                         noise_sigma: float = 2.0) -> np.ndarray:
    """What a camera adds to a rendered frame: ``(H, W, 3)`` uint8 → a new ``(H, W, 3)`` uint8.

    Parameters
    ----------
    frame : the clean rendered frame.
    t : its time in seconds (drives the lighting drift, :func:`lighting_gain`).
    rng : the noise generator (one per clip, so a seed reproduces the clip).
    drift : amplitude of the global brightness change, a fraction (0.03 = ±3 %).
    noise_sigma : standard deviation of the Gaussian sensor noise, grey levels (independent per
        pixel and channel).
    """
    if drift < 0 or noise_sigma < 0:
        raise InputError("sensor effects", f"drift and noise_sigma must be ≥ 0, got {drift} and {noise_sigma}")
    out = frame.astype(np.float32) * np.float32(lighting_gain(t, drift))
    if noise_sigma > 0:
        out += rng.standard_normal(frame.shape, dtype=np.float32) * np.float32(noise_sigma)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
