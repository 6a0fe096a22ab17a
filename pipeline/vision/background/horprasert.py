"""Horprasert, Harwood & Davis (1999), "A statistical approach for real-time robust background
subtraction and shadow detection": :class:`HorprasertSubtractor`, the method of the paper this
project reproduces.

Per pixel colour mean and spread, brightness and chromaticity distortion, thresholds chosen
automatically from the training frames (never below what noise crosses,
:func:`noise_thresholds`), and four classes (:data:`FOREGROUND`, :data:`BACKGROUND`,
:data:`SHADOW`, :data:`HIGHLIGHT`) through :meth:`~HorprasertSubtractor.classify`.

Real cameras re-balance exposure and white balance as people come and go: the subtractor fits
each frame's per-channel affine colour map onto the background
(:func:`~.exposure.fit_exposure`) and undoes it, and widens its thresholds by the frame's own
noise level.

Frames are ``(H, W, 3)`` ``uint8`` BGR, as read by :mod:`pipeline.vision.video`.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import special

from ...errors import InputError
from .base import BackgroundSubtractor, _channel_max, _check_frame
from .cleanup import MaskCleanup
from .exposure import EXPOSURE_WINDOWS, Exposure, fit_exposure

#: Labels of :meth:`HorprasertSubtractor.classify`.
BACKGROUND = 0
FOREGROUND = 1
SHADOW = 2
HIGHLIGHT = 3
CLASS_NAMES = {BACKGROUND: "background", FOREGROUND: "foreground", SHADOW: "shadow", HIGHLIGHT: "highlight"}

#: λ, the weight (in squared spread units) of the prior α = 1 in the brightness distortion.
ALPHA_PRIOR = 1.0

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
#: A SHADOW pixel joins the body (``body_shadow``) only when it keeps at most this fraction of
#: the background's brightness: a lighting drift of a few per cent, or a soft cast shadow, also
#: shades the room seen between an arm and the body.
BODY_SHADOW_BRIGHTNESS = 0.8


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
    body_shadow : a fraction ``f`` of a foreground blob's height (0: off). A pixel classified
        SHADOW that lies between two foreground pixels of its row, above the lowest ``f`` of
        the blob to its left, is body, not shadow (:meth:`apply` and :meth:`raw_mask`): a grey
        shirt before a white wall keeps the wall's chromaticity and is darker, exactly as a
        shadow is, and loses the person half their torso; a person's own shadow lies on the
        floor at their feet (or just behind them, which the camera sees just above the feet)
        or on a wall beside them, not between their arm and their body. Default 0.25.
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
        body_shadow: float = 0.25,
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
        if not 0 <= body_shadow < 1:
            raise InputError("body_shadow", f"expected a fraction of a blob's height in [0, 1), got {body_shadow}")
        self.body_shadow = float(body_shadow)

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

    def _with_body_shadow(self, foreground: np.ndarray, alpha: np.ndarray, scale: float) -> np.ndarray:
        """``foreground`` plus the SHADOW pixels that lie between two foreground pixels of their
        row, above the lowest ``body_shadow`` fraction of the blob to their left (see the class
        docstring; a shadow cast on a wall beside the person is not between body pixels)."""
        if self.body_shadow == 0 or not foreground.any():
            return foreground
        shadow = (self._alpha_hat(alpha) <= self.tau_alpha1_ * scale) & (alpha <= BODY_SHADOW_BRIGHTNESS) & ~foreground
        if not shadow.any():
            return foreground
        height, width = foreground.shape
        columns = np.broadcast_to(np.arange(width), foreground.shape)
        nearest_left = np.maximum.accumulate(np.where(foreground, columns, -1), axis=1)
        has_right = np.maximum.accumulate(foreground[:, ::-1], axis=1)[:, ::-1]
        between = shadow & (nearest_left >= 0) & has_right
        if not between.any():
            return foreground
        _, labels, stats, _ = cv2.connectedComponentsWithStats(foreground.view(np.uint8), connectivity=8)
        rows, cols = np.nonzero(between)
        blob = labels[rows, nearest_left[rows, cols]]
        top, tall = stats[blob, cv2.CC_STAT_TOP], stats[blob, cv2.CC_STAT_HEIGHT]
        above_feet = rows < top + (1.0 - self.body_shadow) * tall
        out = foreground.copy()
        out[rows[above_feet], cols[above_feet]] = True
        return out

    def _raw_mask(self, frame: np.ndarray) -> np.ndarray:
        alpha, cd_hat, scale = self._measure(frame)
        return self._with_body_shadow(self._supported_foreground(alpha, cd_hat, scale), alpha, scale)

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """Foreground mask of one ``(H, W, 3)`` uint8 frame: ``(H, W)`` bool, cleaned (with
        ``test_holes``, holes that are background by the model stay open)."""
        alpha, cd_hat, scale = self._measure(self._checked(frame))
        raw = self._with_body_shadow(self._supported_foreground(alpha, cd_hat, scale), alpha, scale)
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
