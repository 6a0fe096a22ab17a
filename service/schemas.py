"""Typed request and response bodies of the HTTP API."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

JobState = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
ModelState = Literal["training", "ready", "failed"]


class ErrorDetail(BaseModel):
    code: str = Field(description="machine-readable error code, e.g. 'not_found', 'invalid_video'")
    message: str = Field(description="what went wrong and what was expected")
    field: str | None = Field(default=None, description="the request field at fault, where there is one")


class ErrorResponse(BaseModel):
    error: ErrorDetail


class SynthModelRequest(BaseModel):
    """Train a model from the built-in procedural interaction synthesiser."""

    model_config = ConfigDict(extra="forbid")
    synth: Literal["handshake", "push", "pull"]
    takes: int = Field(default=4, ge=1, le=32, description="synthesised takes to train on")
    seed: int = Field(default=0, ge=0, le=2**31 - 1)


class ModelInfo(BaseModel):
    id: str
    name: str
    action: str | None
    state: ModelState
    builtin: bool
    source: str
    created_at: float
    meta: dict
    error: str | None = None
    status_url: str


class ModelList(BaseModel):
    models: list[ModelInfo]


class StageFigures(BaseModel):
    model_config = ConfigDict(extra="allow")
    frames: int = 0
    fps: float = 0.0


class JobCreated(BaseModel):
    id: str
    status_url: str
    stream_url: str
    video_url: str


class JobInfo(BaseModel):
    id: str
    state: JobState
    model: str
    created_at: float
    started_at: float | None = None
    finished_at: float | None = None
    progress: float = Field(description="fraction of the video's frames processed, 0..1")
    frames_done: int
    frames_total: int | None = None
    options: dict
    stages: dict[str, StageFigures]
    summary: dict | None = None
    error: str | None = None
    status_url: str
    stream_url: str
    video_url: str
    poses_url: str


class JobList(BaseModel):
    jobs: list[JobInfo]
    total: int
    limit: int
    offset: int


class Health(BaseModel):
    status: Literal["ok"]


class Readiness(BaseModel):
    ready: bool
    models: dict[str, str]
    queued_jobs: int


class Sample(BaseModel):
    name: str
    url: str


class SampleList(BaseModel):
    samples: list[Sample]
