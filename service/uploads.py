"""Uploads: a request-size limit, uploads copied to disk in chunks, and videos checked by decoding them.

- :class:`BodyLimit` (ASGI middleware) answers 413 to any request whose body is larger than
  the limit — at once when ``Content-Length`` declares it, or as soon as a chunked body
  passes it — so an oversize upload is never stored.
- :func:`save_upload` copies an uploaded file to a path the service chose (never the
  client's file name) in chunks, off the event loop.
- :func:`check_video` opens and decodes an uploaded video and raises :class:`VideoRejected`
  with the HTTP status, an error code and a message naming the problem.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from pathlib import Path

from fastapi import UploadFile

from pipeline.errors import InputError
from pipeline.vision.video import COUNT_SLACK_FRAMES, COUNT_TOLERANCE, VideoInfo, container_name, count_frames, probe

from .settings import Settings

#: Fewest frames a job can run on (the background is learnt from several frames).
MIN_FRAMES = 2

CHUNK_BYTES = 1024 * 1024

#: Room for the multipart framing and the small form fields next to the file, bytes.
FORM_OVERHEAD_BYTES = 64 * 1024

#: An oversize body declared by ``Content-Length`` is read and discarded up to this many bytes
#: before the 413 goes out, so that an ordinary HTTP client (which sends its whole body before
#: reading the answer) sees the 413 instead of a reset connection; beyond it the connection is
#: closed after the answer.
DRAIN_LIMIT_BYTES = 64 * 1024 * 1024

#: The containers the service accepts (as :func:`pipeline.vision.video.container_name` names them).
ACCEPTED_CONTAINERS = ("MP4/QuickTime", "Matroska/WebM", "AVI")


class UploadTooLarge(ValueError):
    """The request body passed the upload limit."""


def error_body(code: str, message: str, field: str | None = None) -> dict:
    """The service's error body ``{"error": {"code", "message", "field"?}}``."""
    detail = {"code": code, "message": message}
    if field is not None:
        detail["field"] = field
    return {"error": detail}


async def answer_early(scope, receive, send, status: int, body: dict) -> None:
    """Answer an HTTP request with a JSON ``body`` without passing it on to the app.

    A declared body is read and discarded first (up to :data:`DRAIN_LIMIT_BYTES`) so that an
    ordinary HTTP client, which sends its whole body before reading the answer, sees the answer
    instead of a reset connection.
    """
    declared = dict(scope.get("headers") or []).get(b"content-length", b"0")
    to_drain = min(int(declared) if declared.isdigit() else 0, DRAIN_LIMIT_BYTES)
    drained, more = 0, to_drain > 0
    while more and drained < to_drain:
        message = await receive()
        if message["type"] != "http.request":
            return  # the client went away
        drained += len(message.get("body", b""))
        more = message.get("more_body", False)
    data = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(data)).encode())]})
    await send({"type": "http.response.body", "body": data})


class BodyLimit:
    """ASGI middleware: 413 for request bodies over ``max_bytes``.

    Parameters
    ----------
    app : the ASGI app it wraps.
    max_bytes : the largest request body let through, bytes (the upload limit plus the multipart form's own bytes).
    limit_bytes : the upload limit the message names (default ``max_bytes``): ``VFRIEND_MAX_UPLOAD_MB``
        as set, not the allowance for the form around the file.
    """

    def __init__(self, app, max_bytes: int, limit_bytes: int | None = None):
        self.app, self.max_bytes = app, int(max_bytes)
        self.limit_bytes = self.max_bytes if limit_bytes is None else int(limit_bytes)

    def _body(self) -> dict:
        return error_body("too_large", f"the upload is larger than the limit of {self.limit_bytes / 2**20:g} MB")

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            return await answer_early(scope, receive, send, 413, self._body())

        received = 0
        exceeded = False
        started = False

        async def counting_receive():
            nonlocal received, exceeded
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    exceeded = True
                    raise UploadTooLarge(self._body()["error"]["message"])
            return message

        async def guarded_send(message):
            nonlocal started
            if exceeded:  # the app failed on the cut body: answer 413 in its place
                if message["type"] == "http.response.start" and not started:
                    started = True
                    await answer_early({}, receive, send, 413, self._body())
                return
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counting_receive, guarded_send)
        except UploadTooLarge:
            if not started:
                await answer_early({}, receive, send, 413, self._body())


async def save_upload(upload: UploadFile, target: Path) -> int:
    """Copy an uploaded file to ``target`` in chunks (the writes run off the event loop); returns bytes written."""
    written = 0
    with open(target, "wb") as out:
        while chunk := await upload.read(CHUNK_BYTES):
            written += len(chunk)
            await asyncio.to_thread(out.write, chunk)
    return written


@dataclass
class VideoRejected(Exception):
    """An uploaded video the service will not run: ``status`` (415 or 422), ``code``, ``message``."""

    status: int
    code: str
    message: str


def check_video(path: Path, settings: Settings) -> VideoInfo:
    """Check an uploaded video by decoding it; the frame count returned is the decoded one.

    Raises :class:`VideoRejected`:

    - 415 ``unsupported_video``: an empty file, or not an MP4/QuickTime, Matroska/WebM or AVI
      file (e.g. a text file renamed ``.mp4``);
    - 422 ``invalid_video``: an accepted container that does not open or decode as its header
      says (truncated, corrupt, no frames);
    - 422 ``video_too_large`` / ``video_too_long``: frame size or duration over the limits.
    """
    if path.stat().st_size == 0:
        raise VideoRejected(415, "unsupported_video", "video: the file is empty (0 bytes), expected a video")
    container = container_name(path)
    if container not in ACCEPTED_CONTAINERS:
        raise VideoRejected(415, "unsupported_video", "video: not a video file (expected MP4/QuickTime, "
                                                      "Matroska/WebM or AVI; its first bytes match none)")
    try:
        info = probe(path, max_side=1 << 30)  # the size is judged below, against the settings
        if info.width > settings.max_width or info.height > settings.max_height:
            raise VideoRejected(422, "video_too_large", f"video: frame size {info.width}x{info.height} exceeds the "
                                                        f"limit of {settings.max_width}x{settings.max_height}")
        if info.duration_s > settings.max_duration_s:
            raise VideoRejected(422, "video_too_long", f"video: duration {info.duration_s:.1f} s exceeds the limit "
                                                       f"of {settings.max_duration_s:g} s")
        decoded = count_frames(path)
    except InputError as exc:
        raise VideoRejected(422, "invalid_video", f"video: {exc.problem}") from None
    # The pipeline reads strictly: a file it would stop on is refused now, with the same tolerance.
    if abs(decoded - info.frames) > max(COUNT_SLACK_FRAMES, COUNT_TOLERANCE * info.frames):
        raise VideoRejected(422, "invalid_video", f"video: {decoded} frames decode but the header declares "
                                                  f"{info.frames}: the file is truncated or corrupt")
    if decoded < MIN_FRAMES:
        raise VideoRejected(422, "invalid_video", f"video: {decoded} frame decodes; a job needs at least {MIN_FRAMES} "
                                                  f"(the empty scene is learnt from several frames)")
    if decoded / info.fps > settings.max_duration_s:
        raise VideoRejected(422, "video_too_long", f"video: duration {decoded / info.fps:.1f} s exceeds the limit "
                                                   f"of {settings.max_duration_s:g} s")
    return VideoInfo(frames=decoded, fps=info.fps, width=info.width, height=info.height, duration_s=decoded / info.fps)
