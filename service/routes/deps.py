"""Dependencies of the route handlers: what the lifespan and ``create_app`` put on ``app.state``.

Each getter takes the connection (an HTTP request or a WebSocket), so the same aliases serve both.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from ..jobs import JobQueue
from ..live import LiveStats
from ..registry import ModelRegistry
from ..settings import Settings
from ..store import StateStore


def get_settings(connection: HTTPConnection) -> Settings:
    return connection.app.state.settings


def get_store(connection: HTTPConnection) -> StateStore:
    return connection.app.state.store


def get_jobs(connection: HTTPConnection) -> JobQueue:
    return connection.app.state.jobs


def get_registry(connection: HTTPConnection) -> ModelRegistry:
    return connection.app.state.registry


def get_live_stats(connection: HTTPConnection) -> LiveStats:
    return connection.app.state.live


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[StateStore, Depends(get_store)]
JobsDep = Annotated[JobQueue, Depends(get_jobs)]
RegistryDep = Annotated[ModelRegistry, Depends(get_registry)]
LiveStatsDep = Annotated[LiveStats, Depends(get_live_stats)]
