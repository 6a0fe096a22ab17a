"""Health routes: liveness (``/healthz``, always open), readiness (``/readyz``) and Prometheus ``/metrics``."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter
from fastapi.responses import JSONResponse, PlainTextResponse

from ..schemas import Health, Readiness
from ..store import StoreUnavailable
from .common import AUTH_ERRORS
from .deps import JobsDep, LiveStatsDep, RegistryDep, StoreDep

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> Health:
    """Liveness: the process answers. Never needs the API key."""
    return Health(status="ok")


@router.get("/readyz", response_model=Readiness,
            responses={**AUTH_ERRORS, 503: {"model": Readiness, "description": "built-in models are still being built "
                                                                              "(or failed), or Redis cannot be reached"}})
async def readyz(registry: RegistryDep, jobs: JobsDep, store: StoreDep):
    """Readiness: 200 once every built-in model is trained and jobs can run, 503 before (and while Redis cannot be reached)."""
    backend = "redis" if store.shared else "sqlite"
    figures = await jobs.figures()
    try:
        models = await asyncio.to_thread(registry.builtin_states)
    except StoreUnavailable as exc:
        models, figures.reachable, figures.problem = {}, False, figures.problem or str(exc)
    ready = figures.reachable and all(state == "ready" for state in models.values())
    if figures.reachable and not ready:
        figures.problem = "built-in models: " + ", ".join(f"{a} {s}" for a, s in models.items() if s != "ready")
    body = Readiness(ready=ready, models=models, queued_jobs=figures.queued, running_jobs=figures.running,
                     backend=backend, problem=figures.problem)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)


@router.get("/metrics", response_class=PlainTextResponse, responses={401: {
    "description": "missing or wrong API key",
    "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}}})
async def metrics(store: StoreDep, jobs: JobsDep, live: LiveStatsDep) -> str:
    """Prometheus text: jobs by state, frames processed, stage frames per second, live mode; with
    Redis also the queue (length, pending entries, consumer lag), active workers and whether Redis answers."""
    figures = await jobs.figures()
    try:
        counts = await asyncio.to_thread(store.count_jobs_by_state)
    except StoreUnavailable:
        counts = {}
    lines = ["# HELP vfriend_jobs Jobs by state.", "# TYPE vfriend_jobs gauge"]
    lines += [f'vfriend_jobs{{state="{s}"}} {n}' for s, n in counts.items()]
    lines += ["# HELP vfriend_frames_processed_total Video frames finished by jobs since the server started "
              "(with Redis: by every worker).",
              "# TYPE vfriend_frames_processed_total counter", f"vfriend_frames_processed_total {figures.frames_processed}",
              "# HELP vfriend_stage_fps Frames per second of each pipeline stage, as last reported by a job.",
              "# TYPE vfriend_stage_fps gauge"]
    lines += [f'vfriend_stage_fps{{stage="{name}"}} {fps:.3f}' for name, fps in sorted(figures.stage_fps.items())]
    lines += ["# HELP vfriend_live_sessions Live connections open.", "# TYPE vfriend_live_sessions gauge",
              f"vfriend_live_sessions {live.sessions}",
              "# HELP vfriend_live_frames_total Live frames processed.", "# TYPE vfriend_live_frames_total counter",
              f"vfriend_live_frames_total {live.frames}",
              "# HELP vfriend_live_frames_dropped_total Live frames dropped because the server was busy.",
              "# TYPE vfriend_live_frames_dropped_total counter", f"vfriend_live_frames_dropped_total {live.dropped}"]
    for name, (help_text, value) in figures.gauges.items():
        lines += [f"# HELP {name} {help_text}", f"# TYPE {name} gauge", f"{name} {value:g}"]
    return "\n".join(lines) + "\n"
