"""BVH motion capture: parse the hierarchy and channels, forward kinematics, canonical joints.

A BVH file is a joint hierarchy (``ROOT``/``JOINT``/``End Site`` with ``OFFSET`` and
``CHANNELS``) followed by ``MOTION``: ``Frames: N``, ``Frame Time: t`` and N lines of channel
values. This reader takes any channel order on any joint (rotations in degrees, applied in the
order listed, i.e. ``Zrotation Yrotation Xrotation`` means ``R = Rz @ Ry @ Rx``) and one root.

Forward kinematics runs over all frames at once: for each joint the ``(F, 3, 3)`` local
rotations are built from its channels in one go and chained onto the parent's.

CMU conventions (the cgspeed BVH release, see ``docs/data.md``):

- lengths are "inches × 0.45": :data:`CMU_SCALE` = 0.0254 / 0.45 ≈ 0.05644 m per unit
  (a standing hip height of ~17 units is ~0.96 m);
- the first frame is a reference T-pose, not motion (``drop_reference=True`` drops it);
- y is up and the floor is near y = 0; the two files of one capture session share the world
  frame, so a pair of files is one :class:`~pipeline.motion.Interaction`.

Resampling to a target frame rate interpolates joint *positions* after forward kinematics:
CMU root Euler angles jump by hundreds of degrees near gimbal lock, so interpolating channels
would be wrong.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .. import skeleton
from ..errors import InputError
from ..motion import Interaction, Motion
from .tokens import parse_floats

#: Metres per CMU BVH unit: the cgspeed conversion stores lengths in inches × 0.45.
CMU_SCALE = 0.0254 / 0.45

#: Canonical vertex → CMU joint name (``*_End`` names an End Site, see :func:`read_bvh`).
#: ``head`` is the crown (the Head End Site); ``neck`` is CMU's Neck, the base of the neck
#: where the clavicles start.
CMU_TO_CANONICAL: dict[str, str] = {
    "head": "Head_End",
    "neck": "Neck",
    "left_shoulder": "LeftArm",
    "left_elbow": "LeftForeArm",
    "left_wrist": "LeftHand",
    "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm",
    "right_wrist": "RightHand",
    "left_hip": "LeftUpLeg",
    "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot",
    "right_hip": "RightUpLeg",
    "right_knee": "RightLeg",
    "right_ankle": "RightFoot",
}

#: Action labels of the CMU trials in ../shared/data/cmu-mocap (from the CMU index).
CMU_LABELS: dict[str, str] = {
    "18_01": "walk_shake_hands",
    "18_02": "walk_shake_hands",
    "20_05": "synchronized_walk",
    "21_05": "synchronized_walk",
    "20_07": "soldiers_march",
    "21_07": "soldiers_march",
}

_AXES = {"x": 0, "y": 1, "z": 2}
_CHANNELS = {f"{axis}{kind}" for axis in "xyz" for kind in ("position", "rotation")}


@dataclass(frozen=True)
class BvhHierarchy:
    """The joint tree of a BVH file.

    Attributes
    ----------
    names : ``J`` joint names in file order; an End Site is named after its parent with
        ``_End`` appended (``Head_End``).
    parents : ``J`` parent indices, -1 for the root; a parent always precedes its children.
    offsets : ``(J, 3)`` offsets from the parent, file units.
    channels : per joint, its channel names lower-cased (``("zrotation", "yrotation", ...)``).
    first_channel : per joint, the column of its first channel in a frame line.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    first_channel: tuple[int, ...]

    @property
    def n_channels(self) -> int:
        return sum(len(c) for c in self.channels)


@dataclass
class BvhClip:
    """A parsed BVH file: hierarchy, frame time and the raw ``(F, C)`` channel values."""

    path: str
    hierarchy: BvhHierarchy
    frame_time: float
    values: np.ndarray

    @property
    def fps(self) -> float:
        """Frames per second, rounded to a whole number where ``1 / frame_time`` is within 0.01 of one."""
        fps = 1.0 / self.frame_time
        return float(round(fps)) if abs(fps - round(fps)) < 0.01 else fps

    def positions(self) -> np.ndarray:
        """``(F, J, 3)`` world joint positions in file units (forward kinematics)."""
        return forward_kinematics(self.hierarchy, self.values)


