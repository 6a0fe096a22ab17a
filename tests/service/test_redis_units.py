"""The Redis backend's parts against a real redis-server of the test's own: the state store, the
pose stream a re-run continues, the attempts limit and a restarted worker's own pending jobs."""

from __future__ import annotations

import shutil
import subprocess
import sys

import msgpack
import pytest
import redis
from redis_helpers import Worker, redis_server  # noqa: F401 - the fixture
from service_helpers import REPO, wait_until

from service.redis_jobs import GROUP, QUEUE, RedisPoseStream, blocking_client, poses_key
from service.redis_store import RedisStore
from service.settings import Settings, SettingsError
from service.store import StoreUnavailable


def _frames(client: redis.Redis, job_id: str) -> list[tuple[bytes, dict]]:
    return [(entry_id, msgpack.unpackb(fields[b"r"], raw=False)) for entry_id, fields in client.xrange(poses_key(job_id))]


def test_the_store_keeps_jobs_and_moves_states_atomically(redis_server):
    store = RedisStore(redis_server.url)
    first = store.add_job("a", "synth-handshake", {"lag": 5}, "clip.mp4", 45)
    store.add_job("b", "synth-handshake", {"lag": 5}, None, 10)
    assert store.job("a") == first and first.state == "queued" and first.attempts == 0 and first.worker is None
    assert [j.id for j in store.jobs()[0]] == ["b", "a"], "newest first"
    assert store.set_job_state("a", "running", only_from=("queued",), worker="w1", attempts=1)
    assert not store.set_job_state("a", "running", only_from=("queued",)), "moves only from the states given"
    assert not store.set_job_state("missing", "done"), "no job, no state"
    store.update_job("a", frames_done=7, stages={"tracker": {"frames": 7}})
    row = store.job("a")
    assert (row.state, row.worker, row.attempts, row.frames_done, row.stages) == ("running", "w1", 1, 7, {"tracker": {"frames": 7}})
    assert store.count_jobs_by_state()["running"] == 1 and store.count_jobs_by_state()["queued"] == 1
    assert [j.id for j in store.jobs(state="running")[0]] == ["a"] and store.jobs(state="queued")[1] == 1
    assert store.set_job_state("a", "done", only_from=("running",), summary={"frames": 45})
    assert store.job("a").summary == {"frames": 45} and store.job("a").finished_at is not None
    store.delete_job("a")
    store.update_job("a", frames_done=9)
    assert store.job("a") is None, "a progress write does not bring back a deleted job"
    assert store.job_ids() == ["b"] and sum(store.count_jobs_by_state().values()) == 1

    store.add_model("m", "a model", "push", "synth:push", meta={"takes": 2})
    store.update_model("m", state="ready", meta={"takes": 2, "n_states": 6})
    assert store.model("m").state == "ready" and store.models()[0].meta == {"takes": 2, "n_states": 6}
    assert store.try_lock("build:m", 30) and not store.try_lock("build:m", 30), "one replica takes a lock"

    redis_server.kill()
    with pytest.raises(StoreUnavailable, match="Redis"):
        store.job("b")
    redis_server.start()
    assert store.job("b").frames_total == 10, "the append-only file kept it; the client reconnected"


def test_a_rerun_continues_the_pose_stream_instead_of_repeating_it(redis_server):
    client = blocking_client(redis_server.url)
    records = [{"type": "frame", "frame": i, "value": i * 10} for i in range(10)]
    crashed = RedisPoseStream(client, "j")
    for record in records[:4]:
        crashed.publish(record)
    rerun = RedisPoseStream(client, "j")  # the same job, run again from its first frame
    assert rerun.existing == 4
    for record in records:
        rerun.publish(record)
    rerun.close({"state": "done", "frames": 10})
    entries = _frames(client, "j")
    assert [r["frame"] for _, r in entries[:-1]] == list(range(10)), "every frame exactly once"
    assert [entry_id for entry_id, _ in entries] == [f"0-{i + 1}".encode() for i in range(10)] + [b"1-0"]
    assert entries[-1][1] == {"type": "summary", "state": "done", "frames": 10}
    assert 0 < client.ttl(poses_key("j")) <= 60, "a finished job's stream expires (its file stays)"


