"""What several routers share: the error responses they declare, looking a row up or answering 404,
the conversions of store rows to response models, integer parameters read by hand, and refusing a
WebSocket before the upgrade."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import TypeVar

from fastapi import WebSocket
from fastapi.responses import JSONResponse

from ..errors import ApiError
from ..schemas import ErrorResponse, JobInfo, JobOptions, ModelInfo, StageFigures
from ..store import JobRow, ModelRow
from ..uploads import error_body

#: Video file extensions kept for a saved input and offered as samples (other inputs are saved as ``input.video``).
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".webm", ".mkv", ".avi")

AUTH_ERRORS = {401: {"model": ErrorResponse, "description": "missing or wrong API key"}}
ERRORS = {**AUTH_ERRORS, 422: {"model": ErrorResponse, "description": "a malformed parameter (the field is named)"}}
NOT_FOUND = {404: {"model": ErrorResponse, "description": "no such job or model"}}

Row = TypeVar("Row")


async def row_or_404(lookup: Callable[[str], Row | None], key: str, what: str, field: str) -> Row:
    """``lookup(key)`` (a store query, run on a thread), or :class:`ApiError` 404 "no {what} '{key}'" naming ``field``."""
    row = await asyncio.to_thread(lookup, key)
    if row is None:
        raise ApiError(404, "not_found", f"no {what} '{key}'", field)
    return row


def job_info(job: JobRow) -> JobInfo:
    base = f"/v1/jobs/{job.id}"
    total = job.frames_total or 0
    progress = 1.0 if job.state == "done" else (min(1.0, job.frames_done / total) if total else 0.0)
    return JobInfo(
        id=job.id, state=job.state, model=job.model_id, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at, progress=progress, frames_done=job.frames_done, frames_total=job.frames_total,
        options=JobOptions(**{k: job.options[k] for k in JobOptions.model_fields if k in job.options}),
        stages={k: StageFigures(**v) for k, v in (job.stages or {}).items()},
        summary=job.summary, error=job.error, input_name=job.upload_name, worker=job.worker, attempts=job.attempts, status_url=base, stream_url=f"{base}/stream",
        video_url=f"{base}/video", poses_url=f"{base}/poses",
    )


def model_info(row: ModelRow) -> ModelInfo:
    return ModelInfo(id=row.id, name=row.name, action=row.action, state=row.state, builtin=row.builtin,
                     source=row.source, created_at=row.created_at, meta=row.meta, error=row.error,
                     status_url=f"/v1/models/{row.id}")


def form_int(value, field: str, default: int | None, low: int, high: int) -> int | None:
    """``value`` (a form field or query parameter read by hand) as an integer in ``[low, high]``,
    ``default`` when missing or blank; :class:`ApiError` 422 naming ``field`` otherwise."""
    if value is None or str(value).strip() == "":
        return default
    try:
        number = int(str(value))
    except ValueError:
        raise ApiError(422, "invalid_request", f"{field}: expected an integer, got {str(value)[:40]!r}", field) from None
    if not low <= number <= high:
        raise ApiError(422, "invalid_request", f"{field}: expected {low} to {high}, got {number}", field)
    return number


async def refuse(websocket: WebSocket, status: int, code: str, message: str, field: str | None = None) -> None:
    """Refuse a WebSocket before the upgrade: an HTTP error response where the server supports
    it (uvicorn does), else accept and close with code 4000 + status."""
    if "websocket.http.response" in websocket.scope.get("extensions", {}):
        await websocket.send_denial_response(JSONResponse(error_body(code, message, field), status_code=status))
    else:
        await websocket.accept()
        await websocket.close(code=4000 + status, reason=message[:120])
