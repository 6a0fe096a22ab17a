"""The two-person text format of Bütepage et al. (hhi-butepage): upper bodies from a depth camera.

Layout of a dataset folder::

    annotation.txt                 rows "action pair rec start end flag"
    shaking/pair_P_rec_R_user_U.txt
    waving/ ... rocket/ ... parachute/ ...

Each line of a user file is ``dt 8 x y z × 8``: the time since the previous frame (seconds),
the joint count, then 8 joint positions in millimetres in the camera frame. The two users of
one recording have the same number of lines and the same time deltas.

What the data shows (see ``docs/data.md`` for the figures):

- joint order in a file: torso, head, then the shoulders, elbows and hands, *right before
  left* (:data:`FILE_JOINTS`). The right hand is the one that shakes, waves and fist-bumps in
  every recording of both users, and it lies on the side a person's right is on when the two
  face each other — *provided the camera frame is mirrored* (x to the camera's right, y up,
  z away from the camera: a left-handed frame).
- so the world frame is made right-handed by negating x, then levelled (the mean
  torso→head direction of both people becomes +y; the camera is tilted ~5–20°), turned about
  +y so that A (user 1) stands at -x facing +x and B (user 2) at +x facing -x, centred between
  them, and lifted so the mean torso height is :data:`TORSO_HEIGHT_M` above a floor at y = 0
  (the data has no legs, so the floor is an estimate).
- the occluded arm of a person seen side-on is sometimes filled in by the tracker as a
  straight vertical arm hanging under the shoulder.

The readers resample both users onto a uniform grid (default 30 fps) from the cumulative time
deltas, and by default crop to the annotated interaction segment.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..motion import Interaction, Motion
from .bvh import resample
from .tokens import parse_floats

#: Joint names in the order they appear on a line of a user file.
FILE_JOINTS: tuple[str, ...] = (
    "torso", "head",
    "right_shoulder", "left_shoulder",
    "right_elbow", "left_elbow",
    "right_wrist", "left_wrist",
)
#: Joint order of the motions this reader returns (canonical order, torso in the neck's place).
JOINTS: tuple[str, ...] = (
    "head", "torso",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)
_REORDER = [FILE_JOINTS.index(n) for n in JOINTS]
N_FILE_JOINTS = len(FILE_JOINTS)

#: Annotation letter → action folder / label.
ACTIONS: dict[str, str] = {"w": "waving", "s": "shaking", "r": "rocket", "p": "parachute"}
#: Assumed height of the torso joint above the floor, metres (the data has no feet).
TORSO_HEIGHT_M = 1.2

_USER_FILE = re.compile(r"^pair_(\d+)_rec_(\d+)_user_([12])\.txt$")


@dataclass(frozen=True)
class Segment:
    """One row of ``annotation.txt``: the frame range ``start``–``end`` (file lines, 0-based, inclusive)."""

    label: str
    pair: int
    rec: int
    start: int
    end: int
    flag: int
    line: int


def read_user_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Parse one ``pair_P_rec_R_user_U.txt`` file.

    Returns
    -------
    dt : ``(F,)`` time deltas in seconds as written.
    positions : ``(F, 8, 3)`` millimetres, camera frame, joints in :data:`FILE_JOINTS` order.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise InputError(path, "binary data, not a two-person text file")
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not a text file (non-ASCII byte at offset {exc.start})") from None
    rows, numbers = [], []
    expected = 2 + 3 * N_FILE_JOINTS
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) >= 2 and not _is_count(tokens[1]):
            raise InputError(path, f"joint count {tokens[1]!r}, expected {N_FILE_JOINTS}", line=number)
        if len(tokens) != expected:
            raise InputError(path, f"{len(tokens)} values, expected {expected} (dt, {N_FILE_JOINTS}, then {N_FILE_JOINTS} × x y z)", line=number)
        rows.append(parse_floats(path, tokens, number))
        numbers.append(number)
    if not rows:
        raise InputError(path, "empty file: no frames")
    table = np.array(rows)
    dt = table[:, 0]
    later = np.flatnonzero(dt[1:] <= 0)
    if later.size:
        raise InputError(path, f"time delta {dt[later[0] + 1]} must be positive", line=numbers[later[0] + 1])
    return dt, table[:, 2:].reshape(-1, N_FILE_JOINTS, 3)


def _is_count(token: str) -> bool:
    """True where the joint-count field says 8 (written as "8" or "8.0")."""
    try:
        return float(token) == N_FILE_JOINTS
    except ValueError:
        return False


def read_annotations(path: str | Path) -> dict[tuple[str, int, int], Segment]:
    """Parse ``annotation.txt`` into ``{(label, pair, rec): Segment}``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a text file") from None
    segments = {}
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != 6 or tokens[0] not in ACTIONS:
            raise InputError(path, f"expected 'action pair rec start end flag' with action one of {'/'.join(ACTIONS)}, found {line.strip()!r}", line=number)
        try:
            pair, rec, start, end, flag = (int(t) for t in tokens[1:])
        except ValueError:
            raise InputError(path, f"expected integers after the action letter, found {line.strip()!r}", line=number) from None
        if not 0 <= start <= end:
            raise InputError(path, f"segment {start}-{end} is not a frame range", line=number)
        segment = Segment(ACTIONS[tokens[0]], pair, rec, start, end, flag, number)
        segments[(segment.label, pair, rec)] = segment
    return segments


