"""FastAPI application: REST for models and jobs, WebSocket pose streams, live mode, health and metrics.

:func:`create_app` builds the app for a :class:`Settings`; the lifespan opens the store, starts
the model registry (built-in models) and the job workers, and stops them again.
:func:`write_openapi` writes the served OpenAPI document (``openapi.yaml``, ``make openapi``).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import shutil
import time
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated

import msgpack
from fastapi import Depends, FastAPI, File, Form, Query, Request, UploadFile, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.websockets import WebSocketDisconnect

from pipeline.errors import InputError
from pipeline.skeleton import N_JOINTS

from . import __version__
from .jobs import JobManager, QueueFull
from .live import LiveOptions, LiveStats, serve_live
from .registry import ModelNotReady, ModelRegistry, UnknownModel
from .schemas import (
    ErrorResponse, Health, JobCreated, JobInfo, JobList, JobOptions, ModelInfo, ModelList, Readiness, Sample, SampleList,
    StageFigures, SynthModelRequest,
)
from .settings import Settings
from .store import JOB_STATES, JobRow, ModelRow, Store, new_id
from .uploads import BodyLimit, FORM_OVERHEAD_BYTES, VideoRejected, answer_early, check_video, error_body, save_upload

log = logging.getLogger("vfriend.app")

#: Video file extensions kept for the saved input (anything else is saved as ``input.video``).
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".webm", ".mkv", ".avi")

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

AUTH_ERRORS = {401: {"model": ErrorResponse, "description": "missing or wrong API key"}}
ERRORS = {**AUTH_ERRORS, 422: {"model": ErrorResponse, "description": "a malformed parameter (the field is named)"}}
NOT_FOUND = {404: {"model": ErrorResponse, "description": "no such job or model"}}


class ApiError(Exception):
    """An error answered as ``{"error": {"code", "message", "field"?}}`` with HTTP ``status``."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None):
        self.status, self.code, self.message, self.field = status, code, message, field


def _first_validation_error(errors: list[dict], prefixes=("body", "query", "path", "form", "header")) -> tuple[str | None, str]:
    first = errors[0] if errors else {}
    location = [str(p) for p in first.get("loc", ()) if p not in prefixes]
    field = ".".join(location) or None
    message = first.get("msg", "invalid request")
    return field, f"{field}: {message}" if field else message


# --- dependencies -----------------------------------------------------------------------------
def get_store(request: Request) -> Store:
    return request.app.state.store


def get_jobs(request: Request) -> JobManager:
    return request.app.state.jobs


def get_registry(request: Request) -> ModelRegistry:
    return request.app.state.registry


def key_matches(settings: Settings, presented: str | None) -> bool:
    """True if auth is off, or ``presented`` equals the API key (compared in constant time)."""
    if settings.api_key is None:
        return True
    return presented is not None and hmac.compare_digest(presented.encode(), settings.api_key.encode())


def _bearer(headers) -> str | None:
    header = headers.get("authorization", "")
    return header[7:].strip() if header[:7].lower() == "bearer " else None


#: Paths open without the API key: liveness, the viewer page and its files, the API docs.
OPEN_PATHS = ("/healthz", "/", "/docs", "/redoc", "/openapi.json")
OPEN_PREFIXES = ("/static/",)


