"""How close two bodies of truncated cones come: overlap between people, distance to a surface.

The friend must not pass into the person (nor the person into the friend) except where they
touch: :func:`cone_overlap` measures, per frame and per pair of cones (one of each person),
how far their surfaces overlap, and in which direction the second person would have to move to
separate. A truncated cone is approximated by its axis segment with the radius interpolated
along it, so the overlap of two cones is ``r_a(s) + r_b(u) - |p_a(s) - p_b(u)|`` at the
closest points ``p_a(s)``, ``p_b(u)`` of the two axes (exact for cylinders, within a few
millimetres for the body's slightly tapered cones). Vectorised over frames.

Any joint set works: the canonical 14-vertex body uses its 16 cones
(:data:`pipeline.skeleton.SEGMENTS`); other sets (the 8-joint upper body of the real data,
``torso`` in the neck's place) use the canonical cones whose two ends they have.
"""

from __future__ import annotations

import numpy as np

from . import skeleton

#: Stature assumed for the cone radii of a joint set without head and ankles, metres.
DEFAULT_STATURE = 1.75
#: Names other joint sets give the neck vertex.
_NECK_ALIASES = ("torso",)


def segments_for(joints) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cones of a joint set: ``(start (S,), end (S,))`` joint indices into ``joints`` and
    ``radii (S, 2)`` at start and end as fractions of stature."""
    joints = tuple(joints)
    index = {name: i for i, name in enumerate(joints)}
    for alias in _NECK_ALIASES:
        if alias in index and "neck" not in index:
            index["neck"] = index[alias]
    start, end, radii = [], [], []
    for segment in skeleton.SEGMENTS:
        a, b = skeleton.JOINTS[segment.start], skeleton.JOINTS[segment.end]
        if a in index and b in index:
            start.append(index[a])
            end.append(index[b])
            radii.append((segment.radius_start, segment.radius_end))
    return np.array(start, np.intp), np.array(end, np.intp), np.array(radii, float).reshape(-1, 2)


def stature_of(positions: np.ndarray, joints) -> float:
    """Stature for the cone radii: :func:`pipeline.skeleton.height` for the canonical body, else
    :data:`DEFAULT_STATURE`."""
    if tuple(joints) == skeleton.JOINTS:
        return skeleton.height(positions)
    return DEFAULT_STATURE


def closest_points(p0, p1, q0, q1) -> tuple[np.ndarray, np.ndarray]:
    """Parameters of the closest points of segments ``p0 → p1`` and ``q0 → q1``.

    All ``(..., 3)`` (broadcast) → ``(s (...), u (...))`` in [0, 1]: the closest points are
    ``p0 + s (p1 - p0)`` and ``q0 + u (q1 - q0)`` (Ericson, *Real-Time Collision Detection*
    5.1.9; parallel and zero-length segments handled).
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    b = np.sum(d1 * d2, axis=-1)
    tiny = 1e-12
    a_safe, e_safe = np.maximum(a, tiny), np.maximum(e, tiny)
    denom = a * e - b * b
    # General case: the closest points of the infinite lines, s clamped, then u clamped and
    # s recomputed for the clamped u. Parallel lines (denom ~ 0): any s, take 0.
    s = np.where(denom > tiny * a_safe * e_safe, np.clip((b * f - c * e) / np.maximum(denom, tiny * a_safe * e_safe), 0.0, 1.0), 0.0)
    u = (b * s + f) / e_safe
    s = np.where(u < 0.0, np.clip(-c / a_safe, 0.0, 1.0), np.where(u > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    u = np.clip(u, 0.0, 1.0)
    # Degenerate segments (points).
    point_p, point_q = a <= tiny, e <= tiny
    s = np.where(point_p, 0.0, np.where(point_q, np.clip(-c / a_safe, 0.0, 1.0), s))
    u = np.where(point_q, 0.0, np.where(point_p, np.clip(f / e_safe, 0.0, 1.0), u))
    return s, u


def cone_overlap(a: np.ndarray, b: np.ndarray, joints, stature_a: float, stature_b: float):
    """Overlap of every cone of person ``a`` with every cone of person ``b``.

    a, b : ``(T, J, 3)`` world poses, metres, in ``joints``; stature_a, stature_b : metres
    (the radii scale with stature).

    Returns ``(overlap (T, Sa, Sb), direction (T, Sa, Sb, 3))``: how far the two cones' surfaces
    pass into each other, metres (negative: the gap between them), and the unit vector from
    ``a``'s closest axis point to ``b``'s (the way ``b`` moves to separate; arbitrary where the
    axes cross). ``Sa = Sb`` = the cones of :func:`segments_for`.
    """
    start, end, radii = segments_for(joints)
    pa0, pa1 = a[:, start, None, :], a[:, end, None, :]
    pb0, pb1 = b[:, None, start, :], b[:, None, end, :]
    s, u = closest_points(pa0, pa1, pb0, pb1)
    point_a = pa0 + s[..., None] * (pa1 - pa0)
    point_b = pb0 + u[..., None] * (pb1 - pb0)
    gap = point_b - point_a
    distance = np.linalg.norm(gap, axis=-1)
    ra = stature_a * (radii[:, 0, None] + s * (radii[:, 1, None] - radii[:, 0, None]))
    rb = stature_b * (radii[None, :, 0] + u * (radii[None, :, 1] - radii[None, :, 0]))
    direction = gap / np.maximum(distance, 1e-9)[..., None]
    return ra + rb - distance, direction


def deepest_overlap(a: np.ndarray, b: np.ndarray, joints, checked: np.ndarray, stature_a: float,
                    stature_b: float) -> tuple[np.ndarray, np.ndarray]:
    """The deepest :func:`cone_overlap` per frame among the ``checked`` ``(Sa, Sb)`` bool cone
    pairs: ``(depth (T,), direction (T, 3))``, metres (−inf where no pair is checked) and the
    unit direction ``b`` moves along to separate."""
    depth, direction = cone_overlap(a, b, joints, stature_a, stature_b)
    depth = np.where(checked, depth, -np.inf).reshape(len(a), -1)
    worst = np.argmax(depth, axis=1)
    frames = np.arange(len(a))
    return depth[frames, worst], direction.reshape(len(a), -1, 3)[frames, worst]


def surface_distance(points: np.ndarray, b: np.ndarray, segment: int, joints, stature_b: float) -> np.ndarray:
    """Distance from ``points`` ``(T, 3)`` to the surface of cone ``segment`` (an index into
    :func:`segments_for`) of person ``b`` ``(T, J, 3)``: ``(T,)`` metres, negative inside."""
    start, end, radii = segments_for(joints)
    p0, p1 = b[:, start[segment]], b[:, end[segment]]
    axis = p1 - p0
    s = np.clip(np.sum((points - p0) * axis, axis=-1) / np.maximum(np.sum(axis * axis, axis=-1), 1e-12), 0.0, 1.0)
    radius = stature_b * (radii[segment, 0] + s * (radii[segment, 1] - radii[segment, 0]))
    return np.linalg.norm(points - (p0 + s[:, None] * axis), axis=-1) - radius
