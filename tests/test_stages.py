"""The streaming pipeline end to end on a small rendered clip, and its failure modes.

A tiny model (few states) and a short 160×120 clip keep this fast; the tracker runs with few
layers and particles, which is enough to check the wiring, not the tracking accuracy.
"""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
import pytest

from pipeline import body_frame
from pipeline.errors import InputError
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import train_model
from pipeline.stream.graph import StageError
from pipeline.stream.posestream import PoseStream, read_pose_stream
from pipeline.stream.smoothing import smooth_poses
from pipeline.stream.stages import QUEUE_SIZE, EncodeSink, PipelineOptions, TrackerStage, run_pipeline
from pipeline.vision.camera import Camera
from pipeline.vision.render import render_actor
from pipeline.vision.video import VideoWriter, probe, processing_size, read_frames

FRAMES = 24
SIZE = (160, 120)
FAST = dict(layers=2, particles=32, lag=4)


@pytest.fixture(scope="module")
def bundle():
    return train_model(synthesize("handshake", takes=2, seed=0, frames=60), n_states=4, seed=0)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A rendered held-out take: the video, its clean-room clip, the truth, and the camera."""
    folder = tmp_path_factory.mktemp("clip")
    take = synthesize("handshake", takes=1, seed=99, frames=FRAMES)[0]
    camera = Camera.default(*SIZE)
    rendered = render_actor(take.a.positions, camera, seed=1)
    with VideoWriter(folder / "video.mp4", 30.0, SIZE) as writer:
        for frame in rendered.frames:
            writer.write(frame)
    with VideoWriter(folder / "empty.mp4", 30.0, SIZE) as writer:
        for _ in range(10):
            writer.write(rendered.background)
    camera.save(folder / "camera.json")
    return {"folder": folder, "video": folder / "video.mp4", "empty": folder / "empty.mp4",
            "camera": str(folder / "camera.json"), "take": take}


def options(clip, **changes):
    return PipelineOptions(camera=clip["camera"], background_clip=str(clip["empty"]), **(FAST | changes))


def test_processing_size_keeps_aspect_and_even_sides():
    assert processing_size(768, 432, 320) == (320, 180)
    assert processing_size(640, 480, 320) == (320, 240)
    assert processing_size(160, 120, 320) == (160, 120)  # never upscaled
    assert processing_size(333, 201, 320) == (320, 192)


def test_pipeline_writes_every_output_with_one_record_per_frame(bundle, clip, tmp_path):
    stream = PoseStream.__new__(PoseStream)  # replaced inside the loop below

    async def main():
        nonlocal stream
        stream = PoseStream()
        received = []

        async def watch():
            async for record in stream.subscribe():
                received.append(record)

        watcher = asyncio.create_task(watch())
        summary = await run_pipeline(clip["video"], bundle, tmp_path, options(clip), stream=stream)
        stream.close({"frames": summary["frames"]})
        await asyncio.wait_for(watcher, 10)
        return summary, received

    summary, received = asyncio.run(main())
    assert summary["frames"] == FRAMES
    assert set(summary["stages"]) == {"ingest", "background", "tracker", "trellis", "render", "encode"}
    assert all(s["frames"] == FRAMES for s in summary["stages"].values())
    assert summary["lag_frames"] == FAST["lag"]
    assert summary["friend_delay_frames_max"] <= FAST["lag"] + 2
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["frames"] == FRAMES and {"fps", "stages", "lag_frames", "model"} <= set(on_disk)

    records, stored_summary = read_pose_stream(tmp_path / "poses.msgpack")
    assert [r["frame"] for r in records] == list(range(FRAMES))
    assert stored_summary["frames"] == FRAMES
    assert [r["frame"] for r in received[:-1]] == list(range(FRAMES))
    tracked = [r for r in records if r["a_pose"] is not None]
    assert len(tracked) >= FRAMES // 2
    friend = np.array([r["b_pose"] for r in records if r["b_pose"] is not None])
    assert friend.shape[1:] == (14, 3)
    assert np.abs(friend[:, [10, 13], 1] - 0.04 * 1.7).max() < 0.2  # the friend's ankles are near the floor

    for name in ("friend.mp4", "friend.webm"):
        info = probe(tmp_path / name)
        assert (info.width, info.height) == SIZE
        assert sum(1 for _ in read_frames(tmp_path / name, strict=False)) == FRAMES


def test_streaming_equals_offline_generation_when_the_lag_covers_the_video(bundle, clip, tmp_path, monkeypatch):
    tracked = []  # the tracker's poses before the stream rounds them to 0.1 mm
    original = TrackerStage.process

    def keep(self, frame):
        out = original(self, frame)
        tracked.append(frame.a_pose.copy())
        return out

    monkeypatch.setattr(TrackerStage, "process", keep)
    asyncio.run(run_pipeline(clip["video"], bundle, tmp_path, options(clip, lag=FRAMES)))
    records, _ = read_pose_stream(tmp_path / "poses.msgpack")
    assert all(np.isfinite(a).all() for a in tracked), "needs every frame tracked to compare with offline"
    # The person is streamed with root and heading smoothed (12 frames before, the lag after),
    # exactly as offline smoothing of the tracker's poses; the friend is generated from the
    # tracker's own poses and moved with the person's smoothed root.
    person = np.array([r["a_pose"] for r in records])
    smoothed = smooth_poses(np.array(tracked), np.arange(FRAMES), 12, 12)
    assert np.abs(person - smoothed).max() < 1e-4 and np.abs(person - np.array(tracked)).max() > 1e-3
    streamed = np.array([r["b_pose"] for r in records])
    offline = bundle.generate(np.array(tracked), lag=None) + _root_shift(np.array(tracked), smoothed)
    assert np.abs(streamed - offline).max() < 1e-4  # records are rounded to 0.1 mm


def _root_shift(poses: np.ndarray, smoothed: np.ndarray) -> np.ndarray:
    """``(T, 1, 3)``: how far smoothing moved each frame's root along the floor."""
    shift = body_frame.root_position(smoothed) - body_frame.root_position(poses)
    return np.stack([shift[:, 0], np.zeros(len(shift)), shift[:, 1]], axis=1)[:, None]


