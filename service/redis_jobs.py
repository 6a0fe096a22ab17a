"""Jobs across machines on Redis Streams: the API side (:class:`RedisJobQueue`, a
:class:`service.jobs.JobQueue`) and the workers (:class:`RedisWorker`).

**The queue** is the stream ``vf:queue`` (one entry ``{"job": id}`` per submitted job) with one
consumer group, ``workers``; each worker process is a consumer of its own name. A worker takes
an entry (``XREADGROUP``), runs the job, and acknowledges and deletes the entry (``XACK``,
``XDEL``) once the job has an outcome (done, failed, cancelled). While it runs a job it
refreshes its claim every third of the claim timeout (``XCLAIM … JUSTID``: the entry's idle time
restarts), so a long job is never taken from a live worker. A worker that dies leaves the
entry pending; once it has been idle past ``claim_timeout_s`` another worker takes it over
(``XAUTOCLAIM``) and runs the job again. Every start counts in the job's ``attempts``; a job
already started ``max_attempts`` times fails with a message instead of looping. A worker that
starts first runs the entries still pending under its own name (a restart with ``--name``), and
a worker that stops cleanly hands its running jobs back at once (their entries are marked idle
past the timeout, their attempt not counted).

**Pose streams.** Each job's records go into the stream ``vf:poses:<id>`` as they are made, the
record at position p under the entry id ``0-(p+1)`` and the final summary under ``1-0``. A
re-run after a crash produces the same records (the pipeline is deterministic for a job and its
seed) and adds only the positions not there yet, so the stream holds every frame exactly once and
continues where it stopped. A WebSocket on any replica reads it from ``?from=N`` (``XREAD`` after
``0-N``) and follows it live; once the job has ended the stream expires after
:data:`STREAM_TTL_S` and readers are served from the job's ``poses.msgpack`` on the shared data dir.

**Cancel**: ``DELETE`` sets ``vf:cancel:<id>``; the worker running the job looks for it every
:data:`CANCEL_POLL_S` and stops the pipeline.

**Outages.** Redis calls that fail for want of a connection are retried (clients reconnect
by themselves once Redis is back); a running job waits for Redis up to :data:`OUTAGE_S` while
publishing, then fails.
"""

from __future__ import annotations

import asyncio
import logging
import os
import shutil
import socket
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import msgpack
import redis
import redis.asyncio as aioredis

from pipeline.stream.posestream import pack

from .jobs import PROGRESS_INTERVAL_S, QueueFigures, QueueFull, failure_message, run_job, stop_tasks, stored_records
from .redis_store import PREFIX, RedisStore, connection_options
from .registry import ModelRegistry
from .settings import Settings
from .store import FINAL_JOB_STATES, JobRow, StoreUnavailable

log = logging.getLogger("vfriend.redis")

QUEUE = f"{PREFIX}queue"
GROUP = "workers"
#: Sorted set: worker name → Unix time of its last heartbeat.
WORKERS = f"{PREFIX}workers"
#: Hash: ``frames_processed`` (every worker's frames), ``stage_fps`` (JSON, the last job to report).
FIGURES = f"{PREFIX}figures"
SUMMARY_ID = "1-0"

#: Seconds a finished job's pose stream stays in Redis (readers then use its file).
STREAM_TTL_S = 60
#: Seconds between a worker's heartbeats; a worker unseen for WORKER_SEEN_S is not counted active.
HEARTBEAT_S = 2.0
WORKER_SEEN_S = 10.0
#: Seconds between a running job's looks for its cancel key.
CANCEL_POLL_S = 0.2
#: Seconds an API replica waits for a cancelled job's worker to stop it before marking it itself.
CANCEL_WAIT_S = 10.0
#: Seconds a job, a reader or a starting process waits for an unreachable Redis before giving up.
OUTAGE_S = 300.0

REDIS_DOWN = (redis.ConnectionError, redis.TimeoutError, StoreUnavailable, ConnectionError, OSError)


def poses_key(job_id: str) -> str:
    return f"{PREFIX}poses:{job_id}"