class _Lines:
    """Non-empty lines of a file with 1-based line numbers, for error messages."""

    def __init__(self, path: str, text: str):
        self.path = path
        self.lines = text.splitlines()
        self.pos = 0  # index of the next line

    def next(self, expected: str) -> tuple[list[str], int]:
        while self.pos < len(self.lines):
            self.pos += 1
            tokens = self.lines[self.pos - 1].split()
            if tokens:
                return tokens, self.pos
        raise InputError(self.path, f"file ends early: expected {expected}", line=len(self.lines) or None)


def _read_text(path: str | Path) -> str:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise InputError(path, "binary data, not a text file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not UTF-8 text (byte {exc.start})") from None


def read_bvh(path: str | Path) -> BvhClip:
    """Parse a BVH file (hierarchy and motion) without any conversion.

    Raises :class:`InputError` naming the line for a malformed hierarchy, a wrong number of
    values on a frame line, bad numbers, or fewer/more frame lines than ``Frames:`` declares.
    """
    path = str(path)
    lines = _Lines(path, _read_text(path))
    hierarchy = _read_hierarchy(lines)
    frame_time, values = _read_motion(lines, hierarchy.n_channels)
    return BvhClip(path, hierarchy, frame_time, values)


def _read_hierarchy(lines: _Lines) -> BvhHierarchy:
    path = lines.path
    tokens, line = lines.next("HIERARCHY")
    if tokens[0].upper() != "HIERARCHY":
        raise InputError(path, f"expected HIERARCHY at the start of a BVH file, found {tokens[0]!r}", line=line)
    tokens, line = lines.next("ROOT")
    if tokens[0].upper() != "ROOT":
        raise InputError(path, f"expected ROOT, found {tokens[0]!r}", line=line)

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    is_end: list[bool] = []
    stack: list[int] = []  # indices of the joints whose braces are open
    opening: tuple[str, str] | None = ("ROOT", " ".join(tokens[1:]) or "root")  # (kind, name) whose '{' comes next
    while True:
        if opening is not None:
            kind, name = opening
            tokens, line = lines.next("'{'")
            if tokens != ["{"]:
                raise InputError(path, f"expected '{{' after {kind}, found {' '.join(tokens)!r}", line=line)
            parent = stack[-1] if stack else -1
            names.append(f"{names[parent]}_End" if kind == "End Site" else name)
            is_end.append(kind == "End Site")
            parents.append(parent)
            offsets.append([])
            channels.append(())
            stack.append(len(names) - 1)
            opening = None
        tokens, line = lines.next("OFFSET, CHANNELS, JOINT, End Site or '}'")
        keyword = tokens[0].upper()
        current = stack[-1]
        if keyword == "OFFSET":
            if len(tokens) != 4:
                raise InputError(path, "expected OFFSET x y z inside a joint", line=line)
            offsets[current] = parse_floats(path, tokens[1:], line, "OFFSET")
        elif keyword == "CHANNELS":
            if is_end[current]:
                raise InputError(path, "CHANNELS in an End Site (End Sites have none)", line=line)
            channels[current] = _channels(path, tokens, line)
        elif keyword in ("JOINT", "END"):
            if is_end[current]:
                raise InputError(path, f"{tokens[0]} inside an End Site (End Sites have no children)", line=line)
            opening = ("JOINT", " ".join(tokens[1:]) or f"joint{len(names)}") if keyword == "JOINT" else ("End Site", "")
        elif keyword == "}":
            closed = stack.pop()
            if len(offsets[closed]) != 3:
                raise InputError(path, f"joint {names[closed]!r} has no OFFSET", line=line)
            if not stack:
                break
        elif keyword == "ROOT":
            raise InputError(path, "a second ROOT: only one root per file is supported", line=line)
        else:
            raise InputError(path, f"unexpected {tokens[0]!r} in the hierarchy", line=line)

    first = np.concatenate([[0], np.cumsum([len(c) for c in channels])[:-1]]).astype(int)
    return BvhHierarchy(tuple(names), tuple(parents), np.array(offsets, dtype=float), tuple(channels), tuple(int(f) for f in first))


