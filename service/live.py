"""The live WebSocket: webcam frames in, tracked and friend poses out, never queued without bound.

Protocol (every message binary msgpack):

- client → server: ``{"jpeg": <bytes>, "t": <any, optional>}``, one frame (JPEG or PNG; any
  size — frames are resized to the session's processing size, set by the first frame).
- server → client, per processed frame: ``{"type": "live", "seq", "frame", "timestamp",
  "a_pose", "b_pose", "state", "confidence", "learning", "dropped", "t"}`` — ``seq`` is the
  arrival number of the client's message the reply answers (0, 1, …, counting every message),
  ``frame`` the session's frame number, ``a_pose``/``b_pose`` ``14 × [x, y, z]`` metres or
  None (none while ``learning`` the background, the first ``warmup`` frames; none where no
  one is tracked), ``dropped`` the frames dropped so far, ``t`` the client's ``t`` echoed.
- server → client, for a message it cannot use: ``{"type": "error", "seq", "message"}``;
  the connection stays open.

Frames are processed one at a time on the session's own thread. A frame arriving while
``live_max_pending`` frames already wait pushes the oldest waiting one out: it is dropped,
counted, and gets no reply. So the newest frame is always processed, the server's memory per
connection is bounded, and replies come in ``seq`` order.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import msgpack
import numpy as np
from fastapi import WebSocket
from starlette.websockets import WebSocketDisconnect

from pipeline.stream.live import LiveSession
from pipeline.stream.stages import PipelineOptions
from pipeline.vision.camera import Camera
from pipeline.vision.video import processing_size

from .settings import Settings

#: Largest frame message accepted, bytes.
MAX_FRAME_BYTES = 4 * 1024 * 1024


@dataclass
class LiveOptions:
    """A live session's settings (query parameters of ``/v1/live``)."""

    lag: int = 0
    layers: int = 4
    particles: int = 128
    warmup: int = 15


class LiveStats:
    """Live-mode figures for ``/metrics`` (updated from session threads)."""

    def __init__(self):
        self._lock = threading.Lock()
        self.sessions = 0
        self.frames = 0
        self.dropped = 0

    def open_session(self, limit: int) -> bool:
        """Count one more session if fewer than ``limit`` are open (one step, so the limit holds
        under concurrency); False if not. The caller ends it with ``add(sessions=-1)``."""
        with self._lock:
            if self.sessions >= limit:
                return False
            self.sessions += 1
            return True

    def add(self, sessions: int = 0, frames: int = 0, dropped: int = 0) -> None:
        with self._lock:
            self.sessions += sessions
            self.frames += frames
            self.dropped += dropped


class BadFrame(ValueError):
    """A client message that is not a usable frame."""


def decode_frame(message: bytes) -> tuple[np.ndarray, object]:
    """A client message → (``(H, W, 3)`` uint8 BGR image, the client's ``t``). Raises :class:`BadFrame`."""
    if len(message) > MAX_FRAME_BYTES:
        raise BadFrame(f"message of {len(message)} bytes is larger than the limit of {MAX_FRAME_BYTES}")
    try:
        payload = msgpack.unpackb(message, raw=False)
    except Exception:  # noqa: BLE001 - any malformed message is the client's error
        raise BadFrame("expected a msgpack map {\"jpeg\": <bytes>}; the message is not msgpack") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("jpeg"), (bytes, bytearray)):
        raise BadFrame("expected a msgpack map with a binary 'jpeg' field")
    image = cv2.imdecode(np.frombuffer(payload["jpeg"], np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise BadFrame("the 'jpeg' field is not an image OpenCV can decode (expected JPEG or PNG bytes)")
    return image, payload.get("t")


class _Session:
    """The pipeline side of one connection: runs on its own single thread."""

    def __init__(self, bundle, settings: Settings, options: LiveOptions):
        self.bundle, self.settings, self.options = bundle, settings, options
        self.live = None

    def process(self, message: bytes) -> dict:
        """One client message → the reply's pose fields (blocking). Raises :class:`BadFrame`."""
        image, client_t = decode_frame(message)
        if self.live is None:
            size = processing_size(image.shape[1], image.shape[0], self.settings.process_width)
            options = PipelineOptions(lag=self.options.lag, layers=self.options.layers, particles=self.options.particles)
            self.live = LiveSession(self.bundle, Camera.default(*size), lag=self.options.lag,
                                    warmup_frames=self.options.warmup, options=options)
        camera = self.live.camera
        if (image.shape[1], image.shape[0]) != (camera.width, camera.height):
            image = cv2.resize(image, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
        records = self.live.step(image)
        # With lag 0 each tracked frame is decided at once; with a lag the reply carries the
        # latest decided frame (None while the trellis fills).
        record = records[-1] if records else {"frame": self.live.frames - 1, "timestamp": None, "a_pose": None,
                                              "b_pose": None, "state": None, "confidence": 0.0}
        return {**record, "learning": self.live.learning, "t": client_t}


async def serve_live(websocket: WebSocket, bundle, settings: Settings, options: LiveOptions, stats: LiveStats) -> None:
    """Serve one accepted live connection until the client leaves (see the module docstring)."""
    pending: deque[tuple[int, bytes]] = deque()
    wake = asyncio.Event()
    counts = {"received": 0, "dropped": 0}
    closed = False
    send_lock = asyncio.Lock()
    loop = asyncio.get_running_loop()
    executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vf-live")
    session = _Session(bundle, settings, options)

    async def send(reply: dict) -> None:
        async with send_lock:
            await websocket.send_bytes(msgpack.packb(reply, use_bin_type=True))

    async def receive() -> None:
        nonlocal closed
        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    break
                seq = counts["received"]
                counts["received"] += 1
                data = message.get("bytes")
                if data is None:
                    await send({"type": "error", "seq": seq, "message": "expected a binary msgpack message, got text"})
                    continue
                if len(pending) >= settings.live_max_pending:
                    pending.popleft()
                    counts["dropped"] += 1
                    stats.add(dropped=1)
                pending.append((seq, data))
                wake.set()
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            closed = True
            wake.set()

    receiver = asyncio.create_task(receive(), name="live-receive")
    try:
        while not (closed and not pending):
            if not pending:
                await wake.wait()
                wake.clear()
                continue
            seq, data = pending.popleft()
            try:
                fields = await loop.run_in_executor(executor, session.process, data)
            except BadFrame as exc:
                await send({"type": "error", "seq": seq, "message": str(exc)})
                continue
            except Exception as exc:  # noqa: BLE001 - reported to this client; the server goes on
                await send({"type": "error", "seq": seq, "message": f"internal error: {type(exc).__name__}: {exc}"})
                await websocket.close(code=1011, reason="internal error")
                break
            stats.add(frames=1)
            if closed:
                break
            await send({**fields, "type": "live", "seq": seq, "dropped": counts["dropped"]})
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        receiver.cancel()
        await asyncio.gather(receiver, return_exceptions=True)
        executor.shutdown(wait=False, cancel_futures=True)
