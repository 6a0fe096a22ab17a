"""The job stream WebSocket (``WS /v1/jobs/{job_id}/stream[?from=N]``): one binary msgpack message
per frame from position ``N``, then a summary message, then a normal close. Refused with an HTTP
error before the upgrade (422 for a bad ``from``, 404 for an unknown job)."""

from __future__ import annotations

import asyncio
import time

import msgpack
from fastapi import APIRouter, WebSocket
from starlette.websockets import WebSocketDisconnect

from .common import refuse
from .deps import JobsDep, StoreDep

router = APIRouter()


@router.websocket("/v1/jobs/{job_id}/stream")
async def stream_job(websocket: WebSocket, job_id: str, store: StoreDep, jobs: JobsDep):
    """One binary msgpack message per frame (from ``?from=N``), then a summary message, then close."""
    raw = websocket.query_params.get("from", "0")
    if not raw.isdigit():
        return await refuse(websocket, 422, "invalid_request", f"from: expected a frame number >= 0, got {raw[:20]!r}", "from")
    if await asyncio.to_thread(store.job, job_id) is None:
        return await refuse(websocket, 404, "not_found", f"no job '{job_id}'", "job_id")
    await websocket.accept()
    try:
        async for record in jobs.records(job_id, int(raw)):
            record = {**record, "sent_at": time.time()}
            await websocket.send_bytes(msgpack.packb(record, use_bin_type=True))
        await websocket.close()
    except (WebSocketDisconnect, RuntimeError, OSError):
        pass  # the client went away; the job goes on
