"""``vfriend run`` (the pipeline on a video) and ``vfriend demo`` (the main job on the built-in synthesiser)."""

from __future__ import annotations

import asyncio
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.evaluation import metrics
from pipeline.evaluation.scenario import render_scenario, train_demo_model
from pipeline.mocap.sources import TRAIN_SEED
from pipeline.stream.posestream import read_pose_stream
from pipeline.stream.stages import PipelineOptions, run_pipeline
from pipeline.vision.video import probe

from .bundles import load_pipeline_model


class ProgressBar:
    """A one-line progress bar on stderr, drawn only on a terminal."""

    def __init__(self, total: int | None, label: str = "frames"):
        self.total, self.label = total, label
        self.enabled = sys.stderr.isatty()
        self.started = time.perf_counter()
        self.last = 0.0

    def __call__(self, done: int, stages: dict) -> None:
        now = time.perf_counter()
        if not self.enabled or now - self.last < 0.2:
            return
        self.last = now
        fps = done / max(now - self.started, 1e-9)
        if self.total:
            filled = int(30 * min(1.0, done / self.total))
            bar = "#" * filled + "." * (30 - filled)
            sys.stderr.write(f"\r[{bar}] {done}/{self.total} {self.label}  {fps:5.1f} fps")
        else:
            sys.stderr.write(f"\r{done} {self.label}  {fps:5.1f} fps")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def _output_folder(path: str) -> tuple[Path, Path | None]:
    """``(folder, made)``: the ``--out`` folder, made if missing, and the outermost folder this
    made (None: it existed); InputError naming it when it is a file or cannot be made."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise InputError("--out", f"{out} is a file; expected a folder for the outputs")
    missing = [folder for folder in (out, *out.parents) if not folder.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError("--out", f"{out} cannot be created: {exc.strerror}") from None
    return out, (missing[-1] if missing else None)


def run(args) -> int:
    bundle = load_pipeline_model(args.model)
    info = probe(args.video)
    out, made = _output_folder(args.out)
    options = PipelineOptions(lag=args.lag, layers=args.layers, particles=args.particles, camera=args.camera,
                              background_frames=args.background_frames, background_clip=args.background_clip,
                              max_frames=args.max_frames, overlay_skeleton=args.overlay_skeleton,
                              smooth_frames=args.smooth, estimate_size=args.estimate_size, seed=args.seed)
    bar = ProgressBar(min(info.frames, args.max_frames or info.frames))
    try:
        summary = asyncio.run(run_pipeline(args.video, bundle, out, options, progress=bar))
    except BaseException:
        if made is not None and not any(p.is_file() for p in made.rglob("*")):
            shutil.rmtree(made)  # a run that failed before writing anything leaves no empty folders behind
        raise
    finally:
        bar.close()
    summary["model"]["file"] = str(args.model)
    Path(args.out, "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps({"frames": summary["frames"], "fps": summary["fps"], "out": str(args.out)}))
    return 0


def demo(args) -> int:
    """Synthesise four takes, train, render a held-out take of person A, run the pipeline, measure."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    say = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731

    say(f"1/4 synthesising 4 {args.action} takes and training the model ...")
    bundle = train_demo_model(args.action, seed=TRAIN_SEED)
    bundle.save(out / "model.npz")
    trained_s = time.perf_counter() - started

    say("2/4 rendering a held-out take of person A as a video ...")
    scenario = render_scenario(args.action, out)
    test = scenario.take

    say("3/4 running the pipeline: background subtraction → tracker → trellis → renderer ...")
    options = PipelineOptions(camera=str(scenario.camera), background_clip=str(scenario.background_clip), seed=args.seed)
    bar = ProgressBar(test.frames)
    try:
        summary = asyncio.run(run_pipeline(scenario.video, bundle, out, options, progress=bar))
    finally:
        bar.close()

    say("4/4 measuring against the truth ...")
    records, _ = read_pose_stream(out / "poses.msgpack")
    tracked = [r for r in records if r["a_pose"] is not None]
    friends = [r for r in records if r["b_pose"] is not None]
    if not tracked or not friends:
        raise InputError(out / "poses.msgpack", "the pipeline tracked no one in the demo video")
    a_idx = [r["frame"] for r in tracked]
    b_idx = [r["frame"] for r in friends]
    quality = {
        "tracking_mpjpe_mm": round(1000 * metrics.mpjpe(np.array([r["a_pose"] for r in tracked]), test.a.positions[a_idx]), 1),
        "friend_mpjpe_mm": round(1000 * metrics.mpjpe(np.array([r["b_pose"] for r in friends]), test.b.positions[b_idx]), 1),
        "friend_from_true_a_mpjpe_mm": round(1000 * metrics.mpjpe(bundle.generate(test.a.positions), test.b.positions), 1),
        "tracked_fraction": round(len(tracked) / len(records), 3),
    }
    summary.update(
        action=args.action, tracker_seed=args.seed, quality=quality, train_seconds=round(trained_s, 1),
        total_seconds=round(time.perf_counter() - started, 1),
        outputs={name: str(out / name) for name in ("friend.mp4", "friend.webm", "poses.msgpack", "input.mp4", "model.npz", "summary.json")},
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"Demo done in {summary['total_seconds']} s: {summary['frames']} frames at {summary['fps']} fps "
          f"(tracking error {quality['tracking_mpjpe_mm']} mm, friend error {quality['friend_mpjpe_mm']} mm; "
          f"friend from the true person A {quality['friend_from_true_a_mpjpe_mm']} mm).")
    print(f"Outputs in {out.resolve()}:")
    for name in ("friend.webm", "friend.mp4", "poses.msgpack", "summary.json", "input.mp4", "model.npz"):
        print(f"  {out / name}")
    return 0
