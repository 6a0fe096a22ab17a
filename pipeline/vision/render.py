"""Shaded cone-body renderer: the 16 truncated cones of :mod:`pipeline.skeleton` drawn through a camera.

The body is a set of *primitives*, each a truncated cone between two points with a radius at
either end (metres) and, per end, a flat or a rounded (spherical) cap. The 16 segments of
:data:`pipeline.skeleton.SEGMENTS` give 16 primitives (radii ``SEGMENT_RADII × stature``), except
that the ``head`` segment is drawn as a neck cone plus a sphere of the head radius whose top is
the crown vertex. Rounded caps at the limb joints make the segments join without gaps, and
three filler cones inside the torso close the notch the two trunk cones leave above the pelvis
(the outline is unchanged). :func:`body_primitives` lists them for one pose.

Each primitive is rasterised only inside its bounding box, vectorised over pixels, as a
screen-space impostor: for a pixel, ``s`` is its position along the projected axis, ``d`` its
distance from the axis (or from the end point beyond a rounded end); the cone's projected radius
at ``s`` uses the perspective-correct depth and radius there. Inside pixels get

- depth ``z_axis - r cos θ`` with ``sin θ = d / r_px`` (the front surface of the cone),
- the surface normal ``sin θ · (across the axis) + cos θ · (toward the camera)``,

and a z-buffer keeps the nearest primitive, so the body's own segments occlude correctly and a
caller can pass the depth of other things (another body, a scene) as ``depth_buffer``.

Shading is Lambert on that normal (cylinder-like across each segment's width) plus ambient:
shirt on the torso and arms, trousers on the pelvis and legs, skin on the neck, face and hands,
hair on the top and back of the head, shoes at the ankles.

Images are ``(H, W, 3)`` uint8 in OpenCV's BGR channel order; :class:`BodyColours` are written as
RGB, the way people write colours. Depth is metres along the camera's optical axis (as
:meth:`Camera.project` returns it), ``inf`` where nothing was drawn.

:func:`soft_shadow` darkens the floor (the plane y = 0) where the body's shadow falls along the
light direction, before the body is drawn; :func:`project_silhouette` is the true foreground
mask (no shadow) and :func:`body_depth` the body's depth alone; :func:`render_actor` renders a
whole motion into a :class:`RenderedClip` (:func:`render_frames` streams it frame by frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .. import skeleton
from ..errors import InputError
from ..motion import Motion
from .camera import Camera
from .scene import apply_sensor_effects, procedural_room

#: Direction *toward* the light in world coordinates: above the person, a little in front
#: (toward +z, where the default camera stands) and to the right (+x). Unit length.
DEFAULT_LIGHT_DIR = tuple(np.array([0.35, 1.0, 0.6]) / np.linalg.norm([0.35, 1.0, 0.6]))
#: Fraction of the surface colour seen with no direct light.
AMBIENT = 0.42
#: Fraction added by direct light falling straight onto the surface.
DIFFUSE = 0.68
#: Nearest depth (metres) a primitive may have and still be drawn.
NEAR = 0.05


@dataclass(frozen=True)
class BodyColours:
    """Surface colours of the rendered person, each an RGB triple 0-255."""

    shirt: tuple[int, int, int] = (62, 104, 160)
    trousers: tuple[int, int, int] = (52, 50, 62)
    skin: tuple[int, int, int] = (224, 178, 148)
    hair: tuple[int, int, int] = (58, 40, 30)
    shoes: tuple[int, int, int] = (28, 26, 26)

    def palette_bgr(self) -> np.ndarray:
        """``(5, 3)`` float32 BGR colours in the order of the ``_SHIRT`` … ``_SHOES`` material indices."""
        rgb = np.array([self.shirt, self.trousers, self.skin, self.hair, self.shoes], dtype=np.float32)
        return rgb[:, ::-1].copy()


# Material indices into BodyColours.palette_bgr().
_SHIRT, _TROUSERS, _SKIN, _HAIR, _SHOES = range(5)


@dataclass(frozen=True)
class _Look:
    """How one cone is dressed: material before/after ``switch`` (a 0-1 fraction from start to
    end along the cone) and whether each end is rounded (a sphere cap) or flat."""

    before: int
    after: int
    switch: float
    round_start: bool
    round_end: bool


#: Material markers beyond the palette: the head (skin on the face, hair on the top and back)
#: and the torso (shirt above the belt, trousers below, by height, so the belt line is level).
_HEAD, _TORSO = -1, -2

_LOOKS: dict[str, _Look] = {
    "head": _Look(_SKIN, _SKIN, 1.0, False, False),           # the neck; the head sphere is added
    "left_clavicle": _Look(_SHIRT, _SHIRT, 1.0, True, True),
    "right_clavicle": _Look(_SHIRT, _SHIRT, 1.0, True, True),
    "left_upper_arm": _Look(_SHIRT, _SHIRT, 1.0, True, True),
    "left_forearm": _Look(_SHIRT, _SKIN, 0.64, True, True),   # sleeve, then the hand
    "right_upper_arm": _Look(_SHIRT, _SHIRT, 1.0, True, True),
    "right_forearm": _Look(_SHIRT, _SKIN, 0.64, True, True),
    "left_trunk": _Look(_TORSO, _TORSO, 1.0, False, True),    # flat at the neck: no hump above it
    "right_trunk": _Look(_TORSO, _TORSO, 1.0, False, True),
    "left_flank": _Look(_TORSO, _TORSO, 1.0, True, True),
    "right_flank": _Look(_TORSO, _TORSO, 1.0, True, True),
    "pelvis": _Look(_TROUSERS, _TROUSERS, 1.0, True, True),
    "left_thigh": _Look(_TROUSERS, _TROUSERS, 1.0, True, True),
    "left_shank": _Look(_TROUSERS, _SHOES, 0.86, True, True),  # trousers, then the shoe
    "right_thigh": _Look(_TROUSERS, _TROUSERS, 1.0, True, True),
    "right_shank": _Look(_TROUSERS, _SHOES, 0.86, True, True),
}

#: Torso fillers, inside the hull of the torso cones: the two trunk cones leave a notch above the
#: pelvis and the neck-shoulder-hip triangles can show pinholes; these close them without
#: changing the outline. ``(start, end, radius fractions of stature)``; "pelvis" is the hips' midpoint.
_FILLERS: tuple[tuple[str, str, float, float], ...] = (
    ("neck", "pelvis", 0.060, 0.055),
    ("left_shoulder", "right_hip", 0.040, 0.045),
    ("right_shoulder", "left_hip", 0.040, 0.045),
)
_FILLER_LOOK = _Look(_TORSO, _TORSO, 1.0, False, True)
#: The belt (shirt above, trousers below) is at the top of the pelvis cone.
_BELT_ABOVE_HIPS = float(skeleton.SEGMENT_RADII[[s.name for s in skeleton.SEGMENTS].index("pelvis"), 0])


@dataclass
class BodyPrimitives:
    """The body as ``N`` truncated cones (world metres) and how each is dressed.

    Attributes
    ----------
    start, end : ``(N, 3)`` axis end points.
    radius : ``(N, 2)`` radii at start and end, metres.
    rounded : ``(N, 2)`` bool, whether each end has a sphere cap (else a flat end).
    before, after, switch : ``(N,)`` materials before/after the fraction ``switch`` along the axis.
    belt_height : height (metres) of the shirt/trousers boundary on the torso.
    """

    start: np.ndarray
    end: np.ndarray
    radius: np.ndarray
    rounded: np.ndarray
    before: np.ndarray
    after: np.ndarray
    switch: np.ndarray
    belt_height: float

    def __len__(self) -> int:
        return len(self.start)


_HEAD_SEGMENT = [s.name for s in skeleton.SEGMENTS].index("head")


def _check_pose(pose: np.ndarray) -> np.ndarray:
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (skeleton.N_JOINTS, 3):
        raise InputError("pose", f"expected a ({skeleton.N_JOINTS}, 3) pose of the canonical joints, got shape {pose.shape}")
    if not np.isfinite(pose).all():
        raise InputError("pose", "pose contains NaN or infinite values")
    return pose


def _stature(pose: np.ndarray, stature: float | None) -> float:
    if stature is None:
        stature = skeleton.height(pose)
    if not np.isfinite(stature) or stature <= 0:
        raise InputError("stature", f"must be a positive height in metres, got {stature}")
    return float(stature)


def body_primitives(pose: np.ndarray, stature: float) -> BodyPrimitives:
    """The cones of one ``(14, 3)`` pose: the 16 segments (the head segment drawn as the neck
    plus a head sphere whose top is the crown), then the head sphere, then the torso fillers."""
    radii = skeleton.cone_radii(stature)
    start = pose[skeleton.SEGMENT_START].copy()
    end = pose[skeleton.SEGMENT_END].copy()
    radius = radii.copy()
    looks = [_LOOKS[s.name] for s in skeleton.SEGMENTS]
    # The head: a sphere of the head radius touching the crown; the segment becomes the neck.
    neck, crown = pose[skeleton.INDEX["neck"]], pose[skeleton.INDEX["head"]]
    axis = crown - neck
    length = np.linalg.norm(axis)
    up = axis / length if length > 1e-9 else np.array([0.0, 1.0, 0.0])
    head_radius = radii[_HEAD_SEGMENT, 1]
    centre = crown - head_radius * up
    end[_HEAD_SEGMENT] = centre
    radius[_HEAD_SEGMENT] = radii[_HEAD_SEGMENT, 0]
    starts, ends, radius = list(start), list(end), list(radius)
    starts.append(centre)
    ends.append(centre)
    radius.append(np.array([head_radius, head_radius]))
    looks.append(_Look(_HEAD, _HEAD, 1.0, True, True))
    hips = skeleton.pelvis(pose)
    points = {name: pose[i] for name, i in skeleton.INDEX.items()} | {"pelvis": hips}
    for a, b, r0, r1 in _FILLERS:
        starts.append(points[a])
        ends.append(points[b])
        radius.append(np.array([r0, r1]) * stature)
        looks.append(_FILLER_LOOK)
    return BodyPrimitives(
        start=np.array(starts), end=np.array(ends), radius=np.array(radius),
        rounded=np.array([[lk.round_start, lk.round_end] for lk in looks]),
        before=np.array([lk.before for lk in looks]), after=np.array([lk.after for lk in looks]),
        switch=np.array([lk.switch for lk in looks]),
        belt_height=float(hips[1] + _BELT_ABOVE_HIPS * stature),
    )


def _bounding_box(u: tuple[float, float], v: tuple[float, float], r: tuple[float, float],
                  width: int, height: int) -> tuple[int, int, int, int] | None:
    """Pixel box ``(u0, v0, u1, v1)`` (exclusive ends) covering two discs (centres ``u``, ``v``,
    radii ``r`` in pixels), clipped to the image; None when it is empty."""
    u0 = max(math.floor(min(u[0] - r[0], u[1] - r[1])) - 1, 0)
    u1 = min(math.ceil(max(u[0] + r[0], u[1] + r[1])) + 2, width)
    v0 = max(math.floor(min(v[0] - r[0], v[1] - r[1])) - 1, 0)
    v1 = min(math.ceil(max(v[0] + r[0], v[1] + r[1])) + 2, height)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1


@dataclass
class _Fragments:
    """The pixels one cone covers, from rasterising it inside its bounding box.

    rows, cols : ``(n,)`` pixel coordinates; depth : ``(n,)`` metres; along : ``(n,)`` 0-1 position
    along the axis (3D, perspective-correct; 0 or 1 on the end caps); across : ``(n, 2)`` unit
    image direction from the axis to the pixel; sin_theta : ``(n,)`` how far round the cone's side
    the pixel is (0 facing the camera, 1 at the outline).
    """

    rows: np.ndarray
    cols: np.ndarray
    depth: np.ndarray
    along: np.ndarray
    across: np.ndarray
    sin_theta: np.ndarray


def _rasterise(uv: np.ndarray, z: np.ndarray, radius: np.ndarray, rounded: np.ndarray, focal: float,
               width: int, height: int) -> _Fragments | None:
    """Rasterise one truncated cone from its projected ends: ``uv`` ``(2, 2)`` pixels, ``z`` ``(2,)``
    depths, ``radius`` ``(2,)`` metres, ``rounded`` ``(2,)`` bool caps."""
    z0, z1 = float(z[0]), float(z[1])
    if z0 < NEAR or z1 < NEAR:
        return None  # partly behind the camera: not drawn (never the case for people in view)
    (ua, va), (ub, vb) = uv.tolist()
    r0, r1 = float(radius[0]), float(radius[1])
    box = _bounding_box((ua, ub), (va, vb), (focal * r0 / z0, focal * r1 / z1), width, height)
    if box is None:
        return None
    u0, v0, u1, v1 = box
    f32 = np.float32
    pu = np.arange(u0, u1, dtype=f32)[None, :] - f32(ua)  # pixel centres at integer coordinates
    pv = np.arange(v0, v1, dtype=f32)[:, None] - f32(va)
    au, av = ub - ua, vb - va
    length2 = au * au + av * av
    if length2 > 1e-8:
        s = pu * f32(au / length2) + pv * f32(av / length2)
    else:  # seen end-on, or a sphere
        s = np.zeros((v1 - v0, u1 - u0), dtype=f32)
    sc = np.clip(s, f32(0.0), f32(1.0))
    du = pu - sc * f32(au)
    dv = pv - sc * f32(av)
    dist2 = du * du + dv * dv
    # 1/z is linear in image position: perspective-correct depth and 3D fraction along the axis.
    inv_z = f32(1.0 / z0) + sc * f32(1.0 / z1 - 1.0 / z0)
    along = sc * f32(1.0 / z1) / inv_z
    r_world = f32(r0) + along * f32(r1 - r0)
    r_pix = f32(focal) * r_world * inv_z
    inside = dist2 < r_pix * r_pix
    if not rounded[0]:
        inside &= s >= 0.0
    if not rounded[1]:
        inside &= s <= 1.0
    iy, ix = np.nonzero(inside)
    if iy.size == 0:
        return None
    dist = np.sqrt(dist2[iy, ix])
    sin_theta = np.minimum(dist / r_pix[iy, ix], f32(1.0))
    cos_theta = np.sqrt(f32(1.0) - sin_theta * sin_theta)
    r_here = r_world[iy, ix]
    depth = 1.0 / inv_z[iy, ix] - r_here * cos_theta
    scale = np.where(dist > 1e-6, 1.0 / np.maximum(dist, f32(1e-6)), f32(0.0))
    across = np.stack([du[iy, ix] * scale, dv[iy, ix] * scale], -1)
    return _Fragments(iy + v0, ix + u0, depth, along[iy, ix], across, sin_theta)


@dataclass
class _Drawn:
    """The outcome of z-buffering the body: ``mask`` and ``depth`` ``(H, W)``, and for shading, per
    pixel of the mask (row-major order): ``rows``, ``cols``, owning primitive ``owner``, ``along``,
    ``across`` ``(n, 2)``, ``sin_theta``."""

    mask: np.ndarray
    depth: np.ndarray
    rows: np.ndarray | None = None
    cols: np.ndarray | None = None
    owner: np.ndarray | None = None
    along: np.ndarray | None = None
    across: np.ndarray | None = None
    sin_theta: np.ndarray | None = None


def _zbuffer(prims: BodyPrimitives, camera: Camera, depth_buffer: np.ndarray | None, keep_surface: bool) -> _Drawn:
    """Rasterise every primitive and keep the nearest per pixel (against ``depth_buffer`` too)."""
    h, w = camera.height, camera.width
    if depth_buffer is None:
        zbuf = np.full((h, w), np.inf, dtype=np.float32)
    else:
        depth_buffer = np.asarray(depth_buffer, dtype=np.float32)
        if depth_buffer.shape != (h, w):
            raise InputError("depth_buffer", f"expected shape ({h}, {w}) to match the camera, got {depth_buffer.shape}")
        zbuf = depth_buffer.copy()
    mask = np.zeros((h, w), dtype=bool)
    if keep_surface:  # a small G-buffer, so shading runs once per visible pixel
        owner = np.empty((h, w), dtype=np.int16)
        g_along = np.empty((h, w), dtype=np.float32)
        g_across = np.empty((h, w, 2), dtype=np.float32)
        g_sin = np.empty((h, w), dtype=np.float32)
    uv, z = camera.project(np.concatenate([prims.start, prims.end]))
    n = len(prims)
    focal = 0.5 * (camera.fx + camera.fy)
    for k in range(n):
        frag = _rasterise(uv[[k, k + n]], z[[k, k + n]], prims.radius[k], prims.rounded[k], focal, w, h)
        if frag is None:
            continue
        nearer = frag.depth < zbuf[frag.rows, frag.cols]
        rows, cols = frag.rows[nearer], frag.cols[nearer]
        zbuf[rows, cols] = frag.depth[nearer]
        mask[rows, cols] = True
        if keep_surface:
            owner[rows, cols] = k
            g_along[rows, cols] = frag.along[nearer]
            g_across[rows, cols] = frag.across[nearer]
            g_sin[rows, cols] = frag.sin_theta[nearer]
    if not keep_surface:
        return _Drawn(mask, zbuf)
    rows, cols = np.nonzero(mask)
    return _Drawn(mask, zbuf, rows, cols, owner[rows, cols], g_along[rows, cols], g_across[rows, cols], g_sin[rows, cols])


def _normals(camera: Camera, drawn: _Drawn) -> np.ndarray:
    """``(n, 3)`` unit surface normals, camera coordinates, of the drawn pixels:
    ``sin θ · (across the axis, perpendicular to the ray) - cos θ · (the viewing ray)``."""
    f32 = np.float32
    ray = np.stack([(drawn.cols.astype(f32) - f32(camera.cx)) * f32(1 / camera.fx),
                    (drawn.rows.astype(f32) - f32(camera.cy)) * f32(1 / camera.fy),
                    np.ones(len(drawn.rows), dtype=f32)], -1)
    ray /= np.sqrt((ray * ray).sum(1, keepdims=True))
    side = np.zeros_like(ray)
    side[:, :2] = drawn.across
    side -= (side * ray).sum(1, keepdims=True) * ray
    side /= np.maximum(np.sqrt((side * side).sum(1, keepdims=True)), f32(1e-9))
    cos_theta = np.sqrt(f32(1.0) - drawn.sin_theta * drawn.sin_theta)
    return drawn.sin_theta[:, None] * side - cos_theta[:, None] * ray


def _shade(prims: BodyPrimitives, drawn: _Drawn, pose: np.ndarray, camera: Camera, colours: BodyColours,
           light_dir) -> np.ndarray:
    """``(n, 3)`` float32 BGR colours of the drawn pixels: material colour × (ambient + Lambert)."""
    normal = _normals(camera, drawn)
    k = drawn.owner
    material = np.where(drawn.along < prims.switch[k], prims.before[k], prims.after[k])
    torso = material == _TORSO
    if torso.any():
        kt = k[torso]
        axis_height = prims.start[kt, 1] + drawn.along[torso] * (prims.end[kt, 1] - prims.start[kt, 1])
        material[torso] = np.where(axis_height > prims.belt_height, _SHIRT, _TROUSERS)
    head = material == _HEAD
    if head.any():
        # Hair on the top and the back of the head; the face looks the way the chest faces.
        up_cam = camera.rotation[:, 1]
        facing_cam = camera.rotation @ skeleton.facing(pose)
        hair = (normal[head] @ up_cam > 0.45) | (normal[head] @ facing_cam < -0.2)
        material[head] = np.where(hair, _HAIR, _SKIN)
    light_cam = (camera.rotation @ _unit(light_dir)).astype(np.float32)
    intensity = np.float32(AMBIENT) + np.float32(DIFFUSE) * np.maximum(normal @ light_cam, np.float32(0.0))
    return colours.palette_bgr()[material] * intensity[:, None]


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-9:
        raise InputError("light_dir", f"must be a non-zero 3-vector, got {v.tolist()}")
    return v / n


def render_body(image: np.ndarray, pose: np.ndarray, camera: Camera, colours: BodyColours = BodyColours(),
                stature: float | None = None, light_dir=DEFAULT_LIGHT_DIR,
                depth_buffer: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draw one shaded person into a copy of ``image``.

    Parameters
    ----------
    image : ``(H, W, 3)`` uint8 BGR, the size of ``camera``.
    pose : ``(14, 3)`` canonical joints, world metres.
    camera : the camera to draw through.
    colours : surface colours (RGB).
    stature : body height in metres for the cone radii (default: :func:`skeleton.height` of the pose).
    light_dir : ``(3,)`` world direction toward the light (normalised here).
    depth_buffer : ``(H, W)`` depth (metres along the optical axis) of what is already in the
        image, ``inf`` where empty; the body is drawn only where it is nearer. Not modified.

    Returns
    -------
    image : ``(H, W, 3)`` uint8, the input with the person drawn in.
    mask : ``(H, W)`` bool, the pixels the person was drawn on (visible parts only).
    depth : ``(H, W)`` float32, the nearer of ``depth_buffer`` and the body; ``inf`` where both are empty.
    """
    image = np.asarray(image)
    if image.shape != (camera.height, camera.width, 3) or image.dtype != np.uint8:
        raise InputError("image", f"expected a ({camera.height}, {camera.width}, 3) uint8 image to match the camera, "
                                  f"got {image.shape} {image.dtype}")
    pose = _check_pose(pose)
    prims = body_primitives(pose, _stature(pose, stature))
    drawn = _zbuffer(prims, camera, depth_buffer, keep_surface=True)
    out = image.copy()
    colour = _shade(prims, drawn, pose, camera, colours, light_dir)
    out[drawn.rows, drawn.cols] = np.clip(colour + 0.5, 0, 255).astype(np.uint8)
    return out, drawn.mask, drawn.depth


