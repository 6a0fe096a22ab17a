"""Job and model state in Redis: the distributed :class:`service.store.StateStore`.

Every API replica and every worker shares it, so any replica lists and shows every job.

Keys (all under :data:`PREFIX`):

- ``job:<id>`` — a hash, one field per :class:`JobRow` attribute, each value JSON (``state`` plain);
- ``jobs`` — a sorted set of every job id scored by its creation time; ``jobs:<state>`` — the
  same per state (listing, paging and counting without scanning);
- ``model:<id>`` — a hash per model as for jobs; ``models`` — the sorted set of model ids;
- ``lock:<name>`` — :meth:`RedisStore.try_lock` (the built-in models are trained once, by
  whichever replica takes the lock first).

State changes run as Lua scripts, so "move to ``done`` only if still ``running``" is one atomic
step however many processes race. The store uses redis-py's blocking client (thread-safe, with a
connection pool), because the protocol is blocking: it is called from worker threads (a job's
progress) and, through ``asyncio.to_thread``, from the routes. A dropped connection is retried;
while Redis cannot be reached every call raises :class:`service.store.StoreUnavailable`.
"""

from __future__ import annotations

import functools
import json
import time
from typing import Any

import redis
import redis.asyncio.retry
from redis.backoff import ExponentialBackoff
from redis.retry import Retry

from .store import JOB_STATES, JobRow, ModelRow, StoreUnavailable, state_change

#: Prefix of every key the service writes.
PREFIX = "vf:"

#: Seconds to wait for a connection / a reply before Redis counts as unreachable.
CONNECT_TIMEOUT_S = 2.0
REPLY_TIMEOUT_S = 10.0

_JOB_FIELDS = ("id", "state", "model_id", "created_at", "started_at", "finished_at", "frames_done", "frames_total",
               "options", "stages", "summary", "error", "upload_name", "worker", "attempts")
_MODEL_FIELDS = ("id", "name", "action", "state", "builtin", "source", "created_at", "meta", "error")

# KEYS[1] the job hash, KEYS[2] the prefix of the per-state sets. ARGV[1] the new state, ARGV[2]
# the number n of states it may move from (0: any), ARGV[3..2+n] those states, then field/value pairs.
_SET_STATE = """
local current = redis.call('HGET', KEYS[1], 'state')
if not current then return 0 end
local n = tonumber(ARGV[2])
if n > 0 then
  local allowed = false
  for i = 3, 2 + n do if ARGV[i] == current then allowed = true end end
  if not allowed then return 0 end
end
local id = cjson.decode(redis.call('HGET', KEYS[1], 'id'))
local created = tonumber(cjson.decode(redis.call('HGET', KEYS[1], 'created_at')))
redis.call('HSET', KEYS[1], 'state', ARGV[1])
for i = 3 + n, #ARGV, 2 do redis.call('HSET', KEYS[1], ARGV[i], ARGV[i + 1]) end
redis.call('ZREM', KEYS[2] .. current, id)
redis.call('ZADD', KEYS[2] .. ARGV[1], created, id)
return 1
"""

# KEYS[1] a hash: set the field/value pairs of ARGV only if it exists (a deleted job stays deleted).
_UPDATE_IF_EXISTS = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
for i = 1, #ARGV, 2 do redis.call('HSET', KEYS[1], ARGV[i], ARGV[i + 1]) end
return 1
"""


def connection_options(asyncio: bool = False) -> dict:
    """The timeouts and retries of every client the service makes (blocking, or ``asyncio``)."""
    retry = (redis.asyncio.retry.Retry if asyncio else Retry)(ExponentialBackoff(cap=0.5, base=0.05), 3)
    return {"socket_connect_timeout": CONNECT_TIMEOUT_S, "socket_timeout": REPLY_TIMEOUT_S, "retry": retry,
            "retry_on_error": [redis.ConnectionError, redis.TimeoutError], "health_check_interval": 10}


def _unavailable(method):
    """Turn "Redis cannot be reached" into :class:`StoreUnavailable`."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except (redis.ConnectionError, redis.TimeoutError) as exc:
            raise StoreUnavailable(f"the state store (Redis) cannot be reached: {exc}") from None
    return wrapper


