"""Tracking measured on real people: clips labelled with which way the person faces.

The harness of ``vfriend eval real``. The clips are named as the BII Sneeze-Cough database
names them (Thi et al., "Recognizing flu-like symptoms from videos", BMC Bioinformatics 2014),
``{subject}_{gender}_{action}_{STD|WLK}_{FCE|LFT|RGT}.avi``: the person stands (``STD``) or
walks (``WLK``), facing the camera (``FCE``), turned to their left (``LFT``: they face image
right) or to their right (``RGT``: image left). Nothing else is known about them, so the
measures use only the label and the silhouette:

- ``heading_ok``: the fraction of tracked frames whose facing (the tracked heading, on the
  floor) is within 45° of the label's direction — toward the camera for ``FCE``, along the
  image's +x or −x axis seen on the floor for ``LFT`` / ``RGT``;
- ``hand_follow``: in frames where the silhouette shows a hand raised beside or above the head
  (:func:`raised_hands`), the fraction of raised hands whose nearer tracked wrist, projected
  into the image, lies within ``0.12 ×`` the silhouette's height of it;
- ``tracked``: the fraction of frames with a pose.

Per subject (:func:`evaluate_subject`): the background is the per-pixel median over the
subject's walking clips (the person keeps moving in them; no clip shows the empty hall), the
camera is calibrated (:func:`~pipeline.vision.calibrate.calibrate_video`) on the subject's
walk toward the camera, and every clip is tracked as ``vfriend track`` tracks it
(:func:`~pipeline.stream.offline.track_video`).
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from .. import body_frame, skeleton
from ..errors import InputError
from ..models.bundle import ModelBundle
from ..stream.offline import TrackedSequence, track_video
from ..stream.stages import PipelineOptions
from ..vision import video as video_io
from ..vision.background import largest_blob
from ..vision.calibrate import calibrate_video
from ..vision.camera import Camera
from ..vision.video_background import fit_background

#: ``S001_M_WAVE_STD_FCE.avi``: subject, gender, action, standing or walking, facing.
CLIP_NAME = re.compile(r"^(S\d{3})_([MF])_([A-Z]{4})_(STD|WLK)_(FCE|LFT|RGT)$")
#: A tracked facing within this of the label's direction counts as right, radians.
HEADING_TOLERANCE = np.radians(45.0)
#: A tracked wrist within this fraction of the silhouette's height of a raised hand follows it.
HAND_TOLERANCE = 0.12
#: Frames sampled from each walking clip for the subject's median background.
BACKGROUND_SAMPLES_PER_CLIP = 20
#: Silhouette geometry of :func:`raised_hands`, in fractions of the silhouette's height: the band
#: above the shoulders, where the torso's axis is measured, and how far beside that axis a pixel
#: must lie to be an arm rather than the head.
SHOULDER_BAND = 0.13
TORSO_BAND = (0.3, 0.5)
ARM_OFFSET = 0.09


@dataclass(frozen=True)
class ClipLabel:
    """What a clip's name says: ``subject`` (``S001``), ``action`` (``WAVE``), ``walking``
    (``WLK``) and ``facing`` (``FCE``, ``LFT`` or ``RGT``)."""

    name: str
    subject: str
    action: str
    walking: bool
    facing: str

    @classmethod
    def parse(cls, path: str | Path) -> "ClipLabel":
        name = Path(path).stem
        match = CLIP_NAME.match(name)
        if match is None:
            raise InputError(path, "is not named as a BII Sneeze-Cough clip (e.g. S001_M_WAVE_STD_FCE.avi)")
        subject, _, action, locomotion, facing = match.groups()
        return cls(name, subject, action, locomotion == "WLK", facing)


def find_clips(folder: str | Path, subjects: list[str] | None = None) -> dict[str, list[Path]]:
    """``{subject: [clip paths, sorted]}`` of the labelled clips in ``folder`` (other files are
    ignored; horizontally flipped ``_HF`` copies do not match the pattern)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "is not a folder of clips")
    clips: dict[str, list[Path]] = {}
    for path in sorted(folder.iterdir()):
        if path.is_file() and CLIP_NAME.match(path.stem):
            clips.setdefault(ClipLabel.parse(path).subject, []).append(path)
    if subjects is not None:
        missing = sorted(set(subjects) - set(clips))
        if missing:
            raise InputError("--subjects", f"no clips of {', '.join(missing)} in {folder}")
        clips = {s: clips[s] for s in subjects}
    if not clips:
        raise InputError(folder, "holds no clips named as BII Sneeze-Cough clips (S001_M_WAVE_STD_FCE.avi, ...)")
    return clips


