"""Metrics shared by tests, benchmarks and the ``vfriend eval`` commands.

All positions are metres, ``(T, J, 3)`` unless stated; results in millimetres say so in their
name. Every function works on any joint set.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .. import body_frame, cones, skeleton


def mpjpe(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Mean per-joint position error, metres: the mean Euclidean distance over frames and joints."""
    predicted, truth = np.asarray(predicted, float), np.asarray(truth, float)
    if predicted.shape != truth.shape:
        raise ValueError(f"shapes differ: {predicted.shape} vs {truth.shape}")
    return float(np.linalg.norm(predicted - truth, axis=-1).mean())


def pck(predicted: np.ndarray, truth: np.ndarray, threshold: float = 0.150) -> float:
    """Fraction of joints within ``threshold`` metres of the truth (percentage of correct keypoints)."""
    return float((np.linalg.norm(np.asarray(predicted) - np.asarray(truth), axis=-1) <= threshold).mean())


def bone_length_cv(positions: np.ndarray, edges: tuple[tuple[int, int], ...]) -> float:
    """Largest coefficient of variation (std / mean) over frames of any bone's length.

    ``positions``: ``(T, J, 3)``; ``edges``: ``(parent, child)`` index pairs
    (see :func:`pipeline.skeleton.edges_for`). 0 for a rigid skeleton.
    """
    if not edges:
        return 0.0
    e = np.asarray(edges, dtype=np.intp)
    lengths = np.linalg.norm(positions[:, e[:, 1]] - positions[:, e[:, 0]], axis=-1)  # (T, E)
    mean = lengths.mean(axis=0)
    return float((lengths.std(axis=0) / np.maximum(mean, 1e-9)).max())


def jerk(positions: np.ndarray, fps: float) -> float:
    """Mean magnitude of the third time derivative of joint positions, m/s³ (finite differences)."""
    positions = np.asarray(positions, float)
    if positions.shape[0] < 4:
        return 0.0
    third = np.diff(positions, n=3, axis=0) * fps**3
    return float(np.linalg.norm(third, axis=-1).mean())


def planted_mask(ankle: np.ndarray, floor_height: float, fps: float,
                 height_tolerance: float = 0.02, speed_threshold: float = 0.25) -> np.ndarray:
    """``(T,)`` True where a foot is planted: ankle within ``height_tolerance`` m of its standing
    height ``floor_height`` and moving slower than ``speed_threshold`` m/s horizontally."""
    near_floor = ankle[:, 1] <= floor_height + height_tolerance
    speed = np.zeros(len(ankle))
    speed[1:] = np.linalg.norm(np.diff(ankle[:, [0, 2]], axis=0), axis=-1) * fps
    speed[0] = speed[1] if len(ankle) > 1 else 0.0
    return near_floor & (speed < speed_threshold)


def foot_skating(positions: np.ndarray, fps: float, joints: tuple[str, ...] = skeleton.JOINTS,
                 height_tolerance: float = 0.02) -> dict:
    """Foot skating of a full-body motion: how far planted feet slide.

    A foot counts as planted on frames where its ankle is within ``height_tolerance`` of the
    lowest ankle height of the motion (its standing height). Returns
    ``{"planted_fraction", "slide_mm_per_frame", "max_slide_mm"}``: the horizontal ankle
    displacement between consecutive planted frames (mean and worst, millimetres), where a
    real foot does not move. ``None`` values where the joint set has no ankles.
    """
    if "left_ankle" not in joints or "right_ankle" not in joints:
        return {"planted_fraction": None, "slide_mm_per_frame": None, "max_slide_mm": None}
    slides, planted_total = [], 0
    for name in ("left_ankle", "right_ankle"):
        ankle = positions[:, joints.index(name)]
        floor = float(np.percentile(ankle[:, 1], 5))
        low = ankle[:, 1] <= floor + height_tolerance
        both = low[1:] & low[:-1]
        step = np.linalg.norm(np.diff(ankle[:, [0, 2]], axis=0), axis=-1)
        slides.append(step[both])
        planted_total += int(low.sum())
    slide = np.concatenate(slides)
    return {
        "planted_fraction": planted_total / (2 * len(positions)),
        "slide_mm_per_frame": float(slide.mean() * 1000) if slide.size else 0.0,
        "max_slide_mm": float(slide.max() * 1000) if slide.size else 0.0,
    }


def hand_distance(a: np.ndarray, b: np.ndarray, joints: tuple[str, ...]) -> np.ndarray:
    """``(T,)`` smallest distance between any hand of person ``a`` and any hand of person ``b``, metres.

    Hands are the ``*_wrist`` joints (or ``*_hand`` where a joint set names them so).
    """
    hands = [i for i, n in enumerate(joints) if n.endswith("_wrist") or n.endswith("_hand")]
    if not hands:
        raise ValueError(f"no hand joints among {joints}")
    d = np.linalg.norm(a[:, hands, None, :] - b[:, None, hands, :], axis=-1)
    return d.reshape(len(a), -1).min(axis=1)


def contact_frame(a: np.ndarray, b: np.ndarray, joints: tuple[str, ...]) -> int:
    """Frame of contact: where the hands of the two people come closest."""
    return int(np.argmin(hand_distance(a, b, joints)))