def _encode(fields: dict[str, Any]) -> dict[str, str]:
    return {k: v if k == "state" else json.dumps(v) for k, v in fields.items()}


def _decode(raw: dict[str, str]) -> dict[str, Any]:
    return {k: v if k == "state" else json.loads(v) for k, v in raw.items()}


class RedisStore:
    """Jobs and models in Redis (see the module docstring). ``url``: ``redis://host:port/db``."""

    shared = True

    def __init__(self, url: str):
        self.url = url
        self.client = redis.Redis.from_url(url, decode_responses=True, **connection_options())
        self._set_state = self.client.register_script(_SET_STATE)
        self._update = self.client.register_script(_UPDATE_IF_EXISTS)

    def close(self) -> None:
        self.client.close()

    @staticmethod
    def job_key(job_id: str) -> str:
        return f"{PREFIX}job:{job_id}"

    @staticmethod
    def model_key(model_id: str) -> str:
        return f"{PREFIX}model:{model_id}"

    @_unavailable
    def ping(self) -> bool:
        return bool(self.client.ping())

    @_unavailable
    def try_lock(self, name: str, ttl_s: float) -> bool:
        """True for the one caller that takes ``lock:<name>`` until it expires after ``ttl_s``."""
        return bool(self.client.set(f"{PREFIX}lock:{name}", str(time.time()), nx=True, px=int(ttl_s * 1000)))

    # --- jobs ---------------------------------------------------------------------------------
    @_unavailable
    def add_job(self, job_id: str, model_id: str, options: dict, upload_name: str | None, frames_total: int | None) -> JobRow:
        created = time.time()
        row = JobRow(id=job_id, state="queued", model_id=model_id, created_at=created, started_at=None, finished_at=None,
                     frames_done=0, frames_total=frames_total, options=options, stages={}, summary=None, error=None,
                     upload_name=upload_name, worker=None, attempts=0)
        with self.client.pipeline(transaction=True) as pipe:
            pipe.hset(self.job_key(job_id), mapping=_encode({f: getattr(row, f) for f in _JOB_FIELDS}))
            pipe.zadd(f"{PREFIX}jobs", {job_id: created})
            pipe.zadd(f"{PREFIX}jobs:queued", {job_id: created})
            pipe.execute()
        return row

    @_unavailable
    def job(self, job_id: str) -> JobRow | None:
        raw = self.client.hgetall(self.job_key(job_id))
        return _job(raw) if raw else None

    def _jobs_by_id(self, ids: list[str]) -> list[JobRow]:
        with self.client.pipeline(transaction=False) as pipe:
            for job_id in ids:
                pipe.hgetall(self.job_key(job_id))
            raws = pipe.execute()
        return [_job(raw) for raw in raws if raw]

    @_unavailable
    def jobs(self, limit: int = 50, offset: int = 0, state: str | None = None) -> tuple[list[JobRow], int]:
        index = f"{PREFIX}jobs:{state}" if state else f"{PREFIX}jobs"
        total = self.client.zcard(index)
        ids = self.client.zrevrange(index, offset, offset + limit - 1)
        return self._jobs_by_id(ids), int(total)

    @_unavailable
    def count_jobs_by_state(self) -> dict[str, int]:
        with self.client.pipeline(transaction=False) as pipe:
            for state in JOB_STATES:
                pipe.zcard(f"{PREFIX}jobs:{state}")
            counts = pipe.execute()
        return {state: int(n) for state, n in zip(JOB_STATES, counts)}

    @_unavailable
    def update_job(self, job_id: str, **fields: Any) -> None:
        assert "state" not in fields, "states change through set_job_state"
        if fields:
            self._update(keys=[self.job_key(job_id)], args=_flatten(_encode(fields)))

    @_unavailable
    def set_job_state(self, job_id: str, state: str, *, only_from: tuple[str, ...] | None = None, **fields: Any) -> bool:
        """Move a job to ``state`` (optionally only if it is in one of ``only_from``), atomically; True if it moved."""
        fields = state_change(state, fields)
        allowed = list(only_from or ())
        args = [state, len(allowed), *allowed, *_flatten(_encode(fields))]
        return bool(self._set_state(keys=[self.job_key(job_id), f"{PREFIX}jobs:"], args=args))

    @_unavailable
    def delete_job(self, job_id: str) -> None:
        with self.client.pipeline(transaction=True) as pipe:
            pipe.delete(self.job_key(job_id))
            pipe.zrem(f"{PREFIX}jobs", job_id)
            for state in JOB_STATES:
                pipe.zrem(f"{PREFIX}jobs:{state}", job_id)
            pipe.execute()

    @_unavailable
    def job_ids(self, states: tuple[str, ...] | None = None) -> list[str]:
        """Ids of all jobs (or of those in ``states``), oldest first."""
        if not states:
            return list(self.client.zrange(f"{PREFIX}jobs", 0, -1))
        scored = []
        for state in states:
            scored += self.client.zrange(f"{PREFIX}jobs:{state}", 0, -1, withscores=True)
        return [job_id for job_id, _ in sorted(scored, key=lambda item: (item[1], item[0]))]

    def mark_running_interrupted(self) -> list[str]:
        """Nothing to do: shared state outlives any one process, and a job whose worker died is
        claimed by another worker (:mod:`service.redis_jobs`), not marked interrupted."""
        return []

    # --- models -------------------------------------------------------------------------------
    @_unavailable
    def add_model(self, model_id: str, name: str, action: str | None, source: str, builtin: bool = False,
                  meta: dict | None = None) -> ModelRow:
        row = ModelRow(id=model_id, name=name, action=action, state="training", builtin=builtin, source=source,
                       created_at=time.time(), meta=meta or {}, error=None)
        with self.client.pipeline(transaction=True) as pipe:
            pipe.hset(self.model_key(model_id), mapping=_encode({f: getattr(row, f) for f in _MODEL_FIELDS}))
            pipe.zadd(f"{PREFIX}models", {model_id: row.created_at})
            pipe.execute()
        return row

    @_unavailable
    def model(self, model_id: str) -> ModelRow | None:
        raw = self.client.hgetall(self.model_key(model_id))
        return ModelRow(**_decode(raw)) if raw else None

    @_unavailable
    def models(self) -> list[ModelRow]:
        ids = self.client.zrange(f"{PREFIX}models", 0, -1)
        with self.client.pipeline(transaction=False) as pipe:
            for model_id in ids:
                pipe.hgetall(self.model_key(model_id))
            rows = [ModelRow(**_decode(raw)) for raw in pipe.execute() if raw]
        return sorted(rows, key=lambda r: (not r.builtin, r.created_at, r.id))

    @_unavailable
    def update_model(self, model_id: str, **fields: Any) -> None:
        if fields:
            self._update(keys=[self.model_key(model_id)], args=_flatten(_encode(fields)))

    @_unavailable
    def delete_model(self, model_id: str) -> None:
        with self.client.pipeline(transaction=True) as pipe:
            pipe.delete(self.model_key(model_id))
            pipe.zrem(f"{PREFIX}models", model_id)
            pipe.execute()

    def mark_training_failed(self) -> list[str]:
        """Nothing to do: another replica may be training right now (see :meth:`try_lock`)."""
        return []


def _flatten(fields: dict[str, str]) -> list[str]:
    return [item for pair in fields.items() for item in pair]


def _job(raw: dict[str, str]) -> JobRow:
    values = _decode(raw)
    return JobRow(**{f: values.get(f) for f in _JOB_FIELDS if f not in ("worker", "attempts")},
                  worker=values.get("worker"), attempts=int(values.get("attempts") or 0))
