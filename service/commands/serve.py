"""``vfriend serve``: the HTTP/WebSocket service under uvicorn."""

from __future__ import annotations

import dataclasses
from pathlib import Path


def serve(args) -> int:
    import uvicorn

    from service.app import create_app
    from service.settings import Settings

    settings = Settings.from_env(args.data_dir)
    if args.concurrency is not None:
        settings = dataclasses.replace(settings, concurrency=args.concurrency)
    if args.samples:
        settings = dataclasses.replace(settings, sample_dirs=tuple(Path(d) for d in args.samples))
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="info")
    return 0
