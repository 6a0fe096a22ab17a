"""``vfriend serve``: the HTTP/WebSocket service under uvicorn; ``vfriend worker``: a job worker on Redis."""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import shutil
import signal
import sys
import tempfile
from pathlib import Path

import uvicorn

from service.app import create_app
from service.redis_jobs import OUTAGE_S, RedisWorker, default_worker_name, retrying
from service.redis_store import RedisStore
from service.registry import ModelRegistry
from service.settings import Settings, SettingsError, check_redis_url

#: Seconds uvicorn waits for open connections (e.g. WebSocket watchers) when stopping.
GRACEFUL_SHUTDOWN_S = 5

LOG_FORMAT = "%(levelname)s:     %(name)s: %(message)s"


def _settings(args) -> Settings | None:
    """The settings of ``serve`` / ``worker``: the environment, then the command's options; None
    (the error printed) when a value is malformed. Starts the log too."""
    logging.basicConfig(level=logging.INFO, format=LOG_FORMAT)
    try:
        settings = Settings.from_env(args.data_dir)
        if getattr(args, "redis", None):
            settings = dataclasses.replace(settings, redis_url=check_redis_url(args.redis, "--redis"))
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None
    if args.concurrency is not None:
        settings = dataclasses.replace(settings, concurrency=args.concurrency)
    return settings


def serve(args) -> int:
    settings = _settings(args)
    if settings is None:
        return 2
    if args.workers is not None:
        if not settings.redis_url:
            print("error: --workers needs --redis (or VFRIEND_REDIS_URL); without Redis use --concurrency", file=sys.stderr)
            return 2
        settings = dataclasses.replace(settings, workers=args.workers)
    if args.samples:
        settings = dataclasses.replace(settings, sample_dirs=tuple(Path(d) for d in args.samples))
    # Uploads larger than 1 MB are spooled to temporary files while the request is parsed:
    # keep those in the data dir (a volume in Docker) rather than a small /tmp, and start clean
    # (with Redis the data dir is shared: each replica keeps a folder of its own).
    spool = settings.data_dir / "tmp"
    if settings.redis_url:
        settings = dataclasses.replace(settings, worker_name=settings.worker_name or default_worker_name())
        spool = spool / settings.worker_name
    shutil.rmtree(spool, ignore_errors=True)
    spool.mkdir(parents=True, exist_ok=True)
    tempfile.tempdir = str(spool)
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info",
                timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S)
    return 0


def worker(args) -> int:
    settings = _settings(args)
    if settings is None:
        return 2
    if not settings.redis_url:
        print("error: vfriend worker needs --redis URL (or VFRIEND_REDIS_URL)", file=sys.stderr)
        return 2
    settings = dataclasses.replace(settings, worker_name=args.name or default_worker_name())
    asyncio.run(_work(settings))
    return 0


async def _work(settings: Settings) -> None:
    """Run jobs from the Redis queue until SIGTERM or SIGINT, then hand running jobs back."""
    log = logging.getLogger("vfriend.worker")
    store = RedisStore(settings.redis_url)
    await asyncio.to_thread(retrying, store.ping, f"connecting to {settings.redis_url}", OUTAGE_S)
    settings.jobs_dir.mkdir(parents=True, exist_ok=True)
    worker = RedisWorker(settings, store, ModelRegistry(settings, store), settings.worker_name, settings.concurrency)
    stopping = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stopping.set)
    await worker.start()
    log.info("worker %s: running up to %d job(s) at once from %s, files in %s", settings.worker_name,
             settings.concurrency, settings.redis_url, settings.data_dir)
    await stopping.wait()
    log.info("worker %s: stopping", settings.worker_name)
    await worker.stop()
    store.close()
