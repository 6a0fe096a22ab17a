"""Background subtraction: binary silhouettes from a static camera.

One interface for every method (:func:`make_subtractor`)::

    subtractor = make_subtractor("horprasert").fit(background_frames)   # (H, W, 3) uint8 each
    mask = subtractor.apply(frame)                                      # (H, W) bool, True = foreground

Methods (:data:`METHODS`):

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

One module per idea:

- :mod:`.base` — the :class:`BackgroundSubtractor` interface, input checks, shared helpers;
- :mod:`.horprasert` — :class:`HorprasertSubtractor`, its classes and thresholds;
- :mod:`.exposure` — :func:`fit_exposure`, the per-frame colour map;
- :mod:`.cleanup` — :class:`MaskCleanup`, :data:`NO_CLEANUP`;
- :mod:`.opencv` — the OpenCV baselines;
- :mod:`.empty_scene` — :func:`estimate_background`, the empty scene from a video with people in it;
- here — :data:`METHODS` and :func:`make_subtractor`, every method by name.
"""

from __future__ import annotations

import inspect

from ...errors import InputError
from .base import BackgroundSubtractor, stack_frames
from .cleanup import NO_CLEANUP, MaskCleanup, largest_blob
from .empty_scene import AUTO_BACKGROUND_SAMPLES, BackgroundEstimate, auto_background_step, estimate_background
from .exposure import (
    CLIPPED_LEVEL,
    EXPOSURE_GAIN_RANGE,
    EXPOSURE_NOISE_WINDOW,
    EXPOSURE_WINDOWS,
    GAIN_PRIOR,
    Exposure,
    fit_exposure,
)
from .horprasert import (
    ALPHA_PRIOR,
    BACKGROUND,
    CLASS_NAMES,
    FOREGROUND,
    HIGHLIGHT,
    NO_VARIATION,
    RAYLEIGH_MEDIAN,
    SHADOW,
    SPUR_FACTOR,
    HorprasertSubtractor,
    noise_thresholds,
)
from .opencv import GSOCSubtractor, KNNSubtractor, MOG2Subtractor

__all__ = [
    "largest_blob",
    "ALPHA_PRIOR",
    "AUTO_BACKGROUND_SAMPLES",
    "BACKGROUND",
    "CLASS_NAMES",
    "CLIPPED_LEVEL",
    "EXPOSURE_GAIN_RANGE",
    "EXPOSURE_NOISE_WINDOW",
    "EXPOSURE_WINDOWS",
    "FOREGROUND",
    "GAIN_PRIOR",
    "HIGHLIGHT",
    "METHODS",
    "NO_CLEANUP",
    "NO_VARIATION",
    "RAYLEIGH_MEDIAN",
    "SHADOW",
    "SPUR_FACTOR",
    "BackgroundEstimate",
    "BackgroundSubtractor",
    "Exposure",
    "GSOCSubtractor",
    "HorprasertSubtractor",
    "KNNSubtractor",
    "MOG2Subtractor",
    "MaskCleanup",
    "auto_background_step",
    "estimate_background",
    "fit_exposure",
    "make_subtractor",
    "noise_thresholds",
    "stack_frames",
]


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