def project_silhouette(pose: np.ndarray, camera: Camera, stature: float | None = None) -> np.ndarray:
    """The true foreground mask of one person: ``(H, W)`` bool, exactly the pixels :func:`render_body` draws."""
    pose = _check_pose(pose)
    return _zbuffer(body_primitives(pose, _stature(pose, stature)), camera, None, keep_surface=False).mask


def body_depth(pose: np.ndarray, camera: Camera, stature: float | None = None) -> np.ndarray:
    """Depth of the body's front surface, ``(H, W)`` float32 metres along the optical axis, ``inf``
    where the body is not; e.g. the tracked person's depth, to pass as ``depth_buffer`` when
    compositing someone else into real footage."""
    pose = _check_pose(pose)
    return _zbuffer(body_primitives(pose, _stature(pose, stature)), camera, None, keep_surface=False).depth


def floor_shadow(pose: np.ndarray, light_dir=DEFAULT_LIGHT_DIR) -> np.ndarray:
    """Joints ``(14, 3)`` projected onto the floor y = 0 along ``light_dir`` (toward the light)."""
    light = _unit(light_dir)
    if light[1] <= 1e-3:
        raise InputError("light_dir", "the light must be above the floor (positive y component)")
    pose = np.asarray(pose, dtype=float)
    return pose - (pose[..., 1:2] / light[1]) * light


