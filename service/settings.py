"""Service settings: the data dir, limits and concurrency, from arguments or ``VFRIEND_*`` variables."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name)
    if value is None or value == "":
        return default
    try:
        return int(value)
    except ValueError:
        raise SystemExit(f"environment variable {name} must be an integer, got {value!r}") from None


@dataclass
class Settings:
    """Everything the service is configured with.

    Attributes
    ----------
    data_dir : where the database (``vfriend.db``), models, uploads and job outputs live.
    max_upload_bytes : the largest video upload accepted (``VFRIEND_MAX_UPLOAD_MB``, default 200 MB).
    max_duration_s : the longest video accepted, seconds (``VFRIEND_MAX_DURATION_S``, default 600).
    max_width, max_height : the largest frame accepted, pixels (``VFRIEND_MAX_WIDTH``/``_HEIGHT``, default 1920×1080).
    concurrency : how many jobs run at once (``VFRIEND_CONCURRENCY``, default 1); further jobs queue.
    api_key : if set (``VFRIEND_API_KEY``), every endpoint but ``/healthz`` needs ``Authorization: Bearer <key>``.
    builtin_models : actions whose synthesised models are built on first start and cached.
    process_width : frames are tracked and composited at this width (aspect kept), default 320.
    live_max_pending : live-mode frames waiting beyond this many are dropped (and counted).
    sample_dirs : folders whose videos the viewer offers as samples (the data dir's ``samples/`` always).
    """

    data_dir: Path = Path("vfriend-data")
    max_upload_bytes: int = 200 * 1024 * 1024
    max_duration_s: float = 600.0
    max_width: int = 1920
    max_height: int = 1080
    concurrency: int = 1
    api_key: str | None = None
    builtin_models: tuple[str, ...] = ("handshake", "push", "pull")
    process_width: int = 320
    live_max_pending: int = 2
    sample_dirs: tuple[Path, ...] = ()
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_env(cls, data_dir: str | Path | None = None) -> "Settings":
        return cls(
            data_dir=Path(data_dir or os.environ.get("VFRIEND_DATA_DIR", "vfriend-data")),
            max_upload_bytes=_env_int("VFRIEND_MAX_UPLOAD_MB", 200) * 1024 * 1024,
            max_duration_s=float(_env_int("VFRIEND_MAX_DURATION_S", 600)),
            max_width=_env_int("VFRIEND_MAX_WIDTH", 1920),
            max_height=_env_int("VFRIEND_MAX_HEIGHT", 1080),
            concurrency=max(1, _env_int("VFRIEND_CONCURRENCY", 1)),
            api_key=os.environ.get("VFRIEND_API_KEY") or None,
            process_width=_env_int("VFRIEND_PROCESS_WIDTH", 320),
        )

    @property
    def database(self) -> Path:
        return self.data_dir / "vfriend.db"

    @property
    def jobs_dir(self) -> Path:
        return self.data_dir / "jobs"

    @property
    def models_dir(self) -> Path:
        return self.data_dir / "models"

    @property
    def uploads_dir(self) -> Path:
        return self.data_dir / "uploads"
