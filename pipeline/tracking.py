"""Tracking as a job: a video (or rendered motion) in, one 3D pose per frame out, and how good it is.

The shared harness of ``vfriend track``, ``vfriend eval tracking``, their tests and benchmarks:

- :func:`track_silhouettes` runs an :class:`~pipeline.vision.apf.AnnealedParticleFilter` over
  binary silhouettes and gathers its results into a :class:`TrackedSequence` (poses, roots,
  headings, states, confidences, and the tracker's own time);
- :func:`track_video` does the whole job for a video file: the processing size, camera,
  background model and tracker exactly as the streaming pipeline (:mod:`pipeline.stages`)
  builds them, then background subtraction and the tracker frame by frame;
- :func:`choose_motion` picks the motion to render from any data source (as
  ``vfriend render-actor`` does), at the model's frame rate, with synthesised takes of a
  held-out seed;
- :func:`render_for_tracking` renders a motion through the default camera onto a procedural
  room, centred on the floor in front of the camera, together with a clip of the empty room
  through the same sensor to learn the background from;
- :func:`evaluate_tracking` renders, subtracts the background, tracks, and measures the
  tracked poses against the rendered truth (:mod:`pipeline.evaluate`).
- :func:`smooth_track` re-fits a track's root and heading by local straight lines (offline,
  or with a fixed lead of later frames), keeping its body-frame poses.

Units: metres, world frame y up, floor y = 0; errors reported in millimetres say so.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import evaluate, skeleton
from .errors import InputError
from .motion import Interaction, Motion
from .npzfile import read_npz
from .vision.camera import Camera

#: Synthesised test takes use the training seed plus this, so they are takes the model did not see
#: (the same offset as ``vfriend eval generation``).
TEST_SEED_OFFSET = 1000

#: Frames of the empty room rendered through the sensor for the background model of an evaluation.
BACKGROUND_FRAMES = 30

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
                      progress: Callable[[int], None] | None = None) -> TrackedSequence:
    """Run ``tracker`` (an :class:`AnnealedParticleFilter`) over ``(H, W)`` bool silhouettes.

    Only the tracker's ``step`` is timed (``seconds``), so the silhouettes may be produced
    lazily (decoded and background-subtracted as they are consumed). ``progress`` is called
    with the number of frames done.
    """
    results, seconds = [], 0.0
    for silhouette in silhouettes:
        started = time.perf_counter()
        results.append(tracker.step(silhouette))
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
    options : :class:`pipeline.stages.PipelineOptions`: ``camera`` (a JSON path), ``layers``,
        ``particles``, ``seed``, ``process_width``, ``max_frames`` and the background source
        (``background_frames``, ``background_clip``, ``background_image``; none of them: the
        empty scene found automatically in frames sampled across the video, see
        :func:`pipeline.stages.fit_background`).
    camera : a :class:`Camera` to use instead of ``options.camera`` (rescaled to the
        processing size).

    Returns the :class:`TrackedSequence`, its camera at the video's own size (the tracker works
    at the processing size, ``options.process_width`` wide; poses are world metres either way).
    """
    from . import stages
    from .vision import video as video_io

    options = options or stages.PipelineOptions()
    stages.check_bundle(bundle)
    video_path = Path(video_path)
    info = video_io.probe(video_path)
    size = stages.processing_size(info.width, info.height, options.process_width)
    camera = camera.scaled(*size) if camera is not None else stages.load_camera(options.camera, size)
    subtractor = stages.fit_background(video_path, size, options)
    tracker = _tracker(bundle, camera, options)
    frames = video_io.read_frames(video_path, max_frames=options.max_frames, size=size)
    result = track_silhouettes(tracker, (subtractor.apply(f) for f in frames), info.fps, progress)
    result.camera = camera.scaled(info.width, info.height)
    return result


def smooth_track(tracked: TrackedSequence, half_window: int = 12, lead: int | None = None) -> TrackedSequence:
    """The track with its floor position and heading smoothed by local straight lines over the
    tracked frames from ``half_window`` before each to ``lead`` after it (None: ``half_window``,
    offline), body-frame poses, states and confidences kept (:mod:`pipeline.smoothing`).

    Returns a new :class:`TrackedSequence` (``half_window`` 0: a copy).
    """
    from .models import features
    from .smoothing import check_window, smooth_poses

    lead = check_window(half_window, lead)
    ok = tracked.tracked
    poses, roots, headings = tracked.poses.copy(), tracked.roots.copy(), tracked.headings.copy()
    if half_window > 0 and ok.any():
        poses[ok] = smooth_poses(tracked.poses[ok], np.flatnonzero(ok), half_window, lead)
        _, roots[ok], headings[ok] = features.to_body_frame(poses[ok])
    return TrackedSequence(poses, roots, headings, tracked.states.copy(), tracked.confidences.copy(),
                           tracked.fps, tracked.camera, tracked.seconds)


