"""Typed request and response bodies of the HTTP API."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

JobState = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
ModelState = Literal["training", "ready", "failed"]
Action = Literal["handshake", "push", "pull"]


class ErrorDetail(BaseModel):
    code: str = Field(description="machine-readable error code, e.g. 'not_found', 'invalid_video', 'too_large'")
    message: str = Field(description="what went wrong and what was expected")
    field: str | None = Field(default=None, description="the request field at fault, where there is one")


class ErrorResponse(BaseModel):
    """Every error the API answers: ``{"error": {"code", "message", "field"?}}``."""

    error: ErrorDetail


class SynthModelRequest(BaseModel):
    """Train a model from the built-in procedural interaction synthesiser."""

    model_config = ConfigDict(extra="forbid")
    synth: Action = Field(description="the action to synthesise")
    takes: int = Field(default=4, ge=1, le=16, description="synthesised takes to train on")
    seed: int = Field(default=0, ge=0, le=2**31 - 1, description="seed of the synthesiser and of the HMMs' initialisation")
    n_states: Annotated[int, Field(ge=2, le=60)] | None = Field(
        default=None, description="HMM states; default (null): chosen by BIC among 20, 25, ..., 40")


class ModelInfo(BaseModel):
    id: str
    name: str
    action: str | None
    state: ModelState
    builtin: bool
    source: str = Field(description="'synth:ACTION' or 'upload'")
    created_at: float = Field(description="Unix time, seconds")
    meta: dict = Field(description="training figures once ready: takes, frames, n_states, joints, fps, train_seconds")
    error: str | None = Field(default=None, description="why training failed")
    status_url: str


class ModelList(BaseModel):
    models: list[ModelInfo]


class StageFigures(BaseModel):
    """One pipeline stage's figures (latencies in milliseconds: the time a frame waited plus was processed)."""

    model_config = ConfigDict(extra="allow")
    frames: int = 0
    fps: float = 0.0
    busy_fps: float | None = None
    queue_depth: int | None = None
    max_queue_depth: int | None = None
    latency_ms_p50: float | None = None
    latency_ms_p95: float | None = None


class JobCreated(BaseModel):
    id: str
    status_url: str
    stream_url: str = Field(description="WebSocket path: one msgpack message per frame, then a summary")
    video_url: str


class JobOptions(BaseModel):
    lag: int = Field(description="trellis lag in frames")
    layers: int = Field(description="annealing layers of the tracker")
    particles: int = Field(description="particles per layer")
    estimate_size: bool = Field(default=False, description="the tracker estimates the person's size (jobs made before this option: false)")


class JobInfo(BaseModel):
    id: str
    state: JobState
    model: str
    created_at: float = Field(description="Unix time, seconds")
    started_at: float | None = None
    finished_at: float | None = None
    progress: float = Field(ge=0, le=1, description="fraction of the video's frames processed, 0..1")
    frames_done: int
    frames_total: int | None = Field(default=None, description="frames of the uploaded video (as decoded)")
    options: JobOptions
    stages: dict[str, StageFigures] = Field(description="per-stage figures, live while the job runs")
    summary: dict | None = Field(default=None, description="the run's summary once done (frames, fps, stages, ...)")
    error: str | None = None
    input_name: str | None = Field(default=None, description="the client's file name (shown only, never used as a path)")
    worker: str | None = Field(default=None, description="the worker that runs or ran it ('local': the server's own pool)")
    attempts: int = Field(default=0, ge=0, description="how many times a worker started it (more than 1: a worker died mid-job)")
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
    ready: bool = Field(description="true once every built-in model is ready")
    models: dict[str, str] = Field(description="state of each built-in model, by action")
    queued_jobs: int
    running_jobs: int
    backend: Literal["sqlite", "redis"] = Field(default="sqlite", description="where jobs and their state live")
    problem: str | None = Field(default=None, description="why the server is not ready, where it is not")


class Sample(BaseModel):
    name: str
    url: str


class SampleList(BaseModel):
    samples: list[Sample]
