"""Smooth time curves for authoring motion: a start value plus minimum-jerk moves, bumps and sways.

A :class:`Curve` is evaluated on an array of times (seconds) and is a pure function of time, so
the same curve sampled at 30 or 60 fps gives the same motion. Every component is twice
continuously differentiable (no jumps in acceleration), so sampled motion has no pops.
"""

from __future__ import annotations

import numpy as np


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress ``10 s³ - 15 s⁴ + 6 s⁵`` for ``s`` clipped to ``[0, 1]``: 0 → 1 with zero
    velocity and acceleration at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def bump(s: np.ndarray) -> np.ndarray:
    """Bell ``64 s³ (1 - s)³``: 0 outside ``(0, 1)``, peak 1 at ``s = 0.5``, C² at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return 64.0 * (s * (1.0 - s)) ** 3


class Curve:
    """A vector-valued trajectory ``value(t)`` of dimension ``D``.

    ``value(t) = start + Σ moves + Σ bumps + Σ oscillations`` where a move changes the value by
    ``delta`` along a minimum-jerk profile over ``[start, start + duration]``, a bump rises to
    ``peak`` and returns over its window, and an oscillation is ``amplitude · sin(2π f t + phase)``.

    Methods return ``self`` so that moves can be chained.
    """

    def __init__(self, start) -> None:
        self.start = np.atleast_1d(np.asarray(start, dtype=float)).copy()
        self._moves: list[tuple[np.ndarray, float, float]] = []
        self._bumps: list[tuple[np.ndarray, float, float]] = []
        self._waves: list[tuple[np.ndarray, float, float]] = []

    @property
    def dim(self) -> int:
        return self.start.shape[0]

    def _vector(self, value) -> np.ndarray:
        v = np.broadcast_to(np.asarray(value, dtype=float), (self.dim,)).copy()
        return v

    def move(self, delta, start: float, duration: float) -> "Curve":
        """Change the value by ``delta`` over ``[start, start + duration]`` seconds."""
        if duration <= 0:
            raise ValueError(f"move duration must be positive, got {duration}")
        self._moves.append((self._vector(delta), float(start), float(duration)))
        return self

    def move_to(self, value, start: float, duration: float) -> "Curve":
        """Move to ``value`` from wherever the moves so far leave the curve at ``start + duration``
        (oscillations not counted)."""
        return self.move(self._vector(value) - self.settled(start + duration), start, duration)

    def bump(self, peak, start: float, duration: float) -> "Curve":
        """Rise by ``peak`` and return over ``[start, start + duration]`` (peak at the middle)."""
        if duration <= 0:
            raise ValueError(f"bump duration must be positive, got {duration}")
        self._bumps.append((self._vector(peak), float(start), float(duration)))
        return self

    def oscillate(self, amplitude, frequency: float, phase: float) -> "Curve":
        """Add ``amplitude · sin(2π · frequency · t + phase)`` (Hz, radians)."""
        self._waves.append((self._vector(amplitude), float(frequency), float(phase)))
        return self

    def settled(self, time: float) -> np.ndarray:
        """``(D,)`` start plus the moves at ``time``, without bumps and oscillations."""
        value = self.start.copy()
        for delta, t0, d in self._moves:
            value += delta * float(minimum_jerk((time - t0) / d))
        return value

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """``t``: ``(...)`` seconds → ``(..., D)`` values."""
        t = np.asarray(t, dtype=float)
        out = np.broadcast_to(self.start, t.shape + (self.dim,)).copy()
        for delta, t0, d in self._moves:
            out += minimum_jerk((t - t0) / d)[..., None] * delta
        for peak, t0, d in self._bumps:
            out += bump((t - t0) / d)[..., None] * peak
        for amplitude, f, phase in self._waves:
            out += np.sin(2.0 * np.pi * f * t + phase)[..., None] * amplitude
        return out

    def at(self, time: float) -> np.ndarray:
        """``(D,)`` value at one time."""
        return self(np.array([time]))[0]

    @property
    def end_time(self) -> float:
        """When the last move or bump ends (0 for a curve without any)."""
        ends = [t0 + d for _, t0, d in self._moves + self._bumps]
        return max(ends, default=0.0)


def add_sway(curve: Curve, rng: np.random.Generator, amplitude, frequencies=(0.1, 0.6), terms: int = 3) -> Curve:
    """Add slow quasi-random sway: ``terms`` sinusoids with random frequencies (Hz) in ``frequencies``
    and random phases, their amplitudes summing to ``amplitude`` (so the sway never exceeds it)."""
    weights = rng.uniform(0.5, 1.0, terms)
    weights /= weights.sum()
    amplitude = np.asarray(amplitude, dtype=float)
    for w in weights:
        direction = rng.uniform(-1.0, 1.0, curve.dim)
        direction /= max(np.abs(direction).max(), 1e-9)
        curve.oscillate(w * amplitude * direction, rng.uniform(*frequencies), rng.uniform(0.0, 2.0 * np.pi))
    return curve
