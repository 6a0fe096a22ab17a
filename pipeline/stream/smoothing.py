"""Smoothing of a tracked person's floor position and heading with local straight lines.

A person's pelvis and facing move smoothly, while a tracker's estimates of them, from one
silhouette at a time, jitter with the gait (seen from the front, the distance from the camera
rests on where the feet meet the floor). Each tracked frame's root ``(x, z)`` and heading are
replaced by the value at that frame of a straight line fitted to the frames from
``half_window`` before it to ``lead`` after it, within its run of consecutive tracked frames;
its body-frame pose is kept. A frame's result needs the ``lead`` frames after it: offline that
is free (``lead = half_window``), a stream can give it ``lead`` frames late. A causal fit
(``lead = 0``) lags the person and is worse than none (docs/tracking.md).

- :func:`smooth_poses` — a whole sequence at once (``pipeline.stream.offline.smooth_track``).
- :class:`StreamingSmoother` — the same, frame by frame, for a stream that decides each frame
  ``lead`` or more frames after it arrived (the pipeline's trellis stage, which waits ``lag``).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .. import body_frame
from ..errors import InputError


def check_window(half_window: int, lead: int | None) -> int:
    """Validate the window; returns ``lead`` (None: ``half_window``)."""
    if int(half_window) != half_window or half_window < 0:
        raise InputError("half_window", f"expected a number of frames >= 0, got {half_window}")
    lead = int(half_window) if lead is None else lead
    if int(lead) != lead or not 0 <= lead <= half_window:
        raise InputError("lead", f"expected a number of frames from 0 to half_window ({half_window}), got {lead}")
    return int(lead)


def line_values_at_zero(tau: np.ndarray, values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Value at ``tau = 0`` of the weighted least-squares straight line through each row's points.

    tau, weights : ``(N, W)`` frame offsets and 0/1 weights; values : ``(N, W, C)``. Returns
    ``(N, C)``; a row whose weighted offsets do not span two frames gets its weighted mean.
    """
    s0, s1, s2 = weights.sum(1), (weights * tau).sum(1), (weights * tau * tau).sum(1)
    sy = np.einsum("nw,nwc->nc", weights, values)
    sty = np.einsum("nw,nwc->nc", weights * tau, values)
    det = s0 * s2 - s1 * s1
    line = det > 1e-9
    return np.where(line[:, None], (s2[:, None] * sy - s1[:, None] * sty) / np.where(line, det, 1.0)[:, None],
                    sy / s0[:, None])


def _root_heading(poses: np.ndarray):
    """Body-frame poses ``(N, J, 3)`` and ``(N, 3)`` rows ``[x, z, heading]``."""
    local, root, heading = body_frame.to_body_frame(poses)
    return local, np.column_stack([root, heading])


def _fitted_root_heading(tau: np.ndarray, values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """:func:`line_values_at_zero` of ``[x, z, heading]`` rows ``(N, W, 3)`` → ``(N, 3)``, each
    window's headings taken relative to their circular mean. (Unwrapping the headings instead
    turns a tracker's one-frame front/back flip — say 7°, 162°, −20° — into a full turn, as
    the jump back is more than half a turn, and the line then spins the person round.)"""
    heading = values[..., 2]
    centre = np.angle(np.einsum("nw,nw->n", weights, np.exp(1j * heading)))
    relative = values.copy()
    relative[..., 2] = body_frame.wrap_angle(heading - centre[:, None])
    fitted = line_values_at_zero(tau, relative, weights)
    fitted[:, 2] += centre
    return fitted


def _placed(local: np.ndarray, fitted: np.ndarray) -> np.ndarray:
    return body_frame.from_body_frame(local, fitted[:, :2], fitted[:, 2])


def smooth_poses(poses: np.ndarray, frames: np.ndarray, half_window: int = 12, lead: int | None = None) -> np.ndarray:
    """Smooth the root and heading of tracked poses ``(N, J, 3)`` at video frames ``frames``
    ``(N,)`` (increasing; a gap ends a run) → ``(N, J, 3)``; ``half_window`` 0: a copy."""
    lead = check_window(half_window, lead)
    poses = np.asarray(poses, float)
    frames = np.asarray(frames, np.int64)
    if half_window == 0 or len(frames) == 0:
        return poses.copy()
    local, values = _root_heading(poses)
    run = np.cumsum(np.diff(frames, prepend=frames[0] - 1) != 1)  # the run each frame belongs to
    # Every frame's window at once: (N, 2h+1) neighbours by position, kept where in the run.
    offsets = np.arange(-half_window, half_window + 1)
    position = np.arange(len(frames))[:, None] + offsets
    index = np.clip(position, 0, len(frames) - 1)
    tau = (frames[index] - frames[:, None]).astype(float)
    inside = (run[index] == run[:, None]) & (tau >= -half_window) & (tau <= lead) & (position == index)
    return _placed(local, _fitted_root_heading(tau, values[index], inside.astype(float)))


class StreamingSmoother:
    """:func:`smooth_poses` one frame at a time: :meth:`push` each tracked pose as it arrives,
    and ask for :meth:`smoothed` (frame) once ``lead`` frames after it have been pushed, or
    before :meth:`end_run` when its run ends (a frame without a tracked person): then the
    result equals :func:`smooth_poses` over the whole sequence. Keeps ``half_window + max_wait + 1`` frames,
    where ``max_wait`` bounds how many frames may be pushed after one before it is asked for."""

    def __init__(self, half_window: int, lead: int, max_wait: int):
        self.half_window, self.lead = int(half_window), check_window(half_window, lead)
        if max_wait < self.lead:
            raise InputError("max_wait", f"must be at least lead ({self.lead}), got {max_wait}")
        self._frames: deque[int] = deque(maxlen=self.half_window + int(max_wait) + 1)
        self._poses: deque[np.ndarray] = deque(maxlen=self._frames.maxlen)

    def push(self, frame: int, pose: np.ndarray) -> None:
        """Add the tracked pose ``(J, 3)`` of video frame ``frame``; a frame that does not follow
        the last one pushed starts a new run."""
        if self._frames and frame != self._frames[-1] + 1:
            self.end_run()
        self._frames.append(int(frame))
        self._poses.append(np.asarray(pose, float))

    def end_run(self) -> None:
        """Forget the current run (ask for its frames first)."""
        self._frames.clear()
        self._poses.clear()

    def smoothed(self, frame: int) -> np.ndarray:
        """The smoothed pose ``(J, 3)`` of a pushed frame of the current (or just ended) run."""
        frames = np.fromiter(self._frames, np.int64, len(self._frames))
        if frame not in frames:
            raise KeyError(f"frame {frame} is not among the frames kept ({frames[:1]}..{frames[-1:]})")
        if self.half_window == 0:
            return self._poses[int(np.flatnonzero(frames == frame)[0])].copy()
        keep = (frames >= frame - self.half_window) & (frames <= frame + self.lead)
        local, values = _root_heading(np.stack([p for p, k in zip(self._poses, keep) if k]))
        tau = (frames[keep] - frame).astype(float)[None]
        fitted = _fitted_root_heading(tau, values[None], np.ones_like(tau))
        at = int(np.flatnonzero(frames[keep] == frame)[0])
        return _placed(local[at:at + 1], fitted)[0]