def test_vfriend_run_streams_the_smoothed_person_and_the_friend_beside_them(bundle, clip, tmp_path, capsys):
    from service.cli import main

    model = tmp_path / "model.npz"
    bundle.save(model)
    common = ["run", str(clip["video"]), "--model", str(model), "--camera", clip["camera"], "--background-clip",
              str(clip["empty"]), "--layers", "2", "--particles", "32", "--lag", "6"]
    streams = {}
    for name, smooth in (("raw", "0"), ("smoothed", "12")):
        assert main([*common, "--smooth", smooth, "--out", str(tmp_path / name)]) == 0
        streams[name], summary = read_pose_stream(tmp_path / name / "poses.msgpack")
        assert summary["frames"] == FRAMES and summary["smooth_frames"] == int(smooth)
        assert summary["smooth_lead"] == min(6, int(smooth)) and summary["estimate_size"] is False
    capsys.readouterr()
    raw = np.array([r["a_pose"] for r in streams["raw"]], float)
    smoothed = np.array([r["a_pose"] for r in streams["smoothed"]], float)
    assert np.isfinite(raw).all(), "the clip's person is tracked in every frame"
    # 12 frames before each, the lag (6) after: as offline smoothing of the same tracker run.
    assert np.abs(smoothed - smooth_poses(raw, np.arange(FRAMES), 12, 6)).max() < 2e-4
    assert np.abs(smoothed - raw).max() > 1e-3
    raw_friend, friend = (np.array([r["b_pose"] for r in streams[name]], float) for name in ("raw", "smoothed"))
    # The same friend (generated from the tracker's own poses), moved with the smoothed root.
    assert np.abs(friend - (raw_friend + _root_shift(raw, smoothed))).max() < 3e-4


def test_vfriend_run_seeds_the_tracker(bundle, clip, tmp_path, capsys):
    from service.cli import main

    model = tmp_path / "model.npz"
    bundle.save(model)
    common = ["run", str(clip["video"]), "--model", str(model), "--camera", clip["camera"], "--background-clip",
              str(clip["empty"]), "--layers", "2", "--particles", "32", "--lag", "6", "--smooth", "0"]
    tracks = {}
    for name, extra in (("default", []), ("seed0", ["--seed", "0"]), ("seed1", ["--seed", "1"])):
        assert main([*common, *extra, "--out", str(tmp_path / name)]) == 0
        records, _ = read_pose_stream(tmp_path / name / "poses.msgpack")
        tracks[name] = np.array([r["a_pose"] for r in records], float)
    capsys.readouterr()
    assert np.array_equal(tracks["default"], tracks["seed0"])  # the default is seed 0
    assert not np.allclose(tracks["seed1"], tracks["seed0"])


def test_a_slow_sink_keeps_ingest_bounded(bundle, clip, tmp_path, monkeypatch):
    """Back-pressure: with a sink 20× slower than the rest, ingest never runs far ahead."""
    ahead = []
    original = EncodeSink.process
    tracker_process = TrackerStage.process
    counts = {"tracked": 0, "encoded": 0}

    def slow_encode(self, frame):
        time.sleep(0.05)
        counts["encoded"] += 1
        return original(self, frame)

    def counting_tracker(self, frame):
        counts["tracked"] += 1
        ahead.append(counts["tracked"] - counts["encoded"])
        return tracker_process(self, frame)

    monkeypatch.setattr(EncodeSink, "process", slow_encode)
    monkeypatch.setattr(TrackerStage, "process", counting_tracker)
    summary = asyncio.run(run_pipeline(clip["video"], bundle, tmp_path, options(clip)))
    assert summary["frames"] == FRAMES
    # between the tracker and the sink: the frames the trellis holds (lag), the one-frame queue
    # into the trellis, two queues of QUEUE_SIZE, one frame inside each of the four stages
    assert max(ahead) <= FAST["lag"] + 1 + 2 * QUEUE_SIZE + 4 < FRAMES