def cancel_key(job_id: str) -> str:
    return f"{PREFIX}cancel:{job_id}"


def record_id(position: int) -> str:
    return f"0-{position + 1}"


def default_worker_name() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"


def blocking_client(url: str) -> redis.Redis:
    return redis.Redis.from_url(url, **connection_options())


def async_client(url: str) -> aioredis.Redis:
    return aioredis.Redis.from_url(url, **connection_options(asyncio=True))


def retrying(call: Callable, what: str, limit_s: float = OUTAGE_S):
    """``call()``, retried while Redis cannot be reached, for at most ``limit_s`` (blocking)."""
    deadline = time.monotonic() + limit_s
    while True:
        try:
            return call()
        except REDIS_DOWN as exc:
            if time.monotonic() > deadline:
                raise StoreUnavailable(f"{what}: Redis could not be reached for {limit_s:.0f} s ({exc})") from None
            time.sleep(0.5)


async def retrying_async(call: Callable, what: str, limit_s: float = OUTAGE_S):
    """``await call()``, retried while Redis cannot be reached, for at most ``limit_s``."""
    deadline = time.monotonic() + limit_s
    while True:
        try:
            return await call()
        except REDIS_DOWN as exc:
            if time.monotonic() > deadline:
                raise StoreUnavailable(f"{what}: Redis could not be reached for {limit_s:.0f} s ({exc})") from None
            await asyncio.sleep(0.5)


async def ensure_group(client: aioredis.Redis) -> None:
    """The queue stream and its consumer group (made if missing: first start, or a Redis that lost its data)."""
    try:
        await client.xgroup_create(QUEUE, GROUP, id="0", mkstream=True)
    except redis.ResponseError as exc:
        if "BUSYGROUP" not in str(exc):
            raise


class RedisPoseStream:
    """One job's pose records into its Redis stream (the pipeline's ``stream``; called from its threads).

    Positions already in the stream — published by an earlier run of the same job, before its
    worker died — are skipped, so a re-run continues the stream instead of repeating it.
    """

    def __init__(self, client: redis.Redis, job_id: str):
        self.client, self.key = client, poses_key(job_id)
        last = retrying(lambda: self.client.xrevrange(self.key, "+", "-", count=1), "reading the pose stream")
        self.existing = int(last[0][0].split(b"-")[1]) if last and not last[0][0].startswith(b"1-") else 0
        self.position = 0

    def _add(self, entry_id: str, data: bytes) -> None:
        try:
            self.client.xadd(self.key, {"r": data}, id=entry_id)
        except redis.ResponseError as exc:
            if "equal or smaller" not in str(exc):
                raise  # else: already there, from an earlier run of this job

    def publish(self, record: dict) -> None:
        position, self.position = self.position, self.position + 1
        if position < self.existing:
            return
        data = pack({**record, "published_at": time.time()})
        retrying(lambda: self._add(record_id(position), data), "publishing a pose record")

    def close(self, summary: dict) -> None:
        """End the stream with ``summary``; it expires :data:`STREAM_TTL_S` later (the files stay)."""
        data = pack({"type": "summary", **summary})
        retrying(lambda: (self._add(SUMMARY_ID, data), self.client.expire(self.key, STREAM_TTL_S)), "ending the pose stream")


