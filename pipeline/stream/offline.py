"""Tracking a whole video offline: one 3D pose per frame out, as the streaming pipeline tracks it.

The product side of ``vfriend track`` (and the harness :mod:`pipeline.evaluation.tracking`
builds on it):

- :func:`track_silhouettes` runs an :class:`~pipeline.vision.apf.AnnealedParticleFilter` over
  binary silhouettes and gathers its results into a :class:`TrackedSequence` (poses, roots,
  headings, states, confidences, and the tracker's own time);
- :func:`track_video` does the whole job for a video file: the processing size, camera,
  background model and tracker exactly as the streaming pipeline (:mod:`pipeline.stream.stages`)
  builds them, then background subtraction and the tracker frame by frame;
- :func:`smooth_track` re-fits a track's root and heading by local straight lines (offline,
  or with a fixed lead of later frames), keeping its body-frame poses;
- :func:`tracking_sheet` draws tracked poses over their frames.

Units: metres, world frame y up, floor y = 0.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from .. import body_frame, skeleton
from ..errors import InputError
from ..npzfile import read_npz
from ..vision import video as video_io
from ..vision.camera import Camera
from ..vision.facing import Facing, FacingCue
from ..vision.video_background import fit_background
from . import stages
from .smoothing import check_window, smooth_poses

#: What :meth:`TrackedSequence.save` writes, with :data:`POSES_FORMAT` in ``format``.
POSES_FORMAT = "vfriend-poses"
POSES_VERSION = 1


@dataclass
class TrackedSequence:
    """The tracker's output for a sequence of ``T`` frames.

    Attributes
    ----------
    poses : ``(T, 14, 3)`` world poses, metres; NaN in frames where no one was tracked.
    roots : ``(T, 2)`` floor position ``(x, z)`` of the root, metres; NaN where no one.
    headings : ``(T,)`` radians about +y (0 faces +x); NaN where no one.
    states : ``(T,)`` the most probable HMM state; -1 where no one.
    confidences : ``(T,)`` in [0, 1]; 0 where no one.
    fps : frame rate of the video (frames per second of the input, not of the tracker).
    camera : the camera the poses were tracked in.
    seconds : time spent in the tracker alone (not decoding, background subtraction or rendering).
    """

    poses: np.ndarray
    roots: np.ndarray
    headings: np.ndarray
    states: np.ndarray
    confidences: np.ndarray
    fps: float
    camera: Camera
    seconds: float = 0.0

    @property
    def frames(self) -> int:
        return int(len(self.poses))

    @property
    def tracked(self) -> np.ndarray:
        """``(T,)`` bool: frames in which someone was tracked."""
        return np.isfinite(self.poses).all(axis=(1, 2))

    @property
    def tracker_fps(self) -> float:
        """Frames per second of the tracker alone."""
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> dict:
        """``{"frames", "tracked_frames", "fps", "mean_confidence", "tracker_fps"}`` (JSON-ready).

        ``fps`` is the video's frame rate; ``mean_confidence`` is over the tracked frames.
        """
        tracked = self.tracked
        mean_confidence = float(self.confidences[tracked].mean()) if tracked.any() else 0.0
        return {"frames": self.frames, "tracked_frames": int(tracked.sum()), "fps": round(float(self.fps), 3),
                "mean_confidence": round(mean_confidence, 3), "tracker_fps": round(self.tracker_fps, 2)}

    def save(self, path: str | Path) -> Path:
        """Write ``POSES.npz`` (loads with ``allow_pickle=False``).

        Arrays: ``poses (T, 14, 3)``, ``roots (T, 2)``, ``headings (T,)``, ``states (T,)`` int64,
        ``confidences (T,)``, ``joints (14,)`` names, ``fps`` (), ``camera`` () the camera's
        JSON (:meth:`Camera.to_dict`), ``tracker_seconds`` (), ``format`` () and ``version`` ().
        """
        path = Path(path)
        if not path.parent.is_dir():
            raise InputError(path, f"the output folder {path.parent} does not exist")
        np.savez_compressed(
            path, poses=self.poses, roots=self.roots, headings=self.headings, states=self.states.astype(np.int64),
            confidences=self.confidences, joints=np.array(skeleton.JOINTS), fps=np.float64(self.fps),
            camera=np.array(json.dumps(self.camera.to_dict())), tracker_seconds=np.float64(self.seconds),
            format=np.array(POSES_FORMAT),
            version=np.int64(POSES_VERSION),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> "TrackedSequence":
        """Read a file written by :meth:`save`; InputError naming the file for anything else."""
        path = Path(path)
        arrays = read_npz(path, "poses file")
        if str(arrays.get("format", "")) != POSES_FORMAT:
            raise InputError(path, f"not a poses file: expected format {POSES_FORMAT!r}")
        try:
            camera = Camera.from_dict(json.loads(str(arrays["camera"])), f"{path}: camera")
            return cls(arrays["poses"], arrays["roots"], arrays["headings"], arrays["states"],
                       arrays["confidences"], float(arrays["fps"]), camera, float(arrays.get("tracker_seconds", 0.0)))
        except (KeyError, json.JSONDecodeError) as exc:
            raise InputError(path, f"corrupt poses file: missing or malformed {exc}") from None


def track_silhouettes(tracker, silhouettes: Iterable[np.ndarray], fps: float,
                      progress: Callable[[int], None] | None = None,
                      facings: Iterable[bool] | None = None) -> TrackedSequence:
    """Run ``tracker`` (an :class:`AnnealedParticleFilter`) over ``(H, W)`` bool silhouettes.

    Only the tracker's ``step`` is timed (``seconds``), so the silhouettes may be produced
    lazily (decoded and background-subtracted as they are consumed). ``progress`` is called
    with the number of frames done. ``facings``: for each silhouette, where the frame shows the
    person facing (:class:`~pipeline.vision.facing.FacingCue`; None: no cue).
    """
    results, seconds = [], 0.0
    for silhouette, facing in zip(silhouettes, facings if facings is not None else itertools.repeat(Facing.UNKNOWN)):
        started = time.perf_counter()
        results.append(tracker.step(silhouette, facing))
        seconds += time.perf_counter() - started
        if progress is not None:
            progress(len(results))
    if not results:
        return TrackedSequence(np.empty((0, skeleton.N_JOINTS, 3)), np.empty((0, 2)), np.empty(0),
                               np.empty(0, np.int64), np.empty(0), float(fps), tracker.camera, seconds)
    return TrackedSequence(
        poses=np.stack([r.pose for r in results]).astype(float),
        roots=np.stack([r.root for r in results]).astype(float),
        headings=np.array([r.heading for r in results], dtype=float),
        states=np.array([r.state for r in results], dtype=np.int64),
        confidences=np.array([r.confidence for r in results], dtype=float),
        fps=float(fps), camera=tracker.camera, seconds=seconds,
    )


def track_video(video_path: str | Path, bundle, options=None, camera: Camera | None = None,
                progress: Callable[[int], None] | None = None) -> TrackedSequence:
    """Track the person in a video file, as the streaming pipeline would.

    Parameters
    ----------
    video_path : the video (one person at a time, static camera).
    bundle : a :class:`~pipeline.models.bundle.ModelBundle` for the canonical 14-vertex body.
    options : :class:`pipeline.stream.stages.PipelineOptions`: ``camera`` (a JSON path), ``layers``,
        ``particles``, ``seed``, ``process_width``, ``max_frames`` and the background source
        (``background_frames``, ``background_clip``, ``background_image``; none of them: the
        empty scene found automatically in frames sampled across the video, see
        :func:`pipeline.vision.video_background.fit_background`).
    camera : a :class:`Camera` to use instead of ``options.camera`` (rescaled to the
        processing size).

    Returns the :class:`TrackedSequence`, its camera at the video's own size (the tracker works
    at the processing size, ``options.process_width`` wide; poses are world metres either way).
    """
    options = options or stages.PipelineOptions()
    stages.check_bundle(bundle)
    video_path = Path(video_path)
    info = video_io.probe(video_path)
    size = video_io.processing_size(info.width, info.height, options.process_width)
    camera = camera.scaled(*size) if camera is not None else stages.load_camera(options.camera, size)
    subtractor = fit_background(video_path, size, background_frames=options.background_frames,
                                background_clip=options.background_clip, background_image=options.background_image)
    tracker = in_process_tracker(bundle, camera, options, fps=info.fps)
    originals = video_io.read_frames(video_path, max_frames=options.max_frames)
    facing_cue = FacingCue()
    seen = ((silhouette, facing_cue(original, silhouette))
            for original in originals for silhouette in [subtractor.apply(video_io.at_size(original, size))])
    for_silhouettes, for_facings = itertools.tee(seen)  # consumed in step: holds one frame
    result = track_silhouettes(tracker, (s for s, _ in for_silhouettes), info.fps, progress,
                               facings=(f for _, f in for_facings))
    result.camera = camera.scaled(info.width, info.height)
    return result


def smooth_track(tracked: TrackedSequence, half_window: int = 12, lead: int | None = None) -> TrackedSequence:
    """The track with its floor position and heading smoothed by local straight lines over the
    tracked frames from ``half_window`` before each to ``lead`` after it (None: ``half_window``,
    offline), body-frame poses, states and confidences kept (:mod:`pipeline.stream.smoothing`).

    Returns a new :class:`TrackedSequence` (``half_window`` 0: a copy).
    """
    lead = check_window(half_window, lead)
    ok = tracked.tracked
    poses, roots, headings = tracked.poses.copy(), tracked.roots.copy(), tracked.headings.copy()
    if half_window > 0 and ok.any():
        poses[ok] = smooth_poses(tracked.poses[ok], np.flatnonzero(ok), half_window, lead)
        _, roots[ok], headings[ok] = body_frame.to_body_frame(poses[ok])
    return TrackedSequence(poses, roots, headings, tracked.states.copy(), tracked.confidences.copy(),
                           tracked.fps, tracked.camera, tracked.seconds)


def in_process_tracker(bundle, camera: Camera, options, fps: float | None = None, **overrides):
    """The pipeline's tracker (:func:`pipeline.stream.stages.make_tracker`), in this process: frames
    are tracked one after another here, so a child process would only add its messaging."""
    return stages.make_tracker(bundle, camera, replace(options, tracker_process=False), fps, **overrides)


def tracking_sheet(video_path: str | Path, tracked: TrackedSequence, indices, columns: int = 4,
                   width: int = 384, colour=(60, 220, 60)) -> np.ndarray:
    """A contact sheet of tracked poses drawn over their frames: ``(rows · h, columns · width, 3)`` uint8 BGR.

    ``indices``: the frame numbers to show (in order). Each panel is the frame resized to
    ``width`` pixels wide with the pose's 16 segments (:func:`pipeline.stream.stages.draw_skeleton`,
    through ``tracked.camera`` rescaled to the panel) and the frame number and confidence
    written in its corner; a frame where no one was tracked shows no skeleton.
    """
    indices = [int(i) for i in indices]
    if not indices:
        raise InputError("indices", "no frames to show")
    if min(indices) < 0 or max(indices) >= tracked.frames:
        raise InputError("indices", f"frame numbers must lie in 0 to {tracked.frames - 1}, got {min(indices)} to {max(indices)}")
    info = video_io.probe(video_path)
    height = int(round(info.height * width / info.width))
    camera = tracked.camera.scaled(width, height)
    wanted, panels = set(indices), {}
    for i, frame in enumerate(video_io.read_frames(video_path, max_frames=max(indices) + 1, size=(width, height), strict=False)):
        if i in wanted:
            panel = frame
            if tracked.tracked[i]:
                # Drawn at twice the size and shrunk: anti-aliased lines two pixels wide.
                big = cv2.resize(panel, (2 * width, 2 * height), interpolation=cv2.INTER_LINEAR)
                big = stages.draw_skeleton(big, tracked.poses[i], camera.scaled(2 * width, 2 * height), colour)
                big = stages.draw_skeleton(big, tracked.poses[i] + [0.004, 0.0, 0.0], camera.scaled(2 * width, 2 * height), colour)
                panel = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA)
            text = f"{i}  conf {tracked.confidences[i]:.2f}" if tracked.tracked[i] else f"{i}  nobody"
            cv2.putText(panel, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(panel, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
            panels[i] = panel
    blank = np.zeros((height, width, 3), np.uint8)
    tiles = [panels.get(i, blank) for i in indices]
    tiles += [blank] * (-len(tiles) % columns)
    return np.vstack([np.hstack(tiles[r:r + columns]) for r in range(0, len(tiles), columns)])
