"""The project's own interaction file: one ``.npz`` holding any number of takes.

Layout (``numpy.savez_compressed``, read with ``allow_pickle=False``):

- ``a_<i>``, ``b_<i>``: ``(T_i, J, 3)`` float64 positions of take ``i`` (metres, y up);
- ``metadata``: a 0-d unicode array holding JSON::

      {"format": "vfriend-interactions", "version": 1,
       "joints": [...], "fps": 30.0,
       "takes": [{"name": ..., "label": ..., "frames": T_i, "meta": {...}}, ...]}

All takes of one file share the joint set and frame rate.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..motion import Interaction, Motion

FORMAT = "vfriend-interactions"
VERSION = 1


def save_interactions(path: str | Path, interactions: list[Interaction]) -> None:
    """Write ``interactions`` (one joint set, one fps) to ``path`` (``.npz`` is appended if missing, as numpy does)."""
    interactions = list(interactions)
    if not interactions:
        raise InputError(path, "no interactions to save")
    first = interactions[0]
    for take in interactions[1:]:
        if take.joints != first.joints or abs(take.fps - first.fps) > 1e-9:
            raise InputError(path, f"take {take.name!r} has a different joint set or fps from {first.name!r}; one file holds one of each")
    takes = []
    arrays: dict[str, np.ndarray] = {}
    for i, take in enumerate(interactions):
        arrays[f"a_{i}"] = take.a.positions
        arrays[f"b_{i}"] = take.b.positions
        try:
            json.dumps(take.meta)
        except (TypeError, ValueError) as exc:
            raise InputError(path, f"meta of take {take.name!r} is not JSON-serialisable: {exc}") from None
        takes.append({"name": take.name, "label": take.label, "frames": take.frames, "meta": take.meta,
                      "names": [take.a.name, take.b.name]})
    metadata = {"format": FORMAT, "version": VERSION, "joints": list(first.joints), "fps": float(first.fps), "takes": takes}
    arrays["metadata"] = np.array(json.dumps(metadata))
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(path, f"folder {path.parent} does not exist")
    np.savez_compressed(path, **arrays)


def load_interactions(path: str | Path) -> list[Interaction]:
    """Read a file written by :func:`save_interactions`.

    Raises :class:`InputError` for a file that is not an ``.npz`` of this format, is truncated
    or corrupt, or was written by a newer version.
    """
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(path, f"not a readable .npz interaction file ({exc})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise InputError(path, "a single .npy array, not a .npz interaction file")
    try:
        with archive:
            metadata = _metadata(path, archive)
            joints = tuple(metadata["joints"])
            fps = float(metadata["fps"])
            interactions = []
            for i, take in enumerate(metadata["takes"]):
                a, b = _array(path, archive, f"a_{i}", len(joints)), _array(path, archive, f"b_{i}", len(joints))
                names = take.get("names", ["", ""])
                interactions.append(Interaction(
                    Motion(a, joints, fps, names[0]), Motion(b, joints, fps, names[1]),
                    str(take["label"]), name=str(take.get("name", "")), meta=dict(take.get("meta", {})),
                ))
    except InputError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, TypeError, AttributeError) as exc:
        raise InputError(path, f"corrupt or truncated interaction file ({type(exc).__name__}: {exc})") from None
    return interactions


def _metadata(path, archive) -> dict:
    if "metadata" not in archive.files:
        raise InputError(path, "no 'metadata' entry: not a vfriend interaction file")
    raw = archive["metadata"]
    if raw.shape != () or raw.dtype.kind != "U":
        raise InputError(path, "'metadata' must be a JSON string")
    try:
        metadata = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise InputError(path, f"'metadata' is not valid JSON ({exc})") from None
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        raise InputError(path, f"not a {FORMAT} file (format {metadata.get('format') if isinstance(metadata, dict) else None!r})")
    version = metadata.get("version")
    if not isinstance(version, int) or version < 1:
        raise InputError(path, f"bad format version {version!r}")
    if version > VERSION:
        raise InputError(path, f"written by a newer version of the format ({version}); this reader knows up to {VERSION}")
    for key, kind in (("joints", list), ("fps", (int, float)), ("takes", list)):
        if not isinstance(metadata.get(key), kind):
            raise InputError(path, f"metadata field {key!r} missing or of the wrong type")
    return metadata


def _array(path, archive, key: str, n_joints: int) -> np.ndarray:
    if key not in archive.files:
        raise InputError(path, f"missing array {key!r}")
    array = archive[key]
    if array.ndim != 3 or array.shape[1:] != (n_joints, 3) or array.dtype.kind != "f":
        raise InputError(path, f"array {key!r} has shape {array.shape} and dtype {array.dtype}, expected (T, {n_joints}, 3) floats")
    return array
