"""Learning a video's background: from an image or a clip of the empty scene, from the video's
first frames, or from the empty scene found automatically in frames sampled across it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from . import video as video_io
from .background import BackgroundSubtractor, auto_background_step, estimate_background, make_subtractor


def fit_background(video_path: str | Path, size: tuple[int, int], *, background_frames: int | None = None,
                   background_clip: str | Path | None = None, background_image: str | Path | None = None,
                   method: str = "horprasert") -> BackgroundSubtractor:
    """A background subtractor fitted for the video, its frames resized to ``size`` ``(width, height)``.

    The background is learnt from, in this order of preference: ``background_image``, a clean
    image of the empty scene (it carries no noise statistics, so the subtractor's noise floor
    stands in for them); ``background_clip``, a separate video of the empty scene through the
    same camera; the video's first ``background_frames`` frames. With none of ``background_clip``, ``background_image`` or ``background_frames``, the
    background is learnt from about :data:`~pipeline.vision.background.AUTO_BACKGROUND_SAMPLES`
    frames sampled evenly across the whole video by
    :func:`~pipeline.vision.background.estimate_background`: the frames that show only the
    room are found as the largest set of mutually agreeing frames (a per-pixel median alone
    keeps a ghost of people who stood in one place for most of the video), regions where no
    frame is empty fall back to the median, and the sampled frames — each mapped to one
    exposure, with pixels unlike the estimated room replaced by it — are what the subtractor
    learns from, so its spreads hold the real frames' noise.
    """
    subtractor = make_subtractor(method)
    if background_image is not None:
        image = cv2.imread(str(background_image), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(background_image, "is not an image OpenCV can read")
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        # One clean image has no spread: the subtractor's noise floor stands in for it.
        return subtractor.fit([image, image])
    if background_clip is not None:
        return subtractor.fit(list(video_io.read_frames(background_clip, size=size, strict=False)))
    if background_frames is not None:
        return subtractor.fit(list(video_io.read_frames(video_path, max_frames=background_frames, size=size)))
    info = video_io.probe(video_path)
    step = auto_background_step(info.frames)
    frames = [f for i, f in enumerate(video_io.read_frames(video_path, size=size, strict=False)) if i % step == 0]
    if len(frames) < 2:
        raise InputError(video_path, f"needs at least 2 frames to learn the background from, sampled {len(frames)}")
    return subtractor.fit(estimate_background(np.stack(frames)).training)
