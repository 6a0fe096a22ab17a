"""Live mode: frames arrive one at a time (a webcam), each answered at once.

The same stages as the file pipeline, driven frame by frame: the first ``warmup_frames``
frames teach the background model (the person should step in afterwards), then every frame
goes through background subtraction, the tracker and the online trellis.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..vision.background import make_subtractor
from ..vision.camera import Camera
from ..vision.facing import FacingCue
from .posestream import frame_record
from .stages import BackgroundStage, Frame, PipelineOptions, TrackerStage, TrellisStage, check_bundle, make_tracker


class LiveSession:
    """One live client's state.

    Parameters
    ----------
    bundle : the model bundle (canonical 14-vertex body).
    camera : the camera of the frames that will be sent (their size must match it).
    lag : trellis lag in frames; 0 answers each frame with its own friend.
    warmup_frames : frames used to learn the background before tracking starts.
    """

    def __init__(self, bundle, camera: Camera, lag: int = 0, warmup_frames: int = 15, fps: float = 15.0,
                 options: PipelineOptions | None = None):
        check_bundle(bundle)
        self.camera, self.fps, self.warmup_frames = camera, fps, warmup_frames
        # In this thread: a live session answers one frame at a time, so there is nothing to overlap.
        options = dataclasses.replace(options or PipelineOptions(lag=lag), tracker_process=False)
        self._background_frames: list[np.ndarray] = []
        self._background: BackgroundStage | None = None
        self._tracker = TrackerStage(make_tracker(bundle, camera, options))
        self._trellis = TrellisStage(bundle, lag, smooth_frames=options.smooth_frames)
        self.frames = 0

    @property
    def learning(self) -> bool:
        return self._background is None

    def step(self, image: np.ndarray) -> list[dict]:
        """Process one ``(H, W, 3)`` uint8 BGR frame → the frame records decided now (none while learning)."""
        if image.shape[:2] != (self.camera.height, self.camera.width):
            raise ValueError(f"frame is {image.shape[1]}x{image.shape[0]}, the session's camera is {self.camera.width}x{self.camera.height}")
        index = self.frames
        self.frames += 1
        if self._background is None:
            self._background_frames.append(image)
            if len(self._background_frames) >= self.warmup_frames:
                self._background = BackgroundStage(make_subtractor("horprasert").fit(self._background_frames), FacingCue())
                self._background_frames = []
            return []
        frame = Frame(index=index, timestamp=index / self.fps, image=image)
        for stage in (self._background, self._tracker):
            (frame,) = stage.process(frame)
        return [frame_record(f.index, f.timestamp, f.a_pose, f.b_pose, f.state, f.confidence) for f in self._trellis.process(frame)]
