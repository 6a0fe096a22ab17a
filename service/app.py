"""FastAPI application: REST for models and jobs, WebSocket pose streams, live mode, health and metrics.

All errors are JSON ``{"error": {"code", "message", "field"?}}``. With ``VFRIEND_API_KEY`` set,
every route but ``/healthz`` needs ``Authorization: Bearer <key>`` (WebSockets may pass
``?token=<key>`` instead, since browsers cannot set headers on them).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import shutil
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated

import msgpack
from fastapi import Depends, FastAPI, File, Form, Query, Request, UploadFile, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from pipeline.errors import InputError

from . import __version__
from .jobs import JobManager, QueueFull
from .registry import ModelNotReady, ModelRegistry
from .schemas import (
    ErrorResponse, Health, JobCreated, JobInfo, JobList, ModelInfo, ModelList, Readiness, Sample, SampleList, StageFigures,
    SynthModelRequest,
)
from .settings import Settings
from .store import JOB_STATES, JobRow, ModelRow, Store, new_id
from .uploads import UploadTooLarge, check_video, save_upload

log = logging.getLogger("vfriend.app")

ERRORS = {code: {"model": ErrorResponse} for code in (400, 401, 404, 409, 413, 415, 422, 503)}


class ApiError(Exception):
    """An error answered as ``{"error": {...}}`` with ``status``."""

    def __init__(self, status: int, code: str, message: str, field: str | None = None):
        self.status, self.code, self.message, self.field = status, code, message, field


def _error_body(code: str, message: str, field: str | None = None) -> dict:
    detail = {"code": code, "message": message}
    if field is not None:
        detail["field"] = field
    return {"error": detail}


# --- dependencies -----------------------------------------------------------------------------
def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_store(request: Request) -> Store:
    return request.app.state.store


def get_jobs(request: Request) -> JobManager:
    return request.app.state.jobs


def get_registry(request: Request) -> ModelRegistry:
    return request.app.state.registry


def _key_matches(settings: Settings, presented: str | None) -> bool:
    if settings.api_key is None:
        return True
    return presented is not None and hmac.compare_digest(presented.encode(), settings.api_key.encode())


def require_api_key(request: Request, settings: Annotated[Settings, Depends(get_settings)]) -> None:
    header = request.headers.get("authorization", "")
    token = header[7:] if header.lower().startswith("bearer ") else None
    if not _key_matches(settings, token):
        raise ApiError(401, "unauthorized", "missing or wrong API key: send 'Authorization: Bearer <key>'")


Auth = Depends(require_api_key)


def _job_info(job: JobRow) -> JobInfo:
    base = f"/v1/jobs/{job.id}"
    total = job.frames_total or 0
    progress = 1.0 if job.state == "done" else (min(1.0, job.frames_done / total) if total else 0.0)
    return JobInfo(
        id=job.id, state=job.state, model=job.model_id, created_at=job.created_at, started_at=job.started_at,
        finished_at=job.finished_at, progress=progress, frames_done=job.frames_done, frames_total=job.frames_total,
        options=job.options, stages={k: StageFigures(**v) for k, v in (job.stages or {}).items()},
        summary=job.summary, error=job.error, status_url=base, stream_url=f"{base}/stream", video_url=f"{base}/video",
        poses_url=f"{base}/poses",
    )


def _model_info(row: ModelRow) -> ModelInfo:
    return ModelInfo(id=row.id, name=row.name, action=row.action, state=row.state, builtin=row.builtin,
                     source=row.source, created_at=row.created_at, meta=row.meta, error=row.error,
                     status_url=f"/v1/models/{row.id}")


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        settings.uploads_dir.mkdir(parents=True, exist_ok=True)
        store = Store(settings.database)
        registry = ModelRegistry(settings, store)
        jobs = JobManager(settings, store, registry)
        app.state.settings, app.state.store, app.state.registry, app.state.jobs = settings, store, registry, jobs
        await registry.start()
        await jobs.start()
        try:
            yield
        finally:
            await jobs.stop()
            await registry.stop()

    app = FastAPI(
        title="Virtual Friend",
        version=__version__,
        summary="Upload a video of one person; get back a virtual partner who reacts to them, as video and a live 3D pose stream.",
        lifespan=lifespan,
    )
    app.state.settings = settings

    # --- errors ------------------------------------------------------------------------------
    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError):
        return JSONResponse(_error_body(exc.code, exc.message, exc.field), status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError):
        first = exc.errors()[0] if exc.errors() else {}
        location = [str(p) for p in first.get("loc", ()) if p not in ("body", "query", "path", "form", "header")]
        field = ".".join(location) or None
        message = first.get("msg", "invalid request")
        return JSONResponse(_error_body("invalid_request", f"{field}: {message}" if field else message, field), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException):
        codes = {404: "not_found", 405: "method_not_allowed", 413: "too_large"}
        return JSONResponse(_error_body(codes.get(exc.status_code, "http_error"), str(exc.detail)), status_code=exc.status_code)

    # --- health ------------------------------------------------------------------------------
    @app.get("/healthz", response_model=Health, tags=["health"])
    async def healthz() -> Health:
        """Liveness: the process answers. Never needs the API key."""
        return Health(status="ok")

    @app.get("/readyz", response_model=Readiness, responses={503: {"model": Readiness}}, tags=["health"], dependencies=[Auth])
    async def readyz(store: Annotated[Store, Depends(get_store)], jobs: Annotated[JobManager, Depends(get_jobs)]):
        """Readiness: the built-in models are trained and jobs can run."""
        models = {a: (row.state if (row := store.model(f"synth-{a}")) else "missing") for a in settings.builtin_models}
        ready = all(state == "ready" for state in models.values())
        body = Readiness(ready=ready, models=models, queued_jobs=jobs.queued)
        return JSONResponse(body.model_dump(), status_code=200 if ready else 503)

    @app.get("/metrics", response_class=PlainTextResponse, tags=["health"], dependencies=[Auth])
    async def metrics(store: Annotated[Store, Depends(get_store)], jobs: Annotated[JobManager, Depends(get_jobs)]) -> str:
        """Prometheus text: jobs by state, frames processed, stage frames per second."""
        lines = ["# HELP vfriend_jobs Jobs by state.", "# TYPE vfriend_jobs gauge"]
        lines += [f'vfriend_jobs{{state="{s}"}} {n}' for s, n in store.count_jobs_by_state().items()]
        lines += ["# HELP vfriend_frames_processed_total Video frames through the pipeline since start.",
                  "# TYPE vfriend_frames_processed_total counter", f"vfriend_frames_processed_total {jobs.frames_processed}",
                  "# HELP vfriend_stage_fps Frames per second of each pipeline stage in the latest job.",
                  "# TYPE vfriend_stage_fps gauge"]
        lines += [f'vfriend_stage_fps{{stage="{name}"}} {fps:.3f}' for name, fps in sorted(jobs.stage_fps.items())]
        return "\n".join(lines) + "\n"

    # --- models ------------------------------------------------------------------------------
    @app.get("/v1/models", response_model=ModelList, tags=["models"], dependencies=[Auth], responses=ERRORS)
    async def list_models(store: Annotated[Store, Depends(get_store)]) -> ModelList:
        return ModelList(models=[_model_info(r) for r in store.models()])

    @app.post(
        "/v1/models", response_model=ModelInfo, status_code=202, tags=["models"], dependencies=[Auth], responses=ERRORS,
        openapi_extra={"requestBody": {"required": True, "content": {
            "application/json": {"schema": SynthModelRequest.model_json_schema()},
            "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
                "file": {"type": "array", "items": {"type": "string", "format": "binary"}, "maxItems": 2,
                         "description": "a native .npz interaction file, or a BVH pair (two .bvh files, A then B)"},
                "action": {"type": "string", "description": "the action label, where the data holds several"},
                "name": {"type": "string"}, "seed": {"type": "integer", "minimum": 0}}}},
        }}},
    )
    async def create_model(request: Request, registry: Annotated[ModelRegistry, Depends(get_registry)]) -> ModelInfo:
        """Train a model in the background, from the synthesiser (JSON) or from uploaded motion files (multipart)."""
        content_type = request.headers.get("content-type", "")
        if content_type.startswith("application/json"):
            try:
                body = SynthModelRequest.model_validate_json(await request.body())
            except ValueError as exc:
                errors = getattr(exc, "errors", lambda: [])()
                field = ".".join(str(p) for p in errors[0]["loc"]) if errors else None
                raise ApiError(422, "invalid_request", f"{field}: {errors[0]['msg']}" if errors else str(exc), field) from None
            return _model_info(registry.create_from_synth(body.synth, body.takes, body.seed))
        if content_type.startswith("multipart/form-data"):
            return _model_info(await _model_from_upload(request, registry))
        raise ApiError(415, "unsupported_media_type", "send JSON {\"synth\": ACTION} or a multipart upload with 'file'", "content-type")

    async def _model_from_upload(request: Request, registry: ModelRegistry) -> ModelRow:
        form = await request.form(max_files=2, max_fields=10)
        uploads = [f for f in form.getlist("file") if hasattr(f, "read")]
        if not uploads:
            raise ApiError(422, "invalid_request", "file: upload one .npz file or two .bvh files", "file")
        suffixes = [Path(f.filename or "").suffix.lower() for f in uploads]
        if not (suffixes == [".npz"] or suffixes == [".bvh", ".bvh"]):
            raise ApiError(415, "unsupported_media_type", f"file: expected one .npz or two .bvh files, got {suffixes}", "file")
        try:
            seed = int(form.get("seed") or 0)
        except ValueError:
            raise ApiError(422, "invalid_request", "seed: expected an integer", "seed") from None
        saved = []
        for upload, suffix in zip(uploads, suffixes):
            target = settings.uploads_dir / f"{new_id()}{suffix}"  # never the client's file name
            try:
                await save_upload(upload, target, settings.max_upload_bytes)
            except UploadTooLarge as exc:
                for path in saved + [target]:
                    path.unlink(missing_ok=True)
                raise ApiError(413, "too_large", str(exc), "file") from None
            saved.append(target)
        action = form.get("action") or None
        name = str(form.get("name") or ", ".join(Path(f.filename or "upload").name for f in uploads))[:200]
        return registry.create_from_files(saved, name=name, action=action, seed=seed)

    @app.get("/v1/models/{model_id}", response_model=ModelInfo, tags=["models"], dependencies=[Auth], responses=ERRORS)
    async def get_model(model_id: str, store: Annotated[Store, Depends(get_store)]) -> ModelInfo:
        row = store.model(model_id)
        if row is None:
            raise ApiError(404, "not_found", f"no model '{model_id}'", "model_id")
        return _model_info(row)

    @app.delete("/v1/models/{model_id}", status_code=204, tags=["models"], dependencies=[Auth], responses=ERRORS)
    async def delete_model(model_id: str, store: Annotated[Store, Depends(get_store)],
                           registry: Annotated[ModelRegistry, Depends(get_registry)]) -> Response:
        row = store.model(model_id)
        if row is None:
            raise ApiError(404, "not_found", f"no model '{model_id}'", "model_id")
        if row.builtin:
            raise ApiError(409, "builtin_model", f"'{model_id}' is a built-in model and cannot be deleted", "model_id")
        await registry.delete(model_id)
        return Response(status_code=204)

    # --- jobs --------------------------------------------------------------------------------
    @app.post("/v1/jobs", response_model=JobCreated, status_code=201, tags=["jobs"], dependencies=[Auth], responses=ERRORS)
    async def create_job(
        request: Request,
        video: Annotated[UploadFile, File(description="the video of one person (mp4, webm, mkv, avi, mov)")],
        model: Annotated[str, Form(min_length=1, max_length=100, description="model id, e.g. synth-handshake")],
        store: Annotated[Store, Depends(get_store)],
        jobs: Annotated[JobManager, Depends(get_jobs)],
        lag: Annotated[int, Form(ge=0, le=120, description="trellis lag in frames")] = 10,
        layers: Annotated[int, Form(ge=1, le=30, description="annealing layers")] = 10,
        particles: Annotated[int, Form(ge=16, le=4096, description="particles per layer")] = 256,
    ) -> JobCreated:
        """Upload a video and start a job: 201 with where to watch it."""
        row = store.model(model)
        if row is None:
            raise ApiError(404, "not_found", f"no model '{model}'", "model")
        if row.state != "ready":
            raise ApiError(409, "model_not_ready", f"model '{model}' is {row.state}" + (f": {row.error}" if row.error else ""), "model")
        job_id = new_id()
        directory = jobs.job_dir(job_id)
        directory.mkdir(parents=True, exist_ok=True)
        suffix = Path(video.filename or "").suffix.lower()
        target = directory / f"input{suffix if suffix in ('.mp4', '.webm', '.mkv', '.avi', '.mov', '.m4v') else '.video'}"
        try:
            await save_upload(video, target, settings.max_upload_bytes)
            info = await asyncio.to_thread(check_video, target, settings)
        except UploadTooLarge as exc:
            shutil.rmtree(directory, ignore_errors=True)
            raise ApiError(413, "too_large", str(exc), "video") from None
        except InputError as exc:
            shutil.rmtree(directory, ignore_errors=True)
            unreadable = "not a video" in exc.problem or "container" in exc.problem or "empty (0 bytes)" in exc.problem
            status, code = (415, "unsupported_video") if unreadable else (422, "invalid_video")
            raise ApiError(status, code, f"video: {exc.problem}", "video") from None
        options = {"lag": lag, "layers": layers, "particles": particles}
        store.add_job(job_id, model, options, (video.filename or "")[:200], info.frames)
        try:
            jobs.submit(job_id)
        except QueueFull as exc:
            store.delete_job(job_id)
            shutil.rmtree(directory, ignore_errors=True)
            raise ApiError(503, "busy", str(exc)) from None
        base = f"/v1/jobs/{job_id}"
        return JobCreated(id=job_id, status_url=base, stream_url=f"{base}/stream", video_url=f"{base}/video")

    @app.get("/v1/jobs", response_model=JobList, tags=["jobs"], dependencies=[Auth], responses=ERRORS)
    async def list_jobs(
        store: Annotated[Store, Depends(get_store)],
        limit: Annotated[int, Query(ge=1, le=200)] = 50,
        offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
        state: Annotated[str | None, Query(pattern="^(" + "|".join(JOB_STATES) + ")$")] = None,
    ) -> JobList:
        rows, total = store.jobs(limit=limit, offset=offset, state=state)
        return JobList(jobs=[_job_info(r) for r in rows], total=total, limit=limit, offset=offset)

    def _job_or_404(store: Store, job_id: str) -> JobRow:
        job = store.job(job_id)
        if job is None:
            raise ApiError(404, "not_found", f"no job '{job_id}'", "job_id")
        return job

    @app.get("/v1/jobs/{job_id}", response_model=JobInfo, tags=["jobs"], dependencies=[Auth], responses=ERRORS)
    async def get_job(job_id: str, store: Annotated[Store, Depends(get_store)]) -> JobInfo:
        return _job_info(_job_or_404(store, job_id))

    @app.get("/v1/jobs/{job_id}/video", tags=["jobs"], dependencies=[Auth], response_class=FileResponse,
             responses={**ERRORS, 200: {"content": {"video/webm": {}, "video/mp4": {}}, "description": "the composited video (HTTP Range supported)"},
                        206: {"description": "partial content (HTTP Range)"}})
    async def get_video(job_id: str, store: Annotated[Store, Depends(get_store)], jobs: Annotated[JobManager, Depends(get_jobs)],
                        format: Annotated[str, Query(pattern="^(webm|mp4)$")] = "webm"):
        job = _job_or_404(store, job_id)
        path = jobs.job_dir(job_id) / f"friend.{format}"
        if job.state != "done" or not path.exists():
            raise ApiError(409, "not_ready", f"job '{job_id}' is {job.state}: the video exists once it is done", "job_id")
        return FileResponse(path, media_type=f"video/{format}", filename=f"friend-{job_id}.{format}")

    @app.get("/v1/jobs/{job_id}/poses", tags=["jobs"], dependencies=[Auth],
             responses={**ERRORS, 200: {"content": {"application/x-msgpack": {}, "application/json": {}},
                                        "description": "the pose stream: msgpack records, or JSON {frames, summary} with Accept: application/json"}})
    async def get_poses(job_id: str, request: Request, store: Annotated[Store, Depends(get_store)],
                        jobs: Annotated[JobManager, Depends(get_jobs)]):
        job = _job_or_404(store, job_id)
        path = jobs.job_dir(job_id) / "poses.msgpack"
        if not path.exists():
            raise ApiError(409, "not_ready", f"job '{job_id}' is {job.state} and has no poses yet", "job_id")
        if "application/json" in request.headers.get("accept", ""):
            from pipeline.posestream import read_pose_stream

            frames, summary = await asyncio.to_thread(read_pose_stream, path)
            return JSONResponse({"frames": frames, "summary": summary})
        return Response(await asyncio.to_thread(path.read_bytes), media_type="application/x-msgpack")

    @app.delete("/v1/jobs/{job_id}", status_code=204, tags=["jobs"], dependencies=[Auth], responses=ERRORS)
    async def delete_job(job_id: str, store: Annotated[Store, Depends(get_store)], jobs: Annotated[JobManager, Depends(get_jobs)]) -> Response:
        """Cancel the job if it is running and remove it and its files."""
        _job_or_404(store, job_id)
        await jobs.delete(job_id)
        return Response(status_code=204)

    # --- samples -----------------------------------------------------------------------------
    def _samples() -> dict[str, Path]:
        found: dict[str, Path] = {}
        for folder in (settings.data_dir / "samples", *settings.sample_dirs):
            for path in sorted(Path(folder).glob("*")):
                if path.suffix.lower() in (".mp4", ".webm", ".mkv", ".avi") and path.is_file():
                    found.setdefault(f"{Path(folder).name}-{path.name}", path)
        return found

    @app.get("/v1/samples", response_model=SampleList, tags=["samples"], dependencies=[Auth], responses=ERRORS)
    async def list_samples() -> SampleList:
        """Sample videos the server offers (for example the input video the demo renders)."""
        return SampleList(samples=[Sample(name=name, url=f"/v1/samples/{name}") for name in _samples()])

    @app.get("/v1/samples/{name}", tags=["samples"], dependencies=[Auth], response_class=FileResponse,
             responses={**ERRORS, 200: {"content": {"video/mp4": {}}, "description": "the sample video"}})
    async def get_sample(name: str):
        path = _samples().get(name)
        if path is None:
            raise ApiError(404, "not_found", f"no sample '{name}'", "name")
        return FileResponse(path, filename=path.name)

    # --- websockets ----------------------------------------------------------------------------
    def _ws_authorised(websocket: WebSocket) -> bool:
        header = websocket.headers.get("authorization", "")
        token = header[7:] if header.lower().startswith("bearer ") else websocket.query_params.get("token")
        return _key_matches(settings, token)

    @app.websocket("/v1/jobs/{job_id}/stream")
    async def stream_job(websocket: WebSocket, job_id: str):
        """One binary msgpack message per frame (from ``?from=N``), then a summary message, then close."""
        if not _ws_authorised(websocket):
            await websocket.close(code=4401, reason="missing or wrong API key")
            return
        store: Store = websocket.app.state.store
        jobs: JobManager = websocket.app.state.jobs
        try:
            start = int(websocket.query_params.get("from", 0))
            if start < 0:
                raise ValueError
        except ValueError:
            await websocket.close(code=4422, reason="'from' must be a frame number >= 0")
            return
        if store.job(job_id) is None:
            await websocket.close(code=4404, reason=f"no job '{job_id}'")
            return
        await websocket.accept()
        try:
            async for record in jobs.records(job_id, start):
                await websocket.send_bytes(msgpack.packb(record, use_bin_type=True))
            await websocket.close()
        except (WebSocketDisconnect, RuntimeError):
            pass  # the client went away; the job goes on

    @app.websocket("/v1/live")
    async def live(websocket: WebSocket):
        """Live mode: send msgpack ``{"jpeg": bytes}`` frames; each answered with the tracked and the friend's pose."""
        if not _ws_authorised(websocket):
            await websocket.close(code=4401, reason="missing or wrong API key")
            return
        from .live import serve_live

        registry: ModelRegistry = websocket.app.state.registry
        model_id = websocket.query_params.get("model", "synth-handshake")
        try:
            bundle = await asyncio.to_thread(registry.load, model_id)
        except (InputError, ModelNotReady) as exc:
            await websocket.close(code=4404, reason=str(exc)[:120])
            return
        await websocket.accept()
        await serve_live(websocket, bundle, settings)

    from .web import mount_web

    mount_web(app)
    return app


def write_openapi(path: str | Path) -> None:
    """Write the served OpenAPI document as YAML (``make openapi``)."""
    import yaml

    spec = create_app(Settings(data_dir=Path("/nonexistent"))).openapi()
    Path(path).write_text(yaml.safe_dump(json.loads(json.dumps(spec)), sort_keys=False, allow_unicode=True))