class ApiKeyAuth:
    """ASGI middleware: with an API key configured, 401 for requests and WebSockets without it.

    HTTP requests send ``Authorization: Bearer <key>``; WebSockets may send ``?token=<key>``.
    The check runs before the app reads a request body, so an unauthorised upload is never stored.
    """

    def __init__(self, app, settings: Settings):
        self.app, self.settings = app, settings

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket") or self.settings.api_key is None:
            return await self.app(scope, receive, send)
        path = scope.get("path", "")
        if path in OPEN_PATHS or path.startswith(OPEN_PREFIXES):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope.get("headers") or []}
        presented = _bearer(headers)
        if presented is None and scope["type"] == "websocket":
            from urllib.parse import parse_qs

            presented = (parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token") or [None])[0]
        if key_matches(self.settings, presented):
            return await self.app(scope, receive, send)
        body = error_body("unauthorized", "missing or wrong API key: send 'Authorization: Bearer <key>'"
                                          + (" or ?token=<key>" if scope["type"] == "websocket" else ""))
        if scope["type"] == "http":
            return await answer_early(scope, receive, send, 401, body)
        await receive()  # the websocket.connect message
        if "websocket.http.response" in scope.get("extensions", {}):
            data = json.dumps(body).encode()
            await send({"type": "websocket.http.response.start", "status": 401,
                        "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(data)).encode())]})
            await send({"type": "websocket.http.response.body", "body": data})
        else:
            await send({"type": "websocket.close", "code": 4401, "reason": "missing or wrong API key"})
StoreDep = Annotated[Store, Depends(get_store)]
JobsDep = Annotated[JobManager, Depends(get_jobs)]
RegistryDep = Annotated[ModelRegistry, Depends(get_registry)]


def _job_info(job: JobRow) -> JobInfo:
    base = f"/v1/jobs/{job.id}"
    total = job.frames_total or 0
    progress = 1.0 if job.state == "done" else (min(1.0, job.frames_done / total) if total else 0.0)
    return JobInfo(
        id=job.id, state=job.state, model=job.model_id, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at, progress=progress, frames_done=job.frames_done, frames_total=job.frames_total,
        options=JobOptions(**{k: job.options[k] for k in JobOptions.model_fields if k in job.options}),
        stages={k: StageFigures(**v) for k, v in (job.stages or {}).items()},
        summary=job.summary, error=job.error, input_name=job.upload_name, status_url=base, stream_url=f"{base}/stream",
        video_url=f"{base}/video", poses_url=f"{base}/poses",
    )


def _model_info(row: ModelRow) -> ModelInfo:
    return ModelInfo(id=row.id, name=row.name, action=row.action, state=row.state, builtin=row.builtin,
                     source=row.source, created_at=row.created_at, meta=row.meta, error=row.error,
                     status_url=f"/v1/models/{row.id}")


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service for ``settings`` (default: :meth:`Settings.from_env`)."""
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        for folder in (settings.data_dir, settings.uploads_dir):
            folder.mkdir(parents=True, exist_ok=True)
        for leftover in settings.uploads_dir.iterdir():  # motion uploads a stopped server never trained on
            leftover.unlink(missing_ok=True)
        store = Store(settings.database)
        registry = ModelRegistry(settings, store)
        jobs = JobManager(settings, store, registry)
        app.state.store, app.state.registry, app.state.jobs = store, registry, jobs
        await registry.start()
        await jobs.start()
        log.info("serving from %s (concurrency %d, auth %s)", settings.data_dir, settings.concurrency,
                 "on" if settings.api_key else "off")
        try:
            yield
        finally:
            await jobs.stop()
            await registry.stop()

    app = FastAPI(title="Virtual Friend", version=__version__, description=DESCRIPTION.strip(), lifespan=lifespan,
                  summary="A virtual partner who reacts to the person in your video: REST uploads, WebSocket pose streams.")
    app.state.settings = settings
    app.state.live = LiveStats()
    app.add_middleware(BodyLimit, max_bytes=settings.max_upload_bytes + FORM_OVERHEAD_BYTES)
    app.add_middleware(ApiKeyAuth, settings=settings)  # added last, so it runs first

    # --- errors ------------------------------------------------------------------------------
    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return JSONResponse(error_body(exc.code, exc.message, exc.field), status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        field, message = _first_validation_error(list(exc.errors()))
        return JSONResponse(error_body("invalid_request", message, field), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        codes = {400: "bad_request", 404: "not_found", 405: "method_not_allowed", 413: "too_large"}
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:  # every method of the path, not only those of the first route matched
            headers["Allow"] = ", ".join(_allowed_methods(request))
        return JSONResponse(error_body(codes.get(exc.status_code, "http_error"), str(exc.detail)), status_code=exc.status_code,
                            headers=headers)

    @app.exception_handler(Exception)
    async def _internal_error(request: Request, exc: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse(error_body("internal_error", f"{type(exc).__name__}: {exc}"), status_code=500)

    # --- health ------------------------------------------------------------------------------
    @app.get("/healthz", response_model=Health, tags=["health"])
    async def healthz() -> Health:
        """Liveness: the process answers. Never needs the API key."""
        return Health(status="ok")

    @app.get("/readyz", response_model=Readiness, tags=["health"],
             responses={**AUTH_ERRORS, 503: {"model": Readiness, "description": "built-in models are still being built (or failed)"}})
    async def readyz(registry: RegistryDep, jobs: JobsDep):
        """Readiness: 200 once every built-in model is trained and jobs can run, 503 before."""
        models = registry.builtin_states()
        ready = all(state == "ready" for state in models.values())
        body = Readiness(ready=ready, models=models, queued_jobs=jobs.queued, running_jobs=jobs.running)
        return JSONResponse(body.model_dump(), status_code=200 if ready else 503)

    @app.get("/metrics", response_class=PlainTextResponse, tags=["health"], responses={401: {
        "description": "missing or wrong API key",
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}}})
    async def metrics(store: StoreDep, jobs: JobsDep) -> str:
        """Prometheus text: jobs by state, frames processed, stage frames per second, live mode."""
        live: LiveStats = app.state.live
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

    # --- models ------------------------------------------------------------------------------
    @app.get("/v1/models", response_model=ModelList, tags=["models"], responses=AUTH_ERRORS)
    async def list_models(store: StoreDep) -> ModelList:
        """Every model: the built-in ones first, then by creation time."""
        return ModelList(models=[_model_info(r) for r in await asyncio.to_thread(store.models)])

    @app.post(
        "/v1/models", response_model=ModelInfo, status_code=202, tags=["models"],
        responses={**ERRORS, 413: {"model": ErrorResponse, "description": "upload over the size limit"},
                   415: {"model": ErrorResponse, "description": "neither JSON nor a multipart upload of .npz / .bvh files"}},
        openapi_extra={"requestBody": {"required": True, "content": {
            "application/json": {"schema": SynthModelRequest.model_json_schema()},
            "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
                "file": {"type": "array", "items": {"type": "string", "format": "binary"}, "minItems": 1, "maxItems": 2,
                         "description": "one native .npz interaction file (vfriend data synth), or a BVH pair (A's then B's)"},
                "action": {"type": "string", "description": "the action to train, where the data holds several"},
                "name": {"type": "string", "maxLength": 200},
                "seed": {"type": "integer", "minimum": 0},
                "n_states": {"type": "integer", "minimum": 2, "maximum": 60,
                             "description": "HMM states (default: chosen by BIC among 20, 25, ..., 40)"}}}},
        }}},
    )
    async def create_model(request: Request, registry: RegistryDep) -> ModelInfo:
        """Train a model in the background — from the synthesiser (JSON body) or from uploaded motion
        files (multipart) — answered 202 at once; poll ``status_url`` until ``ready`` or ``failed``."""
        content_type = request.headers.get("content-type", "").lower()
        if content_type.startswith("application/json"):
            try:
                body = SynthModelRequest.model_validate_json(await request.body())
            except ValidationError as exc:
                field, message = _first_validation_error(exc.errors())
                raise ApiError(422, "invalid_request", message, field) from None
            return _model_info(registry.create_from_synth(body.synth, body.takes, body.seed, body.n_states))
        if content_type.startswith("multipart/form-data"):
            return _model_info(await _model_from_upload(request, registry))
        raise ApiError(415, "unsupported_media_type",
                       "send JSON {\"synth\": ACTION, ...} or a multipart upload with 'file'", "content-type")

    async def _model_from_upload(request: Request, registry: ModelRegistry) -> ModelRow:
        try:
            form = await request.form(max_files=2, max_fields=10)
        except Exception as exc:  # noqa: BLE001 - a malformed multipart body is the client's error
            raise ApiError(422, "invalid_request", f"the multipart body cannot be parsed: {exc}", "file") from None
        uploads = [f for f in form.getlist("file") if hasattr(f, "read")]
        if not uploads:
            raise ApiError(422, "invalid_request", "file: upload one .npz file or two .bvh files", "file")
        suffixes = [Path(f.filename or "").suffix.lower() for f in uploads]
        if not (suffixes == [".npz"] or suffixes == [".bvh", ".bvh"]):
            raise ApiError(415, "unsupported_media_type", f"file: expected one .npz or two .bvh files, got {suffixes}", "file")
        seed = _form_int(form.get("seed"), "seed", 0, 0, 2**31 - 1)
        n_states = _form_int(form.get("n_states"), "n_states", None, 2, 60)
        action = str(form.get("action") or "").strip() or None
        client_names = [Path(f.filename or "upload").name[:200] for f in uploads]
        saved = []
        for upload, suffix in zip(uploads, suffixes):
            target = settings.uploads_dir / f"{new_id()}{suffix}"  # never the client's file name
            await save_upload(upload, target)
            saved.append(target)
        name = str(form.get("name") or ", ".join(client_names))[:200]
        return registry.create_from_files(saved, client_names, name=name, action=action, seed=seed, n_states=n_states)

    def _form_int(value, field: str, default: int | None, low: int, high: int) -> int | None:
        if value is None or str(value).strip() == "":
            return default
        try:
            number = int(str(value))
        except ValueError:
            raise ApiError(422, "invalid_request", f"{field}: expected an integer, got {str(value)[:40]!r}", field) from None
        if not low <= number <= high:
            raise ApiError(422, "invalid_request", f"{field}: expected {low} to {high}, got {number}", field)
        return number

    @app.get("/v1/models/{model_id}", response_model=ModelInfo, tags=["models"],
             responses={**ERRORS, **NOT_FOUND})
    async def get_model(model_id: str, store: StoreDep) -> ModelInfo:
        row = await asyncio.to_thread(store.model, model_id)
        if row is None:
            raise ApiError(404, "not_found", f"no model '{model_id}'", "model_id")
        return _model_info(row)

    @app.delete("/v1/models/{model_id}", status_code=204, tags=["models"],
                responses={**ERRORS, **NOT_FOUND, 409: {"model": ErrorResponse, "description": "a built-in model"}})
    async def delete_model(model_id: str, store: StoreDep, registry: RegistryDep) -> Response:
        """Remove a model and its file (built-in models cannot be removed)."""
        row = await asyncio.to_thread(store.model, model_id)
        if row is None:
            raise ApiError(404, "not_found", f"no model '{model_id}'", "model_id")
        if row.builtin:
            raise ApiError(409, "builtin_model", f"'{model_id}' is a built-in model and cannot be deleted", "model_id")
        await registry.delete(model_id)
        return Response(status_code=204)

    # --- jobs --------------------------------------------------------------------------------
    @app.post("/v1/jobs", response_model=JobCreated, status_code=201, tags=["jobs"],
              responses={**ERRORS, **NOT_FOUND,
                         409: {"model": ErrorResponse, "description": "the model is not ready"},
                         422: {"model": ErrorResponse, "description": "a malformed field, a video that does not decode or is "
                                                                       "over the duration / frame size limits, or a model "
                                                                       "not of the 14-vertex body"},
                         413: {"model": ErrorResponse, "description": "upload over the size limit"},
                         415: {"model": ErrorResponse, "description": "not a video (empty, or no known container)"},
                         503: {"model": ErrorResponse, "description": "too many jobs are waiting"}})
    async def create_job(
        store: StoreDep,
        jobs: JobsDep,
        video: Annotated[UploadFile, File(description="the video of one person, static camera (mp4, mov, webm, mkv, avi)")],
        model: Annotated[str, Form(min_length=1, max_length=100, description="model id, e.g. synth-handshake")],
        lag: Annotated[int, Form(ge=0, le=120, description="trellis lag in frames")] = 10,
        layers: Annotated[int, Form(ge=1, le=30, description="annealing layers of the tracker")] = 10,
        particles: Annotated[int, Form(ge=16, le=4096, description="particles per layer")] = 256,
        estimate_size: Annotated[bool, Form(description="the tracker estimates the person's size against the "
                                                        "model's from the silhouettes (default: the model's size)")] = False,
    ) -> JobCreated:
        """Upload a video and start a job: 201 with where to watch it. The video is checked by
        decoding it first; limits on size, duration and frame size apply."""
        row = await asyncio.to_thread(store.model, model)
        if row is None:
            raise ApiError(404, "not_found", f"no model '{model}'", "model")
        if row.state != "ready":
            raise ApiError(409, "model_not_ready", f"model '{model}' is {row.state}" + (f": {row.error}" if row.error else ""), "model")
        if row.meta.get("joints", N_JOINTS) != N_JOINTS:
            raise ApiError(422, "unsuitable_model", f"model '{model}' is for {row.meta['joints']} joints; tracking video "
                                                    f"needs a model of the canonical {N_JOINTS}-vertex body", "model")
        job_id = new_id()
        directory = jobs.job_dir(job_id)
        directory.mkdir(parents=True)
        suffix = Path(video.filename or "").suffix.lower()
        target = directory / f"input{suffix if suffix in VIDEO_SUFFIXES else '.video'}"  # never the client's name
        try:
            await save_upload(video, target)
            info = await asyncio.to_thread(check_video, target, settings)
        except VideoRejected as exc:
            await asyncio.to_thread(shutil.rmtree, directory, True)
            raise ApiError(exc.status, exc.code, exc.message, "video") from None
        except BaseException:
            await asyncio.to_thread(shutil.rmtree, directory, True)
            raise
        options = {"lag": lag, "layers": layers, "particles": particles, "estimate_size": estimate_size}
        await asyncio.to_thread(store.add_job, job_id, model, options, (video.filename or "")[:200], info.frames)
        try:
            jobs.submit(job_id)
        except QueueFull as exc:
            store.delete_job(job_id)
            await asyncio.to_thread(shutil.rmtree, directory, True)
            raise ApiError(503, "busy", str(exc)) from None
        base = f"/v1/jobs/{job_id}"
        return JobCreated(id=job_id, status_url=base, stream_url=f"{base}/stream", video_url=f"{base}/video")

    @app.get("/v1/jobs", response_model=JobList, tags=["jobs"], responses=ERRORS)
    async def list_jobs(
        store: StoreDep,
        limit: Annotated[int, Query(ge=1, le=200)] = 50,
        offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
        state: Annotated[str | None, Query(pattern="^(" + "|".join(JOB_STATES) + ")$")] = None,
    ) -> JobList:
        """Jobs, newest first, ``limit`` at a time from ``offset``; optionally only those in ``state``."""
        rows, total = await asyncio.to_thread(store.jobs, limit, offset, state)
        return JobList(jobs=[_job_info(r) for r in rows], total=total, limit=limit, offset=offset)

    async def _job_or_404(store: Store, job_id: str) -> JobRow:
        job = await asyncio.to_thread(store.job, job_id)
        if job is None:
            raise ApiError(404, "not_found", f"no job '{job_id}'", "job_id")
        return job

    @app.get("/v1/jobs/{job_id}", response_model=JobInfo, tags=["jobs"], responses={**ERRORS, **NOT_FOUND})
    async def get_job(job_id: str, store: StoreDep) -> JobInfo:
        """State, progress, per-stage figures (live while it runs), the summary once done, the error if it failed."""
        return _job_info(await _job_or_404(store, job_id))

    @app.get("/v1/jobs/{job_id}/video", tags=["jobs"], response_class=FileResponse,
             responses={**ERRORS, **NOT_FOUND,
                        200: {"content": {"video/webm": {}, "video/mp4": {}}, "description": "the composited video"},
                        206: {"content": {"video/webm": {}, "video/mp4": {}}, "description": "part of it (HTTP Range)"},
                        409: {"model": ErrorResponse, "description": "the job is not done"},
                        416: {"description": "the requested range is not satisfiable"}})
    async def get_video(job_id: str, store: StoreDep, jobs: JobsDep,
                        format: Annotated[str, Query(pattern="^(webm|mp4)$", description="webm (VP8) or mp4 (MPEG-4 Part 2)")] = "webm"):
        """The composited video once the job is done; HTTP Range requests are answered 206."""
        job = await _job_or_404(store, job_id)
        path = jobs.job_dir(job_id) / f"friend.{format}"
        if job.state != "done" or not path.exists():
            raise ApiError(409, "not_ready", f"job '{job_id}' is {job.state}: the video exists once it is done", "job_id")
        return FileResponse(path, media_type=f"video/{format}", filename=f"friend-{job_id}.{format}")

    @app.get("/v1/jobs/{job_id}/poses", tags=["jobs"],
             responses={**ERRORS, **NOT_FOUND,
                        200: {"content": {"application/x-msgpack": {}, "application/json": {"schema": {
                            "type": "object", "properties": {"frames": {"type": "array", "items": {"type": "object"}},
                                                             "summary": {"type": ["object", "null"]}}}}},
                              "description": "the pose records (msgpack stream), or JSON {frames, summary} with Accept: application/json"},
                        409: {"model": ErrorResponse, "description": "the job has no poses yet"}})
    async def get_poses(job_id: str, request: Request, store: StoreDep, jobs: JobsDep):
        """The pose stream file: msgpack records back to back (the last one the summary), or JSON with
        ``Accept: application/json``. While a job runs it holds the frames done so far."""
        from pipeline.stream.posestream import read_pose_stream

        job = await _job_or_404(store, job_id)
        path = jobs.job_dir(job_id) / "poses.msgpack"
        if not path.exists():
            raise ApiError(409, "not_ready", f"job '{job_id}' is {job.state} and has no poses yet", "job_id")
        if "application/json" in request.headers.get("accept", ""):
            frames, summary = await asyncio.to_thread(read_pose_stream, path)
            return JSONResponse({"frames": frames, "summary": summary})
        return Response(await asyncio.to_thread(path.read_bytes), media_type="application/x-msgpack")

    @app.delete("/v1/jobs/{job_id}", status_code=204, tags=["jobs"], responses={**ERRORS, **NOT_FOUND})
    async def delete_job(job_id: str, store: StoreDep, jobs: JobsDep) -> Response:
        """A queued or running job is cancelled: it stops, its files are removed, and it stays
        listed as ``cancelled``. A finished job is removed with its files."""
        await _job_or_404(store, job_id)
        await jobs.delete(job_id)
        return Response(status_code=204)

    # --- samples -----------------------------------------------------------------------------
    def _samples() -> dict[str, Path]:
        found: dict[str, Path] = {}
        for folder in (settings.data_dir / "samples", *settings.sample_dirs):
            for path in sorted(Path(folder).glob("*")):
                if path.suffix.lower() in VIDEO_SUFFIXES and path.is_file():
                    found.setdefault(f"{Path(folder).name}-{path.name}", path)
        return found

    @app.get("/v1/samples", response_model=SampleList, tags=["samples"], responses=AUTH_ERRORS)
    async def list_samples() -> SampleList:
        """Sample videos the server offers (the data dir's ``samples/`` and ``vfriend serve --samples DIR``)."""
        return SampleList(samples=[Sample(name=name, url=f"/v1/samples/{name}") for name in await asyncio.to_thread(_samples)])

    @app.get("/v1/samples/{name}", tags=["samples"], response_class=FileResponse,
             responses={**ERRORS, **NOT_FOUND, 200: {"content": {"video/mp4": {}}, "description": "the sample video"}})
    async def get_sample(name: str):
        path = (await asyncio.to_thread(_samples)).get(name)
        if path is None:
            raise ApiError(404, "not_found", f"no sample '{name}'", "name")
        return FileResponse(path, filename=path.name)

    # --- websockets ----------------------------------------------------------------------------
    async def _refuse(websocket: WebSocket, status: int, code: str, message: str, field: str | None = None) -> None:
        """Refuse a WebSocket before the upgrade: an HTTP error response where the server supports
        it (uvicorn does), else accept and close with code 4000 + status."""
        if "websocket.http.response" in websocket.scope.get("extensions", {}):
            await websocket.send_denial_response(JSONResponse(error_body(code, message, field), status_code=status))
        else:
            await websocket.accept()
            await websocket.close(code=4000 + status, reason=message[:120])

    @app.websocket("/v1/jobs/{job_id}/stream")
    async def stream_job(websocket: WebSocket, job_id: str):
        """One binary msgpack message per frame (from ``?from=N``), then a summary message, then close."""
        raw = websocket.query_params.get("from", "0")
        if not raw.isdigit():
            return await _refuse(websocket, 422, "invalid_request", f"from: expected a frame number >= 0, got {raw[:20]!r}", "from")
        store: Store = websocket.app.state.store
        jobs: JobManager = websocket.app.state.jobs
        if await asyncio.to_thread(store.job, job_id) is None:
            return await _refuse(websocket, 404, "not_found", f"no job '{job_id}'", "job_id")
        await websocket.accept()
        try:
            async for record in jobs.records(job_id, int(raw)):
                record = {**record, "sent_at": time.time()}
                await websocket.send_bytes(msgpack.packb(record, use_bin_type=True))
            await websocket.close()
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass  # the client went away; the job goes on

    @app.websocket("/v1/live")
    async def live(websocket: WebSocket):
        """Live mode: send msgpack ``{"jpeg": bytes}`` frames; each processed one is answered with the tracked and the friend's pose."""
        params = websocket.query_params
        try:
            options = _live_options(params)
        except ApiError as exc:
            return await _refuse(websocket, exc.status, exc.code, exc.message, exc.field)
        stats: LiveStats = websocket.app.state.live
        if stats.sessions >= settings.max_live_sessions:
            return await _refuse(websocket, 503, "busy", f"{settings.max_live_sessions} live sessions are already open")
        registry: ModelRegistry = websocket.app.state.registry
        model_id = params.get("model", "synth-handshake")
        try:
            bundle = await asyncio.to_thread(registry.load, model_id)
            from pipeline.stream.stages import check_bundle

            check_bundle(bundle)
        except UnknownModel as exc:
            return await _refuse(websocket, 404, "not_found", str(exc), "model")
        except ModelNotReady as exc:
            return await _refuse(websocket, 409, "model_not_ready", str(exc), "model")
        except InputError as exc:
            return await _refuse(websocket, 422, "unsuitable_model", f"model: {exc.problem}", "model")
        await websocket.accept()
        await serve_live(websocket, bundle, settings, options, stats)

    def _live_options(params) -> LiveOptions:
        limits = {"lag": (0, 120), "layers": (1, 30), "particles": (16, 4096), "warmup": (1, 300)}
        values = {}
        for name, (low, high) in limits.items():
            if name in params:
                values[name] = _form_int(params[name], name, 0, low, high)
        return LiveOptions(**values)

    from .web import mount_web

    mount_web(app)
    _document_security(app)
    return app


def _allowed_methods(request: Request) -> list[str]:
    """The methods the routes of the request's path answer (for a 405's ``Allow``)."""
    from starlette.routing import Match

    methods: set[str] = set()
    for route in request.app.router.routes:
        match, _ = route.matches(request.scope)
        if match != Match.NONE and getattr(route, "methods", None):
            methods |= set(route.methods)
    return sorted(methods)


def _document_security(app: FastAPI) -> None:
    """Add the bearer scheme to the OpenAPI document: on every operation but the open ones."""
    generate = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            spec = generate()
            spec.setdefault("components", {})["securitySchemes"] = {"apiKey": {
                "type": "http", "scheme": "bearer",
                "description": "the server's VFRIEND_API_KEY (only when it is set; WebSockets may send ?token=<key>)"}}
            for path, operations in spec.get("paths", {}).items():
                for operation in operations.values():
                    operation["security"] = [] if path in OPEN_PATHS else [{"apiKey": []}]
        return app.openapi_schema

    app.openapi = openapi


def write_openapi(path: str | Path = "openapi.yaml") -> Path:
    """Write the served OpenAPI document as YAML (``make openapi``); returns the path."""
    path = Path(path)
    path.write_text(openapi_yaml())
    return path


def openapi_yaml() -> str:
    """The served OpenAPI document as YAML text (multi-line descriptions as literal blocks)."""
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    def string(dumper, value: str):
        style = "|" if "\n" in value else None
        return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)

    Dumper.add_representer(str, string)
    spec = create_app(Settings(data_dir=Path("unused-data-dir"))).openapi()
    return yaml.dump(json.loads(json.dumps(spec)), Dumper=Dumper, sort_keys=False, allow_unicode=True, width=100)
