"""Tracking measured: rendered motion with known poses in, the tracker's error out.

The harness of ``vfriend eval tracking``, its tests and benchmarks:

- :func:`choose_motion` picks the motion to render from any data source (as
  ``vfriend render-actor`` does), at the model's frame rate, with synthesised takes of a
  held-out seed;
- :func:`render_for_tracking` renders a motion through the default camera onto a procedural
  room, centred on the floor in front of the camera, together with a clip of the empty room
  through the same sensor to learn the background from;
- :func:`evaluate_tracking` renders, subtracts the background, tracks
  (:func:`pipeline.stream.offline.track_silhouettes`), and measures the tracked poses against the
  rendered truth (:mod:`pipeline.evaluation.metrics`).

Units: metres, world frame y up, floor y = 0; errors reported in millimetres say so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import skeleton
from ..errors import InputError
from ..mocap.sources import SYNTH_PREFIX, load_clips
from ..mocap.synth import synthesize
from ..motion import Interaction, Motion
from ..stream.offline import in_process_tracker, smooth_track, track_silhouettes
from ..stream.stages import PipelineOptions, check_bundle
from ..vision import render
from ..vision.background import make_subtractor
from ..vision.camera import Camera
from ..vision.scene import empty_room_frames, procedural_room
from . import metrics
from .masks import mask_scores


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
    paths = [str(p) for p in paths]
    source = " ".join(paths)
    if take < 0:
        raise InputError("--take", f"expected a take number ≥ 0, got {take}")
    if len(paths) == 1 and paths[0].startswith(SYNTH_PREFIX) and synth_seed is not None:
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
    :func:`scene.procedural_room`), plus :func:`~pipeline.vision.scene.empty_room_frames`.
    """
    camera = camera if camera is not None else Camera.default(*size)
    positions, offset = render.centre_on_floor(motion.positions)
    background = procedural_room(camera, seed=seed)
    clip = render.render_actor(positions, camera, background, seed=seed, fps=motion.fps)
    rng = np.random.default_rng(seed + 1)
    empty = empty_room_frames(background, motion.fps, rng)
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
    return {"mpjpe_mm": 1000 * metrics.mpjpe(p, t), "root_error_mm": 1000 * float(root_error),
            "pck_150mm": metrics.pck(p, t, 0.150), "tracked_frames": int(ok.sum())}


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
    scale : the tracker's ``scale`` (:class:`~pipeline.vision.tracker_settings.TrackerSettings`):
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
    tracker = in_process_tracker(bundle, take.camera, PipelineOptions(layers=layers, particles=particles, seed=seed), scale=scale)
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


