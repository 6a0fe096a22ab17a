"""``vfriend track``, ``vfriend eval tracking`` and ``vfriend calibrate``: the tracker on its own.

- ``track``: background subtraction and the annealed particle filter over a video, as the
  pipeline runs them, writing ``POSES.npz`` (:meth:`pipeline.stream.offline.TrackedSequence.save`)
  and printing a one-line JSON summary, with ``facing``: the shares of the tracked frames in
  which the person faces away from the camera, toward it or sideways
  (:func:`pipeline.evaluation.metrics.facing_shares`).
- ``eval tracking``: renders a motion through the default camera onto a procedural room,
  tracks it and prints its 3D error against the rendered truth
  (:func:`pipeline.evaluation.tracking.evaluate_tracking`). Synthesised motion (``synth:ACTION``) is
  drawn with seed ``--seed`` + :data:`pipeline.mocap.sources.TEST_SEED_OFFSET`, so a model
  trained on ``--data synth:ACTION`` (seed 0) is tested on takes it did not see.
- ``calibrate``: the camera of a video from the silhouettes of the people in it
  (:func:`pipeline.vision.calibrate.calibrate_video`), written as ``camera.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.evaluation.metrics import facing_shares
from pipeline.evaluation.real import evaluate_real
from pipeline.evaluation.scenario import train_demo_model
from pipeline.evaluation.tracking import choose_motion, evaluate_tracking
from pipeline.mocap.sources import TEST_SEED_OFFSET
from pipeline.stream.offline import smooth_track, track_video, tracking_sheet
from pipeline.stream.stages import PipelineOptions
from pipeline.vision.calibrate import calibrate_video
from pipeline.vision.camera import Camera
from pipeline.vision.video import probe

from .bundles import load_pipeline_model
from .run import ProgressBar


def _check_output(path: str) -> Path:
    out = Path(path)
    if out.is_dir():
        raise InputError(out, "is a folder; expected a file name to write")
    if not out.parent.is_dir():
        raise InputError(out, f"the output folder {out.parent} does not exist")
    return out


def track(args) -> int:
    out = _check_output(args.out)
    sheet = _check_output(args.sheet) if args.sheet is not None else None
    if sheet is not None and sheet.suffix.lower() != ".png":
        raise InputError(sheet, "expected a .png file name for the contact sheet")
    if args.sheet_frames is not None and sheet is None:
        raise InputError("--sheet-frames", "needs --sheet PNG")
    if args.calibrate and args.camera is not None:
        raise InputError("--calibrate", "give either --camera or --calibrate, not both")
    info = probe(args.video)
    if args.sheet_frames is not None:
        last = min(info.frames, args.max_frames or info.frames) - 1
        outside = [f for f in args.sheet_frames if not 0 <= f <= last]
        if outside:
            raise InputError("--sheet-frames", f"frames {outside} are not among the frames tracked, 0 to {last}")
    bundle = load_pipeline_model(args.model)
    camera = Camera.load(args.camera) if args.camera is not None else None
    calibration = None
    if args.calibrate:
        camera, calibration = calibrate_video(args.video, stature=args.stature, background_frames=args.background_frames,
                                              background_clip=args.background_clip)
    options = PipelineOptions(layers=args.layers, particles=args.particles, seed=args.seed,
                              background_frames=args.background_frames, background_clip=args.background_clip,
                              max_frames=args.max_frames, estimate_size=args.estimate_size)
    bar = ProgressBar(min(info.frames, args.max_frames or info.frames))
    try:
        result = track_video(args.video, bundle, options, camera=camera, progress=lambda done: bar(done, {}))
    finally:
        bar.close()
    if args.smooth:
        result = smooth_track(result, args.smooth)
    result.save(out)
    summary = {**result.summary(), "facing": facing_shares(result.roots, result.headings, result.camera.position),
               "smooth_frames": args.smooth, "estimate_size": args.estimate_size, "out": str(out)}
    if sheet is not None:
        summary["sheet"] = _write_sheet(args.video, result, args.sheet_frames, sheet)
    if calibration is not None:
        summary["camera"] = {k: calibration[k] for k in ("height_m", "pitch_deg", "fov_deg")}
    print(json.dumps(summary))
    return 0


def _write_sheet(video: str, tracked, frames: list[int] | None, path: Path) -> str:
    """Draw the contact sheet (8 frames spread over the video unless ``frames`` are given)."""
    if frames is None:
        frames = np.linspace(0, tracked.frames - 1, min(8, tracked.frames)).round().astype(int).tolist()
    if not cv2.imwrite(str(path), tracking_sheet(video, tracked, frames)):
        raise InputError(path, "could not be written")
    return str(path)


def eval_tracking(args) -> int:

    width, height = args.size
    if width % 2 or height % 2:
        raise InputError("--size", f"width and height must be even (as for render-actor's video), got {width}x{height}")
    bundle = load_pipeline_model(args.model)
    motion, person = choose_motion(args.motion, person=args.person, take=args.take, fps=bundle.fps,
                                   synth_seed=args.seed + TEST_SEED_OFFSET)
    if args.smooth_lead is not None and args.smooth_lead > args.smooth:
        raise InputError("--smooth-lead", f"expected at most --smooth ({args.smooth}) frames, got {args.smooth_lead}")
    result = evaluate_tracking(bundle, motion, size=(width, height), layers=args.layers, particles=args.particles,
                               seed=args.seed, scale=None if args.estimate_size else 1.0,
                               smooth_frames=args.smooth, smooth_lead=args.smooth_lead)
    result.update(motion=" ".join(args.motion), person=person, take=args.take, model=str(args.model))
    print(json.dumps(result))
    return 0


def eval_real(args) -> int:
    """Track every labelled real clip of a folder and print how often the facing is right, raised
    hands are followed and frames are tracked (:mod:`pipeline.evaluation.real`)."""
    bundle = load_pipeline_model(args.model) if args.model is not None else train_demo_model("handshake")
    options = PipelineOptions(layers=args.layers, particles=args.particles, seed=args.seed)
    report = evaluate_real(args.folder, bundle, subjects=args.subjects, options=options, work_dir=args.work_dir)
    report["parameters"] = {"folder": str(args.folder), "model": args.model or "synth:handshake (trained)",
                            "layers": args.layers, "particles": args.particles, "seed": args.seed}
    print(json.dumps(report))
    return 0


def calibrate(args) -> int:
    out = _check_output(args.out)
    camera, report = calibrate_video(args.video, stature=args.stature, background_frames=args.background_frames,
                                     background_clip=args.background_clip, max_frames=args.max_frames)
    camera.save(out)
    print(json.dumps({**report, "out": str(out)}))
    return 0
