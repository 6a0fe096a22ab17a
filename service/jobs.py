"""Job lifecycle: the :class:`JobQueue` protocol the routes use, and its embedded default,
:class:`JobManager`: a bounded pool of in-process workers runs queued jobs through the streaming
pipeline. (The distributed one, on Redis Streams, is :mod:`service.redis_jobs`; both run a job
with :func:`run_job` and word its failure with :func:`failure_message`.)

States: ``queued`` → ``running`` → ``done`` | ``failed`` | ``cancelled``. A job's files live in
``<data_dir>/jobs/<id>/`` (``input.*``, then ``friend.mp4``, ``friend.webm``, ``poses.msgpack``,
``summary.json``).

- At most ``settings.concurrency`` jobs run at once; the others wait in order (at most
  ``settings.max_queued``; beyond, :class:`QueueFull`).
- Each running job's :func:`pipeline.stream.stages.run_pipeline` runs on **its own event loop in its
  own thread**: its set-up (probing the video, learning the background from frames across the
  whole video, building the tracker) and its stages never hold up the service's loop, which
  keeps answering health checks and feeding WebSockets. Records reach the service's loop
  through a :class:`pipeline.stream.posestream.PoseStream` bound to it.
- A failing job records its error; it never affects another job or the server.
- Cancelling (``DELETE``) stops the pipeline, waits for its stages to close, removes the
  job's files and leaves the job ``cancelled``.
- At start, after a stop or a crash: jobs left ``running`` become ``interrupted`` and their
  partial files are removed; ``queued`` jobs (never started, input on disk) are queued again;
  job folders without a job, and jobs whose folder is gone, are tidied.
"""

from __future__ import annotations

import asyncio
import logging
import shutil
import threading
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from pipeline.errors import InputError
from pipeline.stream.graph import StageError
from pipeline.stream.posestream import PoseStream, read_pose_stream
from pipeline.stream.stages import PipelineOptions, run_pipeline

from .registry import ModelNotReady, ModelRegistry, UnknownModel
from .settings import Settings
from .store import FINAL_JOB_STATES, JobRow, StateStore

log = logging.getLogger("vfriend.jobs")

#: Seconds a stopping server waits for running jobs to wind down before it gives up on them.
STOP_TIMEOUT_S = 10.0

#: Progress is written to the database at most this often per job, seconds.
PROGRESS_INTERVAL_S = 0.5


class QueueFull(RuntimeError):
    """Too many jobs are waiting."""


@dataclass
class QueueFigures:
    """What ``/readyz`` and ``/metrics`` report of the jobs.

    queued, running : jobs waiting and running (on this server, or on every worker when distributed).
    frames_processed : video frames finished by jobs (since this server started; distributed: by every worker).
    stage_fps : ``{stage: frames per second}`` as last reported by a job.
    reachable, problem : False and why when the job backend (Redis) cannot be reached.
    gauges : further Prometheus gauges of the backend, ``{name: (help, value)}``.
    """

    queued: int = 0
    running: int = 0
    frames_processed: int = 0
    stage_fps: dict[str, float] = field(default_factory=dict)
    reachable: bool = True
    problem: str | None = None
    gauges: dict[str, tuple[str, float]] = field(default_factory=dict)


class JobQueue(Protocol):
    """What the routes need of the jobs, whatever runs them (:class:`JobManager` in process,
    :class:`service.redis_jobs.RedisJobQueue` on Redis Streams)."""

    def job_dir(self, job_id: str) -> Path: ...
    async def start(self) -> None: ...
    async def stop(self) -> None: ...
    async def submit(self, job_id: str) -> None:
        """Queue a job whose row is ``queued`` and whose input is in its folder; :class:`QueueFull` if too many wait."""
    async def delete(self, job_id: str) -> bool:
        """Cancel an unfinished job (True; it stays ``cancelled``) or remove a finished one (False)."""
    def records(self, job_id: str, start: int = 0) -> AsyncIterator[dict]:
        """Every pose record of a job from position ``start`` (live while it runs), then one summary."""
    async def figures(self) -> QueueFigures: ...


