"""Service settings: the data dir, limits and concurrency, from arguments or ``VFRIEND_*`` variables."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.vision.video import MAX_SIDE

#: Why the frame-size settings stop at MAX_SIDE.
SIDE_LIMIT = " pixels (the largest frame side the pipeline decodes)"

#: Actions of the synthesiser whose models are built on first start unless configured otherwise.
BUILTIN_ACTIONS = ("handshake", "push", "pull")


class SettingsError(ValueError):
    """A ``VFRIEND_*`` variable holds a value the service cannot use."""


def _env_number(name: str, default: float, minimum: float, cast=int, maximum: float | None = None, why: str = ""):
    value = os.environ.get(name, "").strip()
    if value == "":
        return default
    try:
        number = cast(value)
    except ValueError:
        kind = "an integer" if cast is int else "a number"
        raise SettingsError(f"environment variable {name} must be {kind}, got {value!r}") from None
    if number < minimum:
        raise SettingsError(f"environment variable {name} must be at least {minimum}, got {value!r}")
    if maximum is not None and number > maximum:
        raise SettingsError(f"environment variable {name} must be at most {maximum}{why}, got {value!r}")
    return number


def _env_actions(name: str, default: tuple[str, ...]) -> tuple[str, ...]:
    value = os.environ.get(name)
    if value is None:
        return default
    actions = tuple(a.strip() for a in value.split(",") if a.strip())
    unknown = [a for a in actions if a not in BUILTIN_ACTIONS]
    if unknown:
        raise SettingsError(f"environment variable {name}: unknown action(s) {unknown}; expected a comma-separated "
                            f"subset of {', '.join(BUILTIN_ACTIONS)} (or empty for none)")
    return actions


def check_redis_url(url: str, what: str) -> str:
    """``url`` if it is a Redis URL, else :class:`SettingsError` naming ``what``."""
    if not url.startswith(("redis://", "rediss://", "unix://")):
        raise SettingsError(f"{what} must be a Redis URL such as redis://127.0.0.1:6379/0, got {url!r}")
    return url


def _env_redis_url(name: str) -> str | None:
    value = os.environ.get(name, "").strip()
    return check_redis_url(value, f"environment variable {name}") if value else None


@dataclass(frozen=True)
class Settings:
    """Everything the service is configured with (each from a ``VFRIEND_*`` variable, see :meth:`from_env`).

    Attributes
    ----------
    data_dir : the database (``vfriend.db``), models, uploads and job outputs (``VFRIEND_DATA_DIR``).
    max_upload_bytes : the largest upload accepted, video or motion file (``VFRIEND_MAX_UPLOAD_MB``,
        a number of megabytes, default 200). A larger request is answered 413 as soon as it is
        seen to be larger, without reading the rest.
    max_duration_s : the longest video accepted, seconds (``VFRIEND_MAX_DURATION_S``, default 600).
    max_width, max_height : the largest frame accepted, pixels (``VFRIEND_MAX_WIDTH`` / ``_HEIGHT``,
        default 1920 × 1080; at most 4096, the largest frame the pipeline decodes,
        :data:`pipeline.vision.video.MAX_SIDE`).
    concurrency : jobs run at once (``VFRIEND_CONCURRENCY``, default 1); further jobs queue.
    max_queued : jobs allowed to wait (``VFRIEND_MAX_QUEUED``, default 100); beyond, uploads get 503.
    api_key : if set (``VFRIEND_API_KEY``), every endpoint but ``/healthz`` needs
        ``Authorization: Bearer <key>`` (WebSockets may send ``?token=<key>``).
    builtin_models : actions whose synthesised models are built on first start and cached
        (``VFRIEND_BUILTIN_MODELS``, comma-separated, default ``handshake,push,pull``; empty: none).
    builtin_states : HMM states of the built-in models (``VFRIEND_BUILTIN_STATES``); default
        None: chosen by BIC among 20, 25, …, 40 as :func:`pipeline.models.bundle.train_model` does.
    process_width : frames are tracked and composited at this width, aspect kept
        (``VFRIEND_PROCESS_WIDTH``, default 320).
    live_max_pending : live-mode frames waiting beyond this many are dropped, oldest first, and
        counted (``VFRIEND_LIVE_MAX_PENDING``, default 2).
    max_live_sessions : live connections served at once (``VFRIEND_MAX_LIVE``, default 4); beyond, 503.
    sample_dirs : folders whose videos the viewer offers as samples (the data dir's ``samples/`` always).
    redis_url : run distributed on this Redis (``VFRIEND_REDIS_URL``, ``--redis``): job state, the
        job queue (a Redis Stream with one consumer group) and pose streams there, shared by every
        API replica and worker; None (the default): SQLite and in-process workers.
    workers : with Redis, jobs the API process itself runs at once (``--workers``; 0: API only);
        None: ``concurrency``.
    worker_name : with Redis, this process's consumer name (``--name``; default host-pid).
    claim_timeout_s : with Redis, a job whose worker has not refreshed its claim for this long
        is taken over by another worker (``VFRIEND_CLAIM_TIMEOUT_S``, default 30).
    max_attempts : with Redis, a job started this many times without finishing (its workers died)
        fails instead of running again (``VFRIEND_MAX_ATTEMPTS``, default 3).
    """

    data_dir: Path = Path("vfriend-data")
    max_upload_bytes: int = 200 * 1024 * 1024
    max_duration_s: float = 600.0
    max_width: int = 1920
    max_height: int = 1080
    concurrency: int = 1
    max_queued: int = 100
    api_key: str | None = None
    builtin_models: tuple[str, ...] = BUILTIN_ACTIONS
    builtin_states: int | None = None
    process_width: int = 320
    live_max_pending: int = 2
    max_live_sessions: int = 4
    sample_dirs: tuple[Path, ...] = field(default=())
    redis_url: str | None = None
    workers: int | None = None
    worker_name: str | None = None
    claim_timeout_s: float = 30.0
    max_attempts: int = 3

    @classmethod
    def from_env(cls, data_dir: str | Path | None = None) -> "Settings":
        """Settings from the environment; ``data_dir`` (e.g. ``--data-dir``) overrides ``VFRIEND_DATA_DIR``.

        Raises :class:`SettingsError` naming the variable when one is malformed.
        """
        return cls(
            data_dir=Path(data_dir or os.environ.get("VFRIEND_DATA_DIR") or "vfriend-data"),
            max_upload_bytes=int(_env_number("VFRIEND_MAX_UPLOAD_MB", 200.0, 0.001, float) * 1024 * 1024),
            max_duration_s=_env_number("VFRIEND_MAX_DURATION_S", 600.0, 0.001, float),
            max_width=_env_number("VFRIEND_MAX_WIDTH", 1920, 16, maximum=MAX_SIDE, why=SIDE_LIMIT),
            max_height=_env_number("VFRIEND_MAX_HEIGHT", 1080, 16, maximum=MAX_SIDE, why=SIDE_LIMIT),
            concurrency=_env_number("VFRIEND_CONCURRENCY", 1, 1),
            max_queued=_env_number("VFRIEND_MAX_QUEUED", 100, 0),
            api_key=os.environ.get("VFRIEND_API_KEY") or None,
            builtin_models=_env_actions("VFRIEND_BUILTIN_MODELS", BUILTIN_ACTIONS),
            builtin_states=_env_number("VFRIEND_BUILTIN_STATES", None, 2),
            process_width=_env_number("VFRIEND_PROCESS_WIDTH", 320, 16),
            live_max_pending=_env_number("VFRIEND_LIVE_MAX_PENDING", 2, 1),
            max_live_sessions=_env_number("VFRIEND_MAX_LIVE", 4, 0),
            redis_url=_env_redis_url("VFRIEND_REDIS_URL"),
            claim_timeout_s=_env_number("VFRIEND_CLAIM_TIMEOUT_S", 30.0, 1.0, float),
            max_attempts=_env_number("VFRIEND_MAX_ATTEMPTS", 3, 1),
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
