"""The interface every background subtraction method implements, and what the methods share.

:class:`BackgroundSubtractor` learns a static background from background frames in
:meth:`~BackgroundSubtractor.fit` and then labels new frames in
:meth:`~BackgroundSubtractor.apply`; the raw foreground is cleaned by the same
:class:`~.cleanup.MaskCleanup` for every method. :func:`stack_frames` and ``_check_frame`` check
the input, ``_channel_max`` is the largest of three colour channels (the underscored names are
shared by the modules of this package only).

Frames are ``(H, W, 3)`` ``uint8`` BGR, as read by :mod:`pipeline.vision.video`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable

import numpy as np

from ...errors import InputError
from .cleanup import MaskCleanup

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


# --- colour channels ------------------------------------------------------------------------


def _channel_max(values: np.ndarray, axis: int = 0) -> np.ndarray:
    """The largest of the three colour channels along ``axis`` (faster than ``max(axis=axis)``):
    ``(3, n)`` planes → ``(n,)`` (the default), ``(..., 3)`` images → ``(...)`` with ``axis=-1``."""
    planes = np.moveaxis(values, axis, 0)
    return np.maximum(np.maximum(planes[0], planes[1]), planes[2])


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
