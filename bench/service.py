"""Benchmark of the service: uploads run 1, 2 and 4 at a time on one warm server, against the same
server running them one at a time.

1. Renders the demo-like video: ``vfriend render-actor --motion synth:handshake --size 320x240``.
2. Starts ``vfriend serve`` (a subprocess, fresh data dir, as many job workers as the largest
   level), waits for its built-in models and runs one job untimed (the warm-up).
3. For each level C of ``--concurrency`` (default ``1,2,4``): uploads the video ``--jobs``
   times with at most C jobs in flight (httpx), each with a WebSocket watching its stream
   from the moment its upload is answered, and waits for every summary.
   ``throughput_fps`` = all frames / wall time from the first upload to the last summary;
   ``throughput_ratio`` = that / the throughput at C = 1 (the baseline: the same warm server,
   the same jobs one at a time). Latency per frame = the client's receive time − the record's
   ``published_at`` (the server's clock when the pipeline published the frame; client and
   server share the clock on loopback): the hop from pipeline output to client, p50 / p95
   over every frame of the level.

Prints ONE JSON object. Usage: ``python bench/service.py [--jobs 4] [--concurrency 1,2,4] [--layers 10] [--particles 256]``.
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
    if (summary or {}).get("state") != "done":
        raise SystemExit(f"bench: job {job['id']} did not finish: {summary}")
    return {"id": job["id"], "frames": frames, "latencies": latencies}


async def _run_jobs(url: str, ws_base: str, video: bytes, jobs: int, in_flight: int, options: dict) -> dict:
    """``jobs`` uploads, at most ``in_flight`` of them running at once → throughput and latency figures."""
    slots = asyncio.Semaphore(in_flight)

    async def job(http):
        async with slots:
            return await _one_job(http, ws_base, video, options)

    async with httpx.AsyncClient(base_url=url, timeout=120) as http:
        started = time.perf_counter()
        results = await asyncio.gather(*(job(http) for _ in range(jobs)))
        wall = time.perf_counter() - started
    frames = sum(r["frames"] for r in results)
    latencies = np.array([x for r in results for x in r["latencies"]]) * 1000.0
    return {
        "concurrency": in_flight,
        "throughput_fps": round(frames / wall, 2),
        "wall_s": round(wall, 2),
        "frames": frames,
        "latency_ms_p50": round(float(np.percentile(latencies, 50)), 2),
        "latency_ms_p95": round(float(np.percentile(latencies, 95)), 2),
        "latency_ms_max": round(float(latencies.max()), 2),
        "latency_frames": int(latencies.size),
    }


def _concurrency_levels(text: str) -> list[int]:
    try:
        levels = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated job counts such as 1,2,4, got {text!r}") from None
    if not levels or min(levels) < 1 or levels[0] != 1:
        raise argparse.ArgumentTypeError(f"expected positive counts starting with the baseline 1, got {text!r}")
    return levels


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=4, help="uploads per concurrency level (default 4)")
    parser.add_argument("--concurrency", type=_concurrency_levels, default=[1, 2, 4],
                        help="jobs in flight at once, comma-separated, the first 1: the baseline (default 1,2,4)")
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
        video = (work / "clip" / "video.mp4").read_bytes()

        port = _free_port()
        url, ws_base = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
        log = open(work / "server.log", "wb")
        workers = max(args.concurrency)
        server = subprocess.Popen([*VFRIEND, "serve", "--port", str(port), "--data-dir", str(work / "data"),
                                   "--concurrency", str(workers)], cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
        _wait(lambda: _ready(url), 300, "the server and its built-in models")

        options = {"model": "synth-handshake", "layers": str(args.layers), "particles": str(args.particles), "lag": str(args.lag)}
        asyncio.run(_run_jobs(url, ws_base, video, 1, 1, options))  # warm-up: imports, model load, first-call costs
        levels = [asyncio.run(_run_jobs(url, ws_base, video, args.jobs, c, options)) for c in args.concurrency]
        baseline = levels[0]["throughput_fps"]
        for level in levels:
            level["throughput_ratio"] = round(level["throughput_fps"] / baseline, 3)
        print(json.dumps({
            "levels": levels,
            "baseline": "the same warm server, the same jobs one at a time (concurrency 1)",
            "jobs": args.jobs,
            "frames_per_job": levels[0]["frames"] // args.jobs,
            "server_workers": workers,
            "size": args.size,
            "layers": args.layers,
            "particles": args.particles,
            "lag": args.lag,
            "cpu_count": os.cpu_count(),
            "load_average_1min": round(os.getloadavg()[0], 2),
        }))
        return 0
    finally:
        if server is not None:
            server.terminate()
            try:
                server.wait(timeout=60)
            except subprocess.TimeoutExpired:
                server.kill()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