async def run_job(settings: Settings, registry: ModelRegistry, job: JobRow, stream,
                  progress: Callable[[int, dict], None]) -> dict:
    """Run one job's pipeline (on its own event loop in its own thread) with its records to
    ``stream``; returns the run's summary. Raises what the run raised."""
    directory = settings.jobs_dir / job.id
    bundle = await asyncio.to_thread(registry.load, job.model_id)
    options = PipelineOptions(**job.options, process_width=settings.process_width)
    inputs = sorted(directory.glob("input.*"))
    if not inputs:
        raise InputError("video", "the uploaded video is missing from the job's folder")
    return await run_on_own_loop(
        lambda: run_pipeline(inputs[0], bundle, directory, options, stream=stream, progress=progress),
        name=f"vf-job-{job.id[:8]}",
    )


def failure_message(exc: Exception, job_id: str, settings: Settings) -> str:
    """The error of a failed job for its client: the problem for bad input, else "internal error: …"
    (logged with its traceback), without the service's own paths: ``input.mp4``, not
    ``/data/jobs/<id>/input.mp4``; ``models/<id>.npz``, not ``/data/models/<id>.npz``."""
    if isinstance(exc, (InputError, StageError, UnknownModel, ModelNotReady)):
        message = str(exc)
    else:
        log.error("job %s failed", job_id, exc_info=exc)
        message = f"internal error: {type(exc).__name__}: {exc}"
    directory = settings.jobs_dir / job_id
    for prefix in (directory.resolve(), directory, settings.data_dir.resolve(), settings.data_dir):
        message = message.replace(f"{prefix}/", "")
    return message


async def stored_records(job: JobRow, path: Path, start: int) -> AsyncIterator[dict]:
    """A finished job's records from its pose stream file from position ``start``, then its summary."""
    frames, summary = [], None
    if path.exists():
        try:
            frames, summary = await asyncio.to_thread(read_pose_stream, path)
        except InputError:
            frames, summary = [], None
    for record in frames[start:]:
        yield record
    if summary is None or job.state != "done":
        summary = {"type": "summary", "state": job.state, "error": job.error}
    else:
        summary = {**summary, "type": "summary", "state": "done"}
    yield summary


async def run_on_own_loop(make_coroutine: Callable[[], Coroutine], name: str):
    """Await ``make_coroutine()`` run on a new event loop in a daemon thread.

    Cancelling the awaiting task cancels the coroutine on its loop and waits until it has
    finished (so its cleanup — closing files — is done when the cancellation arrives here).
    """
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    inner: dict = {}
    started, cancel_asked = threading.Event(), threading.Event()

    def deliver(outcome: tuple) -> None:
        if done.done():
            return
        kind, value = outcome
        if kind == "cancelled":
            done.cancel()
        elif kind == "error":
            done.set_exception(value)
        else:
            done.set_result(value)

    def target() -> None:
        async def main():
            inner["loop"], inner["task"] = asyncio.get_running_loop(), asyncio.current_task()
            started.set()
            if cancel_asked.is_set():
                raise asyncio.CancelledError
            return await make_coroutine()

        try:
            outcome = ("result", asyncio.run(main()))
        except asyncio.CancelledError:
            outcome = ("cancelled", None)
        except BaseException as exc:  # noqa: BLE001 - handed to the awaiting task
            outcome = ("error", exc)
        try:
            loop.call_soon_threadsafe(deliver, outcome)
        except RuntimeError:
            pass  # the service's loop is closed: the server stopped

    threading.Thread(target=target, name=name, daemon=True).start()
    try:
        return await asyncio.shield(done)
    except asyncio.CancelledError:
        cancel_asked.set()
        if started.is_set():
            try:
                inner["loop"].call_soon_threadsafe(inner["task"].cancel)
            except RuntimeError:
                pass  # its loop already finished
        try:
            await done
        except BaseException:  # noqa: BLE001 - the outcome of a cancelled run does not matter
            pass
        raise


