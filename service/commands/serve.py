"""``vfriend serve``: the HTTP/WebSocket service under uvicorn."""

from __future__ import annotations

import dataclasses
import logging
import shutil
import sys
import tempfile
from pathlib import Path

import uvicorn

from service.app import create_app
from service.settings import Settings, SettingsError

#: Seconds uvicorn waits for open connections (e.g. WebSocket watchers) when stopping.
GRACEFUL_SHUTDOWN_S = 5


def serve(args) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s:     %(name)s: %(message)s")
    try:
        settings = Settings.from_env(args.data_dir)
    except SettingsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.concurrency is not None:
        settings = dataclasses.replace(settings, concurrency=args.concurrency)
    if args.samples:
        settings = dataclasses.replace(settings, sample_dirs=tuple(Path(d) for d in args.samples))
    # Uploads larger than 1 MB are spooled to temporary files while the request is parsed:
    # keep those in the data dir (a volume in Docker) rather than a small /tmp, and start clean.
    spool = settings.data_dir / "tmp"
    shutil.rmtree(spool, ignore_errors=True)
    spool.mkdir(parents=True, exist_ok=True)
    tempfile.tempdir = str(spool)
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info",
                timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S)
    return 0
