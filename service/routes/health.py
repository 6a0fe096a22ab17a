"""Health routes: liveness (``/healthz``, always open), readiness (``/readyz``) and Prometheus ``/metrics``."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter
from fastapi.responses import JSONResponse, PlainTextResponse

from ..schemas import Health, Readiness
from .common import AUTH_ERRORS
from .deps import JobsDep, LiveStatsDep, RegistryDep, StoreDep

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> Health:
    """Liveness: the process answers. Never needs the API key."""
    return Health(status="ok")


@router.get("/readyz", response_model=Readiness,
            responses={**AUTH_ERRORS, 503: {"model": Readiness, "description": "built-in models are still being built (or failed)"}})
async def readyz(registry: RegistryDep, jobs: JobsDep):
    """Readiness: 200 once every built-in model is trained and jobs can run, 503 before."""
    models = registry.builtin_states()
    ready = all(state == "ready" for state in models.values())
    body = Readiness(ready=ready, models=models, queued_jobs=jobs.queued, running_jobs=jobs.running)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)


@router.get("/metrics", response_class=PlainTextResponse, responses={401: {
    "description": "missing or wrong API key",
    "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}}})
async def metrics(store: StoreDep, jobs: JobsDep, live: LiveStatsDep) -> str:
    """Prometheus text: jobs by state, frames processed, stage frames per second, live mode."""
    counts = await asyncio.to_thread(store.count_jobs_by_state)
    lines = ["# HELP vfriend_jobs Jobs by state.", "# TYPE vfriend_jobs gauge"]
    lines += [f'vfriend_jobs{{state="{s}"}} {n}' for s, n in counts.items()]
    lines += ["# HELP vfriend_frames_processed_total Video frames finished by jobs since the server started.",
              "# TYPE vfriend_frames_processed_total counter", f"vfriend_frames_processed_total {jobs.frames_processed}",
              "# HELP vfriend_stage_fps Frames per second of each pipeline stage, as last reported by a job.",
              "# TYPE vfriend_stage_fps gauge"]
    lines += [f'vfriend_stage_fps{{stage="{name}"}} {fps:.3f}' for name, fps in sorted(jobs.stage_fps.items())]
    lines += ["# HELP vfriend_live_sessions Live connections open.", "# TYPE vfriend_live_sessions gauge",
              f"vfriend_live_sessions {live.sessions}",
              "# HELP vfriend_live_frames_total Live frames processed.", "# TYPE vfriend_live_frames_total counter",
              f"vfriend_live_frames_total {live.frames}",
              "# HELP vfriend_live_frames_dropped_total Live frames dropped because the server was busy.",
              "# TYPE vfriend_live_frames_dropped_total counter", f"vfriend_live_frames_dropped_total {live.dropped}"]
    return "\n".join(lines) + "\n"
