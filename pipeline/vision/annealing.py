"""The annealing primitives of the particle filter (Deutscher, Blake & Reid 2000): the layer's
exponent from the survival rate, systematic resampling, and the weighted circular mean of headings."""

from __future__ import annotations

import numpy as np


def circular_mean(angles: np.ndarray, weights: np.ndarray) -> float:
    """Weighted circular mean of ``angles`` ``(P,)`` (radians) with ``weights`` ``(P,)``."""
    return float(np.arctan2(weights @ np.sin(angles), weights @ np.cos(angles)))


def survival_beta(cost: np.ndarray, survival_rate: float, n_grid: int = 16, n_passes: int = 3) -> float:
    """The annealing exponent β for which weights ``exp(-β cost)`` keep ``survival_rate`` of the particles.

    The survival rate is the effective sample size ``(Σw)² / Σw²`` over the number of
    particles; it falls monotonically from 1 at β = 0. ``n_passes`` rounds each evaluate
    ``n_grid`` values of log β at once and keep the bracketing interval (a vectorised
    bisection; three rounds of 16 fix β to about 0.4 %).

    ``cost``: ``(P,)``. Returns β ≥ 0 (0 when all costs are equal).
    """
    excess = cost - cost.min()
    spread = excess.std()
    if not spread > 0:
        return 0.0
    low, high = np.log(1e-3 / spread), np.log(1e4 / spread)
    for _ in range(n_passes):
        betas = np.exp(np.linspace(low, high, n_grid))
        w = np.exp(-betas[:, None] * excess[None, :])
        survival = w.sum(axis=1) ** 2 / (w * w).sum(axis=1) / len(cost)
        k = int(np.count_nonzero(survival >= survival_rate))
        if k == 0:
            return float(betas[0])
        if k == n_grid:
            return float(betas[-1])
        low, high = np.log(betas[k - 1]), np.log(betas[k])
    return float(np.exp(0.5 * (low + high)))


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices ``(P,)`` of ``P`` particles drawn in proportion to normalised ``weights`` ``(P,)``."""
    n = len(weights)
    positions = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(np.cumsum(weights), positions), n - 1)
