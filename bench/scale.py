"""Benchmark of the distributed service: the same batch of jobs with one and with two workers on
one Redis, and the pose-stream rates one Redis sustains.

1. Renders the demo-like video (``vfriend render-actor --motion synth:handshake --size 320x240``).
2. Starts its own ``redis-server`` (free loopback port, temporary dir, ``--appendonly yes``) and one
   API replica (``vfriend serve --redis URL --workers 0``), and waits for its built-in model.
3. For W = 1, then 2 (``--repeats`` times, alternating, as other work on a shared machine comes
   and goes): starts W ``vfriend worker`` processes, runs one untimed job per worker (each loads
   the model once), then submits ``--jobs`` copies of the video at once and waits for all to be
   done. ``throughput_fps`` = all frames / (last job's ``finished_at`` − first job's
   ``created_at``, the server's clock); then stops the workers. ``ratio`` = the median throughput
   with 2 workers / the median with 1.
4. Pose streams: ``--records`` records of the real size (two 14-joint poses) written through the
   workers' own writer (:class:`service.redis_jobs.RedisPoseStream`: one XADD each) by 1 and by 4
   threads (as 1 and 4 concurrent jobs), then read back the way a WebSocket reads them (XREAD, 256
   at a time): records per second, and the bytes one record takes.

Prints ONE JSON object. Usage: ``python bench/scale.py [--jobs 4] [--layers 6] [--particles 128] [--records 20000]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import redis

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.stream.posestream import frame_record, pack  # noqa: E402
from service.redis_jobs import RedisPoseStream, poses_key  # noqa: E402

VFRIEND = [sys.executable, "-m", "service.cli"]


def _bench_service():
    """bench/service.py, for its helpers (its module name would clash with the service package)."""
    spec = importlib.util.spec_from_file_location("bench_service", REPO / "bench" / "service.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_helpers = _bench_service()
_free_port, _wait, _ready = _helpers._free_port, _helpers._wait, _helpers._ready


def _start(args: list[str], env: dict, log: Path) -> subprocess.Popen:
    with open(log, "ab") as out:
        return subprocess.Popen(VFRIEND + args, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def batch(url: str, video: Path, jobs: int, options: dict) -> dict:
    """Submit ``jobs`` uploads at once; wait for all; the throughput by the server's clock."""
    with httpx.Client(base_url=url, timeout=60) as client:
        ids = []
        for _ in range(jobs):
            with open(video, "rb") as f:
                answer = client.post("/v1/jobs", data={"model": "synth-handshake", **options},
                                     files={"video": ("video.mp4", f, "video/mp4")})
            answer.raise_for_status()
            ids.append(answer.json()["id"])
        rows = {}

        def all_done() -> bool:
            for job_id in ids:
                rows[job_id] = client.get(f"/v1/jobs/{job_id}").json()
            failed = [r for r in rows.values() if r["state"] in ("failed", "cancelled", "interrupted")]
            if failed:
                raise SystemExit(f"bench: a job ended {failed[0]['state']}: {failed[0]['error']}")
            return all(r["state"] == "done" for r in rows.values())

        _wait(all_done, 1800, "the batch")
    frames = sum(r["frames_done"] for r in rows.values())
    seconds = max(r["finished_at"] for r in rows.values()) - min(r["created_at"] for r in rows.values())
    return {"jobs": jobs, "frames": frames, "seconds": round(seconds, 2), "throughput_fps": round(frames / seconds, 2),
            "workers_used": sorted({r["worker"] for r in rows.values()})}


