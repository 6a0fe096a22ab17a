"""Uploads: streamed to disk under a size limit, and videos checked by decoding them."""

from __future__ import annotations

import asyncio
from pathlib import Path

from fastapi import UploadFile

from pipeline.errors import InputError
from pipeline.vision.video import VideoInfo, count_frames, probe

from .settings import Settings

CHUNK_BYTES = 1024 * 1024


class UploadTooLarge(ValueError):
    pass


async def save_upload(upload: UploadFile, target: Path, max_bytes: int) -> int:
    """Copy an upload to ``target`` in chunks, stopping (and removing the file) past ``max_bytes``."""
    written = 0
    with open(target, "wb") as out:
        while chunk := await upload.read(CHUNK_BYTES):
            written += len(chunk)
            if written > max_bytes:
                out.close()
                target.unlink(missing_ok=True)
                raise UploadTooLarge(f"the upload is larger than the limit of {max_bytes // (1024 * 1024)} MB")
            await asyncio.to_thread(out.write, chunk)
    return written


def check_video(path: Path, settings: Settings) -> VideoInfo:
    """Probe and decode the uploaded video; raise :class:`InputError` naming what is wrong.

    Checks the container, the frame size and duration against the service's limits, and that
    the frames actually decode (a truncated file is caught here, before a job is made).
    """
    info = probe(path, max_side=max(settings.max_width, settings.max_height))
    if info.width > settings.max_width or info.height > settings.max_height:
        raise InputError(path, f"frame size {info.width}x{info.height} exceeds the limit of {settings.max_width}x{settings.max_height}")
    if info.duration_s > settings.max_duration_s:
        raise InputError(path, f"duration {info.duration_s:.1f} s exceeds the limit of {settings.max_duration_s:.0f} s")
    decoded = count_frames(path, max_side=max(settings.max_width, settings.max_height))
    if decoded < max(1, int(0.9 * info.frames) - 2):
        raise InputError(path, f"only {decoded} of the {info.frames} frames the header declares decode: the file is truncated or corrupt")
    return VideoInfo(frames=decoded, fps=info.fps, width=info.width, height=info.height, duration_s=decoded / info.fps)
