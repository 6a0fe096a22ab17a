"""Live mode against a real server: JPEG frames in, tracked and friend poses out, drops counted, bad messages survived."""

from __future__ import annotations

import asyncio

import cv2
import httpx
import msgpack
import pytest
import websockets

pytestmark = pytest.mark.slow

LIVE = "/v1/live?model=synth-handshake&layers=2&particles=32&warmup=15"


def _jpeg(image) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return data.tobytes()


def _frame_message(image, t=None) -> bytes:
    return msgpack.packb({"jpeg": _jpeg(image), "t": t}, use_bin_type=True)


async def _reply(ws) -> dict:
    return msgpack.unpackb(await asyncio.wait_for(ws.recv(), 30), raw=False)


def test_live_session(server, media):
    """15 background frames teach the background; 10 clip frames in lock-step get poses; bad messages get
    error replies; 20 frames sent at once are mostly dropped, counted, and the newest is answered."""

    async def session():
        async with websockets.connect(server.ws + LIVE, max_size=2**22) as ws:
            learning = []
            for i in range(15):
                await ws.send(_frame_message(media.background, t=i))
                learning.append(await _reply(ws))
            tracked = []
            for i in range(10):
                await ws.send(_frame_message(media.frames[15 + i], t=15 + i))
                tracked.append(await _reply(ws))

            await ws.send(b"\x00 not msgpack")
            bad_bytes = await _reply(ws)
            await ws.send("a text message")
            bad_text = await _reply(ws)
            await ws.send(msgpack.packb({"jpeg": b"not an image"}))
            bad_image = await _reply(ws)
            await ws.send(_frame_message(media.frames[25], t="after errors"))
            after = await _reply(ws)

            burst = [_frame_message(media.frames[26 + i % 19], t=100 + i) for i in range(20)]
            for message in burst:
                await ws.send(message)
            replies = []
            while not replies or replies[-1]["t"] != 119:
                replies.append(await _reply(ws))
                assert len(replies) <= 20
            return learning, tracked, (bad_bytes, bad_text, bad_image), after, replies

    learning, tracked, errors, after, burst = asyncio.run(session())

    assert [r["seq"] for r in learning] == list(range(15)) and [r["t"] for r in learning] == list(range(15))
    assert all(r["type"] == "live" and r["learning"] and r["a_pose"] is None for r in learning[:14])
    assert all(not r["learning"] for r in tracked), "the background is learnt after the warm-up frames"
    with_person = [r for r in tracked if r["a_pose"] is not None]
    assert with_person, "the person in the clip is tracked"
    assert all(len(r["a_pose"]) == 14 for r in with_person)
    assert all(r["b_pose"] is not None and len(r["b_pose"]) == 14 for r in with_person), "lag 0: the friend at once"
    assert all(r["dropped"] == 0 for r in learning + tracked), "nothing is dropped while the client waits for replies"

    for error, seq in zip(errors, (25, 26, 27)):
        assert error["type"] == "error" and error["seq"] == seq and error["message"]
    assert after["type"] == "live" and after["t"] == "after errors" and after["seq"] == 28, "the connection stays usable"

    seqs = [r["seq"] for r in burst]
    assert seqs == sorted(set(seqs)) and seqs[-1] == 29 + 19, "replies in order, the newest frame always answered"
    dropped = burst[-1]["dropped"]
    assert dropped > 0, "frames sent faster than they are processed are dropped"
    assert len(burst) + dropped == 20, "every frame is either answered or counted as dropped"

    metrics = httpx.get(f"{server.url}/metrics").text
    total = next(line for line in metrics.splitlines() if line.startswith("vfriend_live_frames_dropped_total"))
    assert float(total.split()[1]) >= dropped
