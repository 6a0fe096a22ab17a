import asyncio
import threading

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.stream.posestream import PoseStream, PoseStreamWriter, frame_record, read_pose_stream


def record(i):
    return frame_record(i, i / 30, np.full((14, 3), i / 100), np.full((14, 3), -i / 100), i % 5, 0.9)


def test_file_round_trip_and_truncated_tail(tmp_path):
    path = tmp_path / "poses.msgpack"
    writer = PoseStreamWriter(path)
    for i in range(10):
        writer.write(record(i))
    writer.write({"type": "summary", "frames": 10})
    writer.close()
    frames, summary = read_pose_stream(path)
    assert [f["frame"] for f in frames] == list(range(10))
    assert frames[3]["a_pose"][0] == [0.03, 0.03, 0.03]
    assert summary == {"type": "summary", "frames": 10}
    # a crash mid-record leaves the whole records readable
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 40])
    frames, summary = read_pose_stream(path)
    assert summary is None and 8 <= len(frames) < 10


def test_missing_pose_is_none():
    r = frame_record(0, 0.0, None, np.full((14, 3), np.nan), None, 0.0)
    assert r["a_pose"] is None and r["b_pose"] is None and r["state"] is None


def test_garbage_is_rejected(tmp_path):
    path = tmp_path / "poses.msgpack"
    path.write_bytes(b"\xc1" * 10)
    with pytest.raises(InputError, match="poses.msgpack"):
        read_pose_stream(path)
    path.write_bytes(b"\x01\x02")  # msgpack integers, not records
    with pytest.raises(InputError, match="not a pose stream record"):
        read_pose_stream(path)


def test_late_and_concurrent_subscribers_get_every_frame_once():
    async def main():
        stream = PoseStream()
        got = {"early": [], "late": [], "from5": []}

        async def watch(name, start=0, delay=0.0):
            await asyncio.sleep(delay)
            async for r in stream.subscribe(start):
                got[name].append(r.get("frame", "summary"))

        watchers = [asyncio.create_task(watch("early")), asyncio.create_task(watch("late", delay=0.05)),
                    asyncio.create_task(watch("from5", start=5))]

        def produce():  # publishes from a worker thread, as the pipeline's sink does
            for i in range(20):
                stream.publish(record(i))
            stream.close({"frames": 20})

        await asyncio.sleep(0.01)
        thread = threading.Thread(target=produce)
        thread.start()
        await asyncio.wait_for(asyncio.gather(*watchers), timeout=5)
        thread.join()
        return got

    got = asyncio.run(main())
    assert got["early"] == list(range(20)) + ["summary"]
    assert got["late"] == list(range(20)) + ["summary"]
    assert got["from5"] == list(range(5, 20)) + ["summary"]


def test_a_file_backed_stream_keeps_only_the_latest_records_and_serves_the_rest_from_its_file(tmp_path):
    path = tmp_path / "poses.msgpack"

    async def scenario():
        stream = PoseStream(path=path, keep=4)
        writer = PoseStreamWriter(path)
        for i in range(10):
            record = frame_record(i, i / 30, np.zeros((14, 3)), None, i % 3, 0.5)
            writer.write(record)  # the pipeline writes each record to the file first
            stream.publish({**record, "in_memory": True})
        assert stream.frames == 10 and len(stream._records) == 4
        late = await _take(stream.subscribe(2), 8)
        assert [r["frame"] for r in late] == list(range(2, 10))
        assert [r.get("in_memory", False) for r in late] == [False] * 4 + [True] * 4  # old ones from the file
        assert [r["frame"] for r in stream.history(7)] == [7, 8, 9]
        writer.write(frame_record(10, 10 / 30, None, None, None, 0.0))
        stream.publish(frame_record(10, 10 / 30, None, None, None, 0.0))
        stream.close({"frames": 11})
        writer.close()
        everything = [r async for r in stream.subscribe(0)]
        assert [r["frame"] for r in everything[:-1]] == list(range(11)) and everything[-1]["type"] == "summary"

    asyncio.run(scenario())


async def _take(iterator, n: int) -> list:
    out = []
    async for item in iterator:
        out.append(item)
        if len(out) == n:
            break
    return out