def _tracker(bundle, camera: Camera, options, **overrides):
    """The pipeline's tracker (:func:`pipeline.stages.make_tracker`), in this process: frames
    are tracked one after another here, so a child process would only add its messaging."""
    from dataclasses import replace

    from .stages import make_tracker

    return make_tracker(bundle, camera, replace(options, tracker_process=False), **overrides)


# --- evaluation on rendered motion ---------------------------------------------------------

def choose_motion(paths: list[str], person: str | None = None, take: int = 0, fps: float = 30.0,
                  synth_seed: int | None = None) -> tuple[Motion, str]:
    """The motion of one person in one take of the data at ``paths``, and which person it is.

    paths : a BVH file, a BVH pair, a native ``.npz`` interaction file or ``synth:ACTION``
        (see :mod:`pipeline.mocap.sources`).
    person : ``"A"`` or ``"B"``; None picks B for a BVH pair (the partner, whom a model
        trained on the pair's person A has not seen) and A otherwise.
    take : which take of a multi-take source.
    fps : the frame rate to resample to (the tracker's model's).
    synth_seed : seed of ``synth:ACTION`` takes (None: the sources' default, seed 0, which
        is the training data of ``vfriend train --data synth:ACTION``).

    Returns ``(motion, person)``; the motion has the canonical 14 joints, else InputError.
    """
    from .mocap.sources import SYNTH_PREFIX, load_clips

    paths = [str(p) for p in paths]
    source = " ".join(paths)
    if take < 0:
        raise InputError("--take", f"expected a take number ≥ 0, got {take}")
    if len(paths) == 1 and paths[0].startswith(SYNTH_PREFIX) and synth_seed is not None:
        from .mocap.synth import synthesize

        clips = synthesize(paths[0][len(SYNTH_PREFIX):], takes=take + 1, seed=synth_seed, fps=fps)
    else:
        clips = load_clips(paths, fps=fps)
    if take >= len(clips):
        raise InputError(source, f"no take {take}: the data holds {len(clips)} take(s), numbered 0 to {len(clips) - 1}")
    clip = clips[take]
    is_pair = len(paths) == 2 and all(p.lower().endswith(".bvh") for p in paths)
    if person is None:
        person = "B" if is_pair else "A"
    if isinstance(clip, Interaction):
        motion = clip.a if person == "A" else clip.b
    elif person == "B":
        raise InputError(source, "holds one person's motion; there is no person B (use --person A, or give a BVH pair)")
    else:
        motion = clip
    if motion.joints != skeleton.JOINTS:
        raise InputError(source, f"person {person} has {len(motion.joints)} joints ({', '.join(motion.joints)}); "
                                 f"rendering a body needs the {skeleton.N_JOINTS} canonical joints with legs "
                                 "(an upper-body-only motion such as the 8-joint two-person text data cannot be rendered)")
    return motion, person


@dataclass
class RenderedTake:
    """A motion rendered for tracking, with what the tracker may know and what it must not.

    Attributes
    ----------
    frames : ``(T, H, W, 3)`` uint8 BGR, the person in the room (shadow, lighting drift, noise).
    masks : ``(T, H, W)`` bool true foreground (for scoring the background subtraction only).
    poses : ``(T, 14, 3)`` the rendered poses (the truth), world metres.
    background_frames : ``(N, H, W, 3)`` uint8 the empty room through the same sensor, at the
        times just before the clip (as a camera recording the empty room first would).
    camera : the camera.
    fps : frames per second.
    offset : ``(3,)`` the shift that brought the source motion in front of the camera.
    """

    frames: np.ndarray
    masks: np.ndarray
    poses: np.ndarray
    background_frames: np.ndarray
    camera: Camera
    fps: float
    offset: np.ndarray


