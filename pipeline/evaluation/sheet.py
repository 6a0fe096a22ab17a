"""Contact sheets: a motion or interaction drawn at evenly spaced instants, for looking at data.

Each row is one clip seen through one fixed, side-on orthographic view: image up is +y and
image right is a horizontal axis chosen per clip, the direction from A to B for an
interaction (+x for the project's interactions, so two people who face each other along x
are seen side by side in profile, as from the default camera) and the facing direction for
one person (seen in profile, walking to the right). Every panel of a row shares one scale and
one origin, so travel and height changes are visible; the floor (y = 0) is drawn where the
joint set reaches it. Person A is orange, B blue; each person's left limbs are drawn darker.
Segments are drawn far to near (painter's order by depth) as thick lines.
"""

from __future__ import annotations

import cv2
import numpy as np

from .. import skeleton
from ..body_frame import heading, root_position
from ..motion import Interaction, Motion

COLOURS = {"A": (0, 140, 255), "B": (230, 120, 20)}  # BGR: orange, blue
BACKGROUND = (250, 250, 250)
INK = (40, 40, 40)
#: Segment diameter in metres for joint sets without cone radii.
DEFAULT_DIAMETER = 0.06
#: Radius in metres of the disc drawn at ``head`` for joint sets without a head cone.
HEAD_RADIUS = 0.09


def _segments(joints: tuple[str, ...]) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Edges to draw and their diameters in metres."""
    if tuple(joints) == skeleton.JOINTS:
        edges = [(s.start, s.end) for s in skeleton.SEGMENTS]
        diameters = skeleton.SEGMENT_RADII.mean(axis=1) * 2 * 1.7
        return edges, diameters
    edges = list(skeleton.edges_for(joints))
    return edges, np.full(len(edges), DEFAULT_DIAMETER)


def _people(clip: Motion | Interaction) -> list[tuple[str, np.ndarray]]:
    if isinstance(clip, Interaction):
        return [("A", clip.a.positions), ("B", clip.b.positions)]
    return [("A", clip.positions)]


def view_axis(clip: Motion | Interaction) -> np.ndarray:
    """The horizontal unit vector ``(3,)`` drawn as image right (see the module docstring)."""
    joints = clip.joints
    try:
        if isinstance(clip, Interaction):
            across = (root_position(clip.b.positions, joints) - root_position(clip.a.positions, joints)).mean(axis=0)
            if np.linalg.norm(across) > 0.2:
                return np.array([across[0], 0.0, across[1]]) / np.linalg.norm(across)
            return np.array([1.0, 0.0, 0.0])
        h = heading(clip.positions, joints)
        h = np.arctan2(np.sin(h).mean(), np.cos(h).mean())
        return np.array([np.cos(h), 0.0, -np.sin(h)])
    except ValueError:  # no root or no left/right pairs in this joint set
        return np.array([1.0, 0.0, 0.0])


def instants(frames: int, count: int = 8) -> np.ndarray:
    """``count`` evenly spaced frame indices from the first to the last frame (fewer for short clips)."""
    return np.unique(np.round(np.linspace(0, frames - 1, min(count, frames))).astype(int))


def draw_row(clip: Motion | Interaction, panels: int = 8, panel_size: tuple[int, int] = (200, 260)) -> np.ndarray:
    """One row of ``panels`` panels, ``(h, panels * w, 3)`` uint8 BGR, for one clip."""
    w, h = panel_size
    joints = clip.joints
    people = _people(clip)
    edges, diameters = _segments(joints)
    left = np.array([n.startswith("left_") for n in joints])
    right_axis = view_axis(clip)
    toward_viewer = np.cross(right_axis, [0.0, 1.0, 0.0])
    # (u, y, depth) coordinates of every point: u along image right, depth toward the viewer.
    basis = np.stack([right_axis, [0.0, 1.0, 0.0], toward_viewer], axis=1)
    people = [(who, positions @ basis) for who, positions in people]
    everything = np.concatenate([p for _, p in people], axis=1)  # (T, P*J, 3)
    has_feet = any(n.endswith("ankle") or n.endswith("foot") for n in joints)
    head = joints.index("head") if "head" in joints and tuple(joints) != skeleton.JOINTS else None
    x_lo, x_hi = everything[..., 0].min(), everything[..., 0].max()
    y_lo, y_hi = everything[..., 1].min(), everything[..., 1].max()
    if has_feet:
        y_lo = min(y_lo, 0.0)
    margin = 0.15
    scale = min((w - 2) / (x_hi - x_lo + 2 * margin), (h - 30) / (y_hi - y_lo + 2 * margin))
    x0 = 0.5 * (x_lo + x_hi)
    y_base = h - 8 - margin * scale  # pixel row of y_lo

    def to_pixels(points: np.ndarray) -> np.ndarray:
        u = w / 2 + (points[..., 0] - x0) * scale
        v = y_base - (points[..., 1] - y_lo) * scale
        return np.stack([u, v], axis=-1)

    row = np.full((h, w * panels, 3), BACKGROUND, dtype=np.uint8)
    for k, frame in enumerate(instants(clip.frames, panels)):
        panel = row[:, k * w:(k + 1) * w]
        if has_feet:
            floor_v = int(round(y_base - (0.0 - y_lo) * scale))
            cv2.line(panel, (4, floor_v), (w - 5, floor_v), (150, 150, 150), 1, cv2.LINE_AA)
        strokes = []  # (depth, start, end, thickness, colour)
        for who, positions in people:
            pose = positions[frame]
            pixels = to_pixels(pose)
            base = np.array(COLOURS[who], dtype=float)
            for (i, j), diameter in zip(edges, diameters):
                shade = base * 0.6 if left[i] or left[j] else base
                thickness = max(2, int(round(diameter * scale)))
                strokes.append((0.5 * (pose[i, 2] + pose[j, 2]), pixels[i], pixels[j], thickness, tuple(int(c) for c in shade)))
            if head is not None:
                strokes.append((pose[head, 2], pixels[head], None, max(3, int(round(HEAD_RADIUS * scale))), tuple(int(c) for c in base)))
        for _, p, q, thickness, colour in sorted(strokes, key=lambda s: s[0]):
            if q is None:
                cv2.circle(panel, _pt(p), thickness, colour, -1, cv2.LINE_AA)
            else:
                cv2.line(panel, _pt(p), _pt(q), colour, thickness, cv2.LINE_AA)
        cv2.putText(panel, f"frame {frame}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, INK, 1, cv2.LINE_AA)
        cv2.rectangle(panel, (0, 0), (w - 1, h - 1), (210, 210, 210), 1)
    return row


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))


def contact_sheet(clips: list[Motion | Interaction], panels: int = 8, panel_size: tuple[int, int] = (200, 260)) -> np.ndarray:
    """A titled row of ``panels`` instants per clip, stacked: ``(H, W, 3)`` uint8 BGR."""
    rows = []
    for clip in clips:
        title = np.full((24, panel_size[0] * panels, 3), BACKGROUND, dtype=np.uint8)
        label = clip.label if isinstance(clip, Interaction) else ""
        people = "A (orange) and B (blue)" if isinstance(clip, Interaction) else "one person"
        view = "A->B to the right" if isinstance(clip, Interaction) else "facing to the right"
        text = f"{clip.name or 'clip'}  {label}  {clip.frames} frames @ {clip.fps:g} fps  {people}; side view, {view}"
        cv2.putText(title, text, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.45, INK, 1, cv2.LINE_AA)
        rows += [title, draw_row(clip, panels, panel_size)]
    return np.concatenate(rows, axis=0)
