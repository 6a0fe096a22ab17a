"""FastAPI application: REST for models and jobs, WebSocket pose streams, live mode, health and metrics.

:func:`create_app` builds the app for a :class:`Settings` from the routers of :mod:`service.routes`
(one per area); the lifespan opens the store, starts the model registry (built-in models) and the
job workers, and stops them again. The backend is chosen there, once: SQLite and in-process
workers (the default), or Redis with ``settings.redis_url`` (:func:`open_backend`); the routes
only see the :class:`service.store.StateStore` and :class:`service.jobs.JobQueue` protocols. :func:`write_openapi` writes the served OpenAPI document
(``openapi.yaml``, ``make openapi``).
"""

from __future__ import annotations

import asyncio
import json
import logging
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI

from . import __version__
from .auth import ApiKeyAuth, document_security
from .errors import install_error_handlers
from .jobs import JobManager, JobQueue
from .live import LiveStats
from .redis_jobs import OUTAGE_S, RedisJobQueue, retrying
from .redis_store import RedisStore
from .registry import ModelRegistry
from .routes import health, jobs, live, models, samples, streams
from .settings import Settings
from .store import StateStore, Store
from .uploads import FORM_OVERHEAD_BYTES, BodyLimit
from .web import mount_web

log = logging.getLogger("vfriend.app")

DESCRIPTION = """
Upload a video of one person; get back a virtual partner who reacts to them — the composited
video, and the tracked person's and the friend's 3D poses as a stream while the job runs.

**Errors** are always `{"error": {"code", "message", "field"?}}`.

**Auth**: with `VFRIEND_API_KEY` set, every route needs `Authorization: Bearer <key>`
(WebSockets may pass `?token=<key>` instead: browsers cannot set headers on them) — except
`/healthz`, the viewer page (`/`, `/static/...`) and these docs.

**WebSockets** (not describable in OpenAPI; both send binary msgpack messages):

- `WS /v1/jobs/{job_id}/stream[?from=N]` — one message per frame, in order, from frame
  position `N` (default 0): `{"type": "frame", "frame", "timestamp", "a_pose", "b_pose",
  "state", "confidence", "published_at"?, "sent_at"}` (poses: 14 × [x, y, z] metres, world,
  y up, or null; `published_at`: the server's Unix time when the pipeline produced the frame,
  on frames streamed live; `sent_at`: when the server sent the message), then one
  `{"type": "summary", "state", ...}` and a normal close. A late or reconnecting client gets
  every frame from `N` on, none lost or repeated; many clients may watch one job. Refused
  with HTTP 401 / 404 / 422 before the upgrade (error body as above).
- `WS /v1/live?model=ID[&lag=0&layers=L&particles=P&warmup=15]` — send
  `{"jpeg": <bytes>, "t": <any>}` per webcam frame; each processed frame is answered with
  `{"type": "live", "seq", "frame", "a_pose", "b_pose", "state", "confidence", "learning",
  "dropped", "t"}`; frames it cannot keep up with are dropped (the oldest waiting first) and
  counted in `dropped`; a message it cannot use is answered `{"type": "error", "seq",
  "message"}` and the connection stays open.
"""


async def open_backend(settings: Settings) -> tuple[StateStore, ModelRegistry, JobQueue]:
    """The state store, model registry and job queue for ``settings``: SQLite and in-process
    workers, or (``settings.redis_url``) Redis shared with other replicas and workers."""
    if settings.redis_url:
        store = RedisStore(settings.redis_url)
        await asyncio.to_thread(retrying, store.ping, f"connecting to {settings.redis_url}", OUTAGE_S)
        registry = ModelRegistry(settings, store)
        return store, registry, RedisJobQueue(settings, store, registry)
    for leftover in settings.uploads_dir.iterdir():  # motion uploads a stopped server never trained on
        leftover.unlink(missing_ok=True)
    store = Store(settings.database)
    registry = ModelRegistry(settings, store)
    return store, registry, JobManager(settings, store, registry)


@asynccontextmanager
async def lifespan(app: FastAPI):
    """Open the store, start the model registry and the job workers; stop them again on the way out."""
    settings: Settings = app.state.settings
    for folder in (settings.data_dir, settings.uploads_dir):
        folder.mkdir(parents=True, exist_ok=True)
    store, registry, job_queue = await open_backend(settings)
    app.state.store, app.state.registry, app.state.jobs = store, registry, job_queue
    await registry.start()
    await job_queue.start()
    if settings.redis_url:
        log.info("serving from %s on %s (jobs run here: %s, auth %s)", settings.data_dir, settings.redis_url,
                 job_queue.worker.concurrency if job_queue.worker else 0, "on" if settings.api_key else "off")
    else:
        log.info("serving from %s (concurrency %d, auth %s)", settings.data_dir, settings.concurrency,
                 "on" if settings.api_key else "off")
    try:
        yield
    finally:
        await job_queue.stop()
        await registry.stop()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for ``settings`` (default: :meth:`Settings.from_env`)."""
    settings = settings or Settings.from_env()
    app = FastAPI(title="Virtual Friend", version=__version__, description=DESCRIPTION.strip(), lifespan=lifespan,
                  summary="A virtual partner who reacts to the person in your video: REST uploads, WebSocket pose streams.")
    app.state.settings = settings
    app.state.live = LiveStats()
    app.add_middleware(BodyLimit, max_bytes=settings.max_upload_bytes + FORM_OVERHEAD_BYTES, limit_bytes=settings.max_upload_bytes)
    app.add_middleware(ApiKeyAuth, settings=settings)  # added last, so it runs first
    install_error_handlers(app)
    # The order of inclusion is the order of the paths in the OpenAPI document.
    app.include_router(health.router)
    app.include_router(models.router)
    app.include_router(jobs.router)
    app.include_router(samples.router)
    app.include_router(streams.router)
    app.include_router(live.router)
    mount_web(app)
    document_security(app)
    return app


def write_openapi(path: str | Path = "openapi.yaml") -> Path:
    """Write the served OpenAPI document as YAML (``make openapi``); returns the path."""
    path = Path(path)
    path.write_text(openapi_yaml())
    return path


def openapi_yaml() -> str:
    """The served OpenAPI document as YAML text (multi-line descriptions as literal blocks)."""
    import yaml  # here, not at the top: PyYAML is only a dev dependency, which serving does not need

    class Dumper(yaml.SafeDumper):
        pass

    def string(dumper, value: str):
        style = "|" if "\n" in value else None
        return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)

    Dumper.add_representer(str, string)
    spec = create_app(Settings(data_dir=Path("unused-data-dir"))).openapi()
    return yaml.dump(json.loads(json.dumps(spec)), Dumper=Dumper, sort_keys=False, allow_unicode=True, width=100)
