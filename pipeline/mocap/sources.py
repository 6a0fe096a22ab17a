"""One entry point for motion data named on the command line or in an API call.

A data source is one of:

- two ``.bvh`` files: a BVH pair of one capture session (A = the first, B = the second);
- a folder in the two-person text format (hhi-butepage): the dataset root or one action folder;
- a native ``.npz`` interaction file (:mod:`pipeline.mocap.native`);
- ``synth:ACTION``: takes from the procedural synthesiser (:mod:`pipeline.mocap.synth`).

:func:`load_interactions_from` returns two-person :class:`Interaction` takes (for training and
evaluation); :func:`load_clips` also accepts a single ``.bvh`` file (one person) for
``vfriend data inspect`` and ``vfriend data sheet``.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..motion import Interaction, Motion
from . import bvh, hhi, native
from .synth import synthesize

SYNTH_PREFIX = "synth:"

#: ``synth:ACTION`` as a data source: this many takes of this seed (what ``vfriend train --data
#: synth:ACTION`` learns from; the paper trained on four takes an interaction).
SYNTH_TAKES = 4
TRAIN_SEED = 0

#: Held-out synthesised takes use the training seed plus this, so no model trained on that seed
#: has seen them (``vfriend eval generation``, ``vfriend eval tracking``, the demo).
TEST_SEED_OFFSET = 1000


def _synthesize(spec: str, fps: float) -> list[Interaction]:
    action = spec[len(SYNTH_PREFIX):]
    if not action:
        raise InputError(spec, "expected synth:ACTION, e.g. synth:handshake")
    return synthesize(action, takes=SYNTH_TAKES, seed=TRAIN_SEED, fps=fps)


def _groups(paths: list[str]) -> list[list[str]]:
    """Split paths into sources: consecutive ``.bvh`` files pair up, everything else stands alone."""
    groups: list[list[str]] = []
    for path in paths:
        is_bvh = path.lower().endswith(".bvh")
        if is_bvh and groups and groups[-1][0].lower().endswith(".bvh") and len(groups[-1]) == 1:
            groups[-1].append(path)
        else:
            groups.append([path])
    return groups


def _load_group(group: list[str], fps: float, single_bvh: bool, action: str | None, pairs: list[int] | None):
    first = group[0]
    if first.startswith(SYNTH_PREFIX):
        return _synthesize(first, fps)
    path = Path(first)
    if first.lower().endswith(".bvh"):
        for p in group:
            if not Path(p).is_file():
                raise InputError(p, "no such BVH file")
        if len(group) == 2:
            return [bvh.load_bvh_pair(group[0], group[1], fps=fps)]
        if single_bvh:
            return [bvh.load_bvh(first, fps=fps)]
        raise InputError(first, "a BVH interaction needs two files, person A's and person B's, of one capture session")
    if path.is_dir():
        if not hhi.is_hhi_folder(path):
            raise InputError(path, "a folder, but not in the two-person text format (no action folders or pair_P_rec_R_user_U.txt files)")
        return hhi.load_hhi(path, action=action, pairs=pairs, fps=fps)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.suffix.lower() == ".npz":
        return native.load_interactions(path)
    raise InputError(path, f"unknown data format {path.suffix or '(no extension)'!r}: expected {'a .bvh file' if single_bvh else 'two .bvh files'}, "
                           "a two-person text folder, a .npz interaction file or synth:ACTION")


def _select(clips: list, source: str, action: str | None, pairs: list[int] | None) -> list:
    if action is not None:
        present = sorted({c.label for c in clips if isinstance(c, Interaction)})
        clips = [c for c in clips if isinstance(c, Interaction) and c.label == action]
        if not clips:
            raise InputError(source, f"no action {action!r}; present: {', '.join(present) or 'none'}")
    if pairs is not None:
        present = sorted({c.meta["pair"] for c in clips if isinstance(c, Interaction) and "pair" in c.meta})
        if not present:
            raise InputError(source, "the data has no pair numbers to select by")
        missing = sorted(set(pairs) - set(present))
        if missing:
            raise InputError(source, f"pairs {missing} not present; present: {present}")
        clips = [c for c in clips if c.meta.get("pair") in pairs]
    return clips


def _load(paths: list[str], fps: float, single_bvh: bool, action: str | None, pairs: list[int] | None) -> list:
    paths = [str(p) for p in paths]
    if not paths:
        raise InputError("data", "no data source given")
    if not fps > 0:
        raise InputError("fps", f"must be positive, got {fps}")
    clips = []
    for group in _groups(paths):
        clips.extend(_load_group(group, fps, single_bvh, action, pairs))
    return _select(clips, " ".join(paths), action, pairs)


def load_interactions_from(paths: list[str], action: str | None = None, pairs: list[int] | None = None,
                           fps: float = 30.0) -> list[Interaction]:
    """Two-person takes from any data source (see the module docstring), resampled to ``fps``.

    ``action`` keeps the takes with that label; ``pairs`` keeps the takes whose ``meta["pair"]``
    is listed (two-person text data). Raises :class:`InputError` for unknown paths or formats,
    an action that is not present (naming those that are) and pairs that are not present.
    """
    return _load(paths, fps, False, action, pairs)


def load_clips(paths: list[str], fps: float = 30.0, action: str | None = None,
               pairs: list[int] | None = None) -> list[Motion | Interaction]:
    """Like :func:`load_interactions_from`, and a single ``.bvh`` file gives one person's
    :class:`Motion` (which ``action`` and ``pairs``, selecting takes, leave out)."""
    return _load(paths, fps, True, action, pairs)
