"""Scores of a foreground mask against the true one: the metric background subtraction
(:mod:`pipeline.vision.background`) is measured by.

Masks are ``(H, W)`` bool, True = foreground.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def mask_scores(predicted: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Precision, recall and F1 of a predicted foreground mask against the true one (both ``(H, W)`` bool).

    Each score is 0 when undefined (nothing predicted / nothing true).
    """
    predicted, truth = np.asarray(predicted, bool), np.asarray(truth, bool)
    if predicted.shape != truth.shape:
        raise InputError("mask", f"predicted mask is {predicted.shape}, true mask is {truth.shape}")
    hits = np.count_nonzero(predicted & truth)
    n_predicted, n_true = np.count_nonzero(predicted), np.count_nonzero(truth)
    precision = hits / n_predicted if n_predicted else 0.0
    recall = hits / n_true if n_true else 0.0
    f1 = 2 * hits / (n_predicted + n_true) if n_predicted + n_true else 0.0
    return {"precision": float(precision), "recall": float(recall), "f1": float(f1)}