def _channels(path: str, tokens: list[str], line: int) -> tuple[str, ...]:
    try:
        count = int(tokens[1])
    except (IndexError, ValueError):
        raise InputError(path, "expected CHANNELS n name...", line=line) from None
    listed = tuple(t.lower() for t in tokens[2:])
    if count != len(listed):
        raise InputError(path, f"CHANNELS declares {count} channels but names {len(listed)}", line=line)
    unknown = [t for t in listed if t not in _CHANNELS]
    if unknown:
        raise InputError(path, f"unknown channel {unknown[0]!r} (expected Xposition..Zrotation)", line=line)
    return listed


def _read_motion(lines: _Lines, n_channels: int) -> tuple[float, np.ndarray]:
    path = lines.path
    tokens, line = lines.next("MOTION")
    if tokens[0].upper() == "ROOT":
        raise InputError(path, "a second ROOT: only one root per file is supported", line=line)
    if tokens[0].upper() != "MOTION":
        raise InputError(path, f"expected MOTION after the hierarchy, found {tokens[0]!r}", line=line)
    tokens, line = lines.next("Frames: N")
    if len(tokens) != 2 or tokens[0].lower() != "frames:" or not tokens[1].isdigit():
        raise InputError(path, f"expected 'Frames: N', found {' '.join(tokens)!r}", line=line)
    n_frames = int(tokens[1])
    if n_frames == 0:
        raise InputError(path, "no frames ('Frames: 0')", line=line)
    tokens, line = lines.next("Frame Time: t")
    if len(tokens) != 3 or [t.lower() for t in tokens[:2]] != ["frame", "time:"]:
        raise InputError(path, f"expected 'Frame Time: seconds', found {' '.join(tokens)!r}", line=line)
    frame_time = parse_floats(path, tokens[2:], line, "Frame Time")[0]
    if not frame_time > 0:
        raise InputError(path, f"Frame Time must be positive, got {frame_time}", line=line)

    values = np.empty((n_frames, n_channels))
    for f in range(n_frames):
        try:
            tokens, line = lines.next(f"frame {f + 1} of {n_frames}")
        except InputError:
            raise InputError(path, f"truncated: {f} of {n_frames} frame lines", line=len(lines.lines)) from None
        if len(tokens) != n_channels:
            raise InputError(path, f"frame {f + 1} has {len(tokens)} values, the hierarchy has {n_channels} channels", line=line)
        values[f] = parse_floats(path, tokens, line, f"frame {f + 1}")
    extra = next((i + 1 for i in range(lines.pos, len(lines.lines)) if lines.lines[i].strip()), None)
    if extra is not None:
        raise InputError(path, f"more frame lines than 'Frames: {n_frames}' declares", line=extra)
    return frame_time, values


def axis_rotation(axis: int, degrees: np.ndarray) -> np.ndarray:
    """Rotation matrices about one coordinate axis: ``(F,)`` degrees → ``(F, 3, 3)``."""
    angle = np.radians(degrees)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]  # the plane rotated by +angle about the axis
    rot[..., axis, axis] = 1.0
    rot[..., i, i] = c
    rot[..., i, j] = -s
    rot[..., j, i] = s
    rot[..., j, j] = c
    return rot


def forward_kinematics(hierarchy: BvhHierarchy, values: np.ndarray) -> np.ndarray:
    """World joint positions for every frame.

    Parameters
    ----------
    hierarchy : the joint tree.
    values : ``(F, C)`` channel values (degrees and file units).

    Returns
    -------
    ``(F, J, 3)`` positions in file units. A joint's local translation is its OFFSET plus any
    position channels; its local rotation is the product of its rotation channels in the
    order listed.
    """
    values = np.asarray(values, dtype=float)
    n_frames = values.shape[0]
    n_joints = len(hierarchy.names)
    positions = np.empty((n_frames, n_joints, 3))
    rotations = np.empty((n_frames, n_joints, 3, 3))
    for j in range(n_joints):
        translation = np.broadcast_to(hierarchy.offsets[j], (n_frames, 3)).copy()
        rotation = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
        for k, name in enumerate(hierarchy.channels[j]):
            column = values[:, hierarchy.first_channel[j] + k]
            axis = _AXES[name[0]]
            if name.endswith("position"):
                translation[:, axis] += column
            else:
                rotation = rotation @ axis_rotation(axis, column)
        parent = hierarchy.parents[j]
        if parent < 0:
            positions[:, j] = translation
            rotations[:, j] = rotation
        else:
            positions[:, j] = positions[:, parent] + np.einsum("fij,fj->fi", rotations[:, parent], translation)
            rotations[:, j] = rotations[:, parent] @ rotation
    return positions


