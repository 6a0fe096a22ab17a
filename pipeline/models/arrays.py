"""Named arrays of a model: how the models write themselves into an ``.npz`` without pickle.

Each model's ``to_arrays(prefix)`` returns ``{"prefix.name": ndarray}`` and its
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
