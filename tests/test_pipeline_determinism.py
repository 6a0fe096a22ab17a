"""A job's re-run must produce the records of its first run, so that a re-run after a worker
crash continues the job's pose stream where it stopped (service/redis_jobs.py): the pipeline is
deterministic for a given video, model and seed — the tracker in its own process included."""

from __future__ import annotations

import asyncio

import pytest

from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import train_model
from pipeline.stream.posestream import read_pose_stream
from pipeline.stream.stages import PipelineOptions, run_pipeline
from pipeline.vision.camera import Camera
from pipeline.vision.render import render_actor
from pipeline.vision.video import VideoWriter


@pytest.fixture(scope="module")
def video_and_bundle(tmp_path_factory):
    folder = tmp_path_factory.mktemp("determinism")
    take = synthesize("handshake", takes=1, seed=99, frames=24)[0]
    rendered = render_actor(take.a.positions, Camera.default(160, 120), seed=1)
    with VideoWriter(folder / "video.mp4", 30.0, (160, 120)) as writer:
        for frame in rendered.frames:
            writer.write(frame)
    return folder / "video.mp4", train_model(synthesize("handshake", takes=2, seed=0, frames=60), n_states=4, seed=0)


def _records(video, bundle, out, seed: int) -> list[dict]:
    asyncio.run(run_pipeline(video, bundle, out, PipelineOptions(layers=2, particles=32, lag=4, seed=seed)))
    frames, summary = read_pose_stream(out / "poses.msgpack")
    assert summary is not None and len(frames) == 24
    return frames


def test_the_same_job_and_seed_give_identical_records(video_and_bundle, tmp_path):
    video, bundle = video_and_bundle
    first = _records(video, bundle, tmp_path / "first", seed=3)
    again = _records(video, bundle, tmp_path / "again", seed=3)
    assert again == first, "a re-run repeats the first run's records exactly"
    other = _records(video, bundle, tmp_path / "other", seed=4)
    assert [r["a_pose"] for r in other] != [r["a_pose"] for r in first], "the seed is what fixes the tracker's draws"