def render_for_tracking(motion: Motion, size: tuple[int, int] = (320, 240), seed: int = 0,
                        camera: Camera | None = None) -> RenderedTake:
    """Render ``motion`` centred on the floor in front of the camera onto a procedural room.

    ``camera`` defaults to :meth:`Camera.default` of ``size``; ``seed`` seeds the room and the
    sensor noise. As ``vfriend render-actor`` does (:func:`render.centre_on_floor`,
    :func:`scene.procedural_room`), plus :data:`BACKGROUND_FRAMES` frames of the empty room.
    """
    from .vision import render
    from .vision.scene import apply_sensor_effects, procedural_room

    camera = camera if camera is not None else Camera.default(*size)
    positions, offset = render.centre_on_floor(motion.positions)
    background = procedural_room(camera, seed=seed)
    clip = render.render_actor(positions, camera, background, seed=seed, fps=motion.fps)
    rng = np.random.default_rng(seed + 1)
    empty = np.stack([apply_sensor_effects(background, -(i + 1) / motion.fps, rng) for i in range(BACKGROUND_FRAMES)])
    return RenderedTake(clip.frames, clip.masks, clip.poses, empty, camera, motion.fps, offset)


def tracking_errors(tracked: np.ndarray, truth: np.ndarray) -> dict:
    """Errors of tracked poses against the truth, over the frames where someone was tracked.

    ``tracked``, ``truth``: ``(T, 14, 3)`` world metres (``tracked`` NaN where no one).
    Returns ``{"mpjpe_mm", "root_error_mm", "pck_150mm", "tracked_frames"}``: mean per-joint
    error; mean error of the pelvis's floor position ``(x, z)``; fraction of joints within
    150 mm. A frame with no estimate where the truth has a person counts in
    ``tracked_frames`` only; the errors are NaN when no frame was tracked.
    """
    tracked, truth = np.asarray(tracked, float), np.asarray(truth, float)
    if tracked.shape != truth.shape:
        raise InputError("tracked", f"expected the truth's shape {truth.shape}, got {tracked.shape}")
    ok = np.isfinite(tracked).all(axis=(1, 2))
    if not ok.any():
        return {"mpjpe_mm": float("nan"), "root_error_mm": float("nan"), "pck_150mm": float("nan"), "tracked_frames": 0}
    p, t = tracked[ok], truth[ok]
    root_error = np.linalg.norm((skeleton.pelvis(p) - skeleton.pelvis(t))[:, [0, 2]], axis=-1).mean()
    return {"mpjpe_mm": 1000 * evaluate.mpjpe(p, t), "root_error_mm": 1000 * float(root_error),
            "pck_150mm": evaluate.pck(p, t, 0.150), "tracked_frames": int(ok.sum())}