def resample(positions: np.ndarray, times: np.ndarray, fps: float) -> np.ndarray:
    """Linearly interpolate positions sampled at ``times`` onto a uniform grid at ``fps``.

    Parameters
    ----------
    positions : ``(F, J, 3)``.
    times : ``(F,)`` strictly increasing sample times in seconds, ``times[0]`` is the grid start.
    fps : target frames per second.

    Returns
    -------
    ``(N, J, 3)`` with ``N = floor((times[-1] - times[0]) * fps) + 1``.
    """
    times = np.asarray(times, dtype=float)
    n_out = int(np.floor((times[-1] - times[0]) * fps + 1e-9)) + 1
    grid = times[0] + np.arange(n_out) / fps
    if len(times) == 1:
        return positions[:1].copy()
    right = np.clip(np.searchsorted(times, grid, side="right"), 1, len(times) - 1)
    left = right - 1
    weight = ((grid - times[left]) / (times[right] - times[left]))[:, None, None]
    return positions[left] * (1.0 - weight) + positions[right] * weight


def load_bvh(
    path: str | Path,
    fps: float | None = 30.0,
    drop_reference: bool = True,
    joints: str = "canonical",
    scale: float = CMU_SCALE,
) -> Motion:
    """Read one BVH file as a :class:`Motion` in metres, y up, in the file's world frame.

    Parameters
    ----------
    path : the ``.bvh`` file.
    fps : resample to this frame rate (positions interpolated after FK); ``None`` keeps the file's.
    drop_reference : drop the first frame (CMU's reference T-pose).
    joints : ``"canonical"`` for the 14 vertices of :mod:`pipeline.skeleton` (via
        :data:`CMU_TO_CANONICAL`), ``"all"`` for every joint and End Site of the file.
    scale : metres per file unit (:data:`CMU_SCALE` for CMU files).
    """
    clip = read_bvh(path)
    positions = clip.positions() * scale
    if drop_reference:
        if clip.values.shape[0] < 2:
            raise InputError(path, "only the reference frame, no motion (use drop_reference=False to keep it)")
        positions = positions[1:]
    names = clip.hierarchy.names
    if joints == "canonical":
        missing = [cmu for cmu in CMU_TO_CANONICAL.values() if cmu not in names]
        if missing:
            raise InputError(path, f"no joint {missing[0]!r} for the canonical body (expected CMU joint names); use joints='all'")
        positions = positions[:, [names.index(CMU_TO_CANONICAL[n]) for n in skeleton.JOINTS]]
        names = skeleton.JOINTS
    elif joints != "all":
        raise InputError("joints", f"expected 'canonical' or 'all', got {joints!r}")
    if fps is not None and abs(fps - clip.fps) > 1e-9:
        positions = resample(positions, np.arange(len(positions)) / clip.fps, fps)
    else:
        fps = clip.fps
    return Motion(positions, names, fps, name=Path(path).stem)


