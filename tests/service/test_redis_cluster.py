"""The service distributed on one real Redis: two API replicas (``--workers 0``) and two
``vfriend worker`` processes sharing one data dir — jobs submitted to one replica are watched on
the other, a worker SIGKILLed mid-job, Redis killed and restarted mid-run, cancel from another replica."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from pathlib import Path

import httpx
import msgpack
import pytest
from redis_helpers import RedisServer, Worker, redis_server_path
from service_helpers import Server, collect_stream, frames_of, upload, wait_job, wait_until

pytestmark = pytest.mark.slow

#: Small so the tests are short: a worker unseen for 3 s loses its job; two starts at most.
CLUSTER_ENV = {"VFRIEND_BUILTIN_MODELS": "handshake", "VFRIEND_BUILTIN_STATES": "6",
               "VFRIEND_CLAIM_TIMEOUT_S": "3", "VFRIEND_MAX_ATTEMPTS": "2"}

#: A job long enough to be caught mid-run (150 frames).
#: Four times the default tracker: a job that is still running when a test interrupts it.
SLOW_JOB = {"layers": 20, "particles": 512}


@dataclass
class Cluster:
    redis: RedisServer
    data: Path
    apis: list[Server]
    workers: dict[str, Worker]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    redis_server_path()  # skips (or fails under VFRIEND_CI=1) saying why when redis-server is missing
    root = tmp_path_factory.mktemp("cluster")
    redis = RedisServer(root / "redis").start()
    data = root / "data"
    apis = [Server(data, env=CLUSTER_ENV, args=["--redis", redis.url, "--workers", "0"], name=f"api{i}") for i in (1, 2)]
    workers = {name: Worker(redis.url, data, name, env=CLUSTER_ENV) for name in ("w1", "w2")}
    try:
        for api in apis:
            api.start()
        for worker in workers.values():
            worker.start()
        for api in apis:
            with api.client() as client:
                wait_until(lambda: client.get("/readyz").status_code == 200, 120, interval=0.3, what="the built-in model")
        yield Cluster(redis, data, apis, workers)
    finally:
        for process in [*workers.values(), *apis]:
            process.kill()
        redis.kill()


def _stored(cluster: Cluster, job_id: str) -> list[dict]:
    unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
    unpacker.feed((cluster.data / "jobs" / job_id / "poses.msgpack").read_bytes())
    return [r for r in unpacker if r["type"] == "frame"]


def _plain(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in ("sent_at", "published_at")} for r in records if r.get("type") == "frame"]


def test_built_in_models_are_trained_once_for_all_replicas(cluster):
    logs = "".join(api.log_path.read_text() for api in cluster.apis)
    assert logs.count("model synth-handshake is ready") == 1, "two replicas started together, one trained"
    for api in cluster.apis:
        assert httpx.get(f"{api.url}/readyz").json()["backend"] == "redis"


def test_jobs_submitted_to_one_replica_are_watched_on_the_other(cluster, media):
    first, second = cluster.apis
    with first.client() as one, second.client() as other:
        jobs = [upload(one, media.clip).json() for _ in range(3)]

        async def watch_all():
            return await asyncio.gather(*(collect_stream(second.ws + job["stream_url"]) for job in jobs))

        streams = asyncio.run(watch_all())
        for job, messages in zip(jobs, streams):
            assert frames_of(messages) == list(range(media.clip_frames)), "every frame once, in order, on the other replica"
            assert messages[-1]["type"] == "summary" and messages[-1]["state"] == "done"
            assert _plain(messages) == _stored(cluster, job["id"]), "the stream carries the job's records"
            info = other.get(job["status_url"]).json()
            assert info["state"] == "done" and info["attempts"] == 1 and info["worker"] in cluster.workers
            assert one.get(job["status_url"]).json() == info, "both replicas show the same state"
            assert other.get(job["video_url"], params={"format": "mp4"}).content[4:8] == b"ftyp"
        listed = {j["id"] for j in other.get("/v1/jobs", params={"limit": 200}).json()["jobs"]}
        assert {job["id"] for job in jobs} <= listed
        # a late reader on either replica, from the middle (served from Redis or, once expired, the file)
        late = asyncio.run(collect_stream(first.ws + jobs[0]["stream_url"] + "?from=40"))
        assert frames_of(late) == list(range(40, media.clip_frames)) and late[-1]["state"] == "done"

        metrics = other.get("/metrics").text
        for gauge in ("vfriend_queue_length", "vfriend_queue_pending", "vfriend_queue_lag"):
            assert f"\n{gauge} " in metrics
        assert "\nvfriend_workers_active 2\n" in metrics
        assert 'vfriend_jobs{state="done"}' in metrics


def test_cancel_on_another_replica_stops_the_job_on_its_worker(cluster, media):
    first, second = cluster.apis
    with first.client() as one, second.client() as other:
        job = upload(one, media.long_clip, layers=10, particles=256).json()
        wait_until(lambda: other.get(job["status_url"]).json()["frames_done"] > 0, 120, what="the job to run")
        assert other.delete(job["status_url"]).status_code == 204
        info = one.get(job["status_url"]).json()
        assert info["state"] == "cancelled" and info["frames_done"] < info["frames_total"]
        messages = asyncio.run(collect_stream(first.ws + job["stream_url"]))
        assert messages[-1]["type"] == "summary" and messages[-1]["state"] == "cancelled"
        assert not (cluster.data / "jobs" / job["id"]).exists()
        # the worker that ran it is free again
        after = upload(other, media.clip).json()
        assert wait_job(one, after["id"])["state"] == "done"


def test_a_worker_killed_mid_job_the_job_finishes_on_the_other_with_a_contiguous_stream(cluster, media):
    first, second = cluster.apis
    with first.client() as one, second.client() as other:
        job = upload(one, media.long_clip, **SLOW_JOB).json()
        running = wait_until(lambda: (j := other.get(job["status_url"]).json())["frames_done"] >= 3 and j, 120,
                             interval=0.02, what="the job to be well under way")
        victim = cluster.workers[running["worker"]]
        victim.kill()  # at once: the records it made before dying are in its stream already
        try:
            before = asyncio.run(collect_stream(second.ws + job["stream_url"], stop_after=3))
            rest = asyncio.run(collect_stream(second.ws + job["stream_url"] + f"?from={len(before)}", timeout=180))
            info = one.get(job["status_url"]).json()
            assert info["state"] == "done", info
            assert info["attempts"] == 2 and info["worker"] != running["worker"], "taken over by the other worker"
            frames = frames_of(before) + frames_of(rest)
            assert frames == list(range(150)), "every frame exactly once across the crash and the re-run"
            assert _plain(before + rest) == _stored(cluster, job["id"]), "the re-run continued the same records"
            everything = asyncio.run(collect_stream(first.ws + job["stream_url"]))
            assert frames_of(everything) == list(range(150))
        finally:
            victim.start()


def test_redis_killed_and_restarted_mid_run_every_job_still_finishes(cluster, media):
    first, second = cluster.apis
    with first.client() as one, second.client() as other:
        jobs = [upload(one if i % 2 else other, media.long_clip if i == 0 else media.clip, **(SLOW_JOB if i == 0 else {})).json()
                for i in range(3)]
        wait_until(lambda: other.get(jobs[0]["status_url"]).json()["frames_done"] > 0, 120, what="the first job to run")
        cluster.redis.kill()
        try:
            for api in cluster.apis:
                answer = httpx.get(f"{api.url}/readyz", timeout=30)
                assert answer.status_code == 503 and "Redis" in answer.json()["problem"]
                assert httpx.get(f"{api.url}/healthz", timeout=10).status_code == 200, "the process itself lives on"
                assert httpx.get(f"{api.url}/v1/jobs/{jobs[0]['id']}", timeout=30).json()["error"]["code"] == "unavailable"
        finally:
            cluster.redis.start()
        for api in cluster.apis:
            with api.client() as client:
                wait_until(lambda: client.get("/readyz").status_code == 200, 60, what="the replica to reconnect")
        for job in jobs:
            assert wait_job(one, job["id"], timeout=180)["state"] == "done"
            messages = asyncio.run(collect_stream(second.ws + job["stream_url"]))
            assert frames_of(messages) == list(range(len(_stored(cluster, job["id"])))) and messages[-1]["state"] == "done"
            assert _plain(messages) == _stored(cluster, job["id"])