def evaluate_tracking(bundle, motion: Motion, size: tuple[int, int] = (320, 240), layers: int = 10,
                      particles: int = 256, seed: int = 0, skip_s: float = 1.0, scale: float | None = 1.0,
                      smooth_frames: int = 0, smooth_lead: int | None = None) -> dict:
    """Render ``motion``, subtract the background, track it with ``bundle``'s dynamics, measure.

    Parameters
    ----------
    bundle : the model (its single-person PCA + HMM drive the tracker; its stature sizes the
        cones, as in the pipeline).
    motion : the person to render, canonical joints, at ``bundle.fps`` (see :func:`choose_motion`).
    size : the video's ``(width, height)``.
    layers, particles : the tracker's annealing layers and particles.
    seed : seeds the rendering (room, sensor noise) and the tracker.
    skip_s : ``mpjpe_mm_after_init`` leaves out this many seconds at the start (the tracker's
        initialisation from one silhouette).
    scale : the tracker's ``scale`` (:class:`~pipeline.vision.apf.TrackerSettings`):
        1 (the pipeline's default) tracks the model's size, None estimates the person's.
    smooth_frames : 0 (the default) measures the tracker's own, online output; more smooths
        its root and heading over that many frames before each (:func:`smooth_track`) and
        measures that.
    smooth_lead : how many frames after each the smoothing uses (None: ``smooth_frames``,
        offline; fewer: what a streaming pipeline could give that many frames late).

    Returns a JSON-ready dict: ``frames``, ``mpjpe_mm``, ``root_error_mm``, ``pck_150mm``,
    ``fps`` (tracker frames per second, the tracker alone), ``layers``, ``particles``, and
    ``mpjpe_mm_after_init``, ``tracked_frames``, ``mean_confidence``, ``silhouette_f1`` (the
    background subtraction against the true masks), ``size``, ``stature`` (rendered, metres)
    and ``model_stature`` (the tracker's, metres), ``mode`` (``"online"``; or
    ``"offline-smoothed"`` or ``"fixed-lag-smoothed"``, with ``smooth_frames``,
    ``smooth_lead`` and the unsmoothed ``mpjpe_mm_online``),
    ``scale`` (the tracker's person size at the end: 1 unless estimated).
    """
    from .stages import PipelineOptions, check_bundle
    from .vision.background import make_subtractor, mask_scores

    check_bundle(bundle)
    if scale is not None and not scale > 0:
        raise InputError("scale", f"expected a positive factor or None (estimate it), got {scale!r}")
    if smooth_frames < 0:
        raise InputError("smooth_frames", f"expected a number of frames >= 0, got {smooth_frames}")
    if abs(motion.fps - bundle.fps) > 1e-6:
        raise InputError(motion.name or "motion", f"is at {motion.fps} fps but the model runs at {bundle.fps} fps")
    take = render_for_tracking(motion, size, seed)
    subtractor = make_subtractor("horprasert").fit(take.background_frames)
    silhouettes = [subtractor.apply(f) for f in take.frames]
    tracker = _tracker(bundle, take.camera, PipelineOptions(layers=layers, particles=particles, seed=seed), scale=scale)
    result = track_silhouettes(tracker, silhouettes, motion.fps)
    extra = {"mode": "online"}
    if smooth_frames:
        online = tracking_errors(result.poses, take.poses)
        lead = smooth_frames if smooth_lead is None else int(smooth_lead)
        result = smooth_track(result, smooth_frames, lead)
        extra = {"mode": "offline-smoothed" if lead == smooth_frames else "fixed-lag-smoothed",
                 "smooth_frames": int(smooth_frames), "smooth_lead": lead,
                 "mpjpe_mm_online": _round(online["mpjpe_mm"], 1)}
    errors = tracking_errors(result.poses, take.poses)
    skip = min(int(round(skip_s * motion.fps)), max(0, result.frames - 1))
    after = tracking_errors(result.poses[skip:], take.poses[skip:])
    f1 = float(np.mean([mask_scores(s, m)["f1"] for s, m in zip(silhouettes, take.masks)]))
    summary = result.summary()
    return {
        "frames": result.frames,
        "mpjpe_mm": _round(errors["mpjpe_mm"], 1),
        "root_error_mm": _round(errors["root_error_mm"], 1),
        "pck_150mm": _round(errors["pck_150mm"], 3),
        "fps": summary["tracker_fps"],
        "layers": int(layers),
        "particles": int(particles),
        "mpjpe_mm_after_init": _round(after["mpjpe_mm"], 1),
        "tracked_frames": errors["tracked_frames"],
        "mean_confidence": summary["mean_confidence"],
        "silhouette_f1": round(f1, 3),
        "size": f"{size[0]}x{size[1]}",
        "stature": round(skeleton.height(take.poses), 3),
        "model_stature": round(float(tracker.stature), 3),
        "scale": round(float(tracker.current_scale), 3),
        **extra,
    }


def _round(value: float, digits: int) -> float | None:
    """``value`` rounded, or None (JSON null) when it is NaN."""
    return None if not np.isfinite(value) else round(float(value), digits)


# --- pictures -------------------------------------------------------------------------------

def tracking_sheet(video_path: str | Path, tracked: TrackedSequence, indices, columns: int = 4,
                   width: int = 384, colour=(60, 220, 60)) -> np.ndarray:
    """A contact sheet of tracked poses drawn over their frames: ``(rows · h, columns · width, 3)`` uint8 BGR.

    ``indices``: the frame numbers to show (in order). Each panel is the frame resized to
    ``width`` pixels wide with the pose's 16 segments (:func:`pipeline.stages.draw_skeleton`,
    through ``tracked.camera`` rescaled to the panel) and the frame number and confidence
    written in its corner; a frame where no one was tracked shows no skeleton.
    """
    import cv2

    from .stages import draw_skeleton
    from .vision import video as video_io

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
                big = draw_skeleton(big, tracked.poses[i], camera.scaled(2 * width, 2 * height), colour)
                big = draw_skeleton(big, tracked.poses[i] + [0.004, 0.0, 0.0], camera.scaled(2 * width, 2 * height), colour)
                panel = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA)
            text = f"{i}  conf {tracked.confidences[i]:.2f}" if tracked.tracked[i] else f"{i}  nobody"
            cv2.putText(panel, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(panel, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
            panels[i] = panel
    blank = np.zeros((height, width, 3), np.uint8)
    tiles = [panels.get(i, blank) for i in indices]
    tiles += [blank] * (-len(tiles) % columns)
    return np.vstack([np.hstack(tiles[r:r + columns]) for r in range(0, len(tiles), columns)])
