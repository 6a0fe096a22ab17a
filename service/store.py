"""Job and model state: the :class:`StateStore` protocol and its embedded default, SQLite.

:class:`Store` keeps the state in one SQLite file under the data dir, WAL mode. Each call opens
a short-lived connection, so the store is safe to use from the event loop and from worker
threads alike; WAL lets readers (status polls) run while a job writes progress. The distributed
backend, :class:`service.redis_store.RedisStore`, keeps the same rows in Redis; the routes, the
job runners and the model registry only use the protocol.

Every method blocks (a file or a network round trip): call it off the event loop
(``asyncio.to_thread``) or from a worker thread. A backend that cannot be reached raises
:class:`StoreUnavailable` (answered 503).
"""

from __future__ import annotations

import json
import sqlite3
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Protocol

JOB_STATES = ("queued", "running", "done", "failed", "cancelled", "interrupted")
FINAL_JOB_STATES = ("done", "failed", "cancelled", "interrupted")
MODEL_STATES = ("training", "ready", "failed")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    state TEXT NOT NULL,
    model_id TEXT NOT NULL,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    frames_done INTEGER NOT NULL DEFAULT 0,
    frames_total INTEGER,
    options TEXT NOT NULL DEFAULT '{}',
    stages TEXT NOT NULL DEFAULT '{}',
    summary TEXT,
    error TEXT,
    upload_name TEXT,
    worker TEXT,
    attempts INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_created ON jobs(created_at);
