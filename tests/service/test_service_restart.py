"""State across restarts, on short-lived servers of their own: a crash mid-job, a clean stop, cached models."""

from __future__ import annotations

import asyncio

import pytest
from service_helpers import Server, collect_stream, frames_of, upload, wait_job, wait_until

pytestmark = pytest.mark.slow


def test_crash_mid_job_then_restart(seeded_dir, media):
    server = Server(seeded_dir, concurrency=1).start()
    try:
        with server.client() as client:
            readiness = client.get("/readyz")
            assert readiness.status_code == 200, "cached built-in models are reused, not retrained"
            finished = wait_job(client, upload(client, media.clip).json()["id"])
            assert finished["state"] == "done"
            running = upload(client, media.long_clip, layers=10, particles=256).json()
            waiting = upload(client, media.clip).json()
            wait_until(lambda: client.get(running["status_url"]).json()["frames_done"] > 0, 60, what="progress")
            assert client.get(waiting["status_url"]).json()["state"] == "queued"
        # litter a crash could leave: a folder of no job, a half-written model
        (seeded_dir / "jobs" / "stray").mkdir()
        (seeded_dir / "models" / "abc.partial.npz").write_bytes(b"half")
        server.kill()

        server.start()
        with server.client() as client:
            assert client.get("/readyz").status_code == 200
            info = client.get(running["status_url"]).json()
            assert info["state"] == "interrupted" and "stopped" in info["error"]
            assert not (seeded_dir / "jobs" / running["id"]).exists(), "an interrupted job's partial files are removed"
            stream = asyncio.run(collect_stream(server.ws + running["stream_url"]))
            assert stream == [{**stream[0], "type": "summary", "state": "interrupted"}]
            assert client.get(running["video_url"]).status_code == 409
            poses = client.get(f"/v1/jobs/{running['id']}/poses")
            assert poses.status_code == 409 and "will have none" in poses.json()["error"]["message"], "not 'no poses yet'"

            # a job that had not started is queued again and runs
            assert wait_job(client, waiting["id"])["state"] == "done"

            # finished results are still served
            assert client.get(finished["status_url"]).json()["state"] == "done"
            assert client.get(finished["video_url"], params={"format": "mp4"}).content[4:8] == b"ftyp"
            replay = asyncio.run(collect_stream(server.ws + finished["stream_url"]))
            assert frames_of(replay) == list(range(media.clip_frames)) and replay[-1]["state"] == "done"

            # nothing orphaned: every folder belongs to a job, every job that should have files has them
            jobs = {j["id"]: j for j in client.get("/v1/jobs").json()["jobs"]}
            assert {p.name for p in (seeded_dir / "jobs").iterdir()} == {finished["id"], waiting["id"]}
            assert set(jobs) == {finished["id"], running["id"], waiting["id"]}
            assert not (seeded_dir / "models" / "abc.partial.npz").exists()
    finally:
        server.kill()


def test_clean_stop_interrupts_the_running_job(seeded_dir, media):
    server = Server(seeded_dir, concurrency=1).start()
    try:
        with server.client() as client:
            running = upload(client, media.long_clip, layers=10, particles=256).json()
            wait_until(lambda: client.get(running["status_url"]).json()["state"] == "running", 60, what="the job to start")
        server.stop()
        assert server.process.returncode in (0, -15), "uvicorn ends by re-raising the SIGTERM it handled"
        assert "Application shutdown complete" in server.log_tail()
        server.start()
        with server.client() as client:
            assert client.get(running["status_url"]).json()["state"] == "interrupted"
            assert not (seeded_dir / "jobs" / running["id"]).exists()
    finally:
        server.kill()


def test_builtin_models_are_rebuilt_when_their_cache_does_not_match(tmp_path, seeded_dir):
    """A cached model whose recipe differs from the configured one (here: a fixed state count) is rebuilt."""
    server = Server(seeded_dir, env={"VFRIEND_BUILTIN_MODELS": "push", "VFRIEND_BUILTIN_STATES": "6"}).start()
    try:
        with server.client() as client:
            model = wait_until(lambda: (m := client.get("/v1/models/synth-push").json())["state"] == "ready" and m, 120,
                               what="the rebuilt model")
            assert model["meta"]["n_states"] == 6
            assert client.get("/readyz").json()["models"] == {"push": "ready"}
    finally:
        server.kill()


def test_malformed_settings_stop_the_server_with_a_message(tmp_path):
    import subprocess
    import sys

    from service_helpers import REPO

    result = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--data-dir", str(tmp_path / "d")],
                            cwd=REPO, env={"VFRIEND_MAX_UPLOAD_MB": "lots", "PATH": ""}, capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert "VFRIEND_MAX_UPLOAD_MB" in result.stderr and "'lots'" in result.stderr
