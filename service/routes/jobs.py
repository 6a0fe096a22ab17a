"""Job routes (``/v1/jobs…``): upload a video and start a job, list jobs, a job's state, its
composited video and pose records, cancel or delete it. (The job's live pose stream is a
WebSocket: :mod:`.streams`.)"""

from __future__ import annotations

import asyncio
import shutil
from pathlib import Path
from typing import Annotated

import numpy as np
from fastapi import APIRouter, File, Form, Query, Request, UploadFile
from fastapi.responses import FileResponse, JSONResponse, Response

from pipeline.mocap.bvh import bvh_text
from pipeline.skeleton import N_JOINTS
from pipeline.stream.posestream import read_pose_stream

from ..errors import ApiError
from ..jobs import QueueFull
from ..schemas import ErrorResponse, JobCreated, JobInfo, JobList
from ..store import FINAL_JOB_STATES, JOB_STATES, new_id
from ..uploads import VideoRejected, check_video, save_upload
from .common import ERRORS, NOT_FOUND, VIDEO_SUFFIXES, job_info, row_or_404
from .deps import JobsDep, SettingsDep, StoreDep

router = APIRouter(tags=["jobs"])


def _poses_as_bvh(path: Path, key: str) -> str | None:
    """The pose stream file's ``key`` poses (``"b_pose"``: the friend; ``"a_pose"``: the tracked
    person) as BVH text at the stream's frame rate; None when no frame has one. Blocking: a
    10-minute 60 fps job takes about a second."""
    frames, _ = read_pose_stream(path)
    kept = [f for f in frames if f.get(key) is not None]
    if not kept:
        return None
    times = np.array([f["timestamp"] for f in kept], float)
    step = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    return bvh_text(np.array([f[key] for f in kept], float), 1.0 / step if step > 0 else 30.0)