def load_bvh_pair(
    path_a: str | Path,
    path_b: str | Path,
    fps: float | None = 30.0,
    drop_reference: bool = True,
    joints: str = "canonical",
    scale: float = CMU_SCALE,
    trim: bool = False,
    label: str | None = None,
) -> Interaction:
    """Two BVH files of one capture session as one :class:`Interaction` (A = ``path_a``).

    Both files share the capture's world frame, which is kept. Files whose frame counts
    differ raise :class:`InputError` unless ``trim`` cuts both to the shorter.
    ``label`` defaults to the CMU action of the trial (:data:`CMU_LABELS`), else the file stems.
    """
    # Compare and trim at the files' own frame rate, then resample both the same way.
    a = load_bvh(path_a, None, drop_reference, joints, scale)
    b = load_bvh(path_b, None, drop_reference, joints, scale)
    if a.fps != b.fps:
        raise InputError(path_b, f"frame rate {b.fps} differs from {path_a}'s {a.fps}")
    if a.frames != b.frames:
        if not trim:
            raise InputError(path_b, f"{b.frames} frames but {path_a} has {a.frames}: not one synchronised take (trim to cut both to the shorter)")
        n = min(a.frames, b.frames)
        a, b = a.slice(0, n), b.slice(0, n)
    if fps is not None and abs(fps - a.fps) > 1e-9:
        times = np.arange(a.frames) / a.fps
        a = Motion(resample(a.positions, times, fps), a.joints, fps, a.name)
        b = Motion(resample(b.positions, times, fps), b.joints, fps, b.name)
    name = f"{a.name}+{b.name}"
    if label is None:
        label = CMU_LABELS.get(a.name, name)
    meta = {"files": [str(path_a), str(path_b)], "format": "bvh", "scale_m_per_unit": scale,
            "reference_frame_dropped": drop_reference}
    return Interaction(a, b, label, name=name, meta=meta)


# ---------------------------------------------------------------------- writing

#: The hierarchy :func:`bvh_text` writes, as ``(name, parent, canonical vertex at its end)``:
#: CMU's joint names, so that :func:`load_bvh` (and Blender's importer) read it like a CMU file.
#: Every bone has a joint of its own whose rotation turns it; the neck's five bones start at
#: zero-offset joints (``Head``, ``LeftShoulder``, ...), so the trunk need not be rigid.
_WRITTEN: tuple[tuple[str, str | None, str], ...] = (
    ("Neck", None, "neck"),
    ("Head", "Neck", "head"),
    ("LeftShoulder", "Neck", "left_shoulder"),
    ("LeftArm", "LeftShoulder", "left_elbow"),
    ("LeftForeArm", "LeftArm", "left_wrist"),
    ("LeftHand", "LeftForeArm", ""),
    ("RightShoulder", "Neck", "right_shoulder"),
    ("RightArm", "RightShoulder", "right_elbow"),
    ("RightForeArm", "RightArm", "right_wrist"),
    ("RightHand", "RightForeArm", ""),
    ("LeftHipJoint", "Neck", "left_hip"),
    ("LeftUpLeg", "LeftHipJoint", "left_knee"),
    ("LeftLeg", "LeftUpLeg", "left_ankle"),
    ("LeftFoot", "LeftLeg", ""),
    ("RightHipJoint", "Neck", "right_hip"),
    ("RightUpLeg", "RightHipJoint", "right_knee"),
    ("RightLeg", "RightUpLeg", "right_ankle"),
    ("RightFoot", "RightLeg", ""),
)
#: Metres per unit of the files :func:`bvh_text` writes (centimetres).
WRITTEN_SCALE = 0.01


def _start_vertex(name: str) -> str:
    """The canonical vertex a written joint sits at."""
    parent = next(p for n, p, _ in _WRITTEN if n == name)
    return "neck" if parent is None else next(end for n, _, end in _WRITTEN if n == parent)


