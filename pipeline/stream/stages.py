"""The streaming pipeline: the stages of the product, joined as an async queue graph.

    frame ingest → background subtraction → APF tracker → online trellis (fixed lag) → renderer → sinks

Each stage is a :class:`pipeline.stream.graph.Stage` working on one :class:`Frame` at a time; the
graph (:func:`pipeline.stream.graph.run_graph`) runs them concurrently on worker threads joined by
bounded queues. :func:`run_pipeline` wires them for one video and one model bundle and
writes ``friend.mp4``, ``friend.webm``, ``poses.msgpack`` and ``summary.json``.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from .. import body_frame, skeleton
from ..errors import InputError
from ..vision import video as video_io
from ..vision.apf import AnnealedParticleFilter
from ..vision.camera import Camera
from ..vision.facing import Facing, FacingCue
from ..vision.render import BodyColours, body_depth, render_body, soft_shadow
from ..vision.tracker_settings import TrackerSettings
from ..vision.video_background import fit_background
from .graph import Stage, StageStats, run_graph
from .posestream import PoseStream, PoseStreamWriter, frame_record, pack
from .smoothing import StreamingSmoother
from .tracker_process import ProcessTracker

#: Queue capacity between two stages: small, so the friend never lags far behind the input.
QUEUE_SIZE = 2


@dataclass
class Frame:
    """One video frame on its way through the pipeline; each stage fills in its part.

    Attributes
    ----------
    index : frame number in the video, from 0.
    timestamp : seconds from the start of the video.
    image : ``(H, W, 3)`` uint8 BGR at the processing size.
    original : the frame at the video's own size, for the facing cue (None from the tracker on).
    silhouette : ``(H, W)`` bool foreground mask (background subtraction).
    facing : where the frame shows the person facing (:class:`~pipeline.vision.facing.FacingCue`).
    a_pose : ``(14, 3)`` tracked person, world metres (NaN where no one is tracked); from the
        trellis stage on, with root and heading smoothed (``PipelineOptions.smooth_frames``).
    state : the tracker's HMM state; confidence : the tracker's confidence in [0, 1].
    b_pose : ``(14, 3)`` the friend, world metres (NaN where none).
    composite : ``(H, W, 3)`` uint8 BGR, the frame with the friend drawn in.
    """

    index: int
    timestamp: float
    image: np.ndarray
    original: np.ndarray | None = None
    silhouette: np.ndarray | None = None
    facing: Facing = Facing.UNKNOWN
    a_pose: np.ndarray | None = None
    state: int | None = None
    confidence: float = 0.0
    b_pose: np.ndarray | None = None
    composite: np.ndarray | None = None


@dataclass
class PipelineOptions:
    """How to run the pipeline (the ``vfriend run`` options and the service's job options).

    lag : trellis lag in frames (the friend for frame t is decided when frame t + lag arrives).
    layers, particles : annealed particle filter size (the paper: 10 × 256).
    camera : camera JSON path (default: :meth:`Camera.default` for the processing size).
    process_width : frames are processed at this width, aspect kept (cameras are rescaled).
    background_frames : learn the background from the first N frames; None → automatically
        from frames sampled across the whole video: the largest set of frames that agree with
        each other (the empty scene), see :func:`pipeline.vision.background.estimate_background`.
    background_clip : a separate video of the empty scene, through the same camera, to learn from
        (the most faithful choice: it has the real sensor noise and compression).
    background_image : a clean background image instead (for example render-actor's background.png);
        it carries no noise statistics, so the subtractor's noise floor stands in for them.
    overlay_skeleton : draw the tracked person's skeleton over the frame too.
    seed : random seed of the tracker.
    smooth_frames : smooth the tracked person's root and heading over this many frames before
        each and ``min(lag, smooth_frames)`` after it while the frame waits for its friend
        (:class:`TrellisStage`; 0 or lag 0: the tracker's own poses). The friend is generated
        from the tracker's own poses either way, then moved with the smoothed root.
    estimate_size : let the tracker estimate the person's size against the model's from the
        silhouettes (``TrackerSettings(scale=None)``) instead of tracking the model's
        size; off by default (it helps a person of another size, hurts some walks: see
        docs/tracking.md).
    max_frames : process only the first N frames (None: the whole video).
    tracker_process : run the tracker in a process of its own (:mod:`pipeline.stream.tracker_process`)
        so it has a core to itself instead of sharing the GIL with the other stages.
    """

    lag: int = 10
    layers: int = 10
    particles: int = 256
    camera: str | None = None
    process_width: int = 320
    background_frames: int | None = None
    background_clip: str | None = None
    background_image: str | None = None
    overlay_skeleton: bool = False
    seed: int = 0
    smooth_frames: int = 12
    estimate_size: bool = False
    max_frames: int | None = None
    tracker_process: bool = True


# --- stages ---------------------------------------------------------------------------------
class BackgroundStage(Stage):
    """Silhouettes by background subtraction (Horprasert by default), and where the frame shows
    the person facing (``facing_cue``: a :class:`~pipeline.vision.facing.FacingCue`, or None for no cue)."""

    name = "background"

    def __init__(self, subtractor, facing_cue: FacingCue | None = None):
        self.subtractor = subtractor
        self.facing_cue = facing_cue

    def process(self, frame: Frame) -> list[Frame]:
        frame.silhouette = self.subtractor.apply(frame.image)
        if self.facing_cue is not None:
            frame.facing = self.facing_cue(frame.image if frame.original is None else frame.original, frame.silhouette)
        frame.original = None  # the video's own size is needed no further
        return [frame]


class TrackerStage(Stage):
    """The annealed particle filter: one 3D pose of the real person per frame."""

    name = "tracker"

    def __init__(self, tracker):
        self.tracker = tracker
        self.frames_done = 0
        self.tracked_frames = 0  # frames with a person tracked
        self.confidence_sum = 0.0

    def process(self, frame: Frame) -> list[Frame]:
        result = self.tracker.step(frame.silhouette, frame.facing)
        frame.a_pose = np.asarray(result.pose, float)
        frame.state = None if result.state is None or result.state < 0 else int(result.state)
        frame.confidence = float(result.confidence)
        self.frames_done += 1
        self.tracked_frames += int(np.isfinite(frame.a_pose).all())
        self.confidence_sum += frame.confidence
        return [frame]

    def close(self) -> None:
        close = getattr(self.tracker, "close", None)
        if close is not None:
            close()


class TrellisStage(Stage):
    """Online fixed-lag trellis: the friend for frame t once frame t + lag has been tracked.

    :class:`pipeline.models.bundle.OnlineFriend` does the work (the same causal features and
    placement as offline generation). A frame without a tracked person ends the current
    sequence (its frames are decided at once) and passes on with no friend. Each decided
    frame's record goes straight to the pose stream (file and subscribers), so clients get the
    friend without waiting for the renderer.

    While a frame waits for its friend, the frames after it are tracked: with
    ``smooth_frames`` > 0 and a lag, the tracked person's root and heading are smoothed over
    ``smooth_frames`` frames before it and ``min(lag, smooth_frames)`` after it
    (:class:`pipeline.stream.smoothing.StreamingSmoother`) when it leaves, at no extra delay. The
    friend is generated from the tracker's own poses as they arrive, and moved along the floor
    with the person's smoothed root (it stands where it stood relative to the person).
    """

    name = "trellis"

    def __init__(self, bundle, lag: int, poses: "PoseOutput | None" = None, smooth_frames: int = 0):
        self.online = bundle.online(lag=lag)
        self.poses = poses
        self.waiting: deque[Frame] = deque()  # frames in the trellis, not yet decided, in order
        lead = min(lag, smooth_frames)
        self.smoother = StreamingSmoother(smooth_frames, lead, max_wait=lag) if lead > 0 else None

    def _decided(self, emitted: list[tuple[int, np.ndarray]]) -> list[Frame]:
        out = []
        for _, b_pose in emitted:  # emitted in order, one per waiting frame
            frame = self.waiting.popleft()
            if self.smoother is not None:
                smoothed = self.smoother.smoothed(frame.index)
                # The friend stands where it stood relative to the person: move it with the root.
                shift = body_frame.root_position(smoothed[None]) - body_frame.root_position(frame.a_pose[None])
                b_pose = b_pose + np.array([shift[0, 0], 0.0, shift[0, 1]])
                frame.a_pose = smoothed
            frame.b_pose = b_pose
            out.append(frame)
        return out

    def _end_run(self) -> list[Frame]:
        decided = self._decided(self.online.flush())
        if self.smoother is not None:
            self.smoother.end_run()
        return decided

    def _publish(self, frames: list[Frame]) -> list[Frame]:
        if self.poses is not None:
            for frame in frames:
                self.poses.publish(frame)
        return frames

    def process(self, frame: Frame) -> list[Frame]:
        if frame.a_pose is None or not np.isfinite(frame.a_pose).all():
            return self._publish(self._end_run() + [frame])
        self.waiting.append(frame)
        if self.smoother is not None:
            self.smoother.push(frame.index, frame.a_pose)
        return self._publish(self._decided(self.online.push(frame.a_pose)))

    def flush(self) -> list[Frame]:
        return self._publish(self._end_run())

    def close(self) -> None:
        if self.poses is not None:
            self.poses.close()


class PoseOutput:
    """The pose stream of a run: each frame's record to the file and to subscribers.

    ``tracked`` (optional) tells how many frames the tracker has finished, to measure how far
    behind the input the friend is published (``max_delay``, frames).
    """

    def __init__(self, path: Path, stream: PoseStream | None, tracked: Callable[[], int] | None = None):
        self.writer = PoseStreamWriter(path)
        self.stream = stream
        self.tracked = tracked
        self.max_delay = 0

    def publish(self, frame: Frame) -> None:
        record = frame_record(frame.index, frame.timestamp, frame.a_pose, frame.b_pose, frame.state, frame.confidence)
        self.writer.write(record)
        if self.stream is not None:
            self.stream.publish(record)
        if self.tracked is not None:
            self.max_delay = max(self.max_delay, self.tracked() - 1 - frame.index)

    def close(self) -> None:
        self.writer.close()


class RenderStage(Stage):
    """Composites the friend into the frame: shaded cones through the same camera, with a soft
    floor shadow, hidden behind the real person's silhouette where the friend is farther."""

    name = "render"

    def __init__(self, camera: Camera, stature: float | None, overlay_skeleton: bool = False,
                 a_stature: float | None = None):
        self.camera = camera
        self.stature = stature  # the friend's
        self.a_stature = a_stature  # the tracked person's (None: from the pose)
        self.overlay_skeleton = overlay_skeleton
        self.colours = BodyColours(shirt=(214, 120, 40), trousers=(50, 54, 70))

    def _person_depth(self, frame: Frame) -> np.ndarray | None:
        """Depth of the real person over their silhouette: the tracked body's surface where its
        model covers the silhouette, the tracked pelvis depth on the rest of it."""
        if frame.silhouette is None or frame.a_pose is None or not np.isfinite(frame.a_pose).all():
            return None
        _, pelvis_depth = self.camera.project(skeleton.pelvis(frame.a_pose))
        model = body_depth(frame.a_pose, self.camera, self.a_stature)
        depth = np.where(np.isfinite(model), model, np.float32(pelvis_depth))
        return np.where(frame.silhouette, depth, np.float32(np.inf)).astype(np.float32)

    def process(self, frame: Frame) -> list[Frame]:
        image = frame.image
        if frame.b_pose is not None and np.isfinite(frame.b_pose).all():
            shadowed = soft_shadow(image, frame.b_pose, self.camera, self.stature)
            if frame.silhouette is not None:  # the real person stands in front of the floor shadow
                shadowed[frame.silhouette] = image[frame.silhouette]
            image, _, _ = render_body(shadowed, frame.b_pose, self.camera, self.colours, self.stature,
                                      depth_buffer=self._person_depth(frame))
        if self.overlay_skeleton and frame.a_pose is not None and np.isfinite(frame.a_pose).all():
            image = draw_skeleton(image, frame.a_pose, self.camera)
        frame.composite = image
        return [frame]


def draw_skeleton(image: np.ndarray, pose: np.ndarray, camera: Camera, colour=(60, 220, 60)) -> np.ndarray:
    """The 16 segments of ``pose`` (``(14, 3)`` world) drawn as lines on a copy of ``image``."""
    out = image.copy()
    uv, depth = camera.project(pose)
    for seg in skeleton.SEGMENTS:
        if depth[seg.start] > 0 and depth[seg.end] > 0:
            p, q = (tuple(int(round(v)) for v in uv[i]) for i in (seg.start, seg.end))
            cv2.line(out, p, q, colour, 1, cv2.LINE_AA)
    return out


class EncodeSink(Stage):
    """Writes the composited frames to ``friend.mp4`` (mp4v) and ``friend.webm`` (VP8)."""

    name = "encode"

    def __init__(self, out_dir: Path, fps: float, size: tuple[int, int]):
        self.writers = [video_io.VideoWriter(out_dir / "friend.mp4", fps, size),
                        video_io.VideoWriter(out_dir / "friend.webm", fps, size)]

    def process(self, frame: Frame) -> list[Frame]:
        for writer in self.writers:
            writer.write(frame.composite)
        return []

    def close(self) -> None:
        for writer in self.writers:
            writer.close()


# --- wiring ---------------------------------------------------------------------------------
def load_camera(path: str | None, size: tuple[int, int]) -> Camera:
    """The camera for the processing size: from a JSON file (rescaled), or the default."""
    if path is None:
        return Camera.default(*size)
    return Camera.load(path).scaled(*size)


def make_tracker(bundle, camera: Camera, options: PipelineOptions, fps: float | None = None, **overrides):
    """The annealed particle filter with the bundle's single-person PCA + HMM as its dynamics
    (in a child process when ``options.tracker_process``) for a video of ``fps`` frames per
    second (None: the bundle's own rate); ``overrides``: fields of its
    :class:`~pipeline.vision.tracker_settings.TrackerSettings` beyond what the options set (e.g. a fixed ``scale``)."""
    settings = replace(TrackerSettings(n_layers=options.layers, n_particles=options.particles,
                                       scale=None if options.estimate_size else 1.0,
                                       fps=bundle.fps if fps is None else fps, model_fps=bundle.fps), **overrides)
    tracker = ProcessTracker if options.tracker_process else AnnealedParticleFilter
    return tracker(bundle.pca_a, bundle.hmm, camera, bundle.stature or 1.75, settings, options.seed)


def _frames(video_path: Path, size: tuple[int, int], fps: float, max_frames: int | None) -> Iterator[Frame]:
    for index, original in enumerate(video_io.read_frames(video_path, max_frames=max_frames)):
        yield Frame(index=index, timestamp=index / fps, image=video_io.at_size(original, size), original=original)


def check_bundle(bundle) -> None:
    if tuple(bundle.joints) != skeleton.JOINTS:
        raise InputError("model", f"the pipeline tracks the canonical 14-vertex body; this model is for the joints {list(bundle.joints)}")


def _build(video_path: Path, bundle, out_dir: Path, options: PipelineOptions, stream: PoseStream | None):
    """The stages for one video (blocking set-up work, see :func:`run_pipeline`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    info = video_io.probe(video_path)
    size = video_io.processing_size(info.width, info.height, options.process_width)
    camera = load_camera(options.camera, size)
    subtractor = fit_background(video_path, size, background_frames=options.background_frames,
                                background_clip=options.background_clip, background_image=options.background_image)
    tracker = TrackerStage(make_tracker(bundle, camera, options, fps=info.fps))
    poses = PoseOutput(out_dir / "poses.msgpack", stream, tracked=lambda: tracker.frames_done)
    stages = [
        BackgroundStage(subtractor, FacingCue()),
        tracker,
        TrellisStage(bundle, options.lag, poses, smooth_frames=options.smooth_frames),
        RenderStage(camera, skeleton.height(bundle.b_poses), options.overlay_skeleton, a_stature=bundle.stature),
        EncodeSink(out_dir, info.fps, size),
    ]
    return info, size, stages, tracker, poses


async def run_pipeline(video_path: str | Path, bundle, out_dir: str | Path, options: PipelineOptions | None = None,
                       stream: PoseStream | None = None,
                       progress: Callable[[int, dict], None] | None = None) -> dict:
    """Run the whole pipeline on one video and write its outputs to ``out_dir``.

    Parameters
    ----------
    video_path : the input video (one person, static camera).
    bundle : a :class:`pipeline.models.bundle.ModelBundle` for the canonical 14-vertex body.
    out_dir : gets ``friend.mp4``, ``friend.webm``, ``poses.msgpack`` and ``summary.json``.
    stream : if given, every frame record is published to it as it is produced.
    progress : called after each finished frame with (frames done, per-stage figures).

    Returns the summary (also written to ``summary.json``): ``{"frames", "fps", "stages":
    {name: {"fps", "frames", ...}}, "lag_frames", "model", "smooth_frames", "smooth_lead" (the
    streamed person's smoothing window, frames before and after), ...}``. Cancelling the awaiting task
    stops every stage; the files written so far stay valid (the videos hold the frames done).
    """
    options = options or PipelineOptions()
    check_bundle(bundle)
    video_path, out_dir = Path(video_path), Path(out_dir)
    # Probing, learning the background (which may decode the whole video), building the
    # tracker and opening the encoders all block: they run on a worker thread.
    info, size, stages, tracker, poses = await asyncio.to_thread(_build, video_path, bundle, out_dir, options, stream)

    def on_stats(stats: dict[str, StageStats]) -> None:
        if progress is not None:
            progress(stats["encode"].frames, {n: st.as_dict() for n, st in stats.items()})

    started = time.perf_counter()
    # The queue into the trellis holds one frame, so the tracker is never more than the
    # trellis lag plus two frames ahead of the friend it publishes.
    queue_sizes = [QUEUE_SIZE, QUEUE_SIZE, 1, QUEUE_SIZE, QUEUE_SIZE]
    stats = await run_graph(_frames(video_path, size, info.fps, options.max_frames), stages, queue_size=queue_sizes,
                            on_stats=on_stats)
    elapsed = time.perf_counter() - started
    frames = stats["ingest"].frames
    summary = {
        "frames": frames,
        "fps": round(frames / elapsed, 2) if elapsed > 0 else 0.0,
        "stages": {n: st.as_dict() for n, st in stats.items()},
        "lag_frames": options.lag,
        "friend_delay_frames_max": poses.max_delay,
        "tracked_frames": tracker.tracked_frames,
        "mean_confidence": round(tracker.confidence_sum / max(1, frames), 3),
        "model": {"action": bundle.action, "joints": len(bundle.joints), "n_states": bundle.n_states},
        "video": {"name": video_path.name, "fps": info.fps, "width": info.width, "height": info.height},
        "video_fps": info.fps,
        "size": f"{size[0]}x{size[1]}",
        "layers": options.layers,
        "particles": options.particles,
        "smooth_frames": options.smooth_frames,
        "smooth_lead": min(options.lag, options.smooth_frames),
        "estimate_size": options.estimate_size,
        "seconds": round(elapsed, 3),
    }
    await asyncio.to_thread(_write_summary, out_dir, summary)
    return summary


def _write_summary(out_dir: Path, summary: dict) -> None:
    append_summary(out_dir / "poses.msgpack", summary)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def append_summary(path: Path, summary: dict) -> None:
    """End a pose stream file with its summary record."""
    with open(path, "ab") as f:
        f.write(pack({"type": "summary", **summary}))