@router.post("/v1/jobs", response_model=JobCreated, status_code=201,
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
    settings: SettingsDep,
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
    row = await row_or_404(store.model, model, "model", "model")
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
        named = exc.message.replace("video:", f"video {(video.filename or 'upload')[:200]!r}:", 1)  # the client's file
        raise ApiError(exc.status, exc.code, named, "video") from None
    except BaseException:
        await asyncio.to_thread(shutil.rmtree, directory, True)
        raise
    options = {"lag": lag, "layers": layers, "particles": particles, "estimate_size": estimate_size}
    await asyncio.to_thread(store.add_job, job_id, model, options, (video.filename or "")[:200], info.frames)
    try:
        await jobs.submit(job_id)
    except QueueFull as exc:
        await asyncio.to_thread(store.delete_job, job_id)
        await asyncio.to_thread(shutil.rmtree, directory, True)
        raise ApiError(503, "busy", str(exc)) from None
    base = f"/v1/jobs/{job_id}"
    return JobCreated(id=job_id, status_url=base, stream_url=f"{base}/stream", video_url=f"{base}/video")


@router.get("/v1/jobs", response_model=JobList, responses=ERRORS)
async def list_jobs(
    store: StoreDep,
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
    state: Annotated[str | None, Query(pattern="^(" + "|".join(JOB_STATES) + ")$")] = None,
) -> JobList:
    """Jobs, newest first, ``limit`` at a time from ``offset``; optionally only those in ``state``."""
    rows, total = await asyncio.to_thread(store.jobs, limit, offset, state)
    return JobList(jobs=[job_info(r) for r in rows], total=total, limit=limit, offset=offset)


@router.get("/v1/jobs/{job_id}", response_model=JobInfo, responses={**ERRORS, **NOT_FOUND})
async def get_job(job_id: str, store: StoreDep) -> JobInfo:
    """State, progress, per-stage figures (live while it runs), the summary once done, the error if it failed."""
    return job_info(await row_or_404(store.job, job_id, "job", "job_id"))


@router.get("/v1/jobs/{job_id}/video", response_class=FileResponse,
            responses={**ERRORS, **NOT_FOUND,
                       200: {"content": {"video/webm": {}, "video/mp4": {}}, "description": "the composited video"},
                       206: {"content": {"video/webm": {}, "video/mp4": {}}, "description": "part of it (HTTP Range)"},
                       409: {"model": ErrorResponse, "description": "the job is not done"},
                       416: {"description": "the requested range is not satisfiable"}})
async def get_video(job_id: str, store: StoreDep, jobs: JobsDep,
                    format: Annotated[str, Query(pattern="^(webm|mp4)$", description="webm (VP8) or mp4 (MPEG-4 Part 2)")] = "webm"):
    """The composited video once the job is done; HTTP Range requests are answered 206."""
    job = await row_or_404(store.job, job_id, "job", "job_id")
    path = jobs.job_dir(job_id) / f"friend.{format}"
    if job.state != "done" or not path.exists():
        raise ApiError(409, "not_ready", f"job '{job_id}' is {job.state}: the video exists once it is done", "job_id")
    return FileResponse(path, media_type=f"video/{format}", filename=f"friend-{job_id}.{format}")


@router.get("/v1/jobs/{job_id}/poses",
            responses={**ERRORS, **NOT_FOUND,
                       200: {"content": {"application/x-msgpack": {}, "application/json": {"schema": {
                           "type": "object", "properties": {"frames": {"type": "array", "items": {"type": "object"}},
                                                            "summary": {"type": ["object", "null"]}}}},
                                   "text/plain": {}},
                             "description": "the pose records (msgpack stream), JSON {frames, summary} with Accept: application/json or format=json, or one person as BVH text with format=bvh"},
                       409: {"model": ErrorResponse, "description": "the job has no poses yet"}})
async def get_poses(job_id: str, request: Request, store: StoreDep, jobs: JobsDep,
                    format: Annotated[str | None, Query(pattern="^(msgpack|json|bvh)$", description=(
                        "msgpack (default), json, or bvh: one person's motion as BVH (CMU joint names, "
                        "centimetres), the frames that have that person's pose"))] = None,
                    person: Annotated[str, Query(pattern="^(friend|tracked)$", description=(
                        "with format=bvh: the generated friend or the tracked person"))] = "friend"):
    """The pose stream file: msgpack records back to back (the last one the summary), or JSON with
    ``Accept: application/json`` (or ``format=json``), or one person as BVH (``format=bvh``,
    ``person=friend|tracked``). While a job runs it holds the frames done so far."""
    job = await row_or_404(store.job, job_id, "job", "job_id")
    path = jobs.job_dir(job_id) / "poses.msgpack"
    if not path.exists():
        if job.state in FINAL_JOB_STATES:
            raise ApiError(409, "no_poses", f"job '{job_id}' is {job.state}: it has no poses and will have none "
                                            "(a stopped job's partial files are removed)", "job_id")
        raise ApiError(409, "not_ready", f"job '{job_id}' is {job.state} and has no poses yet", "job_id")
    if format == "bvh":
        text = await asyncio.to_thread(_poses_as_bvh, path, "b_pose" if person == "friend" else "a_pose")
        if text is None:
            raise ApiError(409, "not_ready", f"job '{job_id}' has no frame with the {person}'s pose", "job_id")
        return Response(text, media_type="text/plain",
                        headers={"Content-Disposition": f'attachment; filename="{person}-{job_id}.bvh"'})
    if format == "json" or (format is None and "application/json" in request.headers.get("accept", "")):
        frames, summary = await asyncio.to_thread(read_pose_stream, path)
        return JSONResponse({"frames": frames, "summary": summary})
    return Response(await asyncio.to_thread(path.read_bytes), media_type="application/x-msgpack")


@router.delete("/v1/jobs/{job_id}", status_code=204, responses={**ERRORS, **NOT_FOUND})
async def delete_job(job_id: str, store: StoreDep, jobs: JobsDep) -> Response:
    """A queued or running job is cancelled: it stops, its files are removed, and it stays
    listed as ``cancelled``. A finished job is removed with its files."""
    await row_or_404(store.job, job_id, "job", "job_id")
    await jobs.delete(job_id)
    return Response(status_code=204)
