"""Exposure and white balance: a frame's per-channel affine colour map onto the background.

Real cameras re-balance exposure and white balance as people come and go. :func:`fit_exposure`
fits each frame's map ``frame ≈ gain · background + offset`` (:class:`Exposure`), per channel and
robustly, so that foreground pixels do not pull it; Horprasert's subtractor
(:mod:`.horprasert`) undoes it before it measures distortions, and :func:`~.empty_scene.estimate_background`
compares frames at one exposure through it.

Colours are ``(3, n)`` planes (BGR) of the same ``n`` pixels, grey levels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .base import _channel_max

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