class RedisWorker:
    """Runs jobs from the queue, ``concurrency`` at a time, as the consumer ``name`` (see the module docstring)."""

    def __init__(self, settings: Settings, store: RedisStore, registry: ModelRegistry, name: str, concurrency: int):
        self.settings, self.store, self.registry = settings, store, registry
        self.name, self.concurrency = name, concurrency
        self.claim_ms = int(settings.claim_timeout_s * 1000)
        self._tasks: list[asyncio.Task] = []
        self._running: dict[str, asyncio.Task] = {}  # job id → its run
        self._held: set[str] = set()  # the queue entries this worker is working on
        self._cancel_asked: set[str] = set()
        self._backlog: deque[tuple[str, str]] = deque()
        self._redis_was_down = False
        self._claims_from = 0.0  # no take-overs before this (monotonic): live workers refresh their claims first
        self.heartbeat_s = min(HEARTBEAT_S, settings.claim_timeout_s / 3)

    async def start(self) -> None:
        self.redis = async_client(self.settings.redis_url)
        self.blocking = blocking_client(self.settings.redis_url)
        await retrying_async(lambda: ensure_group(self.redis), "creating the consumer group")
        # What this consumer had taken before it stopped (a restart under the same name) comes first.
        own = await retrying_async(lambda: self.redis.xreadgroup(GROUP, self.name, {QUEUE: "0"}, count=10_000),
                                   "reading this worker's pending jobs")
        for entry_id, fields in (own[0][1] if own else []):
            if fields:
                self._backlog.append((entry_id.decode(), fields[b"job"].decode()))
        if self._backlog:
            log.info("worker %s: finishing %d job(s) it had taken before it stopped", self.name, len(self._backlog))
        self._tasks = [asyncio.create_task(self._slot(), name=f"{self.name}-slot-{i}") for i in range(self.concurrency)]
        self._tasks.append(asyncio.create_task(self._heartbeat(), name=f"{self.name}-heartbeat"))

    async def stop(self) -> None:
        """Stop: running jobs are stopped and handed back to the queue at once (not acknowledged)."""
        held = list(self._held)
        await stop_tasks(list(self._running.values()), self._tasks)
        try:
            await self.redis.zrem(WORKERS, self.name)
            for entry_id in held:  # idle past the claim timeout: another worker takes it over at once
                await self.redis.xclaim(QUEUE, GROUP, self.name, 0, [entry_id], idle=self.claim_ms + 1, justid=True)
        except REDIS_DOWN:
            pass
        await self.redis.aclose()
        self.blocking.close()

    async def _heartbeat(self) -> None:
        while True:
            try:
                now = time.time()
                await self.redis.zadd(WORKERS, {self.name: now})
                await self.redis.zremrangebyscore(WORKERS, "-inf", now - 3600)
            except REDIS_DOWN:
                pass
            await asyncio.sleep(self.heartbeat_s)

    # --- taking entries -----------------------------------------------------------------------
    async def _next_entry(self) -> tuple[str, str] | None:
        if self._backlog:
            return self._backlog.popleft()
        claimed = []
        if time.monotonic() >= self._claims_from:
            _, claimed, *_ = await self.redis.xautoclaim(QUEUE, GROUP, self.name, self.claim_ms, "0-0", count=1)
        for entry_id, fields in claimed:
            entry_id, job_id = entry_id.decode(), fields[b"job"].decode() if fields else None
            if job_id is None or entry_id in self._held:
                continue
            owner = await self._live_owner(job_id)
            if owner is not None:  # its worker lives (its claim went stale in a Redis outage): give it back
                await self.redis.xclaim(QUEUE, GROUP, owner, 0, [entry_id], justid=True)
                continue
            log.warning("worker %s: took over job %s (its worker stopped answering)", self.name, job_id)
            return entry_id, job_id
        got = await self.redis.xreadgroup(GROUP, self.name, {QUEUE: ">"}, count=1, block=1000)
        for _, entries in got or []:
            for entry_id, fields in entries:
                return entry_id.decode(), fields[b"job"].decode()
        return None

    async def _live_owner(self, job_id: str) -> str | None:
        """The worker running ``job_id`` if it is another one whose heartbeat is fresher than the claim timeout."""
        job = await asyncio.to_thread(self.store.job, job_id)
        if job is None or job.state != "running" or not job.worker or job.worker == self.name:
            return None
        seen = await self.redis.zscore(WORKERS, job.worker)
        return job.worker if seen is not None and time.time() - seen < self.settings.claim_timeout_s else None

    async def _slot(self) -> None:
        while True:
            try:
                entry = await self._next_entry()
            except REDIS_DOWN:
                self._redis_was_down = True
                await asyncio.sleep(0.5)
                continue
            except redis.ResponseError as exc:
                if "NOGROUP" not in str(exc):
                    raise
                await retrying_async(lambda: ensure_group(self.redis), "creating the consumer group")
                continue
            if self._redis_was_down:  # Redis is back: give live workers a claim timeout to refresh their claims
                self._redis_was_down = False
                self._claims_from = time.monotonic() + self.settings.claim_timeout_s
                log.info("worker %s: Redis answers again", self.name)
            if entry is None:
                continue
            entry_id, job_id = entry
            self._held.add(entry_id)
            try:
                if await self._handle(entry_id, job_id):
                    await retrying_async(lambda: self._ack(entry_id), "acknowledging a job")
            except REDIS_DOWN:
                log.warning("worker %s: Redis went away while taking job %s; it stays pending", self.name, job_id)
            except Exception:  # noqa: BLE001 - the worker goes on with other jobs; this entry stays pending
                log.exception("worker %s: job %s could not be handled; it stays pending", self.name, job_id)
            finally:
                self._held.discard(entry_id)

    async def _ack(self, entry_id: str) -> None:
        async with self.redis.pipeline(transaction=True) as pipe:
            await pipe.xack(QUEUE, GROUP, entry_id).xdel(QUEUE, entry_id).execute()

    # --- running ------------------------------------------------------------------------------
    async def _handle(self, entry_id: str, job_id: str) -> bool:
        """Run the job of one entry; True when it has an outcome (acknowledge the entry)."""
        job = await asyncio.to_thread(self.store.job, job_id)
        if job is None or job.state not in ("queued", "running"):
            return True  # deleted, cancelled or finished meanwhile
        if await self.redis.exists(cancel_key(job_id)):
            await asyncio.to_thread(self.store.set_job_state, job_id, "cancelled", only_from=("queued", "running"),
                                    error="cancelled by the client")
            return True
        if job.attempts >= self.settings.max_attempts:
            message = (f"the job was started {job.attempts} times and each time its worker stopped before it ended "
                       f"(VFRIEND_MAX_ATTEMPTS={self.settings.max_attempts}); it is not tried again")
            await asyncio.to_thread(lambda: RedisPoseStream(self.blocking, job_id).close({"state": "failed", "error": message}))
            await asyncio.to_thread(self.store.set_job_state, job_id, "failed", only_from=("queued", "running"), error=message)
            log.warning("job %s failed: %s", job_id, message)
            return True
        if not await asyncio.to_thread(self.store.set_job_state, job_id, "running", only_from=("queued", "running"),
                                       worker=self.name, attempts=job.attempts + 1):
            return True
        log.info("worker %s: running job %s (attempt %d)", self.name, job_id, job.attempts + 1)
        task = asyncio.create_task(self._run(job), name=f"job-{job_id}")
        self._running[job_id] = task
        keeper = asyncio.create_task(self._keep_claim(entry_id))
        watcher = asyncio.create_task(self._watch_cancel(job_id, task))
        try:
            return await task
        finally:
            keeper.cancel()
            watcher.cancel()
            self._running.pop(job_id, None)
            self._cancel_asked.discard(job_id)

    async def _keep_claim(self, entry_id: str) -> None:
        """Restart the entry's idle time every third of the claim timeout while the job runs."""
        while True:
            await asyncio.sleep(max(0.2, self.settings.claim_timeout_s / 3))
            try:
                await self.redis.xclaim(QUEUE, GROUP, self.name, 0, [entry_id], justid=True)
            except REDIS_DOWN:
                pass

    async def _watch_cancel(self, job_id: str, task: asyncio.Task) -> None:
        while True:
            await asyncio.sleep(CANCEL_POLL_S)
            try:
                if await self.redis.exists(cancel_key(job_id)):
                    self._cancel_asked.add(job_id)
                    task.cancel()
                    return
            except REDIS_DOWN:
                pass

    def _progress(self, job_id: str) -> Callable[[int, dict], None]:
        last_write, unreported = 0.0, 0

        def progress(frames_done: int, stages: dict) -> None:
            nonlocal last_write, unreported
            unreported += 1
            now = time.monotonic()
            if now - last_write < PROGRESS_INTERVAL_S:
                return
            last_write = now
            fps = {name: float(s.get("fps") or 0.0) for name, s in stages.items()}
            try:
                self.store.update_job(job_id, frames_done=frames_done, stages=stages)
                self.blocking.hincrby(FIGURES, "frames_processed", unreported)
                self.blocking.hset(FIGURES, "stage_fps", msgpack.packb(fps))
                unreported = 0
            except REDIS_DOWN:
                pass  # progress is best effort; the records and the outcome are retried

        return progress

    async def _run(self, job: JobRow) -> bool:
        """One run of a job; True when it ended (done, failed, cancelled), False when this worker stops."""
        store = self.store
        stream = await asyncio.to_thread(RedisPoseStream, self.blocking, job.id)

        def finish(state: str, last: dict, **fields) -> None:
            stream.close({"state": state, **last})  # retries by itself
            retrying(lambda: store.set_job_state(job.id, state, only_from=("running",), **fields), "recording the outcome")

        try:
            summary = await run_job(self.settings, self.registry, job, stream, self._progress(job.id))
        except asyncio.CancelledError:
            if job.id not in self._cancel_asked:  # this worker stops: the job goes back to the queue
                await asyncio.to_thread(retrying, lambda: store.update_job(job.id, attempts=job.attempts), "handing the job back")
                log.info("worker %s: stopping; job %s goes back to the queue", self.name, job.id)
                return False
            await asyncio.to_thread(finish, "cancelled", {"error": "cancelled by the client"}, error="cancelled by the client")
            return True
        except Exception as exc:  # noqa: BLE001 - one job's failure must not take down the worker
            message = failure_message(exc, job.id, self.settings)
            await asyncio.to_thread(finish, "failed", {"error": message}, error=message)
            return True
        await asyncio.to_thread(finish, "done", summary, summary=summary, stages=summary.get("stages", {}),
                                frames_done=summary.get("frames", 0))
        log.info("worker %s: job %s done", self.name, job.id)
        return True