def _rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector ``u`` onto unit vector ``v``."""
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(np.dot(u, v))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * cross + (1 - c) * cross @ cross


def world_from_camera(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid map from the (mirrored) camera frame to the world frame of one recording.

    ``a``, ``b``: ``(F, 8, 3)`` metres in the camera frame, :data:`FILE_JOINTS` order (users 1
    and 2). Returns ``(rotation (3, 3), translation (3,))`` with ``world = rotation @ camera +
    translation``; the rotation includes the mirror ``x → -x`` (its determinant is -1).
    """
    torso, head = FILE_JOINTS.index("torso"), FILE_JOINTS.index("head")
    mirror = np.diag([-1.0, 1.0, 1.0])
    both = np.concatenate([a, b]) @ mirror.T
    up = both[:, head] - both[:, torso]
    up = (up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)).mean(axis=0)
    rotation = _rotation_between(up / np.linalg.norm(up), np.array([0.0, 1.0, 0.0])) @ mirror
    a_torso, b_torso = a[:, torso] @ rotation.T, b[:, torso] @ rotation.T
    across = b_torso.mean(axis=0) - a_torso.mean(axis=0)
    # Turn about +y so that A -> B points along +x.
    angle = np.arctan2(across[2], across[0])
    c, s = np.cos(angle), np.sin(angle)
    turn = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    rotation = turn @ rotation
    centre = 0.5 * (a_torso.mean(axis=0) + b_torso.mean(axis=0)) @ turn.T
    torso_y = 0.5 * (np.median(a_torso[:, 1]) + np.median(b_torso[:, 1]))
    return rotation, np.array([-centre[0], TORSO_HEIGHT_M - torso_y, -centre[2]])


