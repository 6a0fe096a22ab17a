"""The cone body model and its silhouette likelihood, vectorised over particles.

The body is the paper's 14 vertices joined by 16 truncated cones (:mod:`pipeline.skeleton`,
radii ``SEGMENT_RADII × stature``). A cone projects, approximately, to a trapezoid: its axis
between the two projected vertices, its half-width at each end the cone radius times the
focal length over the vertex depth. The model is compared with a binary silhouette through a
fixed set of sample points in every projected cone:

- **interior points** on a grid ``u ∈ (0, 1)`` along the axis × ``v ∈ (-1, 1)`` across it;
- **outline points** at ``v = ±1`` along the cones that form the body's visible outline
  (head, limbs, flanks).

The cost of a pose (0 = perfect, 1 = nothing matches) is a weighted mean of four terms, each
in [0, 1]:

``inside``
    the model should lie inside the silhouette: the mean, over interior points, of the
    distance to the nearest foreground pixel, capped and divided by the cap (0 on the
    foreground: a soft "fraction of model points off the silhouette" that still slopes
    toward the silhouette when the model is far from it);
``coverage``
    the silhouette should be explained by the model: one minus the fraction of the
    silhouette's coarse cells (about 24 over the person's height) that hold at least one
    interior point. A model that fits only part of the silhouette — arms folded into the
    torso, legs together when they are apart — is penalised here;
``edge``
    the model's outline should lie on the silhouette's boundary: the mean, over outline
    points, of the capped distance to the boundary;
``extent``
    the model's image extent (leftmost, topmost, rightmost, lowest point: the vertices
    widened by their cone radius, the crown as a point) should match the silhouette's
    bounding box; the mean of the four capped differences. Measured in continuous pixel
    coordinates, it is the sharpest cue to the distance from the camera (where the feet
    meet the floor, how tall the person looks) that a single view gives.

Everything that depends only on the frame (downscaling, the two distance transforms, the
coverage cells, the bounding box) is computed once per frame in :class:`Observation`;
:class:`Likelihood` then evaluates all particles with a fixed number of array operations and
no Python loop over particles or segments. :func:`cost_reference` computes the same cost for
one pose in plain numpy (vectorised over cones and points, not over poses), for tests and as
the per-particle speed baseline.

Units: poses in metres (world frame, y up); pixel coordinates follow OpenCV (x right, y
down, the pixel in row ``i``, column ``j`` centred at ``(j, i)``).

Why one module of ~670 lines: the cone body, the observation and the likelihood share their
sample grids, working camera and pixel-index tricks, and are only correct together.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .. import skeleton
from ..errors import InputError
from .camera import Camera
from .render import project_silhouette

#: Cones whose sides form the visible outline of the body (the torso's inner cones do not).
OUTLINE_SEGMENTS: tuple[str, ...] = (
    "head",
    "left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm",
    "left_flank", "right_flank",
    "left_thigh", "left_shank", "right_thigh", "right_shank",
)

#: Border, in working pixels, added around the likelihood's maps; sample points off the image
#: read it. Points within it need no clamping, which saves work in the common case.
PAD = 16

#: Nearest depth (metres in front of the camera) a vertex is projected at; vertices closer or
#: behind the camera are clamped there so their cones stay finite.
MIN_DEPTH = 0.05


def _vertex_radii() -> np.ndarray:
    """``(14,)`` how far the body reaches around each vertex, fraction of stature.

    The largest radius of the cones that meet there; the crown (``head``) is the top of the
    head, a point.
    """
    radii = np.zeros(skeleton.N_JOINTS)
    for s, (r0, r1) in zip(skeleton.SEGMENTS, skeleton.SEGMENT_RADII):
        radii[s.start] = max(radii[s.start], r0)
        radii[s.end] = max(radii[s.end], r1)
    radii[skeleton.INDEX["head"]] = 0.0
    return radii


VERTEX_RADII = _vertex_radii()


def _grid(n: int) -> np.ndarray:
    """``n`` cell centres evenly spread over (0, 1)."""
    return (np.arange(n) + 0.5) / n


def _project(poses, camera):
    """World poses ``(..., J, 3)`` → pixels with the coordinate first, ``(2, ..., J)``, and depths
    ``(..., J)`` in metres, clamped to :data:`MIN_DEPTH`.

    Written element by element (no matrix product), so one pose and a batch of poses give
    bit-identical pixels.
    """
    r, t = camera.rotation, camera.translation
    x, y, z = poses[..., 0], poses[..., 1], poses[..., 2]
    cx = r[0, 0] * x + r[0, 1] * y + r[0, 2] * z + t[0]
    cy = r[1, 0] * x + r[1, 1] * y + r[1, 2] * z + t[1]
    depth = np.maximum(r[2, 0] * x + r[2, 1] * y + r[2, 2] * z + t[2], MIN_DEPTH)
    return np.stack([camera.fx * cx / depth + camera.cx, camera.fy * cy / depth + camera.cy]), depth


class ConeBodyModel:
    """The 16 truncated cones of :mod:`pipeline.skeleton` and their sample points.

    Parameters
    ----------
    stature : body height in metres; cone radii are ``SEGMENT_RADII × stature``.
    n_along : sample positions along each cone's axis.
    n_across : interior sample positions across each cone.
    outline_segments : names of the cones whose sides are used by the edge term.
    weights : ``(inside, coverage, edge, extent)`` weights of the cost terms.

    Attributes
    ----------
    radii : ``(16, 2)`` cone radii in metres at the start and end vertex.
    vertex_radii : ``(14,)`` reach of the body around each vertex, metres (extent term).
    u_interior, v_interior : ``(n_along, n_across)`` sample coordinates of interior points.
    u_outline, v_outline : ``(n_along, 2)`` sample coordinates of outline points (v = ±1).
    outline_index : ``(E,)`` indices of the outline cones.
    n_interior, n_outline : sample points per pose.
    """

    def __init__(self, stature: float = 1.75, n_along: int = 6, n_across: int = 3,
                 outline_segments: tuple[str, ...] = OUTLINE_SEGMENTS,
                 weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)):
        if not (np.isfinite(stature) and stature > 0):
            raise InputError("stature", f"must be a positive height in metres, got {stature!r}")
        if n_along < 1 or n_across < 1:
            raise InputError("n_along/n_across", f"must be at least 1, got {n_along} and {n_across}")
        names = [s.name for s in skeleton.SEGMENTS]
        unknown = [n for n in outline_segments if n not in names]
        if unknown:
            raise InputError("outline_segments", f"unknown segments {unknown}; expected names from {names}")
        weights = tuple(float(w) for w in weights)
        if len(weights) != 4 or min(weights) < 0 or sum(weights) <= 0:
            raise InputError("weights", f"expected four non-negative numbers, not all zero, got {weights!r}")
        self.stature = float(stature)
        self.n_along, self.n_across = int(n_along), int(n_across)
        self.weights = weights
        self.radii = skeleton.cone_radii(self.stature)
        self.vertex_radii = VERTEX_RADII * self.stature
        along = _grid(self.n_along)
        self.u_interior, self.v_interior = np.meshgrid(along, 2.0 * _grid(self.n_across) - 1.0, indexing="ij")
        self.u_outline, self.v_outline = np.meshgrid(along, np.array([-1.0, 1.0]), indexing="ij")
        self.outline_index = np.array([names.index(n) for n in outline_segments], dtype=np.intp)
        self._interior_weights = _combination_weights(self.u_interior.ravel(), self.v_interior.ravel())
        self._outline_weights = _combination_weights(self.u_outline.ravel(), self.v_outline.ravel())
        self.n_interior = skeleton.N_SEGMENTS * self.n_along * self.n_across
        self.n_outline = len(self.outline_index) * self.n_along * 2

    def with_stature(self, stature: float) -> "ConeBodyModel":
        """The same body model (sampling, outline cones, weights) for a person ``stature`` metres
        tall: the cones' radii follow the stature."""
        outline = tuple(skeleton.SEGMENTS[i].name for i in self.outline_index)
        return ConeBodyModel(stature, self.n_along, self.n_across, outline, self.weights)

    def cones(self, poses: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Projected cones of poses ``(P, 14, 3)``.

        Returns ``start (P, 16, 2)`` axis start pixels, ``axis (P, 16, 2)`` start→end vector,
        ``normal (P, 16, 2)`` unit normal of the axis, ``half_width (P, 16, 2)`` half-widths in
        pixels at the start and end.
        """
        uv, depth = _project(np.asarray(poses, dtype=float), camera)
        start, axis, normal, w0, w1 = self._cones(uv, depth, camera)
        return (np.moveaxis(start, 0, -1), np.moveaxis(axis, 0, -1), np.moveaxis(normal, 0, -1),
                np.stack([w0, w1], axis=-1))

    def _cones(self, uv, depth, camera, widen=0.0):
        """Cones with the pixel coordinate first: ``start, axis, normal (2, P, 16)``, ``w0, w1 (P, 16)``.

        ``widen``: pixels added to every half-width (see :attr:`Observation.margin`).
        """
        start = uv[:, :, skeleton.SEGMENT_START]
        axis = uv[:, :, skeleton.SEGMENT_END] - start
        length = np.sqrt(axis[0] * axis[0] + axis[1] * axis[1])
        inv = 1.0 / np.maximum(length, 1e-9)
        normal = np.stack([-axis[1] * inv, axis[0] * inv])
        w0 = camera.fx * self.radii[:, 0] / depth[:, skeleton.SEGMENT_START]
        w1 = camera.fx * self.radii[:, 1] / depth[:, skeleton.SEGMENT_END]
        if widen:
            w0 += widen
            w1 += widen
        return start, axis, normal, w0, w1

    def sample_points(self, poses: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """Pixel positions of the sample points of poses ``(P, 14, 3)`` seen by ``camera``.

        Returns ``interior (P, n_interior, 2)`` (cone by cone, ``n_along × n_across`` points
        each) and ``outline (P, n_outline, 2)`` (outline cone by cone, ``n_along × 2`` each).
        """
        uv, depth = _project(np.asarray(poses, dtype=float), camera)
        interior, outline = self._sample_xy(uv, depth, camera)
        return np.moveaxis(interior, 0, -1), np.moveaxis(outline, 0, -1)

    def extents(self, poses: np.ndarray, camera: Camera) -> np.ndarray:
        """Image extent ``(P, 4)`` of poses ``(P, 14, 3)``: left, top, right, bottom, pixels."""
        uv, depth = _project(np.asarray(poses, dtype=float), camera)
        return self._extents(uv, depth, camera)

    def _extents(self, uv, depth, camera, widen=0.0):
        reach = camera.fx * self.vertex_radii / depth + widen
        return np.stack([(uv[0] - reach).min(axis=1), (uv[1] - reach).min(axis=1),
                         (uv[0] + reach).max(axis=1), (uv[1] + reach).max(axis=1)], axis=1)

    def _sample_xy(self, uv, depth, camera, interior_out=None, outline_out=None, offset=0.0, widen=0.0):
        """Sample points, coordinate first: interior ``(2, P, 16·A·B)``, outline ``(2, P, E·A·2)``.

        ``interior_out`` / ``outline_out``: optional arrays of those shapes to write into;
        ``offset`` is added to every coordinate; ``widen`` to every half-width.
        """
        start, axis, normal, w0, w1 = self._cones(uv, depth, camera, widen)
        # A point at (u, v) of a cone is a + u·d + v(1-u)·w0·n + vu·w1·n: a fixed linear
        # combination of four per-cone vectors, so all points of all cones of all particles
        # are one matrix product.
        basis = np.empty(start.shape + (4,))
        basis[..., 0] = start + offset
        basis[..., 1] = axis
        basis[..., 2] = w0 * normal
        basis[..., 3] = w1 * normal
        interior = _points(basis, self._interior_weights, interior_out)
        outline = _points(basis[:, :, self.outline_index], self._outline_weights, outline_out)
        return interior, outline


def _combination_weights(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(4, N)`` weights of (a, d, w0·n, w1·n) for sample coordinates ``u, v`` ``(N,)``."""
    return np.stack([np.ones_like(u), u, v * (1.0 - u), v * u])


#: Rows per matrix product in :func:`_points`. Larger products make OpenBLAS start threads,
#: which on a busy two-core machine costs ten times more than it saves.
_ROWS_PER_PRODUCT = 4096


def _points(basis: np.ndarray, weights: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Cone basis ``(2, P, S, 4)`` × weights ``(4, N)`` → points ``(2, P, S·N)``."""
    two, n, cones = basis.shape[:3]
    if out is None:
        out = np.empty((two, n, cones * weights.shape[1]))
    # 2-D products (far faster than one batched over particles), in row blocks.
    rows, flat_out = basis.reshape(-1, 4), out.reshape(two * n * cones, weights.shape[1])
    for start in range(0, len(rows), _ROWS_PER_PRODUCT):
        block = slice(start, start + _ROWS_PER_PRODUCT)
        np.matmul(rows[block], weights, out=flat_out[block])
    return out


def working_camera(camera: Camera, width: int, height: int) -> Camera:
    """``camera`` for the image resized to ``width`` × ``height`` (pixel centres kept aligned).

    A resized pixel ``j`` covers original pixels around ``(j + 0.5) / s - 0.5``, so the
    principal point maps as ``(c + 0.5) s - 0.5``.
    """
    sx, sy = width / camera.width, height / camera.height
    return Camera(width, height, camera.fx * sx, camera.fy * sy, (camera.cx + 0.5) * sx - 0.5,
                  (camera.cy + 0.5) * sy - 0.5, camera.rotation, camera.translation)


@dataclass
class Observation:
    """What the likelihood reads from one silhouette, computed once per frame.

    Build with :meth:`from_silhouette`. The maps are padded by one pixel of "nothing here" on
    every side; sample points outside the image read that border.

    Attributes
    ----------
    camera : the camera at the working resolution ``w × h``.
    full_camera : the camera of the silhouette as given.
    outside_cost : ``(h + 2 PAD, w + 2 PAD)`` capped distance to the foreground / cap, in [0, 1].
    edge_cost : same shape, capped distance to the silhouette boundary / cap, in [0, 1].
    cell_id : same shape, for each working pixel, the coverage cell it lies in:
        0..n_cells-1 for the silhouette's cells, ``n_cells`` off the silhouette.
    n_cells : number of silhouette cells (0: nobody there).
    extent : ``(4,)`` the silhouette's left, top, right, bottom edges, working pixels.
    extent_cap : difference of extents (working pixels) at which the extent cost saturates.
    n_pixels : foreground pixels in the full-resolution silhouette.
    bbox : ``(x0, y0, x1, y1)`` the person's box, full-resolution pixels (inclusive): the
        foreground blobs of at least ``min_blob`` of the largest one's area.
    bottom_centre : ``(2,)`` full-resolution pixel under the person: the median foreground
        column of the box's lowest row.
    margin : how far (working pixels) the silhouette is expected to reach beyond the body's
        true outline; the likelihood widens every projected cone and the model's extent by it.
    """

    camera: Camera
    full_camera: Camera
    outside_cost: np.ndarray
    edge_cost: np.ndarray
    cell_id: np.ndarray
    n_cells: int
    extent: np.ndarray
    extent_cap: float
    n_pixels: int
    bbox: tuple[int, int, int, int] | None
    bottom_centre: np.ndarray | None
    margin: float = 0.0

    @property
    def empty(self) -> bool:
        """True when the silhouette holds no person (too few foreground pixels)."""
        return self.n_cells == 0

    @property
    def pixel_height(self) -> float:
        """Height of the foreground bounding box in full-resolution pixels (0 when empty)."""
        return 0.0 if self.bbox is None else float(self.bbox[3] - self.bbox[1] + 1)

    @property
    def image_box(self) -> np.ndarray:
        """``(4,)`` the working image's left, top, right, bottom edges (model extents are clipped to it)."""
        return np.array([-0.5, -0.5, self.camera.width - 0.5, self.camera.height - 0.5])

    @classmethod
    def from_silhouette(cls, silhouette: np.ndarray, camera: Camera, working_width: int = 160,
                        cells_per_height: float = 24.0, inside_cap: float = 0.15, edge_cap: float = 0.06,
                        extent_cap: float = 0.1, min_pixels: int = 30, min_blob: float = 0.1,
                        open_size: int = 3, margin: float = 0.0) -> "Observation":
        """Precompute the likelihood's maps for one binary silhouette.

        Parameters
        ----------
        silhouette : ``(H, W)`` bool (or 0 / nonzero) mask at the camera's image size.
        camera : the camera that saw it.
        working_width : the maps' width in pixels (the silhouette is downscaled to it, never
            upscaled). World geometry stays exact; only the lookups are coarser.
        cells_per_height : coverage cells over the silhouette's height.
        inside_cap, edge_cap, extent_cap : distances at which the inside, edge and extent
            costs saturate, as fractions of the silhouette's height.
        min_pixels : fewer foreground pixels than this means nobody is there.
        min_blob : the person's box (extent term, floor point) spans the connected blobs of at
            least this fraction of the largest blob's area, so specks of noise do not stretch it.
        open_size : side, in full-resolution pixels, of the square the silhouette is opened with
            before anything else (0 or 1: not opened). Background subtraction on compressed
            video leaves spurs and trails a pixel or two wide (compression halos, contact
            shadows under the feet) that would move the box's bottom edge, and with it the
            distance from the camera, by several pixels; a 3 × 3 opening removes them and
            moves the edges of an exact silhouette by under half a pixel. When the opening
            would remove more than half the pixels (a person only a few pixels wide) the
            silhouette is kept as it is.
        margin : how far, in full-resolution pixels, the silhouette is expected to reach
            beyond the body's outline (stored in working pixels as :attr:`margin`): about 1
            for background subtraction on real or compressed video, where the partly
            covered pixels at the boundary and the compression halo count as foreground; 0
            for an exact mask.
        """
        mask = np.asarray(silhouette)
        if mask.shape != (camera.height, camera.width):
            raise InputError("silhouette", f"expected a ({camera.height}, {camera.width}) mask to match the camera, "
                                           f"got shape {mask.shape}")
        mask = open_silhouette(mask, open_size)
        width = min(int(working_width), camera.width)
        height = max(1, int(round(camera.height * width / camera.width)))
        work = working_camera(camera, width, height)
        n_pixels = int(np.count_nonzero(mask))
        if n_pixels < min_pixels:
            blank = np.ones((height + 2 * PAD, width + 2 * PAD))
            return cls(work, camera, blank, blank.copy(), np.zeros(blank.shape, np.intp), 0,
                       np.zeros(4), 1.0, n_pixels, None, None)
        mask8 = mask.view(np.uint8)
        small = mask8 * np.uint8(255)
        if (width, height) != (camera.width, camera.height):
            small = cv2.resize(small, (width, height), interpolation=cv2.INTER_AREA)
        sx, sy = width / camera.width, height / camera.height
        bbox = _person_box(mask, small, sx, sy, min_blob)
        lowest = mask[bbox[3], bbox[0]:bbox[2] + 1]
        bottom = np.array([bbox[0] + np.median(np.flatnonzero(lowest)), bbox[3]], dtype=float)
        # The box's edges lie half a pixel beyond the extreme pixel centres; a full-resolution
        # coordinate X is (X + 0.5) s - 0.5 at the working resolution.
        extent = np.array([bbox[0] * sx - 0.5, bbox[1] * sy - 0.5, (bbox[2] + 1) * sx - 0.5, (bbox[3] + 1) * sy - 0.5])
        person_height = (bbox[3] - bbox[1] + 1) * sy

        fg = small >= 128
        if not fg.any():  # a person thinner than a working pixel: keep the most covered pixels
            fg = small >= small.max()

        to_fg = cv2.distanceTransform(np.where(fg, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        cap = max(2.0, inside_cap * person_height)
        outside_cost = _pad(np.minimum(to_fg, cap).astype(float) / cap, 1.0)

        fg8 = fg.astype(np.uint8)
        inner = cv2.erode(fg8, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
        boundary = fg8 > inner
        to_edge = cv2.distanceTransform(np.where(boundary, 0, 255).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        cap = max(2.0, edge_cap * person_height)
        edge_cost = _pad(np.minimum(to_edge, cap).astype(float) / cap, 1.0)

        cell = max(1.0, person_height / cells_per_height)
        cells_x, cells_y = max(1, int(np.ceil(width / cell))), max(1, int(np.ceil(height / cell)))
        fraction = cv2.resize(fg.astype(np.float32), (cells_x, cells_y), interpolation=cv2.INTER_AREA)
        is_fg = fraction >= 0.5
        if not is_fg.any():
            is_fg = fraction >= fraction.max()
        n_cells = int(np.count_nonzero(is_fg))
        ids = np.full(is_fg.shape, n_cells, dtype=np.intp)
        ids[is_fg] = np.arange(n_cells)
        # Each working pixel names the cell its centre falls in, so one pixel index serves
        # both the inside lookup and the coverage lookup.
        cell_rows = np.minimum((np.arange(height) + 0.5) * cells_y // height, cells_y - 1).astype(np.intp)
        cell_cols = np.minimum((np.arange(width) + 0.5) * cells_x // width, cells_x - 1).astype(np.intp)
        cell_id = _pad(ids[cell_rows[:, None], cell_cols[None, :]], n_cells)
        return cls(work, camera, outside_cost, edge_cost, cell_id, n_cells, extent,
                   max(1.0, extent_cap * person_height), n_pixels, bbox, bottom, float(margin) * sx)


def outline_offset(silhouette: np.ndarray, pose: np.ndarray, camera: Camera, stature: float, open_size: int = 3,
                   box: tuple[int, int, int, int] | None = None) -> float:
    """How far, in pixels, a silhouette reaches beyond the outline of the body in ``pose`` on average.

    ``silhouette``: ``(H, W)`` bool at the camera's size (opened as :meth:`Observation.from_silhouette`
    does); ``pose``: ``(14, 3)`` world metres; the body is the cone body of ``stature`` metres as
    :func:`pipeline.vision.render.project_silhouette` draws it. Returns (silhouette pixels off
    the body − body pixels off the silhouette) / the length of the body's outline: about the
    silhouette's margin (see :attr:`Observation.margin`) when the pose is right, since a
    misplaced limb costs about as many pixels on each side; negative where the silhouette
    misses parts of the body. Only pixels within 4 of the person's ``box`` (``(x0, y0, x1, y1)``
    inclusive, default: the whole image) and the body's own box count. NaN when the body is
    not in view.
    """
    body = project_silhouette(pose, camera, stature)
    rows, cols = np.flatnonzero(body.any(axis=1)), np.flatnonzero(body.any(axis=0))
    if len(rows) == 0:
        return float("nan")
    mask = open_silhouette(silhouette, open_size)
    x0, y0, x1, y1 = (0, 0, camera.width - 1, camera.height - 1) if box is None else box
    x0, y0 = max(0, min(x0, cols[0]) - 4), max(0, min(y0, rows[0]) - 4)
    x1, y1 = min(camera.width, max(x1, cols[-1]) + 5), min(camera.height, max(y1, rows[-1]) + 5)
    body, mask = body[y0:y1, x0:x1], mask[y0:y1, x0:x1]
    inner = cv2.erode(body.view(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    outline = np.count_nonzero(body) - np.count_nonzero(inner)
    return (np.count_nonzero(mask & ~body) - np.count_nonzero(body & ~mask)) / max(outline, 1)


def open_silhouette(mask: np.ndarray, size: int) -> np.ndarray:
    """Morphological opening of ``mask`` ``(H, W)`` with a ``size`` × ``size`` square, which
    takes off spurs and thin trails → ``(H, W)`` contiguous bool; the mask as it is when
    ``size`` is 0 or 1, or when the opening would remove more than half of it (a person so
    small or thin that the opening would erase them)."""
    mask = np.ascontiguousarray(mask, dtype=bool)
    if size <= 1:
        return mask
    opened = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_OPEN, np.ones((size, size), np.uint8)).view(bool)
    if 2 * np.count_nonzero(opened) < np.count_nonzero(mask):
        return mask
    return opened


def _person_box(mask: np.ndarray, small: np.ndarray, sx: float, sy: float, min_blob: float) -> tuple[int, int, int, int]:
    """Inclusive full-resolution box ``(x0, y0, x1, y1)`` of the person in ``mask`` ``(H, W)`` bool.

    The blobs are found in ``small``, the mask at the working resolution (scale ``sx``,
    ``sy``; nonzero where any foreground): those of at least ``min_blob`` of the largest
    blob's area count. The box is then made exact from the full-resolution pixels inside it.
    """
    _, _, stats, _ = cv2.connectedComponentsWithStats((small > 0).view(np.uint8), connectivity=8)
    stats = stats[1:]
    keep = stats[stats[:, cv2.CC_STAT_AREA] >= min_blob * stats[:, cv2.CC_STAT_AREA].max()]
    left, top = keep[:, cv2.CC_STAT_LEFT].min(), keep[:, cv2.CC_STAT_TOP].min()
    right = (keep[:, cv2.CC_STAT_LEFT] + keep[:, cv2.CC_STAT_WIDTH]).max()  # exclusive
    bottom = (keep[:, cv2.CC_STAT_TOP] + keep[:, cv2.CC_STAT_HEIGHT]).max()
    # Working pixel j covers full-resolution pixels floor(j / s) .. ceil((j + 1) / s) - 1.
    x0, y0 = int(np.floor(left / sx)), int(np.floor(top / sy))
    x1 = min(mask.shape[1], int(np.ceil(right / sx)))
    y1 = min(mask.shape[0], int(np.ceil(bottom / sy)))
    crop = mask[y0:y1, x0:x1]
    rows, cols = np.flatnonzero(crop.any(axis=1)), np.flatnonzero(crop.any(axis=0))
    return x0 + int(cols[0]), y0 + int(rows[0]), x0 + int(cols[-1]), y0 + int(rows[-1])


def _pad(image: np.ndarray, value) -> np.ndarray:
    """``image`` inside a border of :data:`PAD` pixels of ``value``."""
    out = np.full((image.shape[0] + 2 * PAD, image.shape[1] + 2 * PAD), value, dtype=image.dtype)
    out[PAD:-PAD, PAD:-PAD] = image
    return out


def _pixel_index(x: np.ndarray, y: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Flat index ``(...)`` into a padded map of the pixel nearest to ``(x, y)`` (working pixels).

    The pixel nearest to ``x`` is ``floor(x + 0.5)``, column ``floor(x + 0.5 + PAD)`` of the
    padded map, clamped to the map: points beyond the border read its edge.
    """
    rows, cols = shape
    ix = np.clip(np.floor(x + (0.5 + PAD)), 0, cols - 1)
    iy = np.clip(np.floor(y + (0.5 + PAD)), 0, rows - 1)
    return (iy * cols + ix).astype(np.intp)


def _shifted_pixel_index(x: np.ndarray, y: np.ndarray, shape: tuple[int, int], clamp: bool, out: np.ndarray) -> np.ndarray:
    """:func:`_pixel_index` of points already shifted by ``0.5 + PAD``, overwriting ``x`` and ``y``.

    Shifted coordinates of points on the padded map are non-negative, so truncation is the
    floor; ``clamp`` is only needed when some point may lie beyond the border.
    """
    rows, cols = shape
    if clamp:
        np.clip(x, 0.0, cols - 1.0, out=x)
        np.clip(y, 0.0, rows - 1.0, out=y)
    out[...] = y
    out *= cols
    out += x.astype(np.intp)
    return out


def _extent_cost(model_extent: np.ndarray, obs: Observation) -> np.ndarray:
    """Mean capped difference ``(...)`` of model extents ``(..., 4)`` (clipped to the image) and the silhouette's."""
    box = obs.image_box
    clipped = np.minimum(np.maximum(model_extent, box[[0, 1, 0, 1]]), box[[2, 3, 2, 3]])
    return np.minimum(np.abs(clipped - obs.extent) / obs.extent_cap, 1.0).mean(axis=-1)


@dataclass
class CostTerms:
    """The likelihood's terms for ``P`` poses, each ``(P,)`` in [0, 1] (see the module docstring).

    ``coverage`` is the covered fraction (1 is best); the others are costs (0 is best);
    ``total`` is the weighted mean cost.
    """

    inside: np.ndarray
    coverage: np.ndarray
    edge: np.ndarray
    extent: np.ndarray
    total: np.ndarray


class Likelihood:
    """The silhouette cost of batches of poses, vectorised over poses, points and cones.

    Keeps its work arrays between calls (allocating fresh megabyte-sized temporaries each
    layer costs about as much as the arithmetic), so use one instance per thread.

    Parameters
    ----------
    body : the cone model whose sample points are compared with the silhouette.
    """

    def __init__(self, body: ConeBodyModel):
        self.body = body
        self._work: dict[str, np.ndarray] = {}

    def _array(self, name: str, shape: tuple[int, ...], dtype=float) -> np.ndarray:
        array = self._work.get(name)
        if array is None or array.shape != shape or array.dtype != dtype:
            array = self._work[name] = np.empty(shape, dtype)
        return array

    def terms(self, poses: np.ndarray, obs: Observation) -> CostTerms:
        """All cost terms of poses ``(P, 14, 3)`` (metres) against one observation."""
        body = self.body
        poses = np.asarray(poses, dtype=float)
        n = poses.shape[0]
        if obs.empty:
            return _nothing(n, body.weights)
        widen = obs.margin
        uv, depth = _project(poses, obs.camera)
        extent = _extent_cost(body._extents(uv, depth, obs.camera, widen), obs)
        interior, outline = body._sample_xy(uv, depth, obs.camera, self._array("interior", (2, n, body.n_interior)),
                                            self._array("outline", (2, n, body.n_outline)), offset=0.5 + PAD,
                                            widen=widen)
        # Every sample point lies within the largest cone radius (plus the margin) of some vertex.
        reach = obs.camera.fx * body.radii.max() / depth.min() + widen
        rows, cols = obs.outside_cost.shape
        clamp = not (uv[0].min() - reach > -0.5 - PAD and uv[0].max() + reach < cols - PAD - 1.5
                     and uv[1].min() - reach > -0.5 - PAD and uv[1].max() + reach < rows - PAD - 1.5)

        pixels = _shifted_pixel_index(interior[0], interior[1], (rows, cols), clamp,
                                      self._array("pixels", (n, body.n_interior), np.intp))
        looked_up = self._array("looked_up", (n, body.n_interior))
        inside = np.take(obs.outside_cost.ravel(), pixels, out=looked_up).mean(axis=1)

        # Coverage: mark, per pose, the silhouette cells that hold a model point. Cell ids are
        # offset by pose so one flat boolean array holds every pose's marks; cells off the
        # silhouette share id n_cells, the last column of each row, which is not counted.
        stride = obs.n_cells + 1
        cells = np.take(obs.cell_id.ravel(), pixels, out=self._array("cells", (n, body.n_interior), np.intp))
        cells += (np.arange(n) * stride)[:, None]
        hit = np.zeros(n * stride, dtype=bool)
        hit[cells] = True
        coverage = np.count_nonzero(hit.reshape(n, stride)[:, :-1], axis=1) / obs.n_cells

        pixels = _shifted_pixel_index(outline[0], outline[1], (rows, cols), clamp,
                                      self._array("outline_pixels", (n, body.n_outline), np.intp))
        looked_up = self._array("outline_looked_up", (n, body.n_outline))
        edge = np.take(obs.edge_cost.ravel(), pixels, out=looked_up).mean(axis=1)
        return CostTerms(inside, coverage, edge, extent, _combine(inside, coverage, edge, extent, body.weights))

    def __call__(self, poses: np.ndarray, obs: Observation) -> np.ndarray:
        """Cost ``(P,)`` in [0, 1] of poses ``(P, 14, 3)``; the likelihood is ``exp(-β · cost)``."""
        return self.terms(poses, obs).total


def _combine(inside, coverage, edge, extent, weights):
    w_in, w_cov, w_edge, w_ext = weights
    return (w_in * inside + w_cov * (1.0 - coverage) + w_edge * edge + w_ext * extent) / sum(weights)


def _nothing(n: int, weights) -> CostTerms:
    """Terms against an empty silhouette: nothing is inside, covered, on an edge or in extent."""
    ones, zeros = np.ones(n), np.zeros(n)
    return CostTerms(ones, zeros, ones.copy(), ones.copy(), _combine(ones, zeros, ones, ones, weights))


def cost(poses: np.ndarray, obs: Observation, body: ConeBodyModel) -> np.ndarray:
    """Cost ``(P,)`` in [0, 1] of poses ``(P, 14, 3)``; the likelihood is ``exp(-β · cost)``."""
    return Likelihood(body)(poses, obs)


def cost_reference(pose: np.ndarray, obs: Observation, body: ConeBodyModel) -> float:
    """The cost of ONE pose ``(14, 3)``: plain numpy, vectorised over cones and sample points.

    What one would write for a tracker that weighs its particles one at a time: project the
    14 vertices, build the 16 cones, place every sample point with one product, look the
    points up, count the covered cells with ``np.unique``. Same sample points and the same
    value as :class:`Likelihood` (to about 1e-12); the test oracle and the per-particle
    baseline of ``bench/apf.py``.
    """
    if obs.empty:
        return float(_nothing(1, body.weights).total[0])
    cam = obs.camera
    uv, depth = _project(np.asarray(pose, dtype=float), cam)  # (2, 14), (14,)
    start = uv[:, skeleton.SEGMENT_START]  # (2, 16)
    axis = uv[:, skeleton.SEGMENT_END] - start
    length = np.sqrt(axis[0] * axis[0] + axis[1] * axis[1])
    normal = np.stack([-axis[1], axis[0]]) / np.maximum(length, 1e-9)
    w0 = cam.fx * body.radii[:, 0] / depth[skeleton.SEGMENT_START] + obs.margin
    w1 = cam.fx * body.radii[:, 1] / depth[skeleton.SEGMENT_END] + obs.margin
    # A point (u, v) of a cone is a + u·d + v(1 - u)·w0·n + vu·w1·n, in the padded maps' pixels.
    basis = np.stack([start + (0.5 + PAD), axis, w0 * normal, w1 * normal], axis=-1)  # (2, 16, 4)
    rows, cols = obs.outside_cost.shape

    def pixels(cone_basis, weights):
        points = cone_basis @ weights  # (2, cones, points per cone)
        x = np.clip(points[0].ravel(), 0.0, cols - 1.0).astype(np.intp)
        y = np.clip(points[1].ravel(), 0.0, rows - 1.0).astype(np.intp)
        return y * cols + x

    interior = pixels(basis, body._interior_weights)
    outline = pixels(basis[:, body.outline_index], body._outline_weights)
    inside = obs.outside_cost.ravel()[interior].mean()
    cells = obs.cell_id.ravel()[interior]
    coverage = np.unique(cells[cells < obs.n_cells]).size / obs.n_cells
    edge = obs.edge_cost.ravel()[outline].mean()
    extent = _extent_cost(body._extents(uv[:, None], depth[None], cam, obs.margin)[0], obs)
    return float(_combine(inside, coverage, edge, extent, body.weights))