CREATE TABLE IF NOT EXISTS models (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    action TEXT,
    state TEXT NOT NULL,
    builtin INTEGER NOT NULL DEFAULT 0,
    source TEXT NOT NULL,
    created_at REAL NOT NULL,
    meta TEXT NOT NULL DEFAULT '{}',
    error TEXT
);
"""


@dataclass
class JobRow:
    id: str
    state: str
    model_id: str
    created_at: float
    started_at: float | None
    finished_at: float | None
    frames_done: int
    frames_total: int | None
    options: dict
    stages: dict
    summary: dict | None
    error: str | None
    upload_name: str | None
    worker: str | None = None  # the name of the worker that runs (or ran) it
    attempts: int = 0  # how many times a worker started it


#: Columns added after the first release, with their declarations: added to older databases at open.
_ADDED_JOB_COLUMNS = {"worker": "TEXT", "attempts": "INTEGER NOT NULL DEFAULT 0"}


class StoreUnavailable(RuntimeError):
    """The state backend (Redis) cannot be reached just now."""


@dataclass
class ModelRow:
    id: str
    name: str
    action: str | None
    state: str
    builtin: bool
    source: str
    created_at: float
    meta: dict
    error: str | None


def new_id() -> str:
    return uuid.uuid4().hex


def state_change(state: str, fields: dict[str, Any]) -> dict[str, Any]:
    """The fields a move to ``state`` writes: ``fields`` plus ``started_at`` (to ``running``) or
    ``finished_at`` (to a final state), now, unless given."""
    assert state in JOB_STATES
    fields = dict(fields)
    if state == "running":
        fields.setdefault("started_at", time.time())
    if state in FINAL_JOB_STATES:
        fields.setdefault("finished_at", time.time())
    return fields


class StateStore(Protocol):
    """Where jobs and models live: :class:`Store` (SQLite, one server) or
    :class:`service.redis_store.RedisStore` (shared by every API replica and worker).

    ``shared`` is True when other processes use the same state (then nothing may assume it is
    the only server: no "everything running was interrupted" at start).
    """

    shared: bool

    def add_job(self, job_id: str, model_id: str, options: dict, upload_name: str | None, frames_total: int | None) -> JobRow: ...
    def job(self, job_id: str) -> JobRow | None: ...
    def jobs(self, limit: int = 50, offset: int = 0, state: str | None = None) -> tuple[list[JobRow], int]: ...
    def count_jobs_by_state(self) -> dict[str, int]: ...
    def update_job(self, job_id: str, **fields: Any) -> None: ...
    def set_job_state(self, job_id: str, state: str, *, only_from: tuple[str, ...] | None = None, **fields: Any) -> bool: ...
    def delete_job(self, job_id: str) -> None: ...
    def job_ids(self, states: tuple[str, ...] | None = None) -> list[str]: ...
    def mark_running_interrupted(self) -> list[str]: ...
    def add_model(self, model_id: str, name: str, action: str | None, source: str, builtin: bool = False, meta: dict | None = None) -> ModelRow: ...
    def model(self, model_id: str) -> ModelRow | None: ...
    def models(self) -> list[ModelRow]: ...
    def update_model(self, model_id: str, **fields: Any) -> None: ...
    def delete_model(self, model_id: str) -> None: ...
    def mark_training_failed(self) -> list[str]: ...
    def try_lock(self, name: str, ttl_s: float) -> bool: ...


class Store:
    """SQLite-backed store of jobs and models. ``path``: the database file (created if missing)."""

    shared = False

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(_SCHEMA)
            present = {row[1] for row in db.execute("PRAGMA table_info(jobs)").fetchall()}
            for column, declaration in _ADDED_JOB_COLUMNS.items():
                if column not in present:
                    db.execute(f"ALTER TABLE jobs ADD COLUMN {column} {declaration}")

    def try_lock(self, name: str, ttl_s: float) -> bool:
        """One server owns its SQLite file: every lock is its own."""
        return True

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
        db.row_factory = sqlite3.Row
        try:
            db.execute("PRAGMA busy_timeout=30000")
            yield db
        finally:
            db.close()

    # --- jobs ---------------------------------------------------------------------------------
    def add_job(self, job_id: str, model_id: str, options: dict, upload_name: str | None, frames_total: int | None) -> JobRow:
        with self._connect() as db:
            db.execute(
                "INSERT INTO jobs (id, state, model_id, created_at, options, upload_name, frames_total) VALUES (?, 'queued', ?, ?, ?, ?, ?)",
                (job_id, model_id, time.time(), json.dumps(options), upload_name, frames_total),
            )
        return self.job(job_id)

    def job(self, job_id: str) -> JobRow | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else _job(row)

    def jobs(self, limit: int = 50, offset: int = 0, state: str | None = None) -> tuple[list[JobRow], int]:
        where, args = ("WHERE state = ?", [state]) if state else ("", [])
        with self._connect() as db:
            total = db.execute(f"SELECT COUNT(*) FROM jobs {where}", args).fetchone()[0]
            rows = db.execute(f"SELECT * FROM jobs {where} ORDER BY created_at DESC, id LIMIT ? OFFSET ?", [*args, limit, offset]).fetchall()
        return [_job(r) for r in rows], int(total)

    def count_jobs_by_state(self) -> dict[str, int]:
        with self._connect() as db:
            rows = db.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state").fetchall()
        counts = {state: 0 for state in JOB_STATES}
        counts.update({r[0]: int(r[1]) for r in rows})
        return counts

    def update_job(self, job_id: str, **fields: Any) -> None:
        if not fields:
            return
        for key in ("options", "stages", "summary"):
            if key in fields and fields[key] is not None:
                fields[key] = json.dumps(fields[key])
        columns = ", ".join(f"{k} = ?" for k in fields)
        with self._connect() as db:
            db.execute(f"UPDATE jobs SET {columns} WHERE id = ?", [*fields.values(), job_id])

    def set_job_state(self, job_id: str, state: str, *, only_from: tuple[str, ...] | None = None, **fields: Any) -> bool:
        """Move a job to ``state`` (optionally only if it is in one of ``only_from``); True if it moved."""
        fields = state_change(state, fields)
        for key in ("stages", "summary"):
            if key in fields and fields[key] is not None:
                fields[key] = json.dumps(fields[key])
        columns = ", ".join(["state = ?"] + [f"{k} = ?" for k in fields])
        args: list[Any] = [state, *fields.values(), job_id]
        condition = ""
        if only_from:
            condition = f" AND state IN ({', '.join('?' for _ in only_from)})"
            args += list(only_from)
        with self._connect() as db:
            cursor = db.execute(f"UPDATE jobs SET {columns} WHERE id = ?{condition}", args)
        return cursor.rowcount > 0

    def delete_job(self, job_id: str) -> None:
        with self._connect() as db:
            db.execute("DELETE FROM jobs WHERE id = ?", (job_id,))

    def job_ids(self, states: tuple[str, ...] | None = None) -> list[str]:
        """Ids of all jobs (or of those in ``states``), oldest first."""
        where = f"WHERE state IN ({', '.join('?' for _ in states)})" if states else ""
        with self._connect() as db:
            rows = db.execute(f"SELECT id FROM jobs {where} ORDER BY created_at, id", list(states or ())).fetchall()
        return [r[0] for r in rows]

    def mark_running_interrupted(self) -> list[str]:
        """After a stop: jobs the previous process left ``running`` become ``interrupted``; returns their ids."""
        with self._connect() as db:
            ids = [r[0] for r in db.execute("SELECT id FROM jobs WHERE state = 'running'").fetchall()]
            db.execute(
                "UPDATE jobs SET state = 'interrupted', finished_at = ?, "
                "error = 'the server stopped while this job was running' WHERE state = 'running'",
                (time.time(),),
            )
        return ids

    # --- models -------------------------------------------------------------------------------
    def add_model(self, model_id: str, name: str, action: str | None, source: str, builtin: bool = False, meta: dict | None = None) -> ModelRow:
        with self._connect() as db:
            db.execute(
                "INSERT INTO models (id, name, action, state, builtin, source, created_at, meta) VALUES (?, ?, ?, 'training', ?, ?, ?, ?)",
                (model_id, name, action, int(builtin), source, time.time(), json.dumps(meta or {})),
            )
        return self.model(model_id)

    def model(self, model_id: str) -> ModelRow | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM models WHERE id = ?", (model_id,)).fetchone()
        return None if row is None else _model(row)

    def models(self) -> list[ModelRow]:
        with self._connect() as db:
            rows = db.execute("SELECT * FROM models ORDER BY builtin DESC, created_at, id").fetchall()
        return [_model(r) for r in rows]

    def update_model(self, model_id: str, **fields: Any) -> None:
        if "meta" in fields:
            fields["meta"] = json.dumps(fields["meta"])
        columns = ", ".join(f"{k} = ?" for k in fields)
        with self._connect() as db:
            db.execute(f"UPDATE models SET {columns} WHERE id = ?", [*fields.values(), model_id])

    def delete_model(self, model_id: str) -> None:
        with self._connect() as db:
            db.execute("DELETE FROM models WHERE id = ?", (model_id,))

    def mark_training_failed(self) -> list[str]:
        """After a restart: models whose training the previous process did not finish become ``failed``."""
        with self._connect() as db:
            ids = [r[0] for r in db.execute("SELECT id FROM models WHERE state = 'training'").fetchall()]
            db.execute("UPDATE models SET state = 'failed', error = 'the server stopped during training' WHERE state = 'training'")
        return ids


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _job(row: sqlite3.Row) -> JobRow:
    return JobRow(
        id=row["id"], state=row["state"], model_id=row["model_id"], created_at=row["created_at"],
        started_at=row["started_at"], finished_at=row["finished_at"], frames_done=row["frames_done"],
        frames_total=row["frames_total"], options=_loads(row["options"]) or {}, stages=_loads(row["stages"]) or {},
        summary=_loads(row["summary"]), error=row["error"], upload_name=row["upload_name"],
        worker=row["worker"], attempts=int(row["attempts"] or 0),
    )


def _model(row: sqlite3.Row) -> ModelRow:
    return ModelRow(
        id=row["id"], name=row["name"], action=row["action"], state=row["state"], builtin=bool(row["builtin"]),
        source=row["source"], created_at=row["created_at"], meta=_loads(row["meta"]) or {}, error=row["error"],
    )
