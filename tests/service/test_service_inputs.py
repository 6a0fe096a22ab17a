"""Bad input against a real server: every rejected upload answers a JSON error naming the problem and leaves nothing behind."""

from __future__ import annotations

import httpx
import pytest
from service_helpers import upload

#: Every test here talks to a real server (the shared one starts in ~15 s: it trains the built-in models).
pytestmark = pytest.mark.slow


def _assert_error(response: httpx.Response, status: int, code: str | None = None, field: str | None = None) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/json")
    body = response.json()
    assert set(body) == {"error"} and {"code", "message"} <= set(body["error"]) <= {"code", "message", "field"}
    assert body["error"]["message"]
    if code is not None:
        assert body["error"]["code"] == code
    if field is not None:
        assert body["error"]["field"] == field
    return body["error"]


def _job_folders(server) -> set[str]:
    return {p.name for p in (server.data_dir / "jobs").iterdir()}


@pytest.mark.parametrize("name, status, code, words", [
    ("text_file", 415, "unsupported_video", "not a video"),
    ("empty", 415, "unsupported_video", "empty"),
    ("truncated", 422, "invalid_video", "truncated"),
    ("truncated_webm", 422, "invalid_video", "truncated"),
    ("zero_frames", 422, "invalid_video", "no frames"),
    ("too_long", 422, "video_too_long", "duration 21.0 s exceeds the limit of 20 s"),
    ("too_large", 422, "video_too_large", "656x496 exceeds the limit of 640x480"),
    ("big", 413, "too_large", "limit of 1 MB"),  # VFRIEND_MAX_UPLOAD_MB=1, not the form's allowance on top
])
def test_bad_videos_are_refused(server, client, media, name, status, code, words):
    before = _job_folders(server)
    total = client.get("/v1/jobs").json()["total"]
    error = _assert_error(upload(client, getattr(media, name)), status, code)
    assert words in error["message"]
    assert str(server.data_dir) not in error["message"]
    assert _job_folders(server) == before, "a refused upload leaves no files"
    assert client.get("/v1/jobs").json()["total"] == total, "and no job"


def test_oversize_upload_without_content_length_is_refused(server, client, media):
    """A chunked body (no Content-Length) is cut off at the limit too."""
    def chunks():
        data = media.big.read_bytes()
        boundary = b"--xyz\r\n"
        yield boundary + b'Content-Disposition: form-data; name="model"\r\n\r\nsynth-handshake\r\n'
        yield boundary + b'Content-Disposition: form-data; name="video"; filename="big.mp4"\r\nContent-Type: video/mp4\r\n\r\n'
        for i in range(0, len(data), 64 * 1024):
            yield data[i:i + 64 * 1024]
        yield b"\r\n--xyz--\r\n"

    response = client.post("/v1/jobs", content=chunks(), headers={"content-type": "multipart/form-data; boundary=xyz"})
    _assert_error(response, 413, "too_large")


def test_unknown_model(client, media):
    _assert_error(upload(client, media.clip, model="no-such-model"), 404, "not_found", "model")


@pytest.mark.parametrize("options, field", [
    ({"lag": "-1"}, "lag"),
    ({"particles": "abc"}, "particles"),
    ({"layers": "0"}, "layers"),
    ({"particles": "100000"}, "particles"),
    ({"model": ""}, "model"),
    ({"estimate_size": "perhaps"}, "estimate_size"),
])
def test_malformed_options_name_the_field(client, media, options, field):
    error = _assert_error(upload(client, media.clip, **options), 422, "invalid_request", field)
    assert error["message"].startswith(f"{field}:")


def test_missing_file_field(client):
    response = client.post("/v1/jobs", data={"model": "synth-handshake"}, files={"other": ("x.txt", b"x", "text/plain")})
    _assert_error(response, 422, "invalid_request", "video")
    response = client.post("/v1/jobs", json={"model": "synth-handshake"})
    _assert_error(response, 422, "invalid_request")


def test_bad_query_and_path_parameters(client):
    _assert_error(client.get("/v1/jobs", params={"limit": "0"}), 422, "invalid_request", "limit")
    _assert_error(client.get("/v1/jobs", params={"state": "sleeping"}), 422, "invalid_request", "state")
    _assert_error(client.get("/v1/jobs/nope"), 404, "not_found", "job_id")
    _assert_error(client.get("/v1/jobs/nope/video"), 404, "not_found")
    _assert_error(client.get("/v1/jobs/nope/poses"), 404, "not_found")
    _assert_error(client.delete("/v1/jobs/nope"), 404, "not_found")
    _assert_error(client.get("/v1/jobs/nope/video", params={"format": "gif"}), 422, "invalid_request", "format")
    _assert_error(client.get("/no/such/route"), 404, "not_found")
    _assert_error(client.put("/v1/jobs"), 405, "method_not_allowed")


def test_bad_websocket_requests_are_refused_with_http_errors(server):
    import asyncio

    import websockets

    async def status_of(path: str) -> tuple[int, dict]:
        try:
            async with websockets.connect(server.ws + path):
                return 101, {}
        except websockets.InvalidStatus as exc:
            import json

            return exc.response.status_code, json.loads(bytes(exc.response.body))

    for path, status, field in [("/v1/jobs/nope/stream", 404, "job_id"), ("/v1/jobs/nope/stream?from=-3", 422, "from"),
                                ("/v1/live?model=no-such-model", 404, "model"), ("/v1/live?layers=abc", 422, "layers")]:
        got, body = asyncio.run(status_of(path))
        assert got == status, path
        assert body["error"]["field"] == field