class RedisJobQueue:
    """The jobs as the API replicas see them on Redis (a :class:`service.jobs.JobQueue`); with
    ``settings.workers`` > 0 the replica also runs a :class:`RedisWorker` of that many slots."""

    def __init__(self, settings: Settings, store: RedisStore, registry: ModelRegistry):
        self.settings, self.store, self.registry = settings, store, registry
        workers = settings.concurrency if settings.workers is None else settings.workers
        name = settings.worker_name or default_worker_name()
        self.worker = RedisWorker(settings, store, registry, name, workers) if workers > 0 else None

    def job_dir(self, job_id: str) -> Path:
        return self.settings.jobs_dir / job_id

    async def start(self) -> None:
        self.settings.jobs_dir.mkdir(parents=True, exist_ok=True)
        self.redis = async_client(self.settings.redis_url)
        await retrying_async(lambda: ensure_group(self.redis), "creating the consumer group")
        if self.worker is not None:
            await self.worker.start()

    async def stop(self) -> None:
        if self.worker is not None:
            await self.worker.stop()
        await self.redis.aclose()

    async def submit(self, job_id: str) -> None:
        try:
            waiting = await self.redis.zcard(f"{PREFIX}jobs:queued")
            if waiting > self.settings.max_queued:  # the job itself is one of them
                raise QueueFull(f"{self.settings.max_queued} jobs are already waiting; try again later")
            await self.redis.xadd(QUEUE, {"job": job_id})
        except REDIS_DOWN as exc:
            raise StoreUnavailable(f"the job queue (Redis) cannot be reached: {exc}") from None

    async def cancel(self, job_id: str) -> bool:
        """Cancel a queued or running job, on whichever worker runs it; True if it was unfinished."""
        store = self.store
        if await asyncio.to_thread(store.set_job_state, job_id, "cancelled", only_from=("queued",), error="cancelled by the client"):
            return True
        job = await asyncio.to_thread(store.job, job_id)
        if job is None or job.state != "running":
            return False
        await self.redis.set(cancel_key(job_id), b"1", ex=3600)
        deadline = time.monotonic() + CANCEL_WAIT_S
        while time.monotonic() < deadline:
            await asyncio.sleep(0.1)
            job = await asyncio.to_thread(store.job, job_id)
            if job is None or job.state != "running":
                return True
        # No worker stopped it (its worker died): mark it here; whoever claims the entry skips it.
        await asyncio.to_thread(store.set_job_state, job_id, "cancelled", only_from=("running",), error="cancelled by the client")
        return True

    async def delete(self, job_id: str) -> bool:
        cancelled = await self.cancel(job_id)
        await asyncio.to_thread(shutil.rmtree, self.job_dir(job_id), True)
        if not cancelled:
            await asyncio.to_thread(self.store.delete_job, job_id)
            await self.redis.delete(poses_key(job_id))
        return cancelled

    async def records(self, job_id: str, start: int = 0) -> AsyncIterator[dict]:
        """Every pose record from position ``start`` — from the job's Redis stream, live while it runs,
        then its files once the stream has expired — and one summary."""
        key, position = poses_key(job_id), max(0, int(start))
        down_since = None
        while True:
            try:
                got = await self.redis.xread({key: f"0-{position}"}, count=256, block=1000)
                job = None if got else await asyncio.to_thread(self.store.job, job_id)
            except REDIS_DOWN as exc:
                down_since = down_since or time.monotonic()
                if time.monotonic() - down_since > OUTAGE_S:
                    yield {"type": "summary", "state": "unavailable", "error": f"Redis cannot be reached: {exc}"}
                    return
                await asyncio.sleep(0.5)
                continue
            down_since = None
            if got:
                for entry_id, fields in got[0][1]:
                    record = msgpack.unpackb(fields[b"r"], raw=False)
                    if entry_id.decode() == SUMMARY_ID:
                        yield record
                        return
                    position = int(entry_id.split(b"-")[1])
                    yield record
                continue
            if job is None:
                yield {"type": "summary", "state": "deleted", "error": "the job was deleted"}
                return
            if job.state in FINAL_JOB_STATES:
                # Every record was published before the job ended: look once more, then use its files.
                if await self.redis.xrange(key, f"(0-{position}", "+", count=1):
                    continue
                async for record in stored_records(job, self.job_dir(job_id) / "poses.msgpack", position):
                    yield record
                return

    async def figures(self) -> QueueFigures:
        try:
            async with self.redis.pipeline(transaction=False) as pipe:
                pipe.zcard(f"{PREFIX}jobs:queued").zcard(f"{PREFIX}jobs:running").hget(FIGURES, "frames_processed")
                pipe.hget(FIGURES, "stage_fps").xlen(QUEUE).xpending(QUEUE, GROUP).xinfo_groups(QUEUE)
                pipe.zcount(WORKERS, time.time() - WORKER_SEEN_S, "+inf")
                queued, running, frames, fps, length, pending, groups, workers = await pipe.execute()
        except (*REDIS_DOWN, redis.ResponseError) as exc:
            return QueueFigures(reachable=False, problem=f"Redis cannot be reached: {exc}")
        group = next((g for g in groups if g["name"] in (GROUP, GROUP.encode())), {})
        lag = group.get("lag")
        return QueueFigures(
            queued=int(queued), running=int(running), frames_processed=int(frames or 0),
            stage_fps=msgpack.unpackb(fps, raw=False) if fps else {},
            gauges={
                "vfriend_queue_length": ("Entries in the job queue stream (waiting and being worked on).", float(length)),
                "vfriend_queue_pending": ("Queue entries delivered to a worker and not yet acknowledged.", float(pending["pending"])),
                "vfriend_queue_lag": ("Queue entries not yet delivered to any worker (the consumer group's lag).",
                                      float(lag if lag is not None else 0)),
                "vfriend_workers_active": (f"Workers whose heartbeat was seen in the last {WORKER_SEEN_S:.0f} s.", float(workers)),
                "vfriend_redis_up": ("1 while Redis answers.", 1.0),
            })
