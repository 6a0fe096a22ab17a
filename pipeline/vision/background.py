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

Frames are ``(H, W, 3)`` ``uint8`` BGR, as read by :mod:`pipeline.vision.video`.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import special

from ..errors import InputError

#: Labels of :meth:`HorprasertSubtractor.classify`.
BACKGROUND = 0
FOREGROUND = 1
SHADOW = 2
HIGHLIGHT = 3
CLASS_NAMES = {BACKGROUND: "background", FOREGROUND: "foreground", SHADOW: "shadow", HIGHLIGHT: "highlight"}

#: λ, the weight (in squared spread units) of the prior α = 1 in the brightness distortion.
ALPHA_PRIOR = 1.0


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

    def __call__(self, mask: np.ndarray) -> np.ndarray:
        """``(H, W)`` bool → cleaned ``(H, W)`` bool."""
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
            image = self._fill_holes(image)
        return image.astype(bool)

    def _remove_small_blobs(self, image: np.ndarray) -> np.ndarray:
        _, labels, stats, _ = cv2.connectedComponentsWithStats(image, connectivity=8)
        keep = (stats[:, cv2.CC_STAT_AREA] >= self.min_blob_area).astype(np.uint8)
        keep[0] = 0
        if keep[1:].all():
            return image
        return np.take(keep, labels)

    def _fill_holes(self, image: np.ndarray) -> np.ndarray:
        # Flood the background from a one-pixel frame around the image: what stays unflooded
        # is enclosed by the foreground (4-connected background, 8-connected foreground).
        flooded = cv2.copyMakeBorder(image, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        cv2.floodFill(flooded, None, (0, 0), 1)
        holes = (flooded[1:-1, 1:-1] == 0).astype(np.uint8)
        if self.max_hole_area is not None and holes.any():
            _, labels, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=4)
            small = (stats[:, cv2.CC_STAT_AREA] <= self.max_hole_area).astype(np.uint8)
            small[0] = 0
            holes = np.take(small, labels)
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
    """Horprasert, Harwood & Davis (1999): brightness/chromaticity distortion with shadows.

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
    ``(1 + r)/2`` quantiles of ``α̂`` — never below what Gaussian noise would give at the same
    rate (``sqrt(−ln(1 − r))`` for ``ĈD``, the normal ``(1 ± r)/2`` quantiles for ``α̂``),
    which matters only when the training frames hardly vary. A pixel is

    - FOREGROUND if ``ĈD > τ_CD`` or ``α̂ < τ_αlo`` (much darker than any shadow),
    - else BACKGROUND if ``τ_α1 < α̂ < τ_α2``,
    - else SHADOW if ``α̂ < 0``, else HIGHLIGHT.

    The paper sets ``τ_αlo`` by hand; here it is given as a brightness ratio,
    ``min_shadow_brightness``: a shadow keeps at least that fraction of the background's
    brightness, so ``τ_αlo = (min_shadow_brightness − 1) / a`` per pixel.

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
    cleanup : see :class:`BackgroundSubtractor`.

    Attributes (after :meth:`fit`)
    ------------------------------
    mean_ : ``(H, W, 3)`` float32, ``E`` (BGR grey levels).
    std_ : ``(H, W, 3)`` float32, ``s`` after the lower bound.
    alpha_rms_, cd_rms_ : ``(H, W)`` float32, ``a`` and ``b``.
    tau_cd_, tau_alpha1_, tau_alpha2_ : the automatic thresholds (normalised units).
    """

    min_frames = 2

    #: Most training values put into the threshold histograms (a fixed stride subsample beyond).
    MAX_HISTOGRAM_SAMPLES = 4_000_000

    def __init__(
        self,
        detection_rate: float = 0.999,
        min_shadow_brightness: float = 0.4,
        min_std: float = 2.0,
        min_rms: tuple[float, float] = (0.01, 1.0),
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

    def _fit(self, frames: np.ndarray) -> None:
        n = len(frames)
        total = np.zeros(frames.shape[1:], np.float64)
        total_sq = np.zeros(frames.shape[1:], np.float64)
        for frame in frames:  # one frame at a time: no (N, H, W, 3) float temporaries
            f = frame.astype(np.float64)
            total += f
            total_sq += f * f
        mean = total / n
        std = np.sqrt(np.maximum(total_sq / n - mean * mean, 0.0))
        self.mean_ = mean.astype(np.float32)
        self.std_ = np.maximum(std, self.min_std).astype(np.float32)

        # Planar (3, H, W) constants so that sums over channels are three contiguous adds.
        inv_std = 1.0 / self.std_
        scaled_mean = self.mean_ * inv_std  # E / s
        norm = np.sum(scaled_mean**2, axis=2) + ALPHA_PRIOR  # Σ (E / s)² + λ
        self._inv_std = np.ascontiguousarray(inv_std.transpose(2, 0, 1))
        self._scaled_mean = np.ascontiguousarray(scaled_mean.transpose(2, 0, 1))
        self._alpha_weight = np.ascontiguousarray((scaled_mean / norm[..., None]).transpose(2, 0, 1))
        self._alpha_offset = (ALPHA_PRIOR / norm).astype(np.float32)

        pixels = frames.shape[1] * frames.shape[2]
        stride = max(1, int(np.ceil(n * pixels / self.MAX_HISTOGRAM_SAMPLES)))
        sample = np.arange(0, pixels, stride)
        alpha_samples = np.empty((n, len(sample)), np.float32)
        cd_samples = np.empty((n, len(sample)), np.float32)
        alpha_sq = np.zeros(frames.shape[1:3], np.float64)
        cd_sq = np.zeros(frames.shape[1:3], np.float64)
        for t, frame in enumerate(frames):
            alpha, cd = self.distortions(frame)
            alpha_sq += (alpha - 1.0) ** 2
            cd_sq += cd**2
            alpha_samples[t] = alpha.ravel()[sample]
            cd_samples[t] = cd.ravel()[sample]
        self.alpha_rms_ = np.maximum(np.sqrt(alpha_sq / n), self.min_rms[0]).astype(np.float32)
        self.cd_rms_ = np.maximum(np.sqrt(cd_sq / n), self.min_rms[1]).astype(np.float32)
        self._inv_alpha_rms = 1.0 / self.alpha_rms_
        self._inv_cd_rms = 1.0 / self.cd_rms_

        alpha_hat = (alpha_samples - 1.0) / self.alpha_rms_.ravel()[sample]
        cd_hat = cd_samples / self.cd_rms_.ravel()[sample]
        r = self.detection_rate
        gaussian_alpha = float(special.ndtri((1 + r) / 2))
        self.tau_cd_ = max(float(np.quantile(cd_hat, r)), float(np.sqrt(-np.log(1 - r))))
        low, high = np.quantile(alpha_hat, [(1 - r) / 2, (1 + r) / 2])
        self.tau_alpha1_ = min(float(low), -gaussian_alpha)
        self.tau_alpha2_ = max(float(high), gaussian_alpha)

    def distortions(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw brightness and chromaticity distortion of one frame: ``(α, CD)``, each ``(H, W)`` float32."""
        planes = frame.transpose(2, 0, 1).astype(np.float32)
        planes *= self._inv_std  # I / s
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

    def normalized_distortions(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(α̂, ĈD)`` of one ``(H, W, 3)`` uint8 frame, each ``(H, W)`` float32."""
        frame = self._checked(frame)
        alpha, cd = self.distortions(frame)
        return self._normalize(alpha, cd)

    def _normalize(self, alpha: np.ndarray, cd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        alpha_hat = alpha - 1.0
        alpha_hat *= self._inv_alpha_rms
        cd *= self._inv_cd_rms
        return alpha_hat, cd

    def _checked(self, frame: np.ndarray) -> np.ndarray:
        if self.shape_ is None:
            raise InputError("frame", "HorprasertSubtractor has not been fitted: call fit(background_frames) first")
        return _check_frame(frame, shape=self.shape_)

    def _foreground(self, alpha: np.ndarray, cd_hat: np.ndarray) -> np.ndarray:
        return (cd_hat > self.tau_cd_) | (alpha < self.min_shadow_brightness)

    def _raw_mask(self, frame: np.ndarray) -> np.ndarray:
        alpha, cd = self.distortions(frame)
        cd *= self._inv_cd_rms
        return self._foreground(alpha, cd)

    def classify(self, frame: np.ndarray) -> np.ndarray:
        """Label every pixel of one ``(H, W, 3)`` uint8 frame: ``(H, W)`` uint8 of
        :data:`FOREGROUND`, :data:`BACKGROUND`, :data:`SHADOW`, :data:`HIGHLIGHT` (no clean-up)."""
        frame = self._checked(frame)
        alpha, cd = self.distortions(frame)
        foreground = self._foreground(alpha, cd * self._inv_cd_rms)
        alpha_hat, _ = self._normalize(alpha, cd)
        labels = np.full(alpha.shape, HIGHLIGHT, np.uint8)
        np.copyto(labels, SHADOW, where=alpha_hat < 0)
        np.copyto(labels, BACKGROUND, where=(alpha_hat > self.tau_alpha1_) & (alpha_hat < self.tau_alpha2_))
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


def mask_scores(predicted: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Precision, recall and F1 of a predicted foreground mask against the true one (both ``(H, W)`` bool).

    Each score is 0 when undefined (nothing predicted / nothing true).
    """
    predicted, truth = np.asarray(predicted, bool), np.asarray(truth, bool)
    if predicted.shape != truth.shape:
        raise InputError("mask", f"predicted mask is {predicted.shape}, true mask is {truth.shape}")
    hits = np.count_nonzero(predicted & truth)
    n_predicted, n_true = np.count_nonzero(predicted), np.count_nonzero(truth)
    precision = hits / n_predicted if n_predicted else 0.0
    recall = hits / n_true if n_true else 0.0
    f1 = 2 * hits / (n_predicted + n_true) if n_predicted + n_true else 0.0
    return {"precision": float(precision), "recall": float(recall), "f1": float(f1)}
