"""End-to-end speed of the streaming pipeline against the same stages run one after another.

On the demo scenario (a rendered held-out handshake take, 320×240, the tracker at 10 layers ×
256 particles): frames per second of the queue graph (stages overlapping on worker threads),
per stage (the tracker in its own process), and of the same stages applied to each frame in
turn with no overlap (the tracker in the same process). Prints one JSON object.

    .venv/bin/python bench/pipeline.py [--frames N] [--layers L] [--particles P]
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

# The repository first: this very file is named pipeline.py and would shadow the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.evaluation.scenario import render_scenario, train_demo_model  # noqa: E402
from pipeline.stream.graph import run_sequential  # noqa: E402
from pipeline.stream.stages import PipelineOptions, _build, _frames, run_pipeline  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--action", default="handshake")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--layers", type=int, default=10)
    parser.add_argument("--particles", type=int, default=256)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        bundle = train_demo_model(args.action)
        scenario = render_scenario(args.action, folder / "scenario", frames=args.frames)
        options = PipelineOptions(camera=str(scenario.camera), background_clip=str(scenario.background_clip),
                                  layers=args.layers, particles=args.particles)

        summary = asyncio.run(run_pipeline(scenario.video, bundle, folder / "graph", options))

        # The baseline: the same stages, the tracker in this process, each frame through all in turn.
        sequential = dataclasses.replace(options, tracker_process=False)
        info, size, stages, _, _ = _build(scenario.video, bundle, folder / "sequential", sequential, None)
        frames = list(_frames(scenario.video, size, info.fps, None))  # decoded up front; decoding is timed below
        t0 = time.perf_counter()
        list(_frames(scenario.video, size, info.fps, None))
        decode_s = time.perf_counter() - t0
        sequential_s = run_sequential(iter(frames), stages) + decode_s

    print(json.dumps({
        "fps": summary["fps"],
        "sequential_fps": round(len(frames) / sequential_s, 2),
        "speedup": round(summary["fps"] * sequential_s / len(frames), 2),
        "frames": summary["frames"],
        "size": summary["size"],
        "layers": args.layers,
        "particles": args.particles,
        "lag_frames": summary["lag_frames"],
        "friend_delay_frames_max": summary["friend_delay_frames_max"],
        "stages": {name: {"fps": s["fps"], "busy_fps": s["busy_fps"]} for name, s in summary["stages"].items()},
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }))


if __name__ == "__main__":
    main()