def _turning(rest: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Shortest rotations taking unit ``rest`` ``(3,)`` onto unit ``current`` ``(F, 3)`` → ``(F, 3, 3)``."""
    axis = np.cross(rest, current)
    sin = np.linalg.norm(axis, axis=-1)
    cos = np.sum(rest * current, axis=-1)
    # Opposite directions: any axis perpendicular to rest.
    other = np.cross(rest, [1.0, 0.0, 0.0] if abs(rest[0]) < 0.9 else [0.0, 1.0, 0.0])
    axis = np.where((sin < 1e-9)[:, None], other / np.linalg.norm(other), axis / np.maximum(sin, 1e-12)[:, None])
    return Rotation.from_rotvec(axis * np.arctan2(sin, cos)[:, None]).as_matrix()


def bvh_text(positions: np.ndarray, fps: float) -> str:
    """One person's motion as BVH text.

    positions : ``(F, 14, 3)`` world poses of the canonical body (:data:`pipeline.skeleton.JOINTS`),
        metres, y up; fps : frames per second.

    The hierarchy (:data:`_WRITTEN`, CMU names) has fixed offsets — each bone's mean length over
    the motion along its direction in :func:`pipeline.skeleton.rest_pose` — and per frame the
    root's position and every joint's rotation (``Zrotation Yrotation Xrotation``, degrees), the
    shortest turn of each bone from its rest direction onto the frame's. Lengths in centimetres.
    Bones whose length varies over the motion are written at their mean length, so such a
    motion reads back within its length variation; a motion with rigid bones reads back exactly
    (to the printed precision): ``load_bvh(path, fps=None, drop_reference=False, scale=0.01)``.
    """
    x = np.asarray(positions, float)
    if x.ndim != 3 or x.shape[1:] != (skeleton.N_JOINTS, 3) or len(x) == 0:
        raise InputError("positions", f"expected (F, {skeleton.N_JOINTS}, 3) poses of the canonical body, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError("positions", "expected finite positions")
    if not fps > 0:
        raise InputError("fps", f"expected a positive frame rate, got {fps!r}")
    I = skeleton.INDEX
    rest = skeleton.rest_pose(1.75)
    x = x / WRITTEN_SCALE
    offsets, rest_dirs = {}, {}
    globals_ = {"Neck": np.broadcast_to(np.eye(3), (len(x), 3, 3))}
    for name, parent, end in _WRITTEN:
        if parent is None:  # the root: placed by its position channels, never turned
            continue
        start = _start_vertex(name)
        if end:
            bone = x[:, I[end]] - x[:, I[start]]
            direction = rest[I[end]] - rest[I[start]]
            rest_dirs[name] = direction / np.linalg.norm(direction)
            length = np.linalg.norm(bone, axis=-1)
            current = bone / np.maximum(length, 1e-12)[:, None]
            globals_[name] = _turning(rest_dirs[name], current)
            offsets[name] = (float(length.mean()) * rest_dirs[name])
        else:  # a limb's last joint: no bone of its own, turned with the bone before it
            globals_[name] = globals_[parent]
    lines = ["HIERARCHY"]
    columns = [x[:, I["neck"]]]
    depth = 0

    def child_offset(name):
        """OFFSET of joint ``name``: its parent's bone (zero for a joint at its parent's start)."""
        parent = next(p for n, p, _ in _WRITTEN if n == name)
        if parent is None or _start_vertex(name) == _start_vertex(parent):
            return np.zeros(3)
        return offsets[parent]

    def write(name):
        nonlocal depth
        pad = "  " * depth
        parent = next(p for n, p, _ in _WRITTEN if n == name)
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        offset = child_offset(name)
        lines.append(f"{pad}  OFFSET {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}")
        if parent is None:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
            local = np.broadcast_to(np.eye(3), (len(x), 3, 3))
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Yrotation Xrotation")
            local = np.einsum("fji,fjk->fik", globals_[parent], globals_[name])
        columns.append(Rotation.from_matrix(local).as_euler("ZYX", degrees=True))
        children = [n for n, p, _ in _WRITTEN if p == name]
        depth += 1
        for child in children:
            write(child)
        if not children:
            # The Head's End Site is the crown (as in CMU files); a hand's or foot's continues
            # its limb's last bone by a tenth.
            tip = offsets[name] if name in offsets else 0.1 * offsets[parent]
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {tip[0]:.6f} {tip[1]:.6f} {tip[2]:.6f}")
            lines.append(f"{pad}  }}")
        depth -= 1
        lines.append(f"{pad}}}")

    write("Neck")
    table = np.hstack(columns)
    lines += ["MOTION", f"Frames: {len(x)}", f"Frame Time: {1.0 / fps:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in table]
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, positions: np.ndarray, fps: float) -> Path:
    """Write :func:`bvh_text` of ``positions`` to ``path``; returns the path."""
    path = Path(path)
    if not path.parent.exists():
        raise InputError(path, f"folder {path.parent} does not exist")
    path.write_text(bvh_text(positions, fps))
    return path
