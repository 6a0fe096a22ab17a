"""Sample routes (``/v1/samples…``): the sample videos the server offers — its data dir's
``samples/`` and the folders of ``vfriend serve --samples DIR`` — listed and downloaded."""

from __future__ import annotations

import asyncio
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from ..errors import ApiError
from ..schemas import Sample, SampleList
from ..settings import Settings
from .common import AUTH_ERRORS, ERRORS, NOT_FOUND, VIDEO_SUFFIXES
from .deps import SettingsDep

router = APIRouter(tags=["samples"])


def _samples(settings: Settings) -> dict[str, Path]:
    """Sample name (``FOLDER-FILE``; the first of equal names wins) → video file."""
    found: dict[str, Path] = {}
    for folder in (settings.data_dir / "samples", *settings.sample_dirs):
        for path in sorted(Path(folder).glob("*")):
            if path.suffix.lower() in VIDEO_SUFFIXES and path.is_file():
                found.setdefault(f"{Path(folder).name}-{path.name}", path)
    return found


@router.get("/v1/samples", response_model=SampleList, responses=AUTH_ERRORS)
async def list_samples(settings: SettingsDep) -> SampleList:
    """Sample videos the server offers (the data dir's ``samples/`` and ``vfriend serve --samples DIR``)."""
    names = await asyncio.to_thread(_samples, settings)
    return SampleList(samples=[Sample(name=name, url=f"/v1/samples/{name}") for name in names])


@router.get("/v1/samples/{name}", response_class=FileResponse,
            responses={**ERRORS, **NOT_FOUND, 200: {"content": {"video/mp4": {}}, "description": "the sample video"}})
async def get_sample(name: str, settings: SettingsDep):
    path = (await asyncio.to_thread(_samples, settings)).get(name)
    if path is None:
        raise ApiError(404, "not_found", f"no sample '{name}'", "name")
    return FileResponse(path, filename=path.name)
