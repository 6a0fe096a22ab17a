"""A pinhole camera from silhouettes of people standing and walking on the floor.

A person of known stature ``H`` standing on the floor y = 0 gives one constraint on the
camera per frame: where their feet meet the floor (the silhouette's lowest edge, image row
``v_b``) fixes their distance from the camera, and at that distance the top of their head
(the silhouette's top edge, row ``v_t``) must lie where a point ``H`` above the feet
projects. With roll 0 and the principal point at the image centre, the rows depend on three
unknowns only: the camera's height ``h`` above the floor, its pitch ``θ`` (down positive) and
its focal length ``f`` (pixels). For a floor point at horizontal distance ``Z`` ahead::

    a = (v_b - c_y) / f,   Z = h (cos θ - a sin θ) / (a cos θ + sin θ)
    v_t = c_y + f ((h - H) cos θ - Z sin θ) / (Z cos θ + (h - H) sin θ)

:func:`fit_camera` finds ``(h, θ, f)`` by robust least squares (``scipy.optimize.least_squares``,
soft-L1 loss) over many frames, the residual of a frame being the predicted minus the observed
top row as a fraction of the silhouette's height. People differ in stature (a 1.63 m and a
1.90 m person in one fit pulled a camera's field of view from 50° to 112° when both were
taken to be 1.75 m), so each person seen gets a stature of their own, with a prior about the
assumed one (log-normal, sd 0.04, about 7 cm): the geometry is then learnt from how each
person's apparent height changes with where they stand, and the assumed stature sets the
scale. People at one distance only fix the ratio ``H / h`` and the horizon row; the focal
length then comes from perspective alone and is poorly constrained, so a Gaussian prior on
the horizontal field of view (60° ± 15°) is added, and the report gives the fit's standard
deviations and how much the data alone pin the field of view down.

The world frame follows :meth:`Camera.default`'s conventions: the camera looks along -z,
and the origin is on the floor at the median of the feet seen, so the people are near the
origin as the rest of the pipeline expects.

:func:`silhouette_spans` picks the usable frames (one whole person in view: a dominant blob,
no second person, not cut by the image border, upright proportions); :func:`calibrate_video`
runs background subtraction on a video first, as the pipeline does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..errors import InputError
from . import video as video_io
from .camera import Camera, focal_from_fov, fov_from_focal, look_at
from .video_background import fit_background

#: Default assumed stature of the people seen, metres.
DEFAULT_STATURE = 1.70
#: Prior on the horizontal field of view, degrees (mean, standard deviation).
FOV_PRIOR_DEG = (60.0, 15.0)
#: Scatter of a frame's relative height residual (posture: walking, bending; segmentation).
RELATIVE_SIGMA = 0.02
#: Spread of people's statures about the assumed one, as the standard deviation of its log (about 7 cm).
STATURE_SD = 0.04
#: Fewest usable frames a calibration accepts.
MIN_FRAMES = 5
#: Fewest people's visits for which the report gives the leave-one-visit-out spread.
JACKKNIFE_MIN_VISITS = 3


@dataclass
class SilhouetteSpans:
    """Where whole people stood in the usable frames.

    Attributes
    ----------
    frames : ``(N,)`` indices of the usable frames.
    top : ``(N,)`` image row of the silhouette's top edge (half a pixel above its topmost pixel).
    bottom : ``(N,)`` image row of its bottom edge (half a pixel below its lowest pixel).
    column : ``(N,)`` image column of the middle of its lowest row (where the feet are).
    person : ``(N,)`` which visit of a person each frame belongs to, 0, 1, ...: a new visit
        starts after a frame in which nobody is in view (the people seen one at a time may
        differ in stature; one person keeps theirs).
    n_frames : frames looked at.
    """

    frames: np.ndarray
    top: np.ndarray
    bottom: np.ndarray
    column: np.ndarray
    person: np.ndarray
    n_frames: int

    def __len__(self) -> int:
        return int(len(self.frames))

    @property
    def n_people(self) -> int:
        return int(len(np.unique(self.person)))


def person_span(mask: np.ndarray, min_height: float = 0.15, min_aspect: float = 1.4,
                max_other: float = 0.15, part_area: float = 0.02) -> tuple[float, float, float] | None:
    """``(top, bottom, column)`` of the one whole person in ``mask`` ``(H, W)`` bool, else None.

    The person is the largest foreground blob together with the blobs of at least
    ``part_area`` of its area whose columns overlap it (a head or a foot cut off by a
    background-coloured stripe). None when another blob of at least ``max_other`` of its area
    lies beside it (a second person, clutter), when the box touches the image border (the
    person is cut off), is lower than ``min_height`` of the image, or is less than
    ``min_aspect`` times as tall as wide (not upright, or merged with something).
    """
    mask = np.asarray(mask, dtype=bool)
    height, width = mask.shape
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    if n < 2:
        return None
    stats = stats[1:]
    area = stats[:, cv2.CC_STAT_AREA]
    left = stats[:, cv2.CC_STAT_LEFT]
    right = left + stats[:, cv2.CC_STAT_WIDTH] - 1
    top = stats[:, cv2.CC_STAT_TOP]
    bottom = top + stats[:, cv2.CC_STAT_HEIGHT] - 1
    main = int(np.argmax(area))
    overlaps = (left <= right[main]) & (right >= left[main])
    if np.any(~overlaps & (area >= max_other * area[main])):
        return None
    part = overlaps & (area >= part_area * area[main])
    x0, x1, y0, y1 = left[part].min(), right[part].max(), top[part].min(), bottom[part].max()
    if x0 <= 0 or y0 <= 0 or x1 >= width - 1 or y1 >= height - 1:
        return None
    box_height, box_width = y1 - y0 + 1, x1 - x0 + 1
    if box_height < min_height * height or box_height < min_aspect * box_width:
        return None
    lowest = np.flatnonzero(mask[y1, x0:x1 + 1])
    return float(y0) - 0.5, float(y1) + 0.5, float(x0 + np.median(lowest))


def silhouette_spans(masks, people=None, empty_below: float = 0.002, **criteria) -> SilhouetteSpans:
    """:func:`person_span` of every mask in ``masks`` (an iterable of ``(H, W)`` bool), the usable ones kept.

    people : ``(T,)`` who is in each frame (any integer labels), when known; by default a new
        person is counted after every frame whose foreground covers less than
        ``empty_below`` of the image (nobody in view).
    criteria : :func:`person_span`'s keyword arguments.
    """
    frames, spans, person, n = [], [], [], 0
    visit, present = 0, False
    for i, mask in enumerate(masks):
        n += 1
        mask = np.asarray(mask, dtype=bool)
        if people is None:
            if np.count_nonzero(mask) < empty_below * mask.size:
                visit += int(present)
                present = False
                continue
            present = True
        span = person_span(mask, **criteria)
        if span is not None:
            frames.append(i)
            spans.append(span)
            person.append(visit if people is None else people[i])
    spans = np.asarray(spans, float).reshape(-1, 3)
    _, person = np.unique(np.asarray(person, np.int64), return_inverse=True)
    return SilhouetteSpans(np.asarray(frames, np.int64), spans[:, 0], spans[:, 1], spans[:, 2],
                           person.reshape(-1).astype(np.int64), n)


def _distance(bottom: np.ndarray, h: float, pitch: float, f: float, cy: float) -> np.ndarray:
    """Horizontal distance ``(N,)`` ahead of the camera of the floor points seen at rows ``bottom``."""
    a = (bottom - cy) / f
    c, s = math.cos(pitch), math.sin(pitch)
    # Rows at or above the horizon never meet the floor: keep them finite and far.
    return h * (c - a * s) / np.maximum(a * c + s, 1e-3)


def predicted_top(bottom: np.ndarray, h: float, pitch: float, f: float, cy: float, stature) -> np.ndarray:
    """Image row ``(N,)`` of the point ``stature`` (metres, scalar or ``(N,)``) above the floor
    point seen at rows ``bottom`` ``(N,)``, for a camera ``h`` metres high pitched down by
    ``pitch`` radians with focal length ``f`` and principal row ``cy`` (pixels)."""
    z = _distance(bottom, h, pitch, f, cy)
    c, s = math.cos(pitch), math.sin(pitch)
    depth = np.maximum(z * c + (h - stature) * s, 1e-3)
    return cy + f * ((h - stature) * c - z * s) / depth


def camera_from(width: int, height: int, camera_height: float, pitch: float, focal: float,
                origin: np.ndarray | None = None) -> Camera:
    """The camera ``camera_height`` metres above the floor, pitched down by ``pitch`` radians,
    looking along -z, with the world origin moved to the floor point ``origin`` ``(x, z)``
    (default: below the camera)."""
    ox, oz = (0.0, 0.0) if origin is None else (float(origin[0]), float(origin[1]))
    eye = np.array([-ox, camera_height, -oz])
    target = eye + np.array([0.0, -math.sin(pitch), -math.cos(pitch)])
    rotation = look_at(eye, target)
    return Camera(width, height, focal, focal, width / 2, height / 2, rotation, -rotation @ eye)


def fit_camera(spans: SilhouetteSpans, width: int, height: int, stature: float = DEFAULT_STATURE,
               fov_prior_deg: tuple[float, float] = FOV_PRIOR_DEG, stature_sd: float = STATURE_SD,
               relative_sigma: float = RELATIVE_SIGMA) -> tuple[Camera, dict]:
    """The camera of ``width`` × ``height`` images in which people about ``stature`` metres tall showed ``spans``.

    Unknowns: the camera's height, pitch and focal length, and each person's stature (the
    people of ``spans.person``), with priors: statures ``stature · exp(N(0, stature_sd²))``,
    horizontal field of view ``N(mean, sd²)`` of ``fov_prior_deg``. A frame's residual is the
    predicted minus the observed top row over the silhouette's height, in units of
    ``relative_sigma`` (posture and segmentation noise).

    Returns ``(camera, report)``. ``report`` (JSON-ready): ``height_m``, ``pitch_deg``,
    ``fov_deg`` (horizontal), ``focal_px``, ``frames_used``, ``frames_seen``, ``people``,
    ``statures`` (each person's, metres), ``stature`` (the assumed mean), ``residual_median``
    (median absolute relative height residual), ``sd`` (standard deviations of ``height_m``,
    ``pitch_deg``, ``fov_deg`` from the fit's curvature, priors included),
    ``jackknife_sd`` (the standard deviations of ``height_m``, ``pitch_deg``, ``fov_deg`` over
    refits that each leave one person's visit out, with ``visits``; None with fewer than
    :data:`JACKKNIFE_MIN_VISITS` visits: larger than ``sd`` when a few frames carry the fit),
    ``fov_data_sd_deg`` (the field of view's standard deviation from the data alone, without
    its prior: near or above the prior's means the prior decided it), ``fov_prior_deg``,
    ``distance_m`` (nearest and farthest feet ahead of the camera: a narrow range constrains
    height and pitch only in combination). Raises InputError with fewer than :data:`MIN_FRAMES` usable frames.
    """
    if not (np.isfinite(stature) and 0.5 < stature < 2.5):
        raise InputError("--stature", f"expected a person's height in metres (0.5 to 2.5), got {stature}")
    if len(spans) < MIN_FRAMES:
        raise InputError("silhouettes", f"found {len(spans)} frame(s) with one whole, upright person in view out of "
                                        f"{spans.n_frames}; calibration needs at least {MIN_FRAMES}, with people at "
                                        "several distances from the camera")
    cy = height / 2
    bottom, top, person = spans.bottom, spans.top, spans.person
    size = bottom - top
    n_people = int(person.max()) + 1
    prior_mean, prior_sd = fov_prior_deg

    def residuals(params: np.ndarray, fov_prior: bool = True, rows=slice(None)) -> np.ndarray:
        h, pitch, log_f = params[:3]
        scale = params[3:]  # log of each person's stature over the assumed one
        f = math.exp(log_f)
        statures = stature * np.exp(scale)[person[rows]]
        data = (predicted_top(bottom[rows], h, pitch, f, cy, statures) - top[rows]) / size[rows] / relative_sigma
        parts = [data, scale / stature_sd]
        if fov_prior:
            parts.append([(fov_from_focal(f, width) - prior_mean) / prior_sd])
        return np.concatenate(parts)

    lower = np.concatenate([[0.2, math.radians(-30.0), math.log(focal_from_fov(170.0, width))], np.full(n_people, -0.5)])
    upper = np.concatenate([[20.0, math.radians(80.0), math.log(focal_from_fov(5.0, width))], np.full(n_people, 0.5)])

    def solve(rows=slice(None)):
        """The best of the fits from a grid of starts, on the frames ``rows``."""
        best = None
        for h0 in (1.2, 2.0, 3.5):
            for pitch0 in (0.0, 15.0, 35.0):
                start = np.concatenate([[h0, math.radians(pitch0), math.log(focal_from_fov(prior_mean, width))], np.zeros(n_people)])
                fit = least_squares(residuals, start, bounds=(lower, upper), loss="soft_l1", f_scale=1.0, kwargs={"rows": rows})
                if best is None or fit.cost < best.cost:
                    best = fit
        return best

    best = solve()
    h, pitch, log_f = (float(v) for v in best.x[:3])
    f = math.exp(log_f)
    statures = stature * np.exp(best.x[3:])

    # Uncertainties from the Gauss-Newton covariance (J^T J)^-1 of the whitened residuals: with
    # every prior (the fit's), and without the field-of-view prior (what the data tell).
    def sds(fov_prior: bool) -> tuple[float, float, float]:
        jacobian = _jacobian(lambda p: residuals(p, fov_prior=fov_prior), best.x)
        information = jacobian.T @ jacobian
        # A direction the residuals do not constrain has (nearly) zero information: the tiny
        # ridge turns it into a huge variance instead of a singular matrix.
        ridge = 1e-12 * max(float(np.trace(information)), 1e-12) * np.eye(len(best.x))
        variance = np.diag(np.linalg.inv(information + ridge))[:3]
        sd_h, sd_pitch, sd_log_f = np.sqrt(np.clip(variance, 0.0, 1e4))
        return float(sd_h), math.degrees(sd_pitch), abs(fov_from_focal(f * math.exp(-sd_log_f), width) - fov_from_focal(f, width))

    sd_h, sd_pitch, sd_fov = sds(fov_prior=True)
    data_sd_fov = sds(fov_prior=False)[2]

    # The curvature says how well the frames pin the camera down if every frame is as good as
    # another; a few frames at another distance can carry the whole fit. Refitting without each
    # visit in turn shows that: the jackknife's standard deviations.
    jackknife = None
    if n_people >= JACKKNIFE_MIN_VISITS:
        refits = np.array([solve(np.flatnonzero(person != p)).x[:3] for p in range(n_people)])
        fovs = np.array([fov_from_focal(math.exp(v), width) for v in refits[:, 2]])
        spread = lambda v: float(np.sqrt((n_people - 1) / n_people * np.sum((v - v.mean()) ** 2)))  # noqa: E731
        jackknife = {"height_m": round(spread(refits[:, 0]), 3), "pitch_deg": round(math.degrees(spread(refits[:, 1])), 2),
                     "fov_deg": round(spread(fovs), 2), "visits": n_people}

    distance = _distance(bottom, h, pitch, f, cy)
    camera = camera_from(width, height, h, pitch, f)
    feet = camera.back_project_floor(np.stack([spans.column, bottom], axis=-1))
    camera = camera_from(width, height, h, pitch, f, origin=np.median(feet[:, [0, 2]], axis=0))
    relative = (predicted_top(bottom, h, pitch, f, cy, statures[person]) - top) / size
    report = {
        "height_m": round(h, 3), "pitch_deg": round(math.degrees(pitch), 2), "fov_deg": round(fov_from_focal(f, width), 2),
        "focal_px": round(f, 2), "frames_used": len(spans), "frames_seen": int(spans.n_frames),
        "people": n_people, "statures": [round(float(v), 3) for v in statures], "stature": float(stature),
        "residual_median": round(float(np.median(np.abs(relative))), 4),
        "sd": {"height_m": round(sd_h, 3), "pitch_deg": round(sd_pitch, 2), "fov_deg": round(sd_fov, 2)},
        "jackknife_sd": jackknife,
        "fov_data_sd_deg": round(data_sd_fov, 2),
        "fov_prior_deg": [float(prior_mean), float(prior_sd)],
        "distance_m": [round(float(distance.min()), 2), round(float(distance.max()), 2)],
    }
    return camera, report


def _jacobian(function, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian ``(M, len(x))`` of a vector function at ``x``."""
    columns = []
    for k in range(len(x)):
        dx = np.zeros_like(x)
        dx[k] = step * max(1.0, abs(x[k]))
        columns.append((function(x + dx) - function(x - dx)) / (2 * dx[k]))
    return np.stack(columns, axis=1)


def calibrate_from_silhouettes(masks, stature: float = DEFAULT_STATURE, people=None, fov_prior_deg=FOV_PRIOR_DEG,
                               **criteria) -> tuple[Camera, dict]:
    """The camera that saw ``masks`` (``(T, H, W)`` bool or a sequence of ``(H, W)`` masks) of people
    about ``stature`` metres tall standing or walking on the floor, one at a time:
    :func:`silhouette_spans` then :func:`fit_camera`.

    people : ``(T,)`` labels of who is in each frame, when known (default: a new person after
        every frame with nobody in view). criteria : :func:`person_span`'s keyword arguments.
    """
    masks = list(masks)
    if not masks:
        raise InputError("silhouettes", "no frames given")
    height, width = np.asarray(masks[0]).shape
    spans = silhouette_spans(masks, people=people, **criteria)
    return fit_camera(spans, width, height, stature=stature, fov_prior_deg=fov_prior_deg)


def calibrate_video(video_path: str | Path, stature: float = DEFAULT_STATURE, background_frames: int | None = None,
                    background_clip: str | None = None, max_frames: int | None = None, process_width: int = 320,
                    fov_prior_deg=FOV_PRIOR_DEG, background_image: str | Path | None = None) -> tuple[Camera, dict]:
    """The camera of a video of people walking and standing in an otherwise static scene.

    Silhouettes come from the pipeline's background subtraction
    (:func:`pipeline.vision.video_background.fit_background`: a ``background_image`` or a
    ``background_clip`` of the empty scene, the first ``background_frames`` frames, or by default
    the empty scene found automatically in frames sampled across the video) at
    the pipeline's processing size; the camera is fitted there and returned at the video's
    own size (``camera.json`` as ``vfriend run --camera`` reads it). Returns ``(camera, report)``
    (:func:`fit_camera`'s report, plus ``video``).
    """
    video_path = Path(video_path)
    info = video_io.probe(video_path)
    size = video_io.processing_size(info.width, info.height, process_width)
    subtractor = fit_background(video_path, size, background_frames=background_frames, background_clip=background_clip,
                                background_image=background_image)
    frames = video_io.read_frames(video_path, max_frames=max_frames, size=size, strict=False)
    spans = silhouette_spans(subtractor.apply(frame) for frame in frames)
    camera, report = fit_camera(spans, size[0], size[1], stature=stature, fov_prior_deg=fov_prior_deg)
    camera = camera.scaled(info.width, info.height)
    report["focal_px"] = round(float(camera.fx), 2)  # at the video's own size, as camera.json holds it
    report["video"] = {"name": video_path.name, "width": info.width, "height": info.height, "fitted_at": f"{size[0]}x{size[1]}"}
    return camera, report
