"""The empty scene from a video with people in it.

Where no background-only clip exists, :func:`estimate_background` finds the empty scene in
frames sampled across a video in which people come, stand and go (sampled every
:func:`auto_background_step` frames): the frames that show only the room, rather than a
per-pixel median that keeps a ghost of people who stood still. What it finds
(:class:`BackgroundEstimate`) includes frames for a subtractor to learn from.

Frames are ``(N, H, W, 3)`` ``uint8`` BGR, as read by :mod:`pipeline.vision.video`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .base import _channel_max, stack_frames
from .cleanup import _disk
from .exposure import fit_exposure

#: Frames :func:`pipeline.vision.video_background.fit_background` samples across a video for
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

    far = _channel_max(np.abs(corrected.astype(np.int16) - image.astype(np.int16)), axis=-1) > change_level
    training = np.where(far[..., None], image, corrected)
    return BackgroundEstimate(image=image, empty=empty, training=training, from_empty=from_empty)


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
    differs = _channel_max(np.abs(median - empty), axis=-1) > level
    count, labels = cv2.connectedComponents(differs.astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros(differs.shape, bool)
    frames = frames.astype(np.float32)
    inside = labels.ravel() > 0
    region = labels.ravel()[inside] - 1
    area = np.bincount(region, minlength=count - 1)
    shown = {}
    for name, candidate in (("median", median), ("empty", empty)):
        matches = _channel_max(np.abs(frames - candidate), axis=-1) <= level  # (N, h, w)
        per_region = np.stack([np.bincount(region, weights=m.ravel()[inside], minlength=count - 1) for m in matches])
        shown[name] = np.count_nonzero(per_region >= match * area, axis=0)  # frames showing each region whole
    use_empty = np.concatenate([[False], shown["empty"] >= shown["median"]])
    return use_empty[labels]