async def stop_tasks(running: list[asyncio.Task], loops: list[asyncio.Task]) -> None:
    """Cancel the ``running`` job tasks and give them :data:`STOP_TIMEOUT_S` to end, then cancel
    the ``loops`` (the workers taking jobs) and wait for them."""
    for task in running:
        task.cancel()
    if running:
        await asyncio.wait(running, timeout=STOP_TIMEOUT_S)
    for task in loops:
        task.cancel()
    await asyncio.gather(*loops, return_exceptions=True)


class TimedPoseStream(PoseStream):
    """A pose stream whose in-memory records carry ``published_at``: the server's Unix time when
    the pipeline published the frame (the file keeps the pipeline's record as it is, so a
    subscriber far enough behind to be served from the file gets records without it). WebSocket
    clients compare it with their receive time for the pipeline-to-client latency."""

    def publish(self, record: dict) -> None:
        super().publish({**record, "published_at": time.time()})


class JobManager:
    """Runs jobs, ``settings.concurrency`` at a time, and serves their pose streams.

    Attributes
    ----------
    frames_processed : frames finished by all jobs since the server started.
    stage_fps : ``{stage: frames per second}`` of the job that reported last.
    """

    def __init__(self, settings: Settings, store: StateStore, registry: ModelRegistry):
        self.settings, self.store, self.registry = settings, store, registry
        self._queue: asyncio.Queue[str] = asyncio.Queue()
        self._workers: list[asyncio.Task] = []
        self._running: dict[str, asyncio.Task] = {}
        self._streams: dict[str, PoseStream] = {}
        self._lock = threading.Lock()  # the figures below are updated from pipeline threads
        self._stopping = False
        self.frames_processed = 0
        self.stage_fps: dict[str, float] = {}

    def job_dir(self, job_id: str) -> Path:
        return self.settings.jobs_dir / job_id

    # --- lifecycle ----------------------------------------------------------------------------
    async def start(self) -> None:
        self.settings.jobs_dir.mkdir(parents=True, exist_ok=True)
        await asyncio.to_thread(self._recover)
        for job_id in self.store.job_ids(states=("queued",)):
            self._queue.put_nowait(job_id)
        self._workers = [asyncio.create_task(self._work(), name=f"job-worker-{i}") for i in range(self.settings.concurrency)]

    def _recover(self) -> None:
        """Make the data dir and the database agree after a stop or a crash (see the module docstring)."""
        for job_id in self.store.mark_running_interrupted():
            log.warning("job %s was running when the server stopped: marked interrupted", job_id)
            shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
        known = set(self.store.job_ids())
        for folder in self.settings.jobs_dir.iterdir():
            if folder.name not in known:
                log.warning("removing %s: no job has this folder", folder)
                if folder.is_dir():
                    shutil.rmtree(folder, ignore_errors=True)
                else:
                    folder.unlink(missing_ok=True)
        for job_id in self.store.job_ids(states=("queued",)):
            if not any(self.job_dir(job_id).glob("input.*")):
                self.store.set_job_state(job_id, "interrupted", error="the uploaded video was lost when the server stopped")

    async def stop(self) -> None:
        """Stop the workers; running jobs are stopped and become ``interrupted``, queued ones stay queued."""
        self._stopping = True
        await stop_tasks(list(self._running.values()), self._workers)
        self._workers = []
        await asyncio.to_thread(self._recover)

    async def submit(self, job_id: str) -> None:
        """Queue a job (its row is ``queued`` and its input is in its folder)."""
        if self._queue.qsize() >= self.settings.max_queued:
            raise QueueFull(f"{self.settings.max_queued} jobs are already waiting; try again later")
        self._queue.put_nowait(job_id)

    async def figures(self) -> QueueFigures:
        with self._lock:
            return QueueFigures(queued=self._queue.qsize(), running=len(self._running),
                                frames_processed=self.frames_processed, stage_fps=dict(self.stage_fps))

    async def cancel(self, job_id: str) -> bool:
        """Cancel a queued or running job and wait until it has stopped; True if it was unfinished."""
        if self.store.set_job_state(job_id, "cancelled", only_from=("queued",), error="cancelled by the client"):
            return True
        task = self._running.get(job_id)
        if task is None:
            return False
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        return True

    async def delete(self, job_id: str) -> bool:
        """Cancel an unfinished job (it stays, ``cancelled``, without files) or remove a finished one.

        Returns True if the job was unfinished and is now cancelled, False if it was removed.
        """
        cancelled = await self.cancel(job_id)
        await asyncio.to_thread(shutil.rmtree, self.job_dir(job_id), True)
        if not cancelled:
            self.store.delete_job(job_id)
        return cancelled

    # --- running ------------------------------------------------------------------------------
    async def _work(self) -> None:
        while True:
            job_id = await self._queue.get()
            job = self.store.job(job_id)
            if job is None or not self.store.set_job_state(job_id, "running", only_from=("queued",),
                                                           worker="local", attempts=job.attempts + 1):
                continue  # cancelled or deleted while it waited
            task = asyncio.create_task(self._run(job_id), name=f"job-{job_id}")
            self._running[job_id] = task
            try:
                await asyncio.gather(task, return_exceptions=True)
            finally:
                self._running.pop(job_id, None)

    def _progress(self, job_id: str) -> Callable[[int, dict], None]:
        """The pipeline's progress callback for one job (called on the job's own thread)."""
        last_write = 0.0

        def progress(frames_done: int, stages: dict) -> None:
            nonlocal last_write
            with self._lock:
                self.frames_processed += 1
                self.stage_fps = {name: float(s.get("fps") or 0.0) for name, s in stages.items()}
            now = time.monotonic()
            if now - last_write >= PROGRESS_INTERVAL_S:
                last_write = now
                self.store.update_job(job_id, frames_done=frames_done, stages=stages)

        return progress

    async def _run(self, job_id: str) -> None:
        job = self.store.job(job_id)
        stream = TimedPoseStream(loop=asyncio.get_running_loop(), path=self.job_dir(job_id) / "poses.msgpack")
        self._streams[job_id] = stream
        try:
            summary = await run_job(self.settings, self.registry, job, stream, self._progress(job_id))
        except asyncio.CancelledError:
            if self._stopping:  # left "running": the next start marks it interrupted and tidies its files
                stream.close({"state": "interrupted", "error": "the server is stopping"})
            else:
                stream.close({"state": "cancelled", "error": "cancelled by the client"})
                self.store.set_job_state(job_id, "cancelled", only_from=("running",), error="cancelled by the client")
            raise
        except Exception as exc:  # noqa: BLE001 - one job's failure must not take down the server
            message = failure_message(exc, job_id, self.settings)
            stream.close({"state": "failed", "error": message})
            self.store.set_job_state(job_id, "failed", only_from=("running",), error=message)
        else:
            self.store.set_job_state(job_id, "done", only_from=("running",), summary=summary,
                                     stages=summary.get("stages", {}), frames_done=summary.get("frames", 0))
            stream.close({"state": "done", **summary})
        finally:
            self._streams.pop(job_id, None)

    # --- streaming ----------------------------------------------------------------------------
    async def records(self, job_id: str, start: int = 0, poll_s: float = 0.2) -> AsyncIterator[dict]:
        """Every pose record of a job from frame position ``start`` — live while it runs — then one summary.

        The summary is ``{"type": "summary", "state", ...}``: the run's summary for a done job,
        ``{"state", "error"}`` otherwise.
        """
        while True:
            job = self.store.job(job_id)
            if job is None:
                yield {"type": "summary", "state": "deleted", "error": "the job was deleted"}
                return
            stream = self._streams.get(job_id)
            if stream is not None:
                async for record in stream.subscribe(start):
                    yield record
                return
            if job.state in FINAL_JOB_STATES:
                async for record in stored_records(job, self.job_dir(job_id) / "poses.msgpack", start):
                    yield record
                return
            await asyncio.sleep(poll_s)  # queued (or between the worker taking it and the stream opening)
