"""Benchmark of the service: concurrent uploads against the same jobs run one after another.

1. Renders the demo-like video: ``vfriend render-actor --motion synth:handshake --size 320x240``.
2. Starts ``vfriend serve`` (a subprocess, fresh data dir, ``--concurrency C``) and waits for
   its built-in models.
3. Uploads the video ``--jobs`` times at once (httpx), each with a WebSocket watching its
   stream from the moment its upload is answered, and waits for every summary.
   ``throughput_fps`` = all frames / wall time from the first upload to the last summary.
   Latency per frame = the client's receive time − the record's ``published_at`` (the
   server's clock when the pipeline published the frame; client and server share the clock
   on loopback): the hop from pipeline output to client, p50 / p95 over every frame.
4. Runs the same jobs through ``vfriend run`` (same model file, same tracker settings), one
   after another, each a fresh process: ``sequential_fps`` = all frames / their total wall
   time; ``sequential_pipeline_fps`` counts the pipeline's own seconds only (no process start).

Prints ONE JSON object. Usage: ``python bench/service.py [--jobs 4] [--layers 10] [--particles 256]``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import msgpack
import numpy as np
import websockets

REPO = Path(__file__).resolve().parents[1]
VFRIEND = [sys.executable, "-m", "service.cli"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(check, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            raise SystemExit(f"bench: timed out waiting for {what}")
        time.sleep(0.2)


def _ready(url: str) -> bool:
    try:
        return httpx.get(f"{url}/readyz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


async def _one_job(http: httpx.AsyncClient, ws_base: str, video: bytes, options: dict) -> dict:
    response = await http.post("/v1/jobs", data=options, files={"video": ("input.mp4", video, "video/mp4")})
    response.raise_for_status()
    job = response.json()
    latencies, frames, summary = [], 0, None
    async with websockets.connect(ws_base + job["stream_url"], max_size=2**24) as ws:
        async for message in ws:
            received = time.time()
            record = msgpack.unpackb(message, raw=False)
            if record["type"] == "summary":
                summary = record
                break
            frames += 1
            if "published_at" in record:
                latencies.append(received - record["published_at"])
    return {"id": job["id"], "frames": frames, "latencies": latencies, "summary": summary}


async def _concurrent(url: str, ws_base: str, video: bytes, jobs: int, options: dict) -> tuple[float, list[dict]]:
    async with httpx.AsyncClient(base_url=url, timeout=120) as http:
        started = time.perf_counter()
        results = await asyncio.gather(*(_one_job(http, ws_base, video, options) for _ in range(jobs)))
        return time.perf_counter() - started, results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=4)
    parser.add_argument("--concurrency", type=int, default=os.cpu_count() or 1,
                        help="the server's job workers (default: one per CPU core)")
    parser.add_argument("--layers", type=int, default=10)
    parser.add_argument("--particles", type=int, default=256)
    parser.add_argument("--lag", type=int, default=10)
    parser.add_argument("--size", default="320x240")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="vfriend-bench-service-"))
    server = None
    try:
        subprocess.run([*VFRIEND, "render-actor", "--motion", "synth:handshake", "--size", args.size, "--out", str(work / "clip")],
                       cwd=REPO, check=True, capture_output=True)
        video_path = work / "clip" / "video.mp4"
        video = video_path.read_bytes()

        port = _free_port()
        url, ws_base = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
        log = open(work / "server.log", "wb")
        server = subprocess.Popen([*VFRIEND, "serve", "--port", str(port), "--data-dir", str(work / "data"),
                                   "--concurrency", str(args.concurrency)], cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
        _wait(lambda: _ready(url), 300, "the server and its built-in models")

        options = {"model": "synth-handshake", "layers": str(args.layers), "particles": str(args.particles), "lag": str(args.lag)}
        wall, results = asyncio.run(_concurrent(url, ws_base, video, args.jobs, options))
        frames = sum(r["frames"] for r in results)
        bad = [r for r in results if (r["summary"] or {}).get("state") != "done"]
        if bad:
            raise SystemExit(f"bench: jobs did not finish: {[r['summary'] for r in bad]}")
        latencies = np.array([x for r in results for x in r["latencies"]]) * 1000.0
        model = work / "model.npz"
        shutil.copy2(work / "data" / "models" / "synth-handshake.npz", model)
        server.terminate()
        server.wait(timeout=60)
        server = None

        sequential_wall, pipeline_seconds, sequential_frames = 0.0, 0.0, 0
        for i in range(args.jobs):
            out = work / f"run-{i}"
            t0 = time.perf_counter()
            subprocess.run([*VFRIEND, "run", str(video_path), "--model", str(model), "--lag", str(args.lag),
                            "--layers", str(args.layers), "--particles", str(args.particles), "--out", str(out)],
                           cwd=REPO, check=True, capture_output=True)
            sequential_wall += time.perf_counter() - t0
            summary = json.loads((out / "summary.json").read_text())
            pipeline_seconds += summary["seconds"]
            sequential_frames += summary["frames"]

        throughput = frames / wall
        sequential = sequential_frames / sequential_wall
        print(json.dumps({
            "jobs": args.jobs,
            "frames": frames,
            "throughput_fps": round(throughput, 2),
            "sequential_fps": round(sequential, 2),
            "sequential_pipeline_fps": round(sequential_frames / pipeline_seconds, 2),
            "throughput_ratio": round(throughput / sequential, 3),
            "latency_ms_p50": round(float(np.percentile(latencies, 50)), 2),
            "latency_ms_p95": round(float(np.percentile(latencies, 95)), 2),
            "latency_ms_max": round(float(latencies.max()), 2),
            "latency_frames": int(latencies.size),
            "wall_s": round(wall, 2),
            "sequential_wall_s": round(sequential_wall, 2),
            "frames_per_job": frames // args.jobs,
            "size": args.size,
            "layers": args.layers,
            "particles": args.particles,
            "lag": args.lag,
            "concurrency": args.concurrency,
            "cpu_count": os.cpu_count(),
        }))
        return 0
    finally:
        if server is not None:
            server.kill()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