def test_cancelling_mid_video_stops_and_leaves_valid_partial_outputs(bundle, clip, tmp_path, monkeypatch):
    original = EncodeSink.process

    def slow_encode(self, frame):
        time.sleep(0.1)
        return original(self, frame)

    monkeypatch.setattr(EncodeSink, "process", slow_encode)

    async def main():
        task = asyncio.create_task(run_pipeline(clip["video"], bundle, tmp_path, options(clip)))
        while not (tmp_path / "poses.msgpack").exists() or (tmp_path / "poses.msgpack").stat().st_size == 0:
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.4)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(asyncio.wait_for(main(), 60))
    records, summary = read_pose_stream(tmp_path / "poses.msgpack")
    assert summary is None and 0 < len(records) < FRAMES
    assert [r["frame"] for r in records] == list(range(len(records)))
    written = sum(1 for _ in read_frames(tmp_path / "friend.mp4", strict=False))
    assert 0 < written < FRAMES


def test_a_stage_that_raises_names_the_stage_and_frame(bundle, clip, tmp_path, monkeypatch):
    original = TrackerStage.process

    def broken(self, frame):
        if frame.index == 5:
            raise FloatingPointError("particles degenerated")
        return original(self, frame)

    monkeypatch.setattr(TrackerStage, "process", broken)
    with pytest.raises(StageError) as exc:
        asyncio.run(asyncio.wait_for(run_pipeline(clip["video"], bundle, tmp_path, options(clip)), 60))
    assert exc.value.stage == "tracker" and exc.value.frame == 5
    assert "particles degenerated" in str(exc.value)


def test_a_truncated_video_is_refused_with_its_name(bundle, clip, tmp_path):
    data = clip["video"].read_bytes()
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises((InputError, StageError)) as exc:
        asyncio.run(run_pipeline(broken, bundle, tmp_path / "out", options(clip)))
    assert "broken.mp4" in str(exc.value)


def test_a_video_with_no_person_gives_records_without_poses(bundle, clip, tmp_path):
    summary = asyncio.run(run_pipeline(clip["empty"], bundle, tmp_path, options(clip)))
    records, _ = read_pose_stream(tmp_path / "poses.msgpack")
    assert summary["frames"] == len(records) == 10
    assert summary["tracked_frames"] == 0
    assert all(r["a_pose"] is None and r["b_pose"] is None and r["confidence"] == 0.0 for r in records)
    assert sum(1 for _ in read_frames(tmp_path / "friend.webm", strict=False)) == 10


def test_a_model_for_another_joint_set_is_refused(clip, tmp_path):
    takes = synthesize("push", takes=2, seed=0, frames=40)
    upper = [t for t in takes]
    for t in upper:
        keep = [0, 1, 2, 3, 4, 5, 6, 7]
        t.a.positions, t.b.positions = t.a.positions[:, keep], t.b.positions[:, keep]
        t.a.joints = t.b.joints = tuple(t.a.joints[i] for i in keep)
    small = train_model(upper, n_states=3)
    with pytest.raises(InputError, match="14-vertex"):
        asyncio.run(run_pipeline(clip["video"], small, tmp_path, options(clip)))


def test_the_friend_hides_behind_the_real_person_when_farther():
    from pipeline import skeleton
    from pipeline.stream.stages import Frame, RenderStage
    from pipeline.vision.render import project_silhouette

    camera = Camera.default(160, 120)
    person = skeleton.rest_pose(1.75, root=(0.0, 0.0), heading=0.0)
    behind = skeleton.rest_pose(1.75, root=(0.1, -1.5), heading=np.pi)
    in_front = skeleton.rest_pose(1.75, root=(0.1, 1.5), heading=np.pi)
    image = np.full((120, 160, 3), 90, np.uint8)
    silhouette = project_silhouette(person, camera)
    stage = RenderStage(camera, 1.75, a_stature=1.75)

    def composite(friend):
        frame = Frame(0, 0.0, image.copy(), silhouette=silhouette, a_pose=person, b_pose=friend)
        return stage.process(frame)[0].composite

    back = composite(behind)
    overlap = silhouette & project_silhouette(behind, camera)
    assert overlap.sum() > 50
    assert (back[overlap] == image[overlap]).all()  # hidden where the person stands
    assert (back[~silhouette] != image[~silhouette]).any()  # drawn elsewhere
    front = composite(in_front)
    overlap = silhouette & project_silhouette(in_front, camera)
    assert (front[overlap] != image[overlap]).any(axis=-1).mean() > 0.9  # drawn over the person
