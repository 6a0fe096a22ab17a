"""Fast, in-process checks of the service's parts (no server): settings, video checks, the store, the
request-size limit, a 405's ``Allow`` across the app's routers, and running a coroutine on its own loop
with cancellation."""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import httpx
import cv2
import numpy as np
import pytest

from service.app import create_app
from service.jobs import run_on_own_loop
from service.settings import Settings, SettingsError
from service.store import Store
from service.uploads import BodyLimit, VideoRejected, check_video


def test_settings_from_env(monkeypatch, tmp_path):
    monkeypatch.setenv("VFRIEND_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("VFRIEND_MAX_UPLOAD_MB", "0.5")
    monkeypatch.setenv("VFRIEND_CONCURRENCY", "3")
    monkeypatch.setenv("VFRIEND_BUILTIN_MODELS", "push, pull")
    monkeypatch.setenv("VFRIEND_API_KEY", "")
    settings = Settings.from_env()
    assert settings.data_dir == tmp_path and settings.max_upload_bytes == 512 * 1024
    assert settings.concurrency == 3 and settings.builtin_models == ("push", "pull") and settings.api_key is None
    assert Settings.from_env(tmp_path / "other").data_dir == tmp_path / "other"


@pytest.mark.parametrize("name, value, words", [
    ("VFRIEND_CONCURRENCY", "two", "must be an integer"),
    ("VFRIEND_CONCURRENCY", "0", "at least 1"),
    ("VFRIEND_MAX_DURATION_S", "-5", "at least"),
    ("VFRIEND_BUILTIN_MODELS", "handshake,dance", "unknown action"),
    ("VFRIEND_MAX_WIDTH", "8000", "at most 4096 pixels (the largest frame side the pipeline decodes)"),
])
def test_malformed_settings_name_the_variable(monkeypatch, name, value, words):
    monkeypatch.setenv(name, value)
    with pytest.raises(SettingsError, match=name) as info:
        Settings.from_env()
    assert words in str(info.value)


def _video(path: Path, frames: int, size=(64, 48), fps: float = 10.0) -> Path:
    from pipeline.vision.video import VideoWriter

    with VideoWriter(path, fps, size) as writer:
        for i in range(frames):
            writer.write(np.full((size[1], size[0], 3), 10 * i % 255, np.uint8))
    return path


def test_check_video_classifies_bad_files(tmp_path):
    settings = Settings(data_dir=tmp_path, max_duration_s=5, max_width=100, max_height=100)
    good = _video(tmp_path / "good.mp4", 20)
    assert check_video(good, settings).frames == 20
    cases = {
        "text": (tmp_path / "text.mp4", b"plain text\n" * 10, 415, "unsupported_video"),
        "empty": (tmp_path / "empty.mp4", b"", 415, "unsupported_video"),
        "truncated": (tmp_path / "cut.mp4", good.read_bytes()[:300], 422, "invalid_video"),
    }
    for path, data, status, code in cases.values():
        path.write_bytes(data)
        with pytest.raises(VideoRejected) as info:
            check_video(path, settings)
        assert (info.value.status, info.value.code) == (status, code)
        assert str(tmp_path) not in info.value.message
    with pytest.raises(VideoRejected, match="exceeds the limit of 5 s"):
        check_video(_video(tmp_path / "long.mp4", 60), settings)
    with pytest.raises(VideoRejected, match="128x96 exceeds"):
        check_video(_video(tmp_path / "large.mp4", 2, size=(128, 96)), settings)


def test_a_video_beyond_what_the_pipeline_decodes_is_too_large_not_invalid(tmp_path):
    """4112 px wide: over the pipeline's 4096, so over any limit the settings may set."""
    path = tmp_path / "wide.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (4112, 16))
    for _ in range(3):
        writer.write(np.zeros((16, 4112, 3), np.uint8))
    writer.release()
    with pytest.raises(VideoRejected) as info:
        check_video(path, Settings(data_dir=tmp_path, max_width=4096, max_height=4096))
    assert (info.value.status, info.value.code) == (422, "video_too_large")
    assert "4112x16 exceeds the limit of 4096x4096" in info.value.message


def test_store_recovery_queries(tmp_path):
    store = Store(tmp_path / "db.sqlite")
    for job_id in ("a", "b", "c"):
        store.add_job(job_id, "m", {"lag": 1, "layers": 1, "particles": 16}, None, 10)
    assert store.set_job_state("a", "running", only_from=("queued",))
    assert not store.set_job_state("a", "running", only_from=("queued",)), "a transition happens once"
    store.set_job_state("b", "done")
    assert store.mark_running_interrupted() == ["a"]
    assert store.job("a").state == "interrupted" and store.job("a").finished_at is not None
    assert store.job_ids(states=("queued",)) == ["c"]
    assert store.count_jobs_by_state()["interrupted"] == 1


async def _echo_app(scope, receive, send):
    body = b""
    while True:
        message = await receive()
        body += message.get("body", b"")
        if not message.get("more_body"):
            break
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": str(len(body)).encode()})


def test_body_limit():
    async def post(content, headers=None):
        transport = httpx.ASGITransport(app=BodyLimit(_echo_app, max_bytes=1000))
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            return await client.post("/", content=content, headers=headers)

    assert asyncio.run(post(b"x" * 1000)).text == "1000"
    declared = asyncio.run(post(b"x" * 1001))
    assert declared.status_code == 413 and declared.json()["error"]["code"] == "too_large"

    async def chunks():
        for _ in range(5):
            yield b"x" * 300

    chunked = asyncio.run(post(chunks()))
    assert chunked.status_code == 413


@pytest.mark.parametrize("method, path, allow", [
    ("PUT", "/v1/jobs", "GET, POST"),
    ("POST", "/v1/jobs/some-job", "DELETE, GET"),
    ("PUT", "/v1/models/some-model", "DELETE, GET"),
    ("POST", "/healthz", "GET"),
    ("POST", "/", "GET"),
])
def test_method_not_allowed_names_every_method_of_the_path(tmp_path, method, path, allow):
    async def send():
        transport = httpx.ASGITransport(app=create_app(Settings(data_dir=tmp_path)))
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            return await client.request(method, path)

    response = asyncio.run(send())
    assert response.status_code == 405 and response.json()["error"]["code"] == "method_not_allowed"
    assert response.headers["allow"] == allow


def test_run_on_own_loop_runs_elsewhere_and_cancels_with_cleanup():
    seen = {}

    async def work(seconds: float):
        seen["thread"] = threading.current_thread().name
        try:
            await asyncio.sleep(seconds)
            return "finished"
        finally:
            await asyncio.sleep(0.05)  # cleanup that must be over when the cancellation arrives
            seen["cleaned"] = time.monotonic()

    async def main():
        assert await run_on_own_loop(lambda: work(0.01), name="vf-test") == "finished"
        assert seen["thread"] == "vf-test"
        task = asyncio.create_task(run_on_own_loop(lambda: work(30), name="vf-test-2"))
        await asyncio.sleep(0.2)
        seen.pop("cleaned", None)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return time.monotonic()

    ended = asyncio.run(main())
    assert seen["cleaned"] <= ended, "cancellation returns only after the coroutine's cleanup ran"

    async def failing():
        raise ValueError("boom")

    async def main_failing():
        with pytest.raises(ValueError, match="boom"):
            await run_on_own_loop(failing, name="vf-test-3")

    asyncio.run(main_failing())