def soft_shadow(image: np.ndarray, pose: np.ndarray, camera: Camera, stature: float | None = None,
                strength: float = 0.45, blur: float | None = None, light_dir=DEFAULT_LIGHT_DIR) -> np.ndarray:
    """Darken the floor where the person's shadow falls; returns a new ``(H, W, 3)`` uint8 image.

    Every primitive of the body is projected along ``light_dir`` onto the floor plane y = 0; a
    floor pixel (its camera ray meets y = 0 in front of the camera) is in shadow when its floor
    point lies within a primitive's radius of the projected axis. The hard shadow is blurred
    (Gaussian, ``blur`` pixels σ; default ``width / 160``, at least 1) and multiplies the pixel's
    brightness by ``1 - strength × shadow``, so chromaticity is kept (Horprasert's shadow class).
    Walls are not shadowed. Draw the body after this.
    """
    if not 0.0 <= strength <= 1.0:
        raise InputError("strength", f"must be between 0 and 1, got {strength}")
    image = np.asarray(image)
    if image.shape != (camera.height, camera.width, 3) or image.dtype != np.uint8:
        raise InputError("image", f"expected a ({camera.height}, {camera.width}, 3) uint8 image to match the camera, "
                                  f"got {image.shape} {image.dtype}")
    pose = _check_pose(pose)
    stature = _stature(pose, stature)
    sigma = max(1.0, camera.width / 160.0) if blur is None else float(blur)
    prims = body_primitives(pose, stature)
    start = floor_shadow(prims.start, light_dir)
    end = floor_shadow(prims.end, light_dir)
    # Image box of the shadow: project a square around every shadow point, pad by the blur.
    reach = float(prims.radius.max())
    corners = np.concatenate([start, end])[:, None, :] + reach * np.array(
        [[1, 0, 1], [1, 0, -1], [-1, 0, 1], [-1, 0, -1]], dtype=float)[None]
    uv, z = camera.project(corners.reshape(-1, 3))
    if (z > NEAR).all():
        pad = math.ceil(3 * sigma) + 1
        u0, v0 = max(math.floor(uv[:, 0].min()) - pad, 0), max(math.floor(uv[:, 1].min()) - pad, 0)
        u1 = min(math.ceil(uv[:, 0].max()) + pad + 1, camera.width)
        v1 = min(math.ceil(uv[:, 1].max()) + pad + 1, camera.height)
        if u0 >= u1 or v0 >= v1:
            return image.copy()
    else:  # the shadow reaches behind the camera: search the whole image
        u0, v0, u1, v1 = 0, 0, camera.width, camera.height
    cols, rows = np.meshgrid(np.arange(u0, u1, dtype=float), np.arange(v0, v1, dtype=float))
    floor = camera.back_project_floor(np.stack([cols, rows], -1))
    on_floor = camera.to_camera(floor)[..., 2] > NEAR
    fx, fz = floor[..., 0], floor[..., 2]
    hard = np.zeros(fx.shape, dtype=bool)
    for k in range(len(prims)):
        ax, az = end[k, 0] - start[k, 0], end[k, 2] - start[k, 2]
        px, pz = fx - start[k, 0], fz - start[k, 2]
        length2 = ax * ax + az * az
        t = np.clip((px * ax + pz * az) / length2, 0.0, 1.0) if length2 > 1e-12 else np.zeros_like(px)
        r = prims.radius[k, 0] + t * (prims.radius[k, 1] - prims.radius[k, 0])
        hard |= (px - t * ax) ** 2 + (pz - t * az) ** 2 < r * r
    hard &= on_floor
    soft = cv2.GaussianBlur(hard.astype(np.float32), (0, 0), sigmaX=sigma, sigmaY=sigma,
                            borderType=cv2.BORDER_CONSTANT) * on_floor
    out = image.copy()
    region = out[v0:v1, u0:u1].astype(np.float32)
    region *= (1.0 - strength * soft)[..., None]
    out[v0:v1, u0:u1] = np.clip(region + 0.5, 0, 255).astype(np.uint8)
    return out


