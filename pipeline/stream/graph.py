"""Async stage graph: workers joined by bounded queues.

A :class:`Stage` is a synchronous, stateful step (``process(item) -> list of items``) that
the graph runs on a worker thread, so CPU-heavy numpy/OpenCV work never blocks the event loop
(both release the GIL for their heavy parts). Stages are chained by bounded
``asyncio.Queue`` objects: a slow stage or sink fills its input queue and the stages before it
wait, so memory stays bounded (back-pressure) instead of frames piling up.

A stage may emit no item for an input (buffering) and several later (the fixed-lag trellis
emits frame t − L when frame t arrives; ``flush()`` emits what it still holds at the end).

Failure and cancellation: an exception in a stage stops the whole run and is re-raised as
:class:`StageError` naming the stage and the frame; cancelling the task that awaits
:func:`run_graph` stops every worker promptly, then each stage's ``close()`` runs so sinks
leave valid partial outputs.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from typing import Any

_END = object()  # end-of-stream marker travelling down the queues


class StageError(RuntimeError):
    """A stage raised: ``stage`` and ``frame`` (the item's ``index``, if it has one) name where."""

    def __init__(self, stage: str, frame: int | None, cause: BaseException):
        self.stage, self.frame, self.cause = stage, frame, cause
        where = f"stage '{stage}'" + (f" at frame {frame}" if frame is not None else "")
        super().__init__(f"{where}: {type(cause).__name__}: {cause}")


class Stage:
    """One step of the pipeline. Subclasses override :meth:`process` and, if they buffer, :meth:`flush`."""

    name = "stage"

    def process(self, item: Any) -> list[Any]:
        """Handle one item; return the items to pass on (zero, one or several)."""
        return [item]

    def flush(self) -> list[Any]:
        """Items still held at the end of the input."""
        return []

    def close(self) -> None:
        """Release resources; called once, also after a failure or cancellation."""


@dataclass
class StageStats:
    """Figures of one stage. Times in seconds; latency is the time an item waited plus was processed."""

    name: str
    frames: int = 0
    busy_s: float = 0.0
    started: float | None = None
    finished: float | None = None
    max_queue_depth: int = 0
    queue_depth: int = 0
    latencies: deque = field(default_factory=lambda: deque(maxlen=512))

    @property
    def fps(self) -> float:
        """Items per second of wall time the stage was running."""
        if self.started is None or self.frames == 0:
            return 0.0
        end = self.finished if self.finished is not None else time.perf_counter()
        return self.frames / max(end - self.started, 1e-9)

    @property
    def busy_fps(self) -> float:
        """Items per second of time spent processing (what the stage could do alone)."""
        return self.frames / self.busy_s if self.busy_s > 0 else 0.0

    def as_dict(self) -> dict:
        lat = sorted(self.latencies)
        return {
            "frames": self.frames,
            "fps": round(self.fps, 2),
            "busy_fps": round(self.busy_fps, 2),
            "queue_depth": self.queue_depth,
            "max_queue_depth": self.max_queue_depth,
            "latency_ms_p50": round(1000 * lat[len(lat) // 2], 2) if lat else None,
            "latency_ms_p95": round(1000 * lat[min(len(lat) - 1, int(0.95 * len(lat)))], 2) if lat else None,
        }


def _frame_of(item: Any) -> int | None:
    index = getattr(item, "index", None)
    return int(index) if isinstance(index, int) else None


async def run_graph(
    source: Iterable[Any],
    stages: list[Stage],
    queue_size: int | list[int] = 4,
    on_stats: Callable[[dict[str, StageStats]], None] | None = None,
    source_name: str = "ingest",
) -> dict[str, StageStats]:
    """Run ``source`` through ``stages`` as concurrent workers joined by bounded queues.

    Parameters
    ----------
    source : a (blocking) iterable of items, e.g. decoded frames; it is iterated on a worker
        thread, one item at a time, so decoding overlaps with the other stages.
    stages : applied in order; the last one is normally a sink that returns ``[]``.
    queue_size : capacity of each queue between two workers (the back-pressure bound), or one
        capacity per queue: ``queue_size[i]`` is the capacity of the queue into ``stages[i]``.
    on_stats : called from the event loop after each item the last stage finishes.

    Returns the per-stage figures, keyed by stage name (the source as ``source_name``).
    Raises :class:`StageError` if the source or a stage raises.
    """
    names = [source_name] + [s.name for s in stages]
    if len(set(names)) != len(names):
        raise ValueError(f"stage names must be unique, got {names}")
    stats = {name: StageStats(name) for name in names}
    sizes = [queue_size] * len(stages) if isinstance(queue_size, int) else list(queue_size)
    if len(sizes) != len(stages) or min(sizes, default=1) < 1:
        raise ValueError(f"expected {len(stages)} queue sizes of at least 1, got {queue_size}")
    queues = [asyncio.Queue(maxsize=size) for size in sizes]
    loop = asyncio.get_running_loop()
    # One thread per worker: each stage keeps its own state and runs in order; the executor
    # only lets blocking work leave the event loop.
    executor = ThreadPoolExecutor(max_workers=len(stages) + 1, thread_name_prefix="vf-stage")

    async def feed() -> None:
        st = stats[source_name]
        iterator: Iterator[Any] = iter(source)
        st.started = time.perf_counter()
        while True:
            t0 = time.perf_counter()
            try:
                item = await loop.run_in_executor(executor, next, iterator, _END)
            except Exception as exc:  # noqa: BLE001 - re-raised with the stage named
                raise StageError(source_name, st.frames, exc) from exc
            st.busy_s += time.perf_counter() - t0
            if item is _END:
                break
            st.frames += 1
            await queues[0].put((time.perf_counter(), item))
            st.queue_depth = queues[0].qsize()
            st.max_queue_depth = max(st.max_queue_depth, st.queue_depth)
        st.finished = time.perf_counter()
        await queues[0].put((time.perf_counter(), _END))

    async def work(position: int, stage: Stage) -> None:
        st = stats[stage.name]
        inbox = queues[position]
        outbox = queues[position + 1] if position + 1 < len(stages) else None
        st.started = time.perf_counter()

        async def emit(items: list[Any]) -> None:
            if outbox is None:
                return
            for out in items:
                await outbox.put((time.perf_counter(), out))
                st.max_queue_depth = max(st.max_queue_depth, outbox.qsize())

        while True:
            queued_at, item = await inbox.get()
            st.queue_depth = inbox.qsize()
            if item is _END:
                try:
                    tail = await loop.run_in_executor(executor, stage.flush)
                except Exception as exc:  # noqa: BLE001
                    raise StageError(stage.name, None, exc) from exc
                await emit(tail)
                break
            t0 = time.perf_counter()
            try:
                produced = await loop.run_in_executor(executor, stage.process, item)
            except Exception as exc:  # noqa: BLE001
                raise StageError(stage.name, _frame_of(item), exc) from exc
            t1 = time.perf_counter()
            st.busy_s += t1 - t0
            st.frames += 1
            st.latencies.append(t1 - queued_at)
            await emit(produced)
            if outbox is None and on_stats is not None:
                on_stats(stats)
        st.finished = time.perf_counter()
        if outbox is not None:
            await outbox.put((time.perf_counter(), _END))

    tasks = [asyncio.create_task(feed(), name=source_name)]
    tasks += [asyncio.create_task(work(i, s), name=s.name) for i, s in enumerate(stages)]
    try:
        # Wait for all; the first failure cancels the rest so nothing hangs on a full queue.
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_EXCEPTION)
        for task in pending:
            task.cancel()
        if pending:
            await asyncio.gather(*pending, return_exceptions=True)
        for task in tasks:
            if task.done() and not task.cancelled() and task.exception() is not None:
                raise task.exception()
    except asyncio.CancelledError:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        raise
    finally:
        # Let a stage call already running on a thread finish before closing the stages, so
        # a sink is never closed under its own feet; queued calls are dropped.
        # Closing (finalising encoders, files) is blocking work too: off the event loop.
        await asyncio.shield(loop.run_in_executor(None, partial(executor.shutdown, wait=True, cancel_futures=True)))
        await asyncio.shield(loop.run_in_executor(None, _close_all, stages))
    return stats


def _close_all(stages: list[Stage]) -> None:
    for stage in stages:
        try:
            stage.close()
        except Exception:  # noqa: BLE001 - closing must not mask the run's own error
            pass


def run_sequential(source: Iterable[Any], stages: list[Stage]) -> float:
    """Run the same stages one item at a time with no overlap; returns the wall time in seconds.

    The baseline the pipeline benchmark compares the queue graph against.
    """
    t0 = time.perf_counter()
    try:
        for item in source:
            items = [item]
            for stage in stages:
                items = [out for it in items for out in stage.process(it)]
        pending: list[Any] = []
        for stage in stages:
            pending = [out for it in pending for out in stage.process(it)] + stage.flush()
    finally:
        for stage in stages:
            stage.close()
    return time.perf_counter() - t0