def _queued_job(store: RedisStore, client: redis.Redis, settings: Settings, media, job_id: str, attempts: int = 0) -> str:
    folder = settings.jobs_dir / job_id
    folder.mkdir(parents=True)
    shutil.copy(media.clip, folder / "input.mp4")
    store.add_job(job_id, "synth-handshake", {"lag": 5, "layers": 2, "particles": 32, "estimate_size": False}, "clip.mp4", 45)
    if attempts:
        store.set_job_state(job_id, "running", worker="gone", attempts=attempts)
    return client.xadd(QUEUE, {"job": job_id}).decode()


@pytest.mark.slow
def test_attempts_limit_and_a_restarted_worker_first_finishes_its_own_jobs(redis_server, server, tmp_path, media):
    """Two jobs a crashed worker named ``w-again`` left behind: one it had taken (pending under its
    name), one that had already killed its workers twice. Restarted under its name, it runs its own
    job first and fails the other with a message instead of running it a third time."""
    data = tmp_path / "data"
    shutil.copytree(server.data_dir / "models", data / "models", ignore=shutil.ignore_patterns("*.partial*"))
    settings = Settings(data_dir=data)
    store, client = RedisStore(redis_server.url), blocking_client(redis_server.url)
    store.add_model("synth-handshake", "handshake", "handshake", "synth:handshake", builtin=True)
    store.update_model("synth-handshake", state="ready")
    client.xgroup_create(QUEUE, GROUP, id="0", mkstream=True)
    _queued_job(store, client, settings, media, "doomed", attempts=2)
    client.xreadgroup(GROUP, "someone-else", {QUEUE: ">"}, count=1)  # taken by a worker that died
    _queued_job(store, client, settings, media, "own")
    client.xreadgroup(GROUP, "w-again", {QUEUE: ">"}, count=1)  # taken by w-again before it was killed

    worker = Worker(redis_server.url, data, "w-again", env={"VFRIEND_CLAIM_TIMEOUT_S": "1", "VFRIEND_MAX_ATTEMPTS": "2"}).start()
    try:
        wait_until(lambda: store.job("own").state == "done" and store.job("doomed").state == "failed", 120, interval=0.3,
                   what="both jobs to end")
    finally:
        worker.stop()
    assert "finishing 1 job(s) it had taken before it stopped" in worker.log_tail(200)
    assert store.job("own").worker == "w-again" and store.job("own").attempts == 1
    failed = store.job("doomed")
    assert "started 2 times" in failed.error and "not tried again" in failed.error and failed.attempts == 2
    assert _frames(client, "doomed")[-1][1]["state"] == "failed", "its watchers get the failure"
    assert client.xpending(QUEUE, GROUP)["pending"] == 0 and client.xlen(QUEUE) == 0, "both acknowledged and removed"
    assert [r["frame"] for _, r in _frames(client, "own")[:-1]] == list(range(45))


def test_redis_settings_are_checked(monkeypatch):
    monkeypatch.setenv("VFRIEND_REDIS_URL", "localhost:6379")
    with pytest.raises(SettingsError, match="VFRIEND_REDIS_URL must be a Redis URL"):
        Settings.from_env()
    monkeypatch.setenv("VFRIEND_REDIS_URL", "redis://127.0.0.1:1/0")
    monkeypatch.setenv("VFRIEND_CLAIM_TIMEOUT_S", "0")
    with pytest.raises(SettingsError, match="VFRIEND_CLAIM_TIMEOUT_S must be at least 1"):
        Settings.from_env()


def test_worker_and_workers_need_redis(tmp_path):
    env = {"PATH": "", "PYTHONPATH": str(REPO)}
    worker = subprocess.run([sys.executable, "-m", "service.cli", "worker", "--data-dir", str(tmp_path)], cwd=REPO, env=env,
                            capture_output=True, text=True, timeout=60)
    assert worker.returncode == 2 and "needs --redis URL" in worker.stderr
    serve = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--data-dir", str(tmp_path), "--workers", "0"],
                           cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert serve.returncode == 2 and "--workers needs --redis" in serve.stderr
