"""pipeline/stream/smoothing.py: the streaming smoother equals the whole-sequence one."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import body_frame, skeleton
from pipeline.errors import InputError
from pipeline.stream.smoothing import StreamingSmoother, smooth_poses


def _jittered_walk(n: int = 50, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    root = np.stack([0.03 * t - 0.6, 0.01 * t], axis=1) + rng.normal(0, 0.05, (n, 2))
    heading = 3.0 + 0.02 * t + rng.normal(0, 0.1, n)  # crosses pi: unwrapping matters
    local = np.repeat(skeleton.rest_pose(1.7)[None], n, axis=0)
    local[:, skeleton.INDEX["right_wrist"], 0] += 0.01 * t
    return body_frame.from_body_frame(local, root, heading)


@pytest.mark.parametrize("half_window, lag", [(12, 10), (5, 5), (4, 9), (12, 60)])
def test_streaming_equals_the_whole_sequence(half_window, lag):
    """As the trellis stage uses it: frame t - lag is asked for when frame t arrives; a frame
    without a tracked person (19-21 here) ends the run, and the rest is asked for at the end."""
    poses = _jittered_walk()
    tracked = np.ones(len(poses), bool)
    tracked[19:22] = False
    lead = min(lag, half_window)
    frames = np.flatnonzero(tracked)
    offline = dict(zip(frames, smooth_poses(poses[tracked], frames, half_window, lead)))

    smoother = StreamingSmoother(half_window, lead, max_wait=lag)
    waiting, streamed = [], {}
    for frame, pose in enumerate(poses):
        if not tracked[frame]:
            streamed.update((w, smoother.smoothed(w)) for w in waiting)
            waiting = []
            smoother.end_run()
            continue
        smoother.push(frame, pose)
        waiting.append(frame)
        if len(waiting) > lag:
            first = waiting.pop(0)
            streamed[first] = smoother.smoothed(first)
    streamed.update((w, smoother.smoothed(w)) for w in waiting)

    assert sorted(streamed) == list(frames)
    for frame in frames:
        np.testing.assert_allclose(streamed[frame], offline[frame], atol=1e-9)
    # It did smooth: roots moved, body-frame poses kept.
    moved = np.linalg.norm(body_frame.root_position(np.array([streamed[f] for f in frames]))
                           - body_frame.root_position(poses[frames]), axis=1)
    assert moved.mean() > 0.01
    np.testing.assert_allclose(body_frame.to_body_frame(np.array([streamed[f] for f in frames]))[0],
                               body_frame.to_body_frame(poses[frames])[0], atol=1e-9)


def test_a_gap_in_the_pushed_frames_starts_a_new_run():
    poses = _jittered_walk(20)
    smoother = StreamingSmoother(4, 2, max_wait=2)
    for frame in range(10):
        smoother.push(frame, poses[frame])
    for frame in range(12, 16):  # frames 10 and 11 never came
        smoother.push(frame, poses[frame])
    frames = np.arange(12, 20)
    np.testing.assert_allclose(smoother.smoothed(13), smooth_poses(poses[12:], frames, 4, 2)[1], atol=1e-9)
    with pytest.raises(KeyError, match="frame 9"):
        smoother.smoothed(9)  # of the run before the gap


def test_bad_windows_are_refused():
    poses = _jittered_walk(10)
    with pytest.raises(InputError, match="half_window"):
        smooth_poses(poses, np.arange(10), -1)
    with pytest.raises(InputError, match="lead"):
        smooth_poses(poses, np.arange(10), 3, lead=4)
    with pytest.raises(InputError, match="max_wait"):
        StreamingSmoother(5, 4, max_wait=3)
    np.testing.assert_array_equal(smooth_poses(poses, np.arange(10), 0), poses)


def test_a_one_frame_front_back_flip_does_not_spin_the_person():
    """The tracker's heading 7°, 162°, −20° (one frame facing the other way): the jump back is
    more than half a turn, so unwrapping would count the flip as a full turn and the fitted
    lines would spin the person round over the window. Each window's headings are taken about
    their circular mean instead: the flip is one outlier."""
    n = 40
    heading = np.radians(np.r_[np.full(20, 7.0), 162.0, np.full(n - 21, -20.0)])
    local = np.repeat(skeleton.rest_pose(1.7)[None], n, axis=0)
    poses = body_frame.from_body_frame(local, np.zeros((n, 2)), heading)
    smoothed = body_frame.heading(smooth_poses(poses, np.arange(n), 12))
    turn = np.degrees(np.abs(body_frame.wrap_angle(smoothed - np.radians(np.r_[np.full(20, 7.0), 7.0, np.full(n - 21, -20.0)]))))
    assert turn.max() < 30  # at most the outlier's share of the window, never a half turn
