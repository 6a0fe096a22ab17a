"""Background subtraction: binary silhouettes from a static camera.

One interface for every method (:func:`make_subtractor`)::

    subtractor = make_subtractor("horprasert").fit(background_frames)   # (H, W, 3) uint8 each
    mask = subtractor.apply(frame)                                      # (H, W) bool, True = foreground

Methods:

- ``"horprasert"`` — :class:`HorprasertSubtractor`, Horprasert, Harwood & Davis (1999), "A
  statistical approach for real-time robust background subtraction and shadow detection": per
  pixel colour mean and spread, brightness and chromaticity distortion, thresholds chosen
  automatically from the training frames, and four classes (:data:`FOREGROUND`,
  :data:`BACKGROUND`, :data:`SHADOW`, :data:`HIGHLIGHT`) through :meth:`~HorprasertSubtractor.classify`.
  The method of the paper this project reproduces.
- ``"mog2"``, ``"knn"`` — OpenCV's Gaussian-mixture (Zivkovic 2004/2006) and K-nearest-neighbour
  subtractors, with their shadow detection on (shadow counts as background).
- ``"gsoc"`` — opencv-contrib's ``bgsegm`` GSOC subtractor (sample-based, no shadow class).

Every method learns from background frames in :meth:`BackgroundSubtractor.fit` and then
labels new frames in :meth:`BackgroundSubtractor.apply` without (or with barely) adapting
(the OpenCV methods take a ``learning_rate``, 1e-4 by default), so all compare on the same
footing. The raw
foreground is cleaned by :class:`MaskCleanup` (opening, closing, small blobs removed, holes
filled), the same for all methods.

Real cameras re-balance exposure and white balance as people come and go: Horprasert's
subtractor fits each frame's per-channel affine colour map onto the background
(:func:`fit_exposure`) and undoes it, and widens its thresholds by the frame's own noise level.
Where no background-only clip exists, :func:`estimate_background` finds the empty scene in
frames sampled across a video in which people come, stand and go (the frames that show only
the room, rather than a per-pixel median that keeps a ghost of people who stood still).

Frames are ``(H, W, 3)`` ``uint8`` BGR, as read by :mod:`pipeline.vision.video`.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from scipy import special

from ...errors import InputError

#: Labels of :meth:`HorprasertSubtractor.classify`.
BACKGROUND = 0
FOREGROUND = 1
SHADOW = 2
HIGHLIGHT = 3
CLASS_NAMES = {BACKGROUND: "background", FOREGROUND: "foreground", SHADOW: "shadow", HIGHLIGHT: "highlight"}

#: λ, the weight (in squared spread units) of the prior α = 1 in the brightness distortion.
ALPHA_PRIOR = 1.0

#: Inlier windows, grey levels, of the successive re-fits in :func:`fit_exposure`: wide enough
#: at first for the camera's largest measured re-balancing (≈30 levels on the real recording),
#: then narrowing to a few times the compression noise.
EXPOSURE_WINDOWS = (32.0, 16.0, 8.0)
#: The windows never close below this many robust standard deviations of the inliers'
#: residuals (per channel), so that a noisy frame's background is not cut to its centre.
EXPOSURE_NOISE_WINDOW = 3.0
#: The gains :func:`fit_exposure` allows: an exposure change brightens or darkens the scene,
#: it does not flatten it (a gain near 0 would "explain" any one-coloured foreground).
EXPOSURE_GAIN_RANGE = (0.5, 2.0)
#: λ, grey levels², the weight of the prior gain = 1 in :func:`fit_exposure` (as if the
#: inliers' reference colours had a spread of 5 levels more): it keeps the gain defined when
#: the background has a single colour, and changes nothing measurable on a varied scene.
GAIN_PRIOR = 25.0
#: Colours at or above this level count as clipped and take no part in the exposure fit.
CLIPPED_LEVEL = 250.0
#: ``sqrt(ln 2)``: the median of ``ĈD`` on background whose noise is exactly as modelled (a
#: Rayleigh distribution of unit RMS: two degrees of freedom are left once α is fitted). The
#: reference of :class:`HorprasertSubtractor`'s noise scale when the training frames do not
#: vary at all (below :data:`NO_VARIATION`).
RAYLEIGH_MEDIAN = float(np.sqrt(np.log(2.0)))
NO_VARIATION = 1e-3
#: ``sqrt(2)``: a weak detection (see ``HorprasertSubtractor(remove_spurs=True)``) is one
#: whose ``ĈD`` lies below this multiple of ``τ_CD`` — the threshold at the square of the
#: per-pixel false-alarm rate when ``ĈD`` has a Rayleigh tail.
SPUR_FACTOR = float(np.sqrt(2.0))


def noise_thresholds(detection_rate: float, n_frames: int | None) -> tuple[float, float]:
    """``(τ_CD, τ_α)``: the thresholds that Gaussian noise, normalised by RMS values measured
    on ``n_frames`` training frames, crosses at the rate ``1 − detection_rate`` in a new frame
    (``n_frames`` None: spreads known, not measured — the asymptotic values).

    With ``CD²`` exponential (``CD`` Rayleigh: two degrees of freedom are left once ``α`` is
    fitted) and ``b²`` the mean of ``n`` such values, ``P(CD / b > τ) = (1 + τ²/n)^−n``;
    ``α̂ = (α − 1) / a`` with ``a`` the RMS of ``n`` Gaussian values is Student's t with ``n``
    degrees of freedom. And a new frame's colour lies farther from the mean learnt from the
    training frames than they do themselves (variance ``(1 + 1/n) σ²`` against
    ``(1 − 1/n) σ²``), so both are widened by ``sqrt((n + 1) / (n − 1))``. For many frames
    they tend to ``sqrt(−ln(1 − r))`` and the normal quantile; for few, they are higher:
    with 40 frames and ``r = 0.999`` the asymptotic ``τ_CD = 2.63`` lets about twice the
    intended 0.001 of a new frame's background through.
    """
    r = float(detection_rate)
    if n_frames is None:
        return float(np.sqrt(-np.log1p(-r))), float(special.ndtri((1 + r) / 2))
    n = int(n_frames)
    if n < 2:
        raise InputError("n_frames", f"expected at least 2 training frames, got {n}")
    out_of_sample = np.sqrt((n + 1) / (n - 1))
    tau_cd = float(out_of_sample * np.sqrt(n * np.expm1(-np.log1p(-r) / n)))
    tau_alpha = float(out_of_sample * special.stdtrit(n, (1 + r) / 2))
    return tau_cd, tau_alpha


# --- input checks ---------------------------------------------------------------------------


def _check_frame(frame: np.ndarray, name: str = "frame", shape: tuple[int, ...] | None = None) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise InputError(name, f"expected an (H, W, 3) uint8 BGR image, got shape {frame.shape} dtype {frame.dtype}")
    if shape is not None and frame.shape != shape:
        raise InputError(
            name,
            f"image is {frame.shape[1]}x{frame.shape[0]} but the background was learnt at {shape[1]}x{shape[0]}",
        )
    return frame


def stack_frames(frames: Iterable[np.ndarray], min_frames: int = 1) -> np.ndarray:
    """Stack background frames into one ``(N, H, W, 3)`` ``uint8`` array, checking each.

    Raises InputError if there are fewer than ``min_frames`` frames, a frame is not an
    ``(H, W, 3)`` ``uint8`` image, or the frames differ in size.
    """
    if isinstance(frames, np.ndarray) and frames.ndim == 4:
        stacked = frames
        if stacked.dtype != np.uint8 or stacked.shape[3] != 3:
            raise InputError("frames", f"expected (N, H, W, 3) uint8 BGR images, got shape {stacked.shape} dtype {stacked.dtype}")
    else:
        stacked = []
        for i, frame in enumerate(frames):
            frame = _check_frame(frame, f"frames[{i}]", stacked[0].shape if stacked else None)
            stacked.append(frame)
        stacked = np.stack(stacked) if stacked else np.zeros((0, 0, 0, 3), np.uint8)
    if len(stacked) < min_frames:
        raise InputError("frames", f"expected at least {min_frames} background frame(s) to learn from, got {len(stacked)}")
    return np.ascontiguousarray(stacked)


# --- exposure and white balance -------------------------------------------------------------


def _channel_max(planes: np.ndarray) -> np.ndarray:
    """``(3, n)`` → ``(n,)``, the largest of the three channels (faster than ``max(axis=0)``)."""
    return np.maximum(np.maximum(planes[0], planes[1]), planes[2])


class Exposure(NamedTuple):
    """A frame's per-channel colour map onto the background, ``frame ≈ gain · background + offset``.

    gain, offset : ``(3,)`` float64 each, per channel (BGR).
    inliers : ``(n,)`` bool over the pixels it was fitted on: those the last re-fit used, i.e.
        probably background.
    """

    gain: np.ndarray
    offset: np.ndarray
    inliers: np.ndarray


def fit_exposure(observed: np.ndarray, reference: np.ndarray, windows: tuple[float, ...] = EXPOSURE_WINDOWS,
                 gain_prior: float = GAIN_PRIOR, min_inliers: int = 50) -> Exposure:
    """The per-channel affine colour map ``observed ≈ gain · reference + offset`` of the background.

    A camera's automatic exposure and white balance change every pixel of a frame together;
    on the real recording the change is close to affine per channel (a lift of ≈ 20–30 grey
    levels with a gain near 1 when dark-clothed people walk in). The map is fitted robustly,
    so that foreground pixels do not pull it: from a starting map it is re-fitted by least
    squares, per channel, on the pixels whose three channels all lie within ``windows[k]``
    grey levels of the current map, with narrowing windows. Two starts are tried, no change
    (the identity) and the per-channel median difference (a pure offset: right whenever most
    of the frame is background), and the fit that ends with more inliers — the larger set of
    pixels one colour map explains — is kept; the median start is skipped when it is within
    the last window of the identity. Pixels with a colour at or above :data:`CLIPPED_LEVEL`
    in either image take no part.

    Parameters
    ----------
    observed, reference : ``(3, n)`` colour planes of the same ``n`` pixels (a frame's, the
        background's), grey levels.
    windows : inlier windows of the successive re-fits, grey levels (at least one).
    gain_prior : λ, grey levels²: the gain is ``(cov(E, I) + λ) / (var(E) + λ)`` per channel
        over the inliers, so it falls back to 1 (a pure offset) on a single-coloured background.
    min_inliers : fewest inliers a re-fit needs; with fewer the previous map is kept (the
        identity, with no inliers, if no re-fit had enough).
    """
    observed = np.asarray(observed, np.float32)
    reference = np.asarray(reference, np.float32)
    usable = (_channel_max(observed) < CLIPPED_LEVEL) & (_channel_max(reference) < CLIPPED_LEVEL)
    inliers = np.zeros(observed.shape[1], bool)
    if np.count_nonzero(usable) < min_inliers:
        return Exposure(np.ones(3), np.zeros(3), inliers)
    if not usable.all():
        observed, reference = observed[:, usable], reference[:, usable]
    # Per re-fit, the inliers' means of E, I, E·I and E² per channel: one product with a mask.
    moments = np.concatenate([reference, observed, reference * observed, reference * reference])  # (12, n)
    refit = _ExposureRefit(observed, reference, moments, windows, gain_prior, min_inliers)
    best = refit(np.zeros(3))
    if best[3] < observed.shape[1] / 2:  # the identity start explains less than half the frame
        median_offset = np.median(observed - reference, axis=1).astype(np.float64)
        if np.abs(median_offset).max() >= windows[-1]:
            other = refit(median_offset)
            if other[3] > best[3]:
                best = other
    gain, offset, used, _ = best
    inliers[usable] = used
    return Exposure(gain, offset, inliers)


@dataclass
class _ExposureRefit:
    """The narrowing re-fits of :func:`fit_exposure` from one starting offset (gain 1)."""

    observed: np.ndarray
    reference: np.ndarray
    moments: np.ndarray
    windows: tuple[float, ...]
    gain_prior: float
    min_inliers: int

    def __call__(self, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """``(gain, offset, inliers, score)``: the map, the pixels within the last window of
        it, and how many pixels lie within the nominal last window (to compare starts)."""
        gain = np.ones(3)
        weights = None  # the last inliers, each weighted 1 / their count
        for window in self.windows:
            residual = self._residual(gain, offset)
            if weights is not None:
                window = max(window, EXPOSURE_NOISE_WINDOW * self._spread(residual, weights))
            within = _channel_max(residual) < window
            count = np.count_nonzero(within)
            if count < self.min_inliers:
                break
            weights = within.astype(np.float32) / np.float32(count)
            e_mean, i_mean, ei_mean, ee_mean = (self.moments @ weights).astype(np.float64).reshape(4, 3)
            gain = np.clip((ei_mean - e_mean * i_mean + self.gain_prior) / (ee_mean - e_mean * e_mean + self.gain_prior),
                           *EXPOSURE_GAIN_RANGE)
            offset = i_mean - gain * e_mean
        if weights is None:
            return gain, offset, np.zeros(self.observed.shape[1], bool), 0
        residual = self._residual(gain, offset)
        worst = _channel_max(residual)
        window = max(self.windows[-1], EXPOSURE_NOISE_WINDOW * self._spread(residual, weights))
        return gain, offset, worst < window, int(np.count_nonzero(worst < self.windows[-1]))

    def _residual(self, gain: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """``(3, n)`` absolute residuals of the map."""
        residual = self.reference * gain.astype(np.float32)[:, None]
        residual += offset.astype(np.float32)[:, None]
        residual -= self.observed
        return np.abs(residual, out=residual)

    @staticmethod
    def _spread(residual: np.ndarray, weights: np.ndarray) -> float:
        """The residuals' standard deviation on the weighted pixels, from their mean absolute
        value (σ = sqrt(π/2) E|r| for Gaussian noise), grey levels."""
        return 1.2533 * float((residual[0] + residual[1] + residual[2]) @ weights) / 3.0


# --- mask clean-up --------------------------------------------------------------------------


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


@dataclass(frozen=True)
class MaskCleanup:
    """Morphological clean-up of a raw foreground mask, in this order:

    1. opening with a disk of ``open_radius`` pixels (removes speckle; 0 = off),
    2. closing with a disk of ``close_radius`` pixels (joins nearby pieces; 0 = off),
    3. removal of 8-connected blobs smaller than ``min_blob_area`` pixels (0 = off),
    4. filling of holes (background regions not connected to the image border) of at most
       ``max_hole_area`` pixels (None = every hole, 0 = off).

    The defaults are what measured best on ``vfriend eval background`` (docs/background.md):
    opening and closing cost more at the body's concave edges (between the legs, under the
    arms) than they gained; blob removal and hole filling pay on both sequences.
    """

    open_radius: int = 0
    close_radius: int = 0
    min_blob_area: int = 20
    max_hole_area: int | None = None

    def __post_init__(self):
        for name in ("open_radius", "close_radius", "min_blob_area"):
            if getattr(self, name) < 0:
                raise InputError(name, f"expected a non-negative number of pixels, got {getattr(self, name)}")
        if self.max_hole_area is not None and self.max_hole_area < 0:
            raise InputError("max_hole_area", f"expected a non-negative number of pixels or None, got {self.max_hole_area}")

    def __call__(self, mask: np.ndarray, background_holes: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
                 ) -> np.ndarray:
        """``(H, W)`` bool → cleaned ``(H, W)`` bool.

        ``background_holes``, if given, judges the holes step 4 would fill: called with the
        ``(H, W)`` int32 hole labels (0 = not a hole, 1…n) and their ``(n,)`` pixel counts, it
        returns ``(n,)`` bool, True for a hole that is background after all and stays open.
        """
        image = mask.astype(np.uint8)
        if self.open_radius:
            image = cv2.morphologyEx(image, cv2.MORPH_OPEN, _disk(self.open_radius))
        if self.close_radius:
            # Pad so that closing does not glue the mask to the image border.
            r = self.close_radius
            padded = cv2.copyMakeBorder(image, r, r, r, r, cv2.BORDER_CONSTANT, value=0)
            image = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, _disk(r))[r:-r, r:-r]
        if self.min_blob_area:
            image = self._remove_small_blobs(image)
        if self.max_hole_area != 0:
            image = self._fill_holes(image, background_holes)
        return image.astype(bool)

    def _remove_small_blobs(self, image: np.ndarray) -> np.ndarray:
        _, labels, stats, _ = cv2.connectedComponentsWithStats(image, connectivity=8)
        keep = (stats[:, cv2.CC_STAT_AREA] >= self.min_blob_area).astype(np.uint8)
        keep[0] = 0
        if keep[1:].all():
            return image
        return np.take(keep, labels)

    def _fill_holes(self, image: np.ndarray, background_holes=None) -> np.ndarray:
        # Flood the background from a one-pixel frame around the image: what stays unflooded
        # is enclosed by the foreground (4-connected background, 8-connected foreground).
        flooded = cv2.copyMakeBorder(image, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        cv2.floodFill(flooded, None, (0, 0), 1)
        holes = (flooded[1:-1, 1:-1] == 0).astype(np.uint8)
        if (self.max_hole_area is not None or background_holes is not None) and holes.any():
            _, labels, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=4)
            area = stats[:, cv2.CC_STAT_AREA]
            fill = np.ones(len(area), bool)
            fill[0] = False
            if self.max_hole_area is not None:
                fill &= area <= self.max_hole_area
            if background_holes is not None:
                # A hole smaller than the smallest blob kept is below the mask's resolution
                # either way: filled, whatever the judge says.
                stays_open = np.asarray(background_holes(labels, area[1:]), bool) & (area[1:] >= self.min_blob_area)
                fill[1:] &= ~stays_open
            holes = np.take(fill.astype(np.uint8), labels)
        return image | holes


NO_CLEANUP = MaskCleanup(open_radius=0, close_radius=0, min_blob_area=0, max_hole_area=0)


# --- the interface --------------------------------------------------------------------------


class BackgroundSubtractor(ABC):
    """Learn a static background, then mark foreground pixels in new frames.

    Parameters
    ----------
    cleanup : the clean-up applied to every mask (:data:`NO_CLEANUP` for the raw one).

    Attributes (after :meth:`fit`)
    ------------------------------
    shape_ : ``(H, W, 3)`` of the frames learnt from; :meth:`apply` needs the same.
    """

    #: Fewest background frames :meth:`fit` accepts.
    min_frames = 1

    def __init__(self, cleanup: MaskCleanup = MaskCleanup()):
        if not isinstance(cleanup, MaskCleanup):
            raise InputError("cleanup", f"expected a MaskCleanup, got {type(cleanup).__name__}")
        self.cleanup = cleanup
        self.shape_: tuple[int, int, int] | None = None

    def fit(self, frames: Iterable[np.ndarray]) -> BackgroundSubtractor:
        """Learn the background from ``frames`` (an iterable or ``(N, H, W, 3)`` array of uint8 BGR
        images showing no foreground). Returns ``self``."""
        stacked = stack_frames(frames, self.min_frames)
        self.shape_ = stacked.shape[1:]
        self._fit(stacked)
        return self

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """Foreground mask of one ``(H, W, 3)`` uint8 frame: ``(H, W)`` bool, cleaned."""
        return self.cleanup(self.raw_mask(frame))

    def raw_mask(self, frame: np.ndarray) -> np.ndarray:
        """Foreground mask before clean-up: ``(H, W)`` bool."""
        if self.shape_ is None:
            raise InputError("frame", f"{type(self).__name__} has not been fitted: call fit(background_frames) first")
        return self._raw_mask(_check_frame(frame, shape=self.shape_))

    @abstractmethod
    def _fit(self, frames: np.ndarray) -> None:
        """Learn from checked ``(N, H, W, 3)`` uint8 frames."""

    @abstractmethod
    def _raw_mask(self, frame: np.ndarray) -> np.ndarray:
        """Raw foreground of one checked frame."""


# --- Horprasert et al. 1999 -----------------------------------------------------------------


class HorprasertSubtractor(BackgroundSubtractor):
    """Horprasert, Harwood & Davis (1999): brightness/chromaticity distortion with shadows,
    under a camera that re-balances its exposure and white balance.

    For pixel i with background mean ``E`` and spread ``s`` (per channel, over the training
    frames) and an observed colour ``I``:

    - brightness distortion ``α = argmin_α Σ_c ((I_c − α E_c) / s_c)²
      = Σ_c (I_c E_c / s_c²) / Σ_c (E_c / s_c)²`` (1 = as bright as the background, < 1 darker);
      computed as ``(Σ_c I_c E_c / s_c² + λ) / (Σ_c (E_c / s_c)² + λ)`` with ``λ =``
      :data:`ALPHA_PRIOR` — a weak pull towards α = 1 that changes nothing measurable where
      the background is brighter than its noise but keeps α defined (1) where it is black;
    - chromaticity distortion ``CD = sqrt(Σ_c ((I_c − α E_c) / s_c)²)`` (distance from the
      line through the origin and ``E``, in units of the spread).

    Both are normalised per pixel by their RMS over the training frames, ``a = RMS(α − 1)``
    and ``b = RMS(CD)``: ``α̂ = (α − 1) / a``, ``ĈD = CD / b``. The thresholds come from the
    histograms of ``α̂`` and ``ĈD`` over all training pixels at detection rate ``r``:
    ``τ_CD`` is the ``r`` quantile of ``ĈD``, ``τ_α1``/``τ_α2`` the ``(1 − r)/2`` and
    ``(1 + r)/2`` quantiles of ``α̂`` — never below what Gaussian noise normalised by RMS
    values from the same number of training frames crosses at that rate in a *new* frame
    (:func:`noise_thresholds`; the training frames' own histogram is in-sample, and with
    few frames, or frames that hardly vary, it falls below that). A pixel is

    - FOREGROUND if ``ĈD > k τ_CD`` or ``α < min_shadow_brightness`` (much darker than any shadow),
    - else BACKGROUND if ``k τ_α1 < α̂ < k τ_α2``,
    - else SHADOW if ``α̂ < 0``, else HIGHLIGHT.

    The paper sets its ``τ_αlo`` by hand; here it is given as a brightness ratio,
    ``min_shadow_brightness``: a shadow keeps at least that fraction of the background's
    brightness.

    Two additions for real cameras, each fitted per frame from the frame itself:

    - **Exposure** (``compensate_exposure``): automatic exposure and white balance change the
      whole frame at once, and per channel differently, which moves every pixel's colour off
      its chromaticity line by many spreads ``s``. Each frame's per-channel affine map
      ``I ≈ gain · E + offset`` is fitted robustly on a grid of about
      :data:`EXPOSURE_SAMPLES` pixels (:func:`fit_exposure`) and undone before the
      distortions are computed — for the training frames too, so their spreads hold noise,
      not the camera's drift.
    - **Noise** (``adapt_noise``): a compressed video's noise changes from frame to frame (on
      the real recording the static background is quantised 2–3× more coarsely while someone
      moves than in the empty frames the model learnt from). ``k = max(1, m / m₀)``, where
      ``m`` is the median ``ĈD`` over the frame's probable background (the exposure fit's
      inliers) and ``m₀`` the largest such median of a training frame (the thresholds were
      chosen over all of them); the thresholds are scaled by ``k``.

    Parameters
    ----------
    detection_rate : ``r``, the fraction of training (background) pixels that must come out
        as background; sets ``τ_CD``, ``τ_α1``, ``τ_α2``.
    min_shadow_brightness : brightness ratio ``α`` below which a darker pixel is foreground,
        not shadow (0 < value < 1).
    min_std : lower bound of the per-channel spread ``s``, grey levels (a pixel that never
        changed in training has ``s = 0``; the bound also absorbs compression noise).
    min_rms : lower bounds of ``a`` and ``b``, as ``(a_min, b_min)``, so a pixel that never
        changed does not turn every later 1-level change into a huge normalised distortion.
    compensate_exposure : undo each frame's exposure map (see above).
    adapt_noise : scale the thresholds by each frame's noise level ``k`` (see above).
    test_holes : fill a hole of the mask only when its pixels together are not background
        noise by the model (two-sided Gamma tests of their summed ``ĈD²`` and ``α̂²`` at rate
        ``r``; holes smaller than the clean-up's ``min_blob_area`` are always filled): the
        background seen between the legs stays open. On by default; off, the clean-up fills
        every hole. Only :meth:`apply` uses it.
    remove_spurs : drop weak detections (``τ_CD k < ĈD ≤ sqrt(2) τ_CD k``, foreground by
        ``ĈD`` only) with fewer than 4 of 8 foreground neighbours — background noise that
        touches the person's outline (:meth:`raw_mask` and :meth:`apply`; :meth:`classify`
        stays per pixel). On by default.
    cleanup : see :class:`BackgroundSubtractor`.

    Attributes (after :meth:`fit`)
    ------------------------------
    mean_ : ``(H, W, 3)`` float32, ``E`` (BGR grey levels).
    std_ : ``(H, W, 3)`` float32, ``s`` after the lower bound.
    alpha_rms_, cd_rms_ : ``(H, W)`` float32, ``a`` and ``b``.
    tau_cd_, tau_alpha1_, tau_alpha2_ : the automatic thresholds (normalised units).
    noise_reference_ : ``m₀``, the largest over the training frames of the median ``ĈD`` of
        their background (:data:`RAYLEIGH_MEDIAN` if the training frames do not vary at all).
    """

    min_frames = 2

    #: Most training values put into the threshold histograms (a fixed stride subsample beyond).
    MAX_HISTOGRAM_SAMPLES = 4_000_000
    #: About this many pixels, on a regular grid, are used to fit each frame's exposure map.
    EXPOSURE_SAMPLES = 2048

    def __init__(
        self,
        detection_rate: float = 0.999,
        min_shadow_brightness: float = 0.5,
        min_std: float = 2.0,
        min_rms: tuple[float, float] = (0.01, 1.0),
        compensate_exposure: bool = True,
        adapt_noise: bool = True,
        test_holes: bool = True,
        remove_spurs: bool = True,
        cleanup: MaskCleanup = MaskCleanup(),
    ):
        super().__init__(cleanup)
        if not 0.5 < detection_rate < 1:
            raise InputError("detection_rate", f"expected a fraction between 0.5 and 1, got {detection_rate}")
        if not 0 < min_shadow_brightness < 1:
            raise InputError("min_shadow_brightness", f"expected a brightness ratio between 0 and 1, got {min_shadow_brightness}")
        if not min_std > 0:
            raise InputError("min_std", f"expected a positive spread in grey levels, got {min_std}")
        if len(min_rms) != 2 or not all(v > 0 for v in min_rms):
            raise InputError("min_rms", f"expected two positive lower bounds (a_min, b_min), got {min_rms!r}")
        self.detection_rate = detection_rate
        self.min_shadow_brightness = min_shadow_brightness
        self.min_std = min_std
        self.min_rms = tuple(min_rms)
        self.compensate_exposure = bool(compensate_exposure)
        self.adapt_noise = bool(adapt_noise)
        self.test_holes = bool(test_holes)
        self.remove_spurs = bool(remove_spurs)

    # --- learning

    def _fit(self, frames: np.ndarray) -> None:
        n, height, width = frames.shape[:3]
        stride = max(1, int(np.sqrt(height * width / self.EXPOSURE_SAMPLES)))
        rows, cols = np.mgrid[stride // 2:height:stride, stride // 2:width:stride]
        self._exposure_pixels = (rows * width + cols).ravel()

        # The training frames' own exposure changes are the camera's, not the scene's: each
        # frame is mapped onto the plain mean before the statistics are taken.
        total = np.zeros(frames.shape[1:], np.float64)
        for frame in frames:  # one frame at a time: no (N, H, W, 3) float temporaries
            total += frame
        self._set_exposure_reference(total / n)
        self._mean_planes = np.ascontiguousarray((total / n).transpose(2, 0, 1), np.float32)
        self._max_mean = (total / n).max(axis=(0, 1))  # (3,), per channel
        total[:] = 0.0
        total_sq = np.zeros(frames.shape[1:], np.float64)
        for frame in frames:
            planes, _ = self._compensated(frame)
            f = planes.transpose(1, 2, 0).astype(np.float64)
            total += f
            total_sq += f * f
        mean = total / n
        std = np.sqrt(np.maximum(total_sq / n - mean * mean, 0.0))
        self.mean_ = mean.astype(np.float32)
        self.std_ = np.maximum(std, self.min_std).astype(np.float32)
        self._set_exposure_reference(self.mean_)
        self._mean_planes = np.ascontiguousarray(self.mean_.transpose(2, 0, 1))
        self._max_mean = self.mean_.max(axis=(0, 1)).astype(np.float64)

        # Planar (3, H, W) constants so that sums over channels are three contiguous adds.
        inv_std = 1.0 / self.std_
        scaled_mean = self.mean_ * inv_std  # E / s
        norm = np.sum(scaled_mean**2, axis=2) + ALPHA_PRIOR  # Σ (E / s)² + λ
        self._inv_std = np.ascontiguousarray(inv_std.transpose(2, 0, 1))
        self._scaled_mean = np.ascontiguousarray(scaled_mean.transpose(2, 0, 1))
        self._alpha_weight = np.ascontiguousarray((scaled_mean / norm[..., None]).transpose(2, 0, 1))
        self._alpha_offset = (ALPHA_PRIOR / norm).astype(np.float32)

        pixels = height * width
        sample = np.arange(0, pixels, max(1, int(np.ceil(n * pixels / self.MAX_HISTOGRAM_SAMPLES))))
        alpha_samples = np.empty((n, len(sample)), np.float32)
        cd_samples = np.empty((n, len(sample)), np.float32)
        cd_at_exposure_pixels = np.empty((n, len(self._exposure_pixels)), np.float32)
        exposure_inliers = np.empty((n, len(self._exposure_pixels)), bool)
        alpha_sq = np.zeros((height, width), np.float64)
        cd_sq = np.zeros((height, width), np.float64)
        for t, frame in enumerate(frames):
            planes, exposure = self._compensated(frame, self._inv_std)
            alpha, cd = self._distortions(planes)
            alpha_sq += (alpha - 1.0) ** 2
            cd_sq += cd**2
            alpha_samples[t] = alpha.ravel()[sample]
            cd_samples[t] = cd.ravel()[sample]
            cd_at_exposure_pixels[t] = cd.ravel()[self._exposure_pixels]
            exposure_inliers[t] = exposure.inliers
        self.alpha_rms_ = np.maximum(np.sqrt(alpha_sq / n), self.min_rms[0]).astype(np.float32)
        self.cd_rms_ = np.maximum(np.sqrt(cd_sq / n), self.min_rms[1]).astype(np.float32)
        self._inv_alpha_rms = 1.0 / self.alpha_rms_
        self._inv_cd_rms = 1.0 / self.cd_rms_

        cd_hat_at_exposure_pixels = cd_at_exposure_pixels / self.cd_rms_.ravel()[self._exposure_pixels]
        medians = [np.median(values[inliers]) for values, inliers in zip(cd_hat_at_exposure_pixels, exposure_inliers)
                   if inliers.any()]
        # The thresholds are chosen over all training frames, so a frame is noisier than
        # they allow for only when it is noisier than the noisiest of them. Identical training
        # frames (one clean image) measure no noise: the model's own assumption, noise exactly
        # at the spreads' lower bounds, stands in for it.
        noisiest = float(np.max(medians)) if medians else 0.0
        varied = noisiest > NO_VARIATION
        self.noise_reference_ = noisiest if varied else RAYLEIGH_MEDIAN

        alpha_hat = (alpha_samples - 1.0) / self.alpha_rms_.ravel()[sample]
        cd_hat = cd_samples / self.cd_rms_.ravel()[sample]
        r = self.detection_rate
        # Spreads at their lower bounds everywhere were not estimated from the n frames.
        noise_cd, noise_alpha = noise_thresholds(r, n if varied else None)
        self.tau_cd_ = max(float(np.quantile(cd_hat, r)), noise_cd)
        low, high = np.quantile(alpha_hat, [(1 - r) / 2, (1 + r) / 2])
        self.tau_alpha1_ = min(float(low), -noise_alpha)
        self.tau_alpha2_ = max(float(high), noise_alpha)

    def _set_exposure_reference(self, mean: np.ndarray) -> None:
        self._exposure_reference = np.ascontiguousarray(mean.reshape(-1, 3)[self._exposure_pixels].T, np.float32)

    # --- per frame

    def exposure(self, frame: np.ndarray) -> Exposure:
        """The camera's colour map of one ``(H, W, 3)`` uint8 frame onto the background mean
        (:func:`fit_exposure` on about :data:`EXPOSURE_SAMPLES` grid pixels): ``frame ≈ gain ·
        mean_ + offset`` on its background, BGR. With ``compensate_exposure`` off, the identity
        map, its inliers the pixels within the last of :data:`EXPOSURE_WINDOWS` of the mean."""
        observed = frame.reshape(-1, 3)[self._exposure_pixels].T
        if self.compensate_exposure:
            return fit_exposure(observed, self._exposure_reference)
        residual = np.abs(observed.astype(np.float32) - self._exposure_reference)
        return Exposure(np.ones(3), np.zeros(3), _channel_max(residual) < EXPOSURE_WINDOWS[-1])

    def _compensated(self, frame: np.ndarray, scale: np.ndarray | None = None) -> tuple[np.ndarray, Exposure]:
        """``(3, H, W)`` float32 planes of the frame with its exposure map undone (times the
        ``(3, H, W)`` planes ``scale`` if given), and the map."""
        exposure = self.exposure(frame)
        planes = np.empty((3,) + frame.shape[:2], np.float32)
        for c, channel in enumerate(cv2.split(frame)):
            inverse_gain = 1.0 / exposure.gain[c] if self.compensate_exposure else 1.0
            np.multiply(channel, np.float32(inverse_gain), out=planes[c], dtype=np.float32)
            if self.compensate_exposure:
                planes[c] -= np.float32(exposure.offset[c] * inverse_gain)
                # Where the map takes the background past white, a clipped pixel only says
                # "at least this bright": it is as bright as the background if that is brighter.
                if exposure.gain[c] * self._max_mean[c] + exposure.offset[c] > 255.0:
                    np.maximum(planes[c], self._mean_planes[c], out=planes[c], where=channel == 255)
            if scale is not None:
                planes[c] *= scale[c]
        return planes, exposure

    def _distortions(self, planes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(α, CD)`` from ``(3, H, W)`` float32 planes of ``I / s`` (overwritten)."""
        alpha = planes[0] * self._alpha_weight[0]
        alpha += self._alpha_offset
        alpha += planes[1] * self._alpha_weight[1]
        alpha += planes[2] * self._alpha_weight[2]
        residual = self._scaled_mean * alpha  # α E / s, (3, H, W)
        np.subtract(planes, residual, out=residual)
        np.square(residual, out=residual)
        cd = residual[0]
        cd += residual[1]
        cd += residual[2]
        np.sqrt(cd, out=cd)
        return alpha, cd

    def _noise_scale(self, cd_hat: np.ndarray, exposure: Exposure) -> float:
        if not self.adapt_noise or not exposure.inliers.any():
            return 1.0
        median = float(np.median(cd_hat.ravel()[self._exposure_pixels[exposure.inliers]]))
        return max(1.0, median / self.noise_reference_)

    def _measure(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(α, ĈD, k)`` of one checked frame."""
        planes, exposure = self._compensated(frame, self._inv_std)
        alpha, cd = self._distortions(planes)
        cd *= self._inv_cd_rms
        return alpha, cd, self._noise_scale(cd, exposure)

    def distortions(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw brightness and chromaticity distortion of one ``(H, W, 3)`` uint8 frame, after
        its exposure map (:meth:`exposure`) is undone: ``(α, CD)``, each ``(H, W)`` float32."""
        planes, _ = self._compensated(self._checked(frame), self._inv_std)
        return self._distortions(planes)

    def normalized_distortions(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(α̂, ĈD)`` of one ``(H, W, 3)`` uint8 frame, each ``(H, W)`` float32 (not divided by
        the frame's noise scale, :meth:`noise_scale`)."""
        alpha, cd_hat, _ = self._measure(self._checked(frame))
        return self._alpha_hat(alpha), cd_hat

    def _alpha_hat(self, alpha: np.ndarray, pixels: np.ndarray | None = None) -> np.ndarray:
        """The normalised brightness distortion ``α̂ = (α − 1) / a``: of an ``(H, W)`` float32
        ``alpha``, or, given flat ``pixels`` ``(n,)``, of those pixels only → ``(n,)``."""
        if pixels is None:
            return (alpha - 1.0) * self._inv_alpha_rms
        return (alpha.ravel()[pixels] - 1.0) * self._inv_alpha_rms.ravel()[pixels]

    def noise_scale(self, frame: np.ndarray) -> float:
        """``k`` of one ``(H, W, 3)`` uint8 frame: how much noisier its background is than the
        training frames' (1 with ``adapt_noise`` off, never below 1)."""
        return self._measure(self._checked(frame))[2]

    def _checked(self, frame: np.ndarray) -> np.ndarray:
        if self.shape_ is None:
            raise InputError("frame", "HorprasertSubtractor has not been fitted: call fit(background_frames) first")
        return _check_frame(frame, shape=self.shape_)

    def _foreground(self, alpha: np.ndarray, cd_hat: np.ndarray, scale: float) -> np.ndarray:
        return (cd_hat > self.tau_cd_ * scale) | (alpha < self.min_shadow_brightness)

    def _supported_foreground(self, alpha: np.ndarray, cd_hat: np.ndarray, scale: float) -> np.ndarray:
        """The per-pixel foreground, without its weak spurs when ``remove_spurs`` is on.

        A pixel is a *weak* detection when only ``ĈD`` makes it foreground and by less than
        ``sqrt(2) τ_CD k``, the threshold at the square of the per-pixel false-alarm rate
        ``1 − r`` (for the Rayleigh tail the thresholds assume, squaring the rate doubles
        ``τ²``). Background noise crosses ``τ_CD`` at rate ``1 − r`` everywhere, and where it
        does beside the person blob removal cannot take it away: it sticks out of the outline,
        with fewer than half of its 8 neighbours foreground. A weak detection with such a
        minority of foreground neighbours is dropped; one on a straight or concave stretch of
        the outline, or inside, is kept. (Within a cast shadow the same noise sticks out of
        the feet: the rule holds there too.)
        """
        foreground = self._foreground(alpha, cd_hat, scale)
        if not self.remove_spurs:
            return foreground
        weak = foreground & (cd_hat <= np.float32(SPUR_FACTOR * self.tau_cd_ * scale)) & (alpha >= self.min_shadow_brightness)
        if not weak.any():
            return foreground
        neighbours = cv2.boxFilter(foreground.view(np.uint8), ddepth=cv2.CV_16U, ksize=(3, 3), normalize=False,
                                   borderType=cv2.BORDER_CONSTANT)
        # The box counts the pixel itself: < 5 is fewer than 4 of the 8 neighbours.
        return foreground & ~(weak & (neighbours < 5))

    def _background_holes(self, alpha: np.ndarray, cd_hat: np.ndarray, scale: float):
        """The hole judge of :meth:`MaskCleanup.__call__` when ``test_holes`` is on: a hole is
        background when its pixels' ``ĈD²`` together are what background noise gives.

        The thresholds take the tail of ``ĈD`` as Rayleigh's: ``ĈD²`` exponential with the mean
        ``θ = τ_CD² / −ln(1 − r)`` (so that one pixel exceeds ``τ_CD`` at the rate ``1 − r``), and
        the sum over a hole of ``n`` pixels Gamma(``n``, ``θ``). A hole whose sum of
        ``(ĈD / k)²`` lies between that distribution's ``1 − r`` and ``r`` quantiles is
        background seen through a gap between the limbs and stays open, if its brightness is
        noise-like too: ``(α̂ / k)²`` summed over the hole within the ``1 − r`` and ``r``
        quantiles of ``φ χ²(n)``, ``φ`` scaling one pixel's ``χ²(1)`` to the band ``±τ_α``.
        One with more is foreground too weak pixel by pixel (a shirt of the background's
        colour, or darker: a grey shirt before a white wall — or a shadow, which this cannot
        tell apart); one with less is quieter than the background ever was in training (a
        still shirt in front of a flickering screen, Wallflower's camouflage): all are filled.
        """
        r = self.detection_rate
        theta = self.tau_cd_**2 / -np.log1p(-r)
        # α̂ of background noise: Gaussian, its square χ²(1) scaled so that one pixel leaves
        # the band ±τ_α at the rate 1 − r; the sum over n pixels is Gamma(n / 2, 2 φ).
        tau_alpha = max(-self.tau_alpha1_, self.tau_alpha2_)
        phi = tau_alpha**2 / (2.0 * special.gammaincinv(0.5, r))

        def judge(labels: np.ndarray, area: np.ndarray) -> np.ndarray:
            n = area.astype(np.float64)
            inside = np.flatnonzero(labels)  # the holes' pixels only: they are few
            flat = labels.ravel()[inside]
            evidence = np.square(cd_hat.ravel()[inside] / scale)
            brightness = np.square(self._alpha_hat(alpha, inside) / scale)
            chroma = np.bincount(flat, weights=evidence, minlength=len(area) + 1)[1:]
            bright = np.bincount(flat, weights=brightness, minlength=len(area) + 1)[1:]
            chroma_ok = (chroma >= theta * special.gammaincinv(n, 1 - r)) & (chroma <= theta * special.gammaincinv(n, r))
            bright_ok = (bright >= 2 * phi * special.gammaincinv(n / 2, 1 - r)) & (bright <= 2 * phi * special.gammaincinv(n / 2, r))
            return chroma_ok & bright_ok

        return judge

    def _raw_mask(self, frame: np.ndarray) -> np.ndarray:
        return self._supported_foreground(*self._measure(frame))

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """Foreground mask of one ``(H, W, 3)`` uint8 frame: ``(H, W)`` bool, cleaned (with
        ``test_holes``, holes that are background by the model stay open)."""
        alpha, cd_hat, scale = self._measure(self._checked(frame))
        raw = self._supported_foreground(alpha, cd_hat, scale)
        return self.cleanup(raw, self._background_holes(alpha, cd_hat, scale) if self.test_holes else None)

    def classify(self, frame: np.ndarray) -> np.ndarray:
        """Label every pixel of one ``(H, W, 3)`` uint8 frame: ``(H, W)`` uint8 of
        :data:`FOREGROUND`, :data:`BACKGROUND`, :data:`SHADOW`, :data:`HIGHLIGHT` (no clean-up)."""
        alpha, cd_hat, scale = self._measure(self._checked(frame))
        foreground = self._foreground(alpha, cd_hat, scale)
        alpha_hat = self._alpha_hat(alpha)
        labels = np.full(alpha.shape, HIGHLIGHT, np.uint8)
        np.copyto(labels, SHADOW, where=alpha_hat < 0)
        np.copyto(labels, BACKGROUND, where=(alpha_hat > self.tau_alpha1_ * scale) & (alpha_hat < self.tau_alpha2_ * scale))
        np.copyto(labels, FOREGROUND, where=foreground)
        return labels


# --- OpenCV subtractors ---------------------------------------------------------------------


class _OpenCVSubtractor(BackgroundSubtractor):
    """An OpenCV ``BackgroundSubtractor`` behind this module's interface.

    :meth:`fit` feeds the background frames with OpenCV's automatic learning rate; :meth:`apply`
    runs with ``learning_rate``. The default, 1e-4, keeps the model practically as learnt; it
    is not 0 because OpenCV's KNN derives its sample-update periods from ``log(1 − rate)`` and,
    measured on the Wallflower data, misses most of the person at exactly 0 (F1 0.26 vs 0.99).
    OpenCV's shadow value (127) counts as background.
    """

    def __init__(self, learning_rate: float, cleanup: MaskCleanup):
        super().__init__(cleanup)
        if not 0 <= learning_rate <= 1:
            raise InputError("learning_rate", f"expected a rate between 0 and 1, got {learning_rate}")
        self.learning_rate = learning_rate
        self._model = None

    @abstractmethod
    def _create(self):
        """A fresh OpenCV model."""

    def _fit(self, frames: np.ndarray) -> None:
        self._model = self._create()
        for frame in frames:
            self._model.apply(frame, learningRate=-1)

    def _raw_mask(self, frame: np.ndarray) -> np.ndarray:
        return self._model.apply(frame, learningRate=self.learning_rate) == 255


class MOG2Subtractor(_OpenCVSubtractor):
    """OpenCV ``createBackgroundSubtractorMOG2`` (Zivkovic's adaptive Gaussian mixture).

    Parameters
    ----------
    history : frames the model remembers.
    var_threshold : squared Mahalanobis distance beyond which a pixel is foreground.
    detect_shadows : mark shadows (then counted as background).
    learning_rate : model update rate in :meth:`apply` (0 = frozen; see :class:`_OpenCVSubtractor`).
    """

    def __init__(self, history: int = 500, var_threshold: float = 16.0, detect_shadows: bool = True,
                 learning_rate: float = 1e-4, cleanup: MaskCleanup = MaskCleanup()):
        super().__init__(learning_rate, cleanup)
        self.history, self.var_threshold, self.detect_shadows = history, var_threshold, detect_shadows

    def _create(self):
        return cv2.createBackgroundSubtractorMOG2(self.history, self.var_threshold, self.detect_shadows)


class KNNSubtractor(_OpenCVSubtractor):
    """OpenCV ``createBackgroundSubtractorKNN`` (Zivkovic & van der Heijden's K nearest neighbours).

    Parameters
    ----------
    history : frames the model remembers.
    dist2_threshold : squared colour distance within which a sample matches.
    detect_shadows : mark shadows (then counted as background).
    learning_rate : model update rate in :meth:`apply` (0 = frozen; see :class:`_OpenCVSubtractor`).
    """

    def __init__(self, history: int = 500, dist2_threshold: float = 400.0, detect_shadows: bool = True,
                 learning_rate: float = 1e-4, cleanup: MaskCleanup = MaskCleanup()):
        super().__init__(learning_rate, cleanup)
        self.history, self.dist2_threshold, self.detect_shadows = history, dist2_threshold, detect_shadows

    def _create(self):
        return cv2.createBackgroundSubtractorKNN(self.history, self.dist2_threshold, self.detect_shadows)


class GSOCSubtractor(_OpenCVSubtractor):
    """opencv-contrib ``cv2.bgsegm.createBackgroundSubtractorGSOC`` (sample-based, no shadow class).

    Parameters
    ----------
    samples : samples kept per pixel (``nSamples``).
    replace_rate : probability of replacing a sample, how fast the model follows the scene.
    propagation_rate : probability of propagating a sample to a neighbour.
    learning_rate : model update rate in :meth:`apply` (0 = frozen; see :class:`_OpenCVSubtractor`).
    """

    def __init__(self, samples: int = 20, replace_rate: float = 0.003, propagation_rate: float = 0.01,
                 learning_rate: float = 1e-4, cleanup: MaskCleanup = MaskCleanup()):
        super().__init__(learning_rate, cleanup)
        if not hasattr(cv2, "bgsegm"):
            raise InputError("method", "gsoc needs OpenCV's contrib modules (install opencv-contrib-python-headless)")
        self.samples, self.replace_rate, self.propagation_rate = samples, replace_rate, propagation_rate

    def _create(self):
        return cv2.bgsegm.createBackgroundSubtractorGSOC(
            nSamples=self.samples, replaceRate=self.replace_rate, propagationRate=self.propagation_rate
        )


METHODS: dict[str, type[BackgroundSubtractor]] = {
    "horprasert": HorprasertSubtractor,
    "mog2": MOG2Subtractor,
    "knn": KNNSubtractor,
    "gsoc": GSOCSubtractor,
}


def make_subtractor(method: str = "horprasert", **params) -> BackgroundSubtractor:
    """A background subtractor by name (see :data:`METHODS`), with its parameters.

    Raises InputError for an unknown method or a parameter the method does not take.
    """
    if method not in METHODS:
        raise InputError("method", f"unknown background subtraction method {method!r}, expected one of {sorted(METHODS)}")
    cls = METHODS[method]
    try:
        inspect.signature(cls).bind(**params)
    except TypeError:
        accepted = [p for p in inspect.signature(cls).parameters]
        raise InputError("params", f"{method} takes the parameters {accepted}, got {sorted(params)}") from None
    return cls(**params)


# --- the empty scene from a video with people in it -----------------------------------------

#: Frames :func:`pipeline.stages.fit_background` samples across a video for
#: :func:`estimate_background` (enough that the shortest empty stretch of the real recording,
#: 2.5 s of 139 s, gives 3 samples).
AUTO_BACKGROUND_SAMPLES = 150


def auto_background_step(n_frames: int) -> int:
    """Every how many frames of a video of ``n_frames`` to sample for :func:`estimate_background`:
    at most about :data:`AUTO_BACKGROUND_SAMPLES` samples, spread across the whole video."""
    return max(1, -(-int(n_frames) // AUTO_BACKGROUND_SAMPLES))


@dataclass
class BackgroundEstimate:
    """What :func:`estimate_background` found.

    Attributes
    ----------
    image : ``(H, W, 3)`` uint8, the empty scene (at the exposure of the frames' median).
    empty : ``(N,)`` bool, the frames judged to show nothing but the background.
    training : ``(N, H, W, 3)`` uint8, every frame mapped to that exposure, with the pixels
        that differ from ``image`` by more than the change level replaced by it: frames to
        :meth:`BackgroundSubtractor.fit` on, which keep the real frames' noise.
    from_empty : ``(H, W)`` bool, where ``image`` comes from the empty frames (elsewhere from
        the median of all frames).
    """

    image: np.ndarray
    empty: np.ndarray
    training: np.ndarray
    from_empty: np.ndarray


def estimate_background(frames: np.ndarray, analysis_width: int = 80, change_level: float = 20.0,
                        max_changed: float = 0.01, min_empty: int = 3, region_match: float = 0.9) -> BackgroundEstimate:
    """The empty scene, from frames sampled across a video in which people come, stay and go.

    A per-pixel median over time fails where people stood for more than half of the video
    (at a table, say): it keeps a "ghost" of them. Frames that show only the room are instead
    found as the largest set of frames that agree with each other, and the two candidates are
    then arbitrated region by region:

    1. Each frame (reduced to ``analysis_width`` pixels wide) is mapped onto the per-pixel
       median's exposure (:func:`fit_exposure`), so that the camera's re-balancing is not
       taken for change.
    2. Two frames agree when at most ``max_changed`` of their pixels differ by more than
       ``change_level`` grey levels (in any channel). The frame that agrees with the most
       others, together with the frames it agrees with, is the empty set (the room is seen
       whole, unchanged, more often than any one person holds one pose at one place).
    3. Where the empty set's median and the median of all frames differ (connected regions
       of the reduced image), the one that more frames show *whole* (``region_match`` of the
       region's pixels within ``change_level``) wins: a ghost is a blend of people that no
       frame shows, while the empty room is seen whenever no one is there; and a person who
       stands still in the "empty" set for a while loses to the room seen around them the rest
       of the time. With fewer than ``min_empty`` frames in the empty set, the median is kept.

    Parameters
    ----------
    frames : ``(N, H, W, 3)`` uint8 BGR, sampled across the video (N ≥ 2).
    analysis_width : width, pixels, of the reduced frames the comparisons run on.
    change_level : grey levels beyond which a pixel counts as changed.
    max_changed : fraction of changed pixels up to which two frames agree.
    min_empty : fewest frames the empty set needs to be used.
    region_match : fraction of a region's pixels a frame must match to show it whole.
    """
    frames = stack_frames(frames, min_frames=2)
    n, height, width = frames.shape[:3]
    small_size = (min(analysis_width, width), max(1, round(height * min(analysis_width, width) / width)))
    small = np.stack([cv2.resize(f, small_size, interpolation=cv2.INTER_AREA) for f in frames]).astype(np.float32)
    median = np.median(small, axis=0)

    # 1. every frame at the median's exposure (one map per frame, used at both sizes)
    maps = [fit_exposure(f.reshape(-1, 3).T, median.reshape(-1, 3).T) for f in small]
    gain = np.stack([m.gain for m in maps]).astype(np.float32)[:, None, None, :]  # (N, 1, 1, 3)
    offset = np.stack([m.offset for m in maps]).astype(np.float32)[:, None, None, :]
    small = np.clip((small - offset) / gain, 0, 255).astype(np.uint8)

    # 2. the largest set of mutually agreeing frames
    disagreement = _pairwise_changed_fraction(small, change_level)  # (N, N)
    agrees = disagreement <= max_changed
    seed = int(np.argmax(agrees.sum(axis=1)))
    empty = agrees[seed]

    corrected = np.empty_like(frames)
    for k, frame in enumerate(frames):
        corrected[k] = np.clip((frame - offset[k]) / gain[k] + 0.5, 0, 255)
    image = np.median(corrected, axis=0)
    from_empty = np.zeros((height, width), bool)
    if np.count_nonzero(empty) >= min_empty:
        # 3. arbitrate where the two candidates differ
        small_median = np.median(small, axis=0)
        small_empty = np.median(small[empty], axis=0)
        choice = _regions_shown_whole(small, small_median, small_empty, change_level, region_match)
        if choice.any():
            from_empty = cv2.resize(choice.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
            from_empty = cv2.dilate(from_empty, _disk(max(1, round(width / small_size[0])))).astype(bool)
            image[from_empty] = np.median(corrected[empty][:, from_empty], axis=0)
    image = np.clip(image + 0.5, 0, 255).astype(np.uint8)

    far = _channel_max_image(np.abs(corrected.astype(np.int16) - image.astype(np.int16))) > change_level
    training = np.where(far[..., None], image, corrected)
    return BackgroundEstimate(image=image, empty=empty, training=training, from_empty=from_empty)


def _channel_max_image(images: np.ndarray) -> np.ndarray:
    """``(..., 3)`` → ``(...)``, the largest of the three channels."""
    return np.maximum(np.maximum(images[..., 0], images[..., 1]), images[..., 2])


def _pairwise_changed_fraction(frames: np.ndarray, level: float) -> np.ndarray:
    """``(N, h, w, 3)`` uint8 → ``(N, N)``: the fraction of pixels that differ by more than
    ``level`` in some channel, for every pair of frames."""
    n = len(frames)
    planes = [np.ascontiguousarray(frames[..., c].reshape(n, -1)) for c in range(3)]  # (N, P) each
    fractions = np.empty((n, n), np.float32)
    for k in range(n):
        changed = cv2.absdiff(planes[0], np.broadcast_to(planes[0][k], planes[0].shape).copy())
        for plane in planes[1:]:
            np.maximum(changed, cv2.absdiff(plane, np.broadcast_to(plane[k], plane.shape).copy()), out=changed)
        fractions[k] = np.count_nonzero(changed > level, axis=1) / changed.shape[1]
    return fractions


def _regions_shown_whole(frames: np.ndarray, median: np.ndarray, empty: np.ndarray, level: float,
                         match: float) -> np.ndarray:
    """``(h, w)`` bool: the regions where ``empty`` differs from ``median`` by more than
    ``level`` and more of ``frames`` (``(N, h, w, 3)`` uint8) show ``empty`` whole than
    ``median``."""
    differs = _channel_max_image(np.abs(median - empty)) > level
    count, labels = cv2.connectedComponents(differs.astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros(differs.shape, bool)
    frames = frames.astype(np.float32)
    inside = labels.ravel() > 0
    region = labels.ravel()[inside] - 1
    area = np.bincount(region, minlength=count - 1)
    shown = {}
    for name, candidate in (("median", median), ("empty", empty)):
        matches = _channel_max_image(np.abs(frames - candidate)) <= level  # (N, h, w)
        per_region = np.stack([np.bincount(region, weights=m.ravel()[inside], minlength=count - 1) for m in matches])
        shown[name] = np.count_nonzero(per_region >= match * area, axis=0)  # frames showing each region whole
    use_empty = np.concatenate([[False], shown["empty"] >= shown["median"]])
    return use_empty[labels]
