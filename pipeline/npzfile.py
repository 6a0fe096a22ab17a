"""Reading the project's own ``.npz`` files (model bundles, tracked poses) without pickle."""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from .errors import InputError


def read_npz(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` at ``path``, read with ``allow_pickle=False``.

    ``what`` names the kind of file in the errors: :class:`InputError` naming the file when it
    is missing (``"{what} not found"``) or not a readable ``.npz`` (not a zip, truncated,
    corrupt, a single ``.npy`` array, an object array: ``"not a readable {what} (.npz): ..."``).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} not found")
    with path.open("rb") as head:
        magic = head.read(6)
    if not magic.startswith(b"PK") and magic != b"\x93NUMPY":
        raise InputError(path, f"not a readable {what} (.npz): not a zip archive (it starts {magic!r})")
    unreadable = (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError, KeyError)
    try:
        npz = np.load(path, allow_pickle=False)
    except unreadable as exc:
        raise InputError(path, f"not a readable {what} (.npz): {_reason(exc)}") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise InputError(path, f"not a readable {what} (.npz): a single .npy array")
    try:
        with npz:
            return {key: npz[key] for key in npz.files}
    except unreadable as exc:
        raise InputError(path, f"not a readable {what} (.npz): {_reason(exc)}") from None


def _reason(exc: Exception) -> str:
    """What went wrong, without numpy's advice to load pickled data (never done here)."""
    if "pickle" in str(exc):
        return "it holds pickled (object) arrays, which are never loaded; expected arrays of numbers and text"
    return str(exc)
