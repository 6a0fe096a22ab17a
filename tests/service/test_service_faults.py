"""Faults found by trying the service as a new user and an operator would (issue 15's list), each refused clearly."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
import websockets
from service_helpers import upload, wait_until, write_video


def test_a_one_frame_video_is_refused_at_upload_naming_the_clients_file(server, client, tmp_path):
    one = write_video(tmp_path / "one.mp4", [np.full((120, 160, 3), 100, np.uint8)], 15.0)
    before = client.get("/v1/jobs").json()["total"]
    response = upload(client, one, filename="holiday.mp4")
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert error["code"] == "invalid_video" and error["field"] == "video"
    assert "'holiday.mp4'" in error["message"] and "at least 2" in error["message"]
    assert str(server.data_dir) not in error["message"]
    assert client.get("/v1/jobs").json()["total"] == before, "no job is made"


def test_live_warmup_below_what_the_background_needs_is_refused(server):
    with pytest.raises(websockets.InvalidStatus) as refused:
        asyncio.run(websockets.connect(server.ws + "/v1/live?model=synth-handshake&warmup=1").__aenter__())
    assert refused.value.response.status_code == 422
    error = json.loads(refused.value.response.body)["error"]
    assert error["field"] == "warmup" and "expected 2 to 300" in error["message"]


def test_the_live_session_limit_holds_when_connections_arrive_together(server, client):
    """The shared server allows 4 (VFRIEND_MAX_LIVE's default); six connections opened at the same moment."""

    async def six_at_once():
        async def attempt():
            try:
                return await websockets.connect(server.ws + "/v1/live?model=synth-handshake&layers=2&particles=32")
            except websockets.InvalidStatus as exc:
                return exc.response.status_code

        outcomes = await asyncio.gather(*(attempt() for _ in range(6)))
        opened = [o for o in outcomes if not isinstance(o, int)]
        metrics = await asyncio.to_thread(lambda: client.get("/metrics").text)
        for ws in opened:
            await ws.close()
        return outcomes, opened, metrics

    outcomes, opened, metrics = asyncio.run(six_at_once())
    assert len(opened) == 4 and sorted(o for o in outcomes if isinstance(o, int)) == [503, 503]
    assert "\nvfriend_live_sessions 4\n" in metrics
    wait_until(lambda: "\nvfriend_live_sessions 0\n" in client.get("/metrics").text, 30, what="the sessions to close")
