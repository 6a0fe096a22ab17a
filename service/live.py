"""The live WebSocket: webcam frames in, tracked and friend poses out, never queued without bound.

Client → server: binary msgpack ``{"jpeg": <bytes>}`` per frame (optionally ``"t"``, the
client's timestamp, echoed back). Server → client: one binary msgpack map per processed frame
``{"type": "live", "frame", "a_pose", "b_pose", "state", "confidence", "dropped", "learning", "t"}``,
or ``{"type": "error", "message"}`` for a message it cannot use. Frames that arrive while
``live_max_pending`` frames already wait are dropped (the oldest first) and counted.
"""

from __future__ import annotations

import asyncio
from collections import deque

import cv2
import msgpack
import numpy as np
from fastapi import WebSocket, WebSocketDisconnect

from .settings import Settings

MAX_FRAME_BYTES = 4 * 1024 * 1024


def _decode(message: bytes) -> tuple[np.ndarray, object]:
    try:
        payload = msgpack.unpackb(message, raw=False)
    except Exception:  # noqa: BLE001 - any malformed message is the client's error
        raise ValueError("expected a msgpack map {\"jpeg\": bytes}") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("jpeg"), (bytes, bytearray)):
        raise ValueError("expected a msgpack map with a binary 'jpeg' field")
    image = cv2.imdecode(np.frombuffer(payload["jpeg"], np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError("the 'jpeg' field is not a JPEG image OpenCV can decode")
    return image, payload.get("t")


async def serve_live(websocket: WebSocket, bundle, settings: Settings) -> None:
    from pipeline.live import LiveSession
    from pipeline.stages import processing_size
    from pipeline.vision.camera import Camera

    pending: deque[tuple[bytes]] = deque()
    wake = asyncio.Event()
    dropped = 0
    closed = False

    async def receive() -> None:
        nonlocal dropped, closed
        try:
            while True:
                message = await websocket.receive_bytes()
                if len(message) > MAX_FRAME_BYTES:
                    await websocket.send_bytes(msgpack.packb({"type": "error", "message": f"frame larger than {MAX_FRAME_BYTES} bytes"}))
                    continue
                if len(pending) >= settings.live_max_pending:
                    pending.popleft()
                    dropped += 1
                pending.append(message)
                wake.set()
        except (WebSocketDisconnect, RuntimeError, KeyError):
            closed = True
            wake.set()

    receiver = asyncio.create_task(receive())
    session = None
    try:
        while True:
            await wake.wait()
            wake.clear()
            while pending:
                message = pending.popleft()
                try:
                    image, client_t = await asyncio.to_thread(_decode, message)
                    if session is None:
                        size = processing_size(image.shape[1], image.shape[0], settings.process_width)
                        session = LiveSession(bundle, Camera.default(*size))
                    if (image.shape[1], image.shape[0]) != (session.camera.width, session.camera.height):
                        image = cv2.resize(image, (session.camera.width, session.camera.height), interpolation=cv2.INTER_AREA)
                    records = await asyncio.to_thread(session.step, image)
                except ValueError as exc:
                    await websocket.send_bytes(msgpack.packb({"type": "error", "message": str(exc)}))
                    continue
                if not records:
                    records = [{"frame": session.frames - 1, "a_pose": None, "b_pose": None, "state": None, "confidence": 0.0}]
                for record in records:
                    reply = {**record, "type": "live", "dropped": dropped, "learning": session.learning, "t": client_t}
                    await websocket.send_bytes(msgpack.packb(reply, use_bin_type=True))
            if closed:
                return
    except (WebSocketDisconnect, RuntimeError):
        return
    finally:
        receiver.cancel()
        await asyncio.gather(receiver, return_exceptions=True)
