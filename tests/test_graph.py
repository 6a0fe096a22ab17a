"""The async stage graph on small synthetic stages: order, back-pressure, failure, cancellation, lag."""

import asyncio
import threading
import time
from dataclasses import dataclass

import pytest

from pipeline.stream.graph import Stage, StageError, run_graph, run_sequential


@dataclass
class Item:
    index: int
    value: float = 0.0


class Double(Stage):
    name = "double"

    def process(self, item):
        item.value = 2 * item.index
        return [item]


class Delay(Stage):
    """Holds each item back ``lag`` items, like the fixed-lag trellis."""

    name = "delay"

    def __init__(self, lag):
        self.lag, self.held = lag, []

    def process(self, item):
        self.held.append(item)
        return [self.held.pop(0)] if len(self.held) > self.lag else []

    def flush(self):
        out, self.held = self.held, []
        return out


class Collect(Stage):
    name = "sink"

    def __init__(self, delay=0.0):
        self.items, self.delay, self.closed = [], delay, False

    def process(self, item):
        time.sleep(self.delay)
        self.items.append(item)
        return []

    def close(self):
        self.closed = True


def items(n, produced=None, delay=0.0):
    for i in range(n):
        if delay:
            time.sleep(delay)
        if produced is not None:
            produced.append(i)
        yield Item(i)


def test_items_pass_every_stage_in_order_with_figures():
    sink = Collect()
    stats = asyncio.run(run_graph(items(50), [Double(), Delay(3), sink]))
    assert [it.index for it in sink.items] == list(range(50))
    assert all(it.value == 2 * it.index for it in sink.items)
    assert stats["ingest"].frames == 50 and stats["sink"].frames == 50 and stats["delay"].frames == 50
    assert set(stats["sink"].as_dict()) >= {"frames", "fps", "queue_depth", "latency_ms_p50", "latency_ms_p95"}
    assert sink.closed


def test_slow_sink_bounds_how_far_ingest_runs_ahead():
    produced, sink = [], Collect(delay=0.005)
    in_flight = []

    class Watch(Stage):
        name = "watch"

        def process(self, item):
            in_flight.append(len(produced) - len(sink.items))
            return [item]

    asyncio.run(run_graph(items(120, produced), [Watch(), Double(), sink], queue_size=2))
    assert len(sink.items) == 120
    # at most a queue's worth between each pair of workers, plus one item inside each worker
    assert max(in_flight) <= 3 * 2 + 4


def test_a_stage_that_raises_fails_the_run_naming_stage_and_frame():
    class Broken(Stage):
        name = "tracker"

        def process(self, item):
            if item.index == 7:
                raise ValueError("no silhouette")
            return [item]

    sink = Collect()
    with pytest.raises(StageError) as exc:
        asyncio.run(asyncio.wait_for(run_graph(items(1000), [Broken(), sink], queue_size=2), timeout=10))
    assert exc.value.stage == "tracker" and exc.value.frame == 7
    assert "tracker" in str(exc.value) and "frame 7" in str(exc.value)
    assert sink.closed


def test_a_failing_source_is_reported_as_the_ingest_stage():
    def broken_source():
        yield Item(0)
        raise OSError("truncated file")

    with pytest.raises(StageError, match="ingest"):
        asyncio.run(run_graph(broken_source(), [Collect()]))


def test_cancellation_stops_every_stage_promptly_and_closes_them():
    sink = Collect(delay=0.01)

    async def main():
        task = asyncio.create_task(run_graph(items(10_000), [Double(), sink], queue_size=2))
        await asyncio.sleep(0.2)
        at_cancel = len(sink.items)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return at_cancel

    at_cancel = asyncio.run(main())
    assert sink.closed
    assert 0 < at_cancel
    # only the item already inside the sink may finish after the cancel
    assert len(sink.items) - at_cancel <= 1
    assert not [t for t in threading.enumerate() if t.name.startswith("vf-stage")]


def test_sequential_baseline_gives_the_same_output():
    sink = Collect()
    run_sequential(items(20), [Double(), Delay(4), sink])
    assert [it.index for it in sink.items] == list(range(20))
    assert sink.closed


def test_duplicate_stage_names_are_refused():
    with pytest.raises(ValueError, match="unique"):
        asyncio.run(run_graph(items(1), [Collect(), Collect()]))
