"""The models' arrays: the one check of their inputs, and how they write themselves into an
``.npz`` without pickle.

:func:`as_frames` turns any input into a finite float ``(frames, dims)`` array or an error naming
it. Each model's ``to_arrays(prefix)`` returns ``{"prefix.name": ndarray}`` and its
``from_arrays(arrays, prefix)`` reads them back with :func:`get_array`, which names a missing
array in its error.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def array_key(prefix: str, name: str) -> str:
    """Array name ``"{prefix}.{name}"`` (just ``name`` for an empty prefix)."""
    prefix = prefix.rstrip(".")
    return f"{prefix}.{name}" if prefix else name


def get_array(arrays, prefix: str, name: str) -> np.ndarray:
    """``arrays["{prefix}.{name}"]``; :class:`InputError` naming it when it is missing."""
    key = array_key(prefix, name)
    if key not in arrays:
        raise InputError(key, "missing from the model arrays")
    return np.asarray(arrays[key])


def as_frames(X, name: str = "X", n_dims: int | None = None, min_frames: int = 1) -> np.ndarray:
    """``X`` as a finite float ``(N, D)`` array (``N >= min_frames``; ``D == n_dims`` when
    given), or an :class:`InputError` naming ``name``."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise InputError(name, f"expected a 2-D array (frames, dims), got shape {X.shape}")
    if X.shape[0] < min_frames:
        raise InputError(name, "has no frames" if min_frames == 1 else f"needs at least {min_frames} frames, got {X.shape[0]}")
    if n_dims is not None and X.shape[1] != n_dims:
        raise InputError(name, f"expected {n_dims} columns (the model's dimension), got {X.shape[1]}")
    if not np.all(np.isfinite(X)):
        raise InputError(name, "contains NaN or infinite values")
    return X
