"""The optional API key, on a server of its own (``guarded``: ``VFRIEND_API_KEY`` set), and auth off on the shared one."""

from __future__ import annotations

import asyncio
import json

import httpx
import pytest
import websockets
from service_helpers import API_KEY as KEY

#: Every test here talks to a real server (the shared one starts in ~15 s: it trains the built-in models).
pytestmark = pytest.mark.slow


def _ws_status(url: str, **connect) -> int:
    async def status() -> int:
        try:
            async with websockets.connect(url, **connect):
                return 101
        except websockets.InvalidStatus as exc:
            assert json.loads(bytes(exc.response.body))["error"]["code"] in ("unauthorized", "not_found")
            return exc.response.status_code

    return asyncio.run(status())


@pytest.mark.parametrize("path", ["/v1/models", "/v1/jobs", "/v1/jobs/x", "/readyz", "/metrics", "/v1/samples"])
def test_routes_need_the_key(guarded, path):
    with httpx.Client(base_url=guarded.url, timeout=10) as client:
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": KEY}, {"Authorization": f"Basic {KEY}"}):
            response = client.get(path, headers=headers)
            assert response.status_code == 401, (path, headers)
            assert response.json()["error"]["code"] == "unauthorized"
        assert client.get(path, headers={"Authorization": f"Bearer {KEY}"}).status_code in (200, 404)


def test_open_routes(guarded):
    with httpx.Client(base_url=guarded.url, timeout=10) as client:
        assert client.get("/healthz").json() == {"status": "ok"}
        assert client.get("/").status_code == 200
        assert client.get("/openapi.json").status_code == 200


def test_upload_without_the_key_is_refused_before_it_is_stored(guarded, media):
    with httpx.Client(base_url=guarded.url, timeout=10) as client:
        with open(media.clip, "rb") as f:
            response = client.post("/v1/jobs", data={"model": "synth-handshake"}, files={"video": ("c.mp4", f, "video/mp4")})
        assert response.status_code == 401
        with open(media.clip, "rb") as f:
            response = client.post("/v1/jobs", data={"model": "synth-handshake"}, files={"video": ("c.mp4", f, "video/mp4")},
                                   headers={"Authorization": f"Bearer {KEY}"})
        assert response.status_code == 404, "past the key check: there is no such model on this server"
    assert not list((guarded.data_dir / "jobs").iterdir())


def test_websockets_take_the_key_as_token_or_header(guarded):
    stream = f"{guarded.ws}/v1/jobs/x/stream"
    assert _ws_status(stream) == 401
    assert _ws_status(stream + "?token=wrong") == 401
    assert _ws_status(stream + f"?token={KEY}") == 404, "authorised; the job does not exist"
    assert _ws_status(stream, additional_headers={"Authorization": f"Bearer {KEY}"}) == 404
    assert _ws_status(f"{guarded.ws}/v1/live?model=synth-handshake") == 401


def test_auth_off_needs_no_key(client):
    assert client.get("/v1/models").status_code == 200
    assert client.get("/v1/models", headers={"Authorization": "Bearer anything"}).status_code == 200