def load_recording(
    folder: str | Path,
    pair: int,
    rec: int,
    label: str | None = None,
    fps: float = 30.0,
    crop: bool = True,
    segment: Segment | None = None,
) -> Interaction:
    """One recording (both users) as an :class:`Interaction` in metres, y up, resampled to ``fps``.

    Parameters
    ----------
    folder : the action folder holding ``pair_P_rec_R_user_{1,2}.txt``.
    pair, rec : which recording.
    label : the action (default: the folder name).
    fps : output frame rate; frames are interpolated from the cumulative time deltas.
    crop : keep only the annotated segment (needs ``segment``).
    segment : the annotation row of this recording, attached to ``meta`` either way.
    """
    folder = Path(folder)
    label = label or folder.name
    files = [folder / f"pair_{pair}_rec_{rec}_user_{u}.txt" for u in (1, 2)]
    (dt_a, a_mm), (dt_b, b_mm) = (read_user_file(f) for f in files)
    if len(a_mm) != len(b_mm):
        raise InputError(files[1], f"{len(b_mm)} frames but {files[0].name} has {len(a_mm)}: the two users of a recording must have equal length")
    if not np.allclose(dt_a, dt_b, rtol=0, atol=1e-6):
        raise InputError(files[1], f"time deltas differ from {files[0].name}'s: the two users must share one clock")
    times = np.cumsum(dt_a) - dt_a[0]
    a_cam, b_cam = a_mm / 1000.0, b_mm / 1000.0
    rotation, translation = world_from_camera(a_cam, b_cam)
    a = (a_cam @ rotation.T + translation)[:, _REORDER]
    b = (b_cam @ rotation.T + translation)[:, _REORDER]
    a, b = resample(a, times, fps), resample(b, times, fps)
    name = f"{label}/pair_{pair}_rec_{rec}"
    meta = {
        "format": "hhi",
        "pair": pair,
        "rec": rec,
        "files": [str(f) for f in files],
        "source_frames": int(len(a_mm)),
        "source_fps": float((len(times) - 1) / times[-1]) if times[-1] > 0 else None,
        # How far the camera's y axis was from vertical.
        "level_deg": float(np.degrees(np.arccos(np.clip(rotation[1, 1], -1.0, 1.0)))),
        "world_from_camera": {"rotation": rotation.tolist(), "translation": translation.tolist(), "camera_units": "m"},
        "cropped": False,
    }
    if segment is not None:
        if segment.end >= len(a_mm):
            raise InputError(files[0], f"annotation.txt line {segment.line}: segment end {segment.end} beyond the file's {len(a_mm)} frames")
        meta.update(start=segment.start, end=segment.end, flag=segment.flag,
                    start_s=float(times[segment.start]), end_s=float(times[segment.end]))
        if crop:
            grid = np.arange(len(a)) / fps
            keep = (grid >= times[segment.start] - 1e-9) & (grid <= times[segment.end] + 1e-9)
            a, b = a[keep], b[keep]
            meta["cropped"] = True
    elif crop:
        raise InputError(files[0], "no annotation for this recording to crop to (use crop=False to keep it whole)")
    return Interaction(Motion(a, JOINTS, fps, f"{name}/user_1"), Motion(b, JOINTS, fps, f"{name}/user_2"), label, name=name, meta=meta)


def _has_user_files(folder: Path) -> bool:
    return any(_USER_FILE.match(p.name) for p in folder.iterdir())


def is_hhi_folder(path: str | Path) -> bool:
    """True for one action folder of user files, or a dataset root with such folders inside."""
    path = Path(path)
    if not path.is_dir():
        return False
    return _has_user_files(path) or any(p.is_dir() and _has_user_files(p) for p in path.iterdir())


def load_hhi(
    path: str | Path,
    action: str | None = None,
    pairs: list[int] | None = None,
    fps: float = 30.0,
    crop: bool = True,
) -> list[Interaction]:
    """Every recording of a dataset root or of one action folder, sorted by action, pair, rec.

    ``action`` keeps one action folder of a root; ``pairs`` keeps those pair numbers. The
    annotation is read from ``annotation.txt`` in the root (the action folder's parent).
    Raises :class:`InputError` for an unknown action or pairs that are not present.
    """
    path = Path(path)
    if not path.is_dir():
        raise InputError(path, "not a folder of two-person text files")
    if _has_user_files(path):
        root, folders = path.parent, [path]
    else:
        root = path
        folders = sorted(p for p in path.iterdir() if p.is_dir() and _has_user_files(p))
        if not folders:
            raise InputError(path, "no action folders with pair_P_rec_R_user_U.txt files")
    if action is not None:
        present = [f.name for f in folders]
        folders = [f for f in folders if f.name == action]
        if not folders:
            raise InputError(path, f"no action {action!r}; present: {', '.join(present)}")
    annotation = root / "annotation.txt"
    segments = read_annotations(annotation) if annotation.is_file() else {}
    if crop and not segments:
        raise InputError(annotation, "missing: needed to crop recordings to their annotated segment")
    recordings = []
    for folder in folders:
        found = {}
        for p in folder.iterdir():
            match = _USER_FILE.match(p.name)
            if match:
                found.setdefault((int(match[1]), int(match[2])), set()).add(int(match[3]))
        for (pair, rec), users in sorted(found.items()):
            if users != {1, 2}:
                raise InputError(folder / f"pair_{pair}_rec_{rec}_user_{min({1, 2} - users)}.txt", "missing: a recording needs both users")
            recordings.append((folder, pair, rec))
    if pairs is not None:
        present = sorted({pair for _, pair, _ in recordings})
        missing = sorted(set(pairs) - set(present))
        if missing:
            raise InputError(path, f"pairs {missing} not present; present: {present}")
        recordings = [r for r in recordings if r[1] in pairs]
    return [
        load_recording(folder, pair, rec, folder.name, fps, crop, segments.get((folder.name, pair, rec)))
        for folder, pair, rec in recordings
    ]
