"""The pose stream: one msgpack record per frame, to a file and to in-process subscribers.

A record is a map::

    {"type": "frame", "frame": int, "timestamp": float (s, video time),
     "a_pose": [[x, y, z] * 14] | None,  "b_pose": [[x, y, z] * 14] | None,   # metres, world
     "state": int | None, "confidence": float}

and the stream ends with one ``{"type": "summary", ...}`` map (the run's summary). The file
is the records packed back to back (a msgpack stream, no framing); a file cut short by a crash
still reads up to its last whole record.

:class:`PoseStream` gives a subscriber that connects late, or reconnects, every frame from the
one it asks for, none lost or repeated; records are published from worker threads and
consumed from the event loop. Bound to the run's file, it keeps only the latest records in
memory and reads older ones back from the file (a 10-minute 60 fps job would otherwise hold
about 240 MB of records until it ends).
"""

from __future__ import annotations

import asyncio
import itertools
import threading
from collections import deque
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import msgpack
import numpy as np

from ..errors import InputError


def pose_to_list(pose: np.ndarray | None) -> list | None:
    """``(J, 3)`` metres → nested lists of floats rounded to 0.1 mm; ``None`` (or NaN) → ``None``."""
    if pose is None:
        return None
    pose = np.asarray(pose, dtype=float)
    if not np.isfinite(pose).all():
        return None
    return np.round(pose, 4).tolist()


def frame_record(frame: int, timestamp: float, a_pose, b_pose, state: int | None, confidence: float) -> dict:
    """Build one frame record (see the module docstring)."""
    return {
        "type": "frame",
        "frame": int(frame),
        "timestamp": float(timestamp),
        "a_pose": pose_to_list(a_pose),
        "b_pose": pose_to_list(b_pose),
        "state": None if state is None else int(state),
        "confidence": float(confidence),
    }


def pack(record: dict) -> bytes:
    return msgpack.packb(record, use_bin_type=True)


def read_pose_stream(path: str | Path) -> tuple[list[dict], dict | None]:
    """Read a pose stream file → (frame records, summary or None).

    A truncated last record (an interrupted run) is ignored; anything that is not a msgpack
    stream of records raises :class:`InputError`.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "pose stream file not found") from None
    unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
    unpacker.feed(data)
    frames, summary = [], None
    try:
        for obj in unpacker:
            if not isinstance(obj, dict) or obj.get("type") not in ("frame", "summary"):
                raise InputError(path, f"record {len(frames)} is not a pose stream record")
            if obj["type"] == "frame":
                frames.append(obj)
            else:
                summary = obj
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(path, f"not a msgpack pose stream ({exc})") from None
    return frames, summary


class PoseStreamWriter:
    """Appends records to a pose stream file, flushing each so readers see frames as they come."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._file = open(self.path, "wb")

    def write(self, record: dict) -> None:
        self._file.write(pack(record))
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


#: Records a file-backed :class:`PoseStream` keeps in memory (about 7 KB each): enough for every
#: subscriber that keeps up; one further behind reads the older records from the file.
KEEP_RECORDS = 256


class PoseStream:
    """In-process publish/subscribe of one run's records, with the whole history.

    ``publish`` and ``close`` may be called from any thread; ``subscribe`` is an async iterator
    for the event loop given at construction (or the running one). ``path``: the run's pose
    stream file, which gets every record (flushed) before it is published here
    (:class:`PoseStreamWriter`); then only the last ``keep`` records stay in memory and older
    ones are read back from it. Without ``path`` every record stays in memory.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None, path: str | Path | None = None,
                 keep: int = KEEP_RECORDS):
        self._loop = loop or asyncio.get_running_loop()
        self._path = None if path is None else Path(path)
        self._records: deque[dict] = deque(maxlen=None if path is None else max(1, int(keep)))
        self._count = 0  # records published
        self._summary: dict | None = None
        self._closed = False
        self._lock = threading.Lock()
        self._changed = asyncio.Event()

    @property
    def frames(self) -> int:
        return self._count

    def _from(self, position: int) -> list[dict]:
        """The records from ``position`` on: the older ones from the file, the rest from memory."""
        with self._lock:
            first = self._count - len(self._records)
            window = list(itertools.islice(self._records, max(0, position - first), None))
        if position >= first:
            return window
        return self._read_file(position, first) + window

    def _read_file(self, start: int, stop: int) -> list[dict]:
        """Records ``start`` to ``stop`` (excluded) of the file, which holds them whole by now."""
        unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
        with open(self._path, "rb") as file:
            records: list[dict] = []
            index = 0
            while index < stop:
                chunk = file.read(1 << 20)
                if not chunk:
                    raise RuntimeError(f"{self._path}: the pose stream file ends at record {index}, before {stop}")
                unpacker.feed(chunk)
                for record in unpacker:
                    if start <= index < stop:
                        records.append(record)
                    index += 1
                    if index >= stop:
                        break
        return records

    @property
    def closed(self) -> bool:
        return self._closed

    def _wake(self) -> None:
        self._changed.set()

    def publish(self, record: dict) -> None:
        with self._lock:
            if self._closed:
                raise RuntimeError("pose stream is closed")
            self._records.append(record)
            self._count += 1
        self._loop.call_soon_threadsafe(self._wake)

    def close(self, summary: dict | None = None) -> None:
        """End the stream; ``summary`` (if any) is the last message every subscriber gets."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._summary = None if summary is None else {"type": "summary", **summary}
        self._loop.call_soon_threadsafe(self._wake)

    def history(self, start: int = 0) -> Iterator[dict]:
        return iter(self._from(max(0, int(start))))

    async def subscribe(self, start: int = 0) -> AsyncIterator[dict]:
        """Every record from position ``start`` on, as they arrive, then the summary (if any)."""
        position = max(0, int(start))
        while True:
            with self._lock:
                closed, summary = self._closed, self._summary
            batch = self._from(position)
            for record in batch:
                yield record
            position += len(batch)
            if closed and position >= self._count:
                if summary is not None:
                    yield summary
                return
            if not batch:
                self._changed.clear()
                # re-check after clearing so a publish between the check and the clear is not missed
                with self._lock:
                    more = self._count > position or self._closed
                if not more:
                    await self._changed.wait()

