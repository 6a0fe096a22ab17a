"""Job lifecycle: a bounded pool of workers runs queued jobs through the streaming pipeline.

States: ``queued`` → ``running`` → ``done`` | ``failed`` | ``cancelled``; jobs that a stopped
server left unfinished become ``interrupted`` at the next start. A job's files live in
``<data_dir>/jobs/<id>/`` (``input.*``, ``friend.mp4``, ``friend.webm``, ``poses.msgpack``,
``summary.json``). A failing job records its error and never affects another job or the server.
"""

from __future__ import annotations

import asyncio
import logging
import shutil
import time
from collections.abc import AsyncIterator
from pathlib import Path

from pipeline.errors import InputError
from pipeline.graph import StageError
from pipeline.posestream import PoseStream, read_pose_stream

from .registry import ModelRegistry
from .settings import Settings
from .store import FINAL_JOB_STATES, JobRow, Store

log = logging.getLogger("vfriend.jobs")

#: Jobs waiting beyond this many are refused (the upload is answered 503) instead of queued.
MAX_QUEUED = 100


class QueueFull(RuntimeError):
    pass


class JobManager:
    """Runs jobs, ``settings.concurrency`` at a time, and serves their live pose streams."""

    def __init__(self, settings: Settings, store: Store, registry: ModelRegistry):
        self.settings, self.store, self.registry = settings, store, registry
        self._queue: asyncio.Queue[str] = asyncio.Queue()
        self._workers: list[asyncio.Task] = []
        self._running: dict[str, asyncio.Task] = {}
        self._streams: dict[str, PoseStream] = {}
        self.frames_processed = 0
        self.stage_fps: dict[str, float] = {}

    def job_dir(self, job_id: str) -> Path:
        return self.settings.jobs_dir / job_id

    async def start(self) -> None:
        self.settings.jobs_dir.mkdir(parents=True, exist_ok=True)
        for job_id in self.store.mark_unfinished_interrupted():
            log.warning("job %s was unfinished when the server stopped: marked interrupted", job_id)
        self._workers = [asyncio.create_task(self._work(), name=f"job-worker-{i}") for i in range(self.settings.concurrency)]

    async def stop(self) -> None:
        for task in list(self._running.values()):
            task.cancel()
        for worker in self._workers:
            worker.cancel()
        await asyncio.gather(*self._workers, return_exceptions=True)
        self._workers = []
        self.store.mark_unfinished_interrupted()

    def submit(self, job_id: str) -> None:
        if self._queue.qsize() >= MAX_QUEUED:
            raise QueueFull(f"{MAX_QUEUED} jobs are already waiting; try again later")
        self._queue.put_nowait(job_id)

    @property
    def queued(self) -> int:
        return self._queue.qsize()

    async def cancel(self, job_id: str) -> bool:
        """Cancel a queued or running job; True if it was unfinished."""
        if self.store.set_job_state(job_id, "cancelled", only_from=("queued",)):
            return True
        task = self._running.get(job_id)
        if task is None:
            return False
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        return True

    async def delete(self, job_id: str) -> None:
        await self.cancel(job_id)
        self.store.delete_job(job_id)
        await asyncio.to_thread(shutil.rmtree, self.job_dir(job_id), True)

    # --- running ------------------------------------------------------------------------------
    async def _work(self) -> None:
        while True:
            job_id = await self._queue.get()
            if not self.store.set_job_state(job_id, "running", only_from=("queued",)):
                continue  # cancelled or deleted while it waited
            task = asyncio.create_task(self._run(job_id), name=f"job-{job_id}")
            self._running[job_id] = task
            try:
                await asyncio.gather(task, return_exceptions=True)
            finally:
                self._running.pop(job_id, None)

    async def _run(self, job_id: str) -> None:
        from pipeline.stages import PipelineOptions, run_pipeline

        job = self.store.job(job_id)
        directory = self.job_dir(job_id)
        stream = PoseStream()
        self._streams[job_id] = stream
        last_write = 0.0

        def progress(frames_done: int, stages: dict) -> None:
            nonlocal last_write
            self.frames_processed += 1
            self.stage_fps = {name: s.get("fps", 0.0) for name, s in stages.items()}
            now = time.monotonic()
            if now - last_write > 0.5:  # keep the database writes few
                last_write = now
                self.store.update_job(job_id, frames_done=frames_done, stages=stages)

        try:
            bundle = await asyncio.to_thread(self.registry.load, job.model_id)
            options = PipelineOptions(**job.options, process_width=self.settings.process_width)
            inputs = sorted(directory.glob("input.*"))
            if not inputs:
                raise InputError("video", "the uploaded video is missing from the job's folder")
            summary = await run_pipeline(inputs[0], bundle, directory, options, stream=stream, progress=progress)
        except asyncio.CancelledError:
            stream.close({"state": "cancelled"})
            self.store.set_job_state(job_id, "cancelled", only_from=("running",), error="cancelled by the client")
            raise
        except (InputError, StageError) as exc:
            stream.close({"state": "failed", "error": str(exc)})
            self.store.set_job_state(job_id, "failed", error=str(exc))
        except Exception as exc:  # noqa: BLE001 - one job's failure must not take down the server
            log.exception("job %s failed", job_id)
            stream.close({"state": "failed", "error": f"{type(exc).__name__}: {exc}"})
            self.store.set_job_state(job_id, "failed", error=f"internal error: {type(exc).__name__}: {exc}")
        else:
            stream.close({"state": "done", **summary})
            self.store.set_job_state(job_id, "done", summary=summary, stages=summary.get("stages", {}), frames_done=summary.get("frames", 0))
        finally:
            self._streams.pop(job_id, None)

    # --- streaming ----------------------------------------------------------------------------
    async def records(self, job_id: str, start: int = 0, poll_s: float = 0.2) -> AsyncIterator[dict]:
        """Every pose record of a job from frame position ``start``, live while it runs, then its summary."""
        while True:
            job = self.store.job(job_id)
            if job is None:
                return
            stream = self._streams.get(job_id)
            if stream is not None:
                async for record in stream.subscribe(start):
                    yield record
                return
            if job.state in FINAL_JOB_STATES:
                async for record in self._stored_records(job, start):
                    yield record
                return
            await asyncio.sleep(poll_s)  # queued: wait for it to start

    async def _stored_records(self, job: JobRow, start: int) -> AsyncIterator[dict]:
        path = self.job_dir(job.id) / "poses.msgpack"
        frames, summary = ([], None)
        if path.exists():
            frames, summary = await asyncio.to_thread(read_pose_stream, path)
        for record in frames[start:]:
            yield record
        if summary is None:
            summary = {"type": "summary", "state": job.state, "error": job.error}
        yield summary