def stream_rates(redis_url: str, records: int) -> dict:
    """Records per second one Redis takes through RedisPoseStream (1 and 4 writers) and gives to a reader."""
    client = redis.Redis.from_url(redis_url)
    rng = np.random.default_rng(0)
    record = frame_record(0, 0.0, rng.normal(size=(14, 3)), rng.normal(size=(14, 3)), 7, 0.8)
    size = len(pack({**record, "published_at": time.time()}))
    figures = {"record_bytes": size}
    for writers in (1, 4):
        per_writer = records // writers
        streams = [RedisPoseStream(redis.Redis.from_url(redis_url), f"bench-{writers}-{i}") for i in range(writers)]

        def write(stream):
            for frame in range(per_writer):
                stream.publish({**record, "frame": frame})

        threads = [threading.Thread(target=write, args=(s,)) for s in streams]
        started = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.perf_counter() - started
        figures[f"write_records_per_s_{writers}_writers"] = round(per_writer * writers / elapsed)
    started, read, last = time.perf_counter(), 0, "0-0"
    while read < records:
        got = client.xread({poses_key("bench-1-0"): last}, count=256)
        if not got:
            break
        entries = got[0][1]
        read += len(entries)
        last = entries[-1][0]
    figures["read_records_per_s_one_reader"] = round(read / (time.perf_counter() - started))
    figures["redis_used_memory_bytes_per_record"] = round(client.info("memory")["used_memory"] / (2 * records))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=4)
    parser.add_argument("--layers", type=int, default=6)
    parser.add_argument("--particles", type=int, default=128)
    parser.add_argument("--records", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    executable = shutil.which("redis-server") or "/usr/bin/redis-server"
    if not Path(executable).exists():
        raise SystemExit("bench: needs redis-server (Debian: apt-get install redis-server)")
    root = Path(tempfile.mkdtemp(prefix="vfriend-scale-"))
    port = _free_port()
    redis_url = f"redis://127.0.0.1:{port}/0"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "VFRIEND_BUILTIN_MODELS": "handshake"}
    processes = []
    try:
        subprocess.run(VFRIEND + ["render-actor", "--motion", "synth:handshake", "--size", "320x240", "--out", str(root / "actor")],
                       cwd=REPO, env=env, check=True, capture_output=True)
        video = root / "actor" / "video.mp4"
        (root / "redis").mkdir()
        redis_process = subprocess.Popen([executable, "--port", str(port), "--bind", "127.0.0.1", "--dir", str(root / "redis"),
                                          "--appendonly", "yes", "--save", ""], stdout=subprocess.DEVNULL)
        processes.append(redis_process)
        api_port = _free_port()
        url = f"http://127.0.0.1:{api_port}"
        processes.append(_start(["serve", "--port", str(api_port), "--data-dir", str(root / "data"), "--redis", redis_url,
                                 "--workers", "0"], env, root / "api.log"))
        _wait(lambda: _ready(url), 300, "the API replica and its built-in model")
        options = {"layers": str(args.layers), "particles": str(args.particles), "lag": "10"}
        runs = {"1_workers": [], "2_workers": []}
        for repeat in range(args.repeats):
            for count in (1, 2):
                workers = [_start(["worker", "--redis", redis_url, "--data-dir", str(root / "data"),
                                   "--name", f"w{count}-{repeat}-{i}"], env, root / f"worker-{count}-{i}.log") for i in range(count)]
                _wait(lambda: f"vfriend_workers_active {count}\n" in httpx.get(f"{url}/metrics").text, 120, "the workers")
                try:
                    batch(url, video, count, {**options, "layers": "1", "particles": "16"})  # warm-up, untimed
                    runs[f"{count}_workers"].append(batch(url, video, args.jobs, options))
                finally:
                    for worker in workers:
                        _stop(worker)
        rates = stream_rates(redis_url, args.records)
    finally:
        for process in reversed(processes):
            _stop(process)
        shutil.rmtree(root, ignore_errors=True)
    one, two = (float(np.median([r["throughput_fps"] for r in runs[k]])) for k in ("1_workers", "2_workers"))
    print(json.dumps({
        "benchmark": "scale",
        "parameters": {"jobs": args.jobs, "video": "render-actor synth:handshake 320x240", "layers": args.layers,
                       "particles": args.particles, "lag": 10, "records": args.records, "repeats": args.repeats, "cpu_count": os.cpu_count(),
                       "load_average": os.getloadavg()[0]},
        "runs": runs,
        "throughput_fps_median": {"1_worker": one, "2_workers": two},
        "ratio_2_to_1_workers": round(two / one, 3),
        "pose_streams": rates,
    }, indent=2))


if __name__ == "__main__":
    main()