def centre_on_floor(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift a motion so its mean root (pelvis) is over the origin, keeping heights.

    ``positions`` ``(T, 14, 3)`` → (shifted ``(T, 14, 3)``, ``offset`` ``(3,)`` metres with
    ``shifted = positions + offset``; ``offset[1]`` is 0). Motion capture sits wherever the
    capture volume was (CMU takes are metres from their origin); the default camera looks at the
    origin.
    """
    positions = np.asarray(positions, dtype=float)
    root = skeleton.pelvis(positions).mean(axis=0)
    offset = np.array([-root[0], 0.0, -root[2]])
    return positions + offset, offset


@dataclass
class RenderedClip:
    """A rendered motion with its ground truth.

    Attributes
    ----------
    frames : ``(T, H, W, 3)`` uint8 BGR video frames (shadow, lighting drift and noise included).
    masks : ``(T, H, W)`` bool true foreground (the person, no shadow).
    poses : ``(T, 14, 3)`` the rendered poses, world metres.
    camera : the camera they were rendered through.
    background : ``(H, W, 3)`` uint8 BGR clean background (no person, shadow, drift or noise).
    fps : frames per second.
    """

    frames: np.ndarray
    masks: np.ndarray
    poses: np.ndarray
    camera: Camera
    background: np.ndarray
    fps: float = 30.0


def _motion_positions(motion) -> np.ndarray:
    """``(T, 14, 3)`` canonical positions from an array or a :class:`Motion`, else InputError."""
    if isinstance(motion, Motion):
        if motion.joints != skeleton.JOINTS:
            raise InputError(motion.name or "motion",
                             f"has {len(motion.joints)} joints ({', '.join(motion.joints)}); rendering needs the "
                             f"{skeleton.N_JOINTS} canonical joints of pipeline.skeleton, legs included")
        motion = motion.positions
    positions = np.asarray(motion, dtype=float)
    if positions.ndim != 3 or positions.shape[1:] != (skeleton.N_JOINTS, 3) or len(positions) == 0:
        raise InputError("motion", f"expected (T, {skeleton.N_JOINTS}, 3) canonical joint positions with T ≥ 1, "
                                   f"got shape {positions.shape}")
    if not np.isfinite(positions).all():
        raise InputError("motion", "positions contain NaN or infinite values")
    return positions


def render_frames(motion, camera: Camera, background: np.ndarray, seed: int = 0, shadow: bool = True,
                  colours: BodyColours | None = None, noise_sigma: float = 2.0, drift: float = 0.03,
                  fps: float = 30.0, stature: float | None = None, light_dir=DEFAULT_LIGHT_DIR):
    """Render a motion frame by frame: yields ``(frame (H, W, 3) uint8, mask (H, W) bool)``.

    The streaming form of :func:`render_actor` (same arguments, ``background`` required), for
    writing long clips without holding them in memory. Per frame: the background, the soft floor
    shadow, the shaded body, then :func:`scene.apply_sensor_effects` at time ``t / fps``.
    """
    positions = _motion_positions(motion)
    background = np.asarray(background)
    if background.shape != (camera.height, camera.width, 3) or background.dtype != np.uint8:
        raise InputError("background", f"expected a ({camera.height}, {camera.width}, 3) uint8 image to match the camera, "
                                       f"got {background.shape} {background.dtype}")
    if not fps > 0:
        raise InputError("fps", f"must be positive, got {fps}")
    stature = skeleton.height(positions) if stature is None else stature
    stature = _stature(positions[0], stature)
    colours = BodyColours() if colours is None else colours
    rng = np.random.default_rng(seed)
    for i, pose in enumerate(positions):
        image = soft_shadow(background, pose, camera, stature, light_dir=light_dir) if shadow else background
        image, mask, _ = render_body(image, pose, camera, colours, stature, light_dir)
        yield apply_sensor_effects(image, i / fps, rng, drift=drift, noise_sigma=noise_sigma), mask


def render_actor(motion, camera: Camera, background: np.ndarray | None = None, seed: int = 0, shadow: bool = True,
                 colours: BodyColours | None = None, noise_sigma: float = 2.0, drift: float = 0.03,
                 fps: float = 30.0, stature: float | None = None, light_dir=DEFAULT_LIGHT_DIR) -> RenderedClip:
    """Render a person moving by ``motion`` into a video with its ground truth.

    Parameters
    ----------
    motion : ``(T, 14, 3)`` canonical joint positions (world metres) or a :class:`Motion` of them,
        placed as given (see :func:`centre_on_floor` to bring capture data in front of the camera).
    camera : the camera to render through.
    background : ``(H, W, 3)`` uint8 BGR; default :func:`scene.procedural_room` of the camera and ``seed``.
    seed : seeds the room (when generated) and the sensor noise.
    shadow : cast the soft floor shadow (:func:`soft_shadow`).
    colours : the person's colours (default :class:`BodyColours`).
    noise_sigma, drift : sensor noise σ (grey levels) and lighting drift amplitude (fraction).
    fps : frame rate, for the drift's time axis.
    stature : body height in metres (default: :func:`skeleton.height` over the whole motion, so the
        cones keep their size from frame to frame).
    light_dir : world direction toward the light.
    """
    positions = _motion_positions(motion)
    if background is None:
        background = procedural_room(camera, seed=seed)
    h, w = camera.height, camera.width
    frames = np.empty((len(positions), h, w, 3), dtype=np.uint8)
    masks = np.empty((len(positions), h, w), dtype=bool)
    for i, (frame, mask) in enumerate(render_frames(positions, camera, background, seed, shadow, colours,
                                                    noise_sigma, drift, fps, stature, light_dir)):
        frames[i], masks[i] = frame, mask
    return RenderedClip(frames, masks, positions.copy(), camera, np.asarray(background).copy(), float(fps))