def root_relative_mpjpe(predicted: np.ndarray, truth: np.ndarray, joints: tuple[str, ...]) -> float:
    """*How it moves*: MPJPE (metres) after moving each pose's floor root (:func:`pipeline.body_frame.root_position`,
    ``(x, z)``) to the origin, so where the person stands does not count."""
    predicted, truth = np.asarray(predicted, float), np.asarray(truth, float)
    if predicted.shape != truth.shape:
        raise ValueError(f"shapes differ: {predicted.shape} vs {truth.shape}")

    def centred(x):
        root = body_frame.root_position(x, joints)
        return x - np.stack([root[..., 0], np.zeros(len(x)), root[..., 1]], axis=-1)[:, None, :]

    return mpjpe(centred(predicted), centred(truth))


def placement_error(predicted: np.ndarray, truth: np.ndarray, joints: tuple[str, ...]) -> float:
    """*Where it stands*: mean floor distance (metres) between the two motions' roots, per frame."""
    a, b = body_frame.root_position(np.asarray(predicted, float), joints), body_frame.root_position(np.asarray(truth, float), joints)
    return float(np.linalg.norm(a - b, axis=-1).mean())


def frechet_distance(x: np.ndarray, y: np.ndarray) -> float:
    """Fréchet distance between Gaussians fitted to two samples ``(N, D)`` and ``(M, D)``:
    ``|mu_x - mu_y|^2 + tr(S_x + S_y - 2 (S_x S_y)^(1/2))`` (the FID formula), in the samples'
    units squared. 0 for the same distribution; grows with a shifted mean or a different spread."""
    x, y = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(y, float))
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"feature sizes differ: {x.shape[1]} vs {y.shape[1]}")
    if len(x) < 2 or len(y) < 2:
        raise ValueError(f"need at least 2 samples each, got {len(x)} and {len(y)}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    sx, sy = np.atleast_2d(np.cov(x, rowvar=False)), np.atleast_2d(np.cov(y, rowvar=False))
    root = scipy.linalg.sqrtm(sx @ sy)
    if np.iscomplexobj(root):
        root = root.real  # round-off of a product of PSD matrices
    return float(max(np.sum((mx - my) ** 2) + np.trace(sx + sy - 2.0 * root), 0.0))


def contact_hits(real_contact: np.ndarray, generated_distance: np.ndarray, hit: float = 0.04) -> tuple[int, int]:
    """``(hits, frames)``: of the frames and pairs where the real pair is in contact
    (``real_contact`` ``(T, P)`` bool), how many have the generated contact joint within
    ``hit`` metres of A's contact point (``generated_distance`` ``(T, P)``, absolute value)."""
    real_contact = np.asarray(real_contact, bool)
    close = np.abs(np.asarray(generated_distance, float)) <= hit
    return int(np.sum(close & real_contact)), int(real_contact.sum())


def contact_onset_error(real_contact: np.ndarray, generated_contact: np.ndarray, fps: float) -> float | None:
    """Seconds between the first real and the first generated contact frame (any pair;
    ``(T, P)`` bool each); a generated partner that never touches counts as touching at the end
    of the take. None when the real pair never touches."""
    real_any, generated_any = np.any(real_contact, axis=1), np.any(generated_contact, axis=1)
    if not real_any.any():
        return None
    real_onset = int(np.argmax(real_any))
    generated_onset = int(np.argmax(generated_any)) if generated_any.any() else len(real_any)
    return abs(generated_onset - real_onset) / fps


def penetration_fraction(a: np.ndarray, b: np.ndarray, joints: tuple[str, ...], checked: np.ndarray,
                         stature_a: float, stature_b: float, threshold: float = 0.01) -> float:
    """Fraction of frames where any ``checked`` ``(S, S)`` pair of cones (A's, B's) overlaps by more
    than ``threshold`` metres (:func:`pipeline.cones.deepest_overlap`)."""
    depth, _ = cones.deepest_overlap(np.asarray(a, float), np.asarray(b, float), joints, checked, stature_a, stature_b)
    return float(np.mean(depth > threshold))


def facing_shares(roots: np.ndarray, headings: np.ndarray, camera_position: np.ndarray,
                  within: float = np.pi / 4) -> dict:
    """Which way a tracked person faces, seen from the camera: fractions of the frames with someone.

    ``roots`` ``(T, 2)`` floor positions ``(x, z)`` and ``headings`` ``(T,)`` radians about +y
    (0 faces +x; NaN where no one), ``camera_position`` ``(3,)`` world metres. A frame faces
    ``"away"`` when the person's facing direction is within ``within`` radians of the camera's
    line of sight to them (the back to the camera), ``"camera"`` when it is within ``within``
    of the opposite, else ``"sideways"``; ``"frames"`` counts the frames with someone. The
    shares are None when no frame has someone.
    """
    roots, headings = np.asarray(roots, dtype=float), np.asarray(headings, dtype=float)
    present = np.isfinite(headings) & np.isfinite(roots).all(axis=1)
    sight = roots[present] - np.asarray(camera_position, dtype=float)[[0, 2]]
    off = np.abs(body_frame.wrap_angle(headings[present] - body_frame.floor_heading(sight)))
    n = int(present.sum())
    if n == 0:
        return {"frames": 0, "away": None, "camera": None, "sideways": None}
    away, camera = float(np.mean(off <= within)), float(np.mean(off >= np.pi - within))
    return {"frames": n, "away": round(away, 3), "camera": round(camera, 3), "sideways": round(1.0 - away - camera, 3)}