def median_background(clips: list[Path], samples_per_clip: int = BACKGROUND_SAMPLES_PER_CLIP) -> np.ndarray:
    """The per-pixel median ``(H, W, 3)`` uint8 of frames sampled evenly from ``clips`` (videos
    of one static camera in which the person keeps moving)."""
    frames = []
    for clip in clips:
        info = video_io.probe(clip)
        step = max(1, info.frames // samples_per_clip)
        frames += [f for i, f in enumerate(video_io.read_frames(clip, strict=False)) if i % step == 0]
    if len(frames) < 3:
        raise InputError(clips[0] if clips else "clips", f"needs at least 3 frames for a median background, got {len(frames)}")
    return np.median(np.stack(frames), axis=0).astype(np.uint8)


def label_heading(label: ClipLabel, camera: Camera, root: np.ndarray) -> np.ndarray:
    """The heading (radians about +y, 0 faces +x) the label says, for a person at floor
    positions ``root`` ``(T, 2)``: toward the camera (``FCE``) or along the image's +x
    (``LFT``) / −x (``RGT``) axis seen on the floor. Returns ``(T,)``."""
    if label.facing == "FCE":
        towards = camera.position[[0, 2]] - np.asarray(root, float)
    else:
        image_right = camera.rotation[0, [0, 2]]
        towards = np.broadcast_to(image_right if label.facing == "LFT" else -image_right, np.shape(root))
    return body_frame.floor_heading(towards)


def heading_errors(tracked: TrackedSequence, label: ClipLabel) -> np.ndarray:
    """``(T_tracked,)`` absolute angle, radians, between the tracked facing and the label's, on
    the tracked frames."""
    ok = tracked.tracked
    expected = label_heading(label, tracked.camera, tracked.roots[ok])
    return np.abs(body_frame.wrap_angle(tracked.headings[ok] - expected))


def raised_hands(silhouette: np.ndarray) -> tuple[np.ndarray, float]:
    """Hands the silhouette shows raised beside or above the head, and the silhouette's height.

    On the person's blob (``H`` rows tall): the torso's axis is the median column of the rows
    :data:`TORSO_BAND` of the way down; an arm raised to the head shows as pixels in the top
    :data:`SHOULDER_BAND` of the blob more than :data:`ARM_OFFSET` ``× H`` beside that axis.
    On each side of the axis with such pixels, the raised hand is the topmost of them (the
    fingertips of a wave, the hands of arms stretched up).

    Returns ``(hands (k, 2) float pixels (x, y), k in 0..2, height in pixels)``.
    """
    person = largest_blob(silhouette)
    rows = np.flatnonzero(person.any(axis=1))
    if len(rows) == 0:
        return np.empty((0, 2)), 0.0
    top, bottom = rows[0], rows[-1]
    height = float(bottom - top + 1)
    torso = person[int(top + TORSO_BAND[0] * height):int(top + TORSO_BAND[1] * height) + 1]
    ys, xs = np.nonzero(torso)
    if len(xs) == 0:
        return np.empty((0, 2)), height
    axis = float(np.median(xs))
    ys, xs = np.nonzero(person[top:int(top + SHOULDER_BAND * height) + 1])
    hands = []
    for side in (-1, 1):
        beside = side * (xs - axis) > ARM_OFFSET * height
        if beside.any():
            first = np.argmin(np.where(beside, ys, np.iinfo(ys.dtype).max))
            hands.append((float(xs[first]), float(ys[first] + top)))
    return np.array(hands, float).reshape(-1, 2), height


def hand_distances(pose: np.ndarray, camera: Camera, hands: np.ndarray) -> np.ndarray:
    """``(k,)`` pixel distance from each raised hand ``(k, 2)`` to the nearer of the pose's two
    wrists projected through ``camera``."""
    wrists = pose[[skeleton.JOINTS.index("left_wrist"), skeleton.JOINTS.index("right_wrist")]]
    uv, _ = camera.project(wrists)
    return np.linalg.norm(hands[:, None, :] - uv[None, :, :], axis=-1).min(axis=1)


def score_clip(tracked: TrackedSequence, silhouettes: list[np.ndarray], label: ClipLabel) -> dict:
    """The clip's measures (see the module docstring) from its track and its silhouettes (at the
    size of ``tracked.camera``). Returns ``{"frames", "tracked", "heading_ok", "raised_frames",
    "raised_hands", "hand_follow"?}``, plus the counts the totals pool."""
    ok = tracked.tracked
    errors = heading_errors(tracked, label)
    raised_frames = followed = raised = 0
    for i, silhouette in enumerate(silhouettes):
        hands, height = raised_hands(silhouette)
        if len(hands) == 0:
            continue
        raised_frames += 1
        raised += len(hands)
        if ok[i]:
            followed += int(np.count_nonzero(hand_distances(tracked.poses[i], tracked.camera, hands) <= HAND_TOLERANCE * height))
    report = {
        "frames": tracked.frames,
        "tracked": round(float(ok.mean()), 3) if tracked.frames else 0.0,
        "heading_ok": round(float(np.mean(errors <= HEADING_TOLERANCE)), 3) if len(errors) else None,
        "raised_frames": raised_frames,
        "counts": {"tracked": int(ok.sum()), "heading_ok": int(np.count_nonzero(errors <= HEADING_TOLERANCE)),
                   "raised_hands": raised, "followed": followed},
    }
    if raised:
        report["hand_follow"] = round(followed / raised, 3)
    return report


def evaluate_subject(clips: list[Path], bundle: ModelBundle, options: PipelineOptions | None = None,
                     work_dir: str | Path | None = None) -> dict:
    """Background, camera and every clip of one subject: ``{"camera": {...}, "clips": {NAME: scores}}``.

    ``clips``: one subject's labelled clips, with at least one walking clip (for the
    background) and its walk toward the camera (``WAVE_WLK_FCE``, else any ``WLK_FCE``; for the
    calibration). ``work_dir`` keeps ``{subject}-background.png`` (default: a temporary folder).
    """
    labels = {clip: ClipLabel.parse(clip) for clip in clips}
    walking = [clip for clip, label in labels.items() if label.walking]
    towards = sorted((c for c, l in labels.items() if l.walking and l.facing == "FCE"), key=lambda c: labels[c].action != "WAVE")
    subject = next(iter(labels.values())).subject
    if not walking or not towards:
        raise InputError(subject, "needs walking clips, one of them toward the camera (…_WLK_FCE), for the background and the camera")
    options = options or PipelineOptions()
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(work_dir) if work_dir is not None else Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        background = folder / f"{subject}-background.png"
        cv2.imwrite(str(background), median_background(walking))
        camera, calibration = calibrate_video(towards[0], background_image=background, process_width=options.process_width)
        options = replace(options, background_image=str(background))
        scores = {}
        for clip, label in labels.items():
            tracked = track_video(clip, bundle, options, camera=camera)
            info = video_io.probe(clip)
            size = video_io.processing_size(info.width, info.height, options.process_width)
            subtractor = fit_background(clip, size, background_image=background)
            silhouettes = [subtractor.apply(f) for f in video_io.read_frames(clip, size=size, strict=False)]
            # Scored at the silhouettes' size: the track's camera rescaled to it.
            scores[label.name] = score_clip(replace(tracked, camera=tracked.camera.scaled(*size)), silhouettes, label)
    return {"camera": {"calibrated_on": towards[0].name, "height_m": calibration["height_m"],
                       "pitch_deg": calibration["pitch_deg"], "fov_deg": calibration["fov_deg"]}, "clips": scores}


def summarise(clips: dict[str, dict]) -> dict:
    """The totals over clips, pooled over frames and hands: ``{"heading_ok", "hand_follow",
    "tracked", "raised_frames", "by_type": {"STD_FCE": {"heading_ok", ...}, ...}}``."""
    def pooled(items) -> dict:
        counts = [c["counts"] for c in items]
        frames = sum(c["frames"] for c in items)
        tracked, ok = sum(c["tracked"] for c in counts), sum(c["heading_ok"] for c in counts)
        hands, followed = sum(c["raised_hands"] for c in counts), sum(c["followed"] for c in counts)
        return {"heading_ok": round(ok / tracked, 3) if tracked else None,
                "hand_follow": round(followed / hands, 3) if hands else None,
                "tracked": round(tracked / frames, 3) if frames else None,
                "raised_frames": sum(c["raised_frames"] for c in items)}
    by_type: dict[str, list[dict]] = {}
    for name, scores in clips.items():
        label = ClipLabel.parse(name)
        by_type.setdefault(f"{'WLK' if label.walking else 'STD'}_{label.facing}", []).append(scores)
    return {**pooled(list(clips.values())), "by_type": {kind: pooled(items) for kind, items in sorted(by_type.items())}}


def evaluate_real(folder: str | Path, bundle: ModelBundle, subjects: list[str] | None = None,
                  options: PipelineOptions | None = None, work_dir: str | Path | None = None) -> dict:
    """Every subject's clips in ``folder`` (:func:`evaluate_subject`), with the totals.

    Returns ``{"heading_ok", "hand_follow", "tracked", "raised_frames", "by_type", "clips":
    {NAME: {"frames", "tracked", "heading_ok", "raised_frames", "hand_follow"?}}, "subjects":
    {SUBJECT: {"camera": ...}}}``.
    """
    clips, subjects_report = {}, {}
    for subject, paths in find_clips(folder, subjects).items():
        result = evaluate_subject(paths, bundle, options, work_dir)
        clips.update(result["clips"])
        subjects_report[subject] = {"camera": result["camera"]}
    summary = summarise(clips)
    for scores in clips.values():
        scores.pop("counts")
    return {**summary, "clips": clips, "subjects": subjects_report}
