"""Background subtraction measured: F1 and speed of every method on sequences with true masks
(the harness of ``vfriend eval background``, :mod:`service.commands.background`).

Two sequences, each with background-only training frames, test frames and true masks:

- ``rendered_shadows``: person A of one synthesised handshake take
  (:func:`pipeline.mocap.synth.synthesize`), rendered by :func:`pipeline.vision.render.render_actor`
  through the default camera (320×240) into the procedural room, with its soft cast shadow on
  the floor, lighting drift and sensor noise. The true mask is the person only (no shadow), so a
  method that calls the shadow foreground loses precision. Training frames: the clean room
  through the same sensor effects, as a clip recorded just before the take.
- ``wallflower_camouflage``: the Wallflower "Camouflage" benchmark (Toyama et al. 1999) from
  ``../shared/data/video/wallflower-camouflage`` with its protocol: train on frames 0–199, run
  on 200–251, score frame 251 against the hand-segmented mask (thresholded at 128).

And one real recording without true masks, ``../shared/data/video/one-by-one-person-detection.mp4``
(people in turn walk in, stand at a table for most of the clip, leave; the camera's automatic
exposure re-balances when dark-clothed people come in), at the pipeline's processing size
(320 wide), scored on what is known about it (:func:`real_video_report`): the foreground on
the frames its SOURCES.md lists as background only, and on frames with a person the recall of
a pseudo-truth (the strong change against the nearest empty frame, its largest blob) and the
foreground outside that person's neighbourhood. Each subtractor is learnt three ways: the
pipeline's automatic background (:func:`~pipeline.vision.background.estimate_background`), the
per-pixel median it replaced, and the first 50 frames.

Printed (one JSON object)::

    {"sequences": {NAME: {METHOD: {"f1", "precision", "recall", "false_positives", "false_negatives", "fps"}}},
     "parameters": {NAME: {...what each sequence ran with...}},
     "real_video": {"one_by_one": {BACKGROUND: {VARIANT: {"empty_fg", "empty_frames_over_1pct",
                                                          "person_recall", "person_fg_outside", "fps"}}},
                    "parameters": {...}},
     "skipped": {NAME: "why"}}          # only when a sequence's data is missing

F1 pools the pixel counts of every scored frame (frames where the person is visible). ``fps``
is frames through :meth:`~pipeline.vision.background.BackgroundSubtractor.apply` (mask clean-up
included, learning excluded) per second of wall time on the machine it runs on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from ..mocap.synth import synthesize
from ..vision import video as video_io
from ..vision.background import METHODS, auto_background_step, estimate_background, fit_exposure, make_subtractor
from ..vision.camera import Camera
from ..vision.render import render_actor
from ..vision.scene import apply_sensor_effects

RENDER_SEED = 0
RENDER_SIZE = (320, 240)
RENDER_FPS = 30.0
RENDER_TRAIN_FRAMES = 40


@dataclass
class Sequence:
    """Frames to learn from and to label, with the truth.

    Attributes
    ----------
    name : the sequence's name in the report.
    background : ``(N, H, W, 3)`` uint8 BGR frames with no foreground (training).
    frames : ``(T, H, W, 3)`` uint8 BGR frames run through each method in order.
    truth : frame index in ``frames`` → ``(H, W)`` bool true foreground, for the scored frames.
    parameters : what the sequence was made with (reported).
    """

    name: str
    background: np.ndarray
    frames: np.ndarray
    truth: dict[int, np.ndarray]
    parameters: dict = field(default_factory=dict)


def wallflower_sequence(folder: Path) -> Sequence:
    """The Wallflower Camouflage protocol: train 0–199, run 200–251, score 251."""
    frames = np.stack(list(video_io.read_image_sequence(Path(folder) / "input", max_frames=252)))
    if len(frames) < 252:
        raise InputError(Path(folder) / "input", f"expected at least 252 frames (b00000-b00251), found {len(frames)}")
    truth_path = Path(folder) / "groundtruth" / "hand_segmented_00251.png"
    truth = cv2.imread(str(truth_path), cv2.IMREAD_GRAYSCALE)
    if truth is None:
        raise InputError(truth_path, "missing or not an image (the ground-truth mask of frame 251)")
    if truth.shape != frames.shape[1:3]:
        raise InputError(truth_path, f"mask is {truth.shape[1]}x{truth.shape[0]}, frames are {frames.shape[2]}x{frames.shape[1]}")
    return Sequence(
        name="wallflower_camouflage",
        background=frames[:200],
        frames=frames[200:252],
        truth={51: truth >= 128},
        parameters={"source": str(folder), "size": [frames.shape[2], frames.shape[1]],
                    "train_frames": "0-199", "run_frames": "200-251", "scored_frames": [251], "truth_threshold": 128},
    )


def rendered_shadows_sequence(seed: int = RENDER_SEED, size: tuple[int, int] = RENDER_SIZE,
                              train_frames: int = RENDER_TRAIN_FRAMES) -> Sequence:
    """Person A of a synthesised handshake, rendered with a soft cast shadow (true mask: no shadow)."""
    take = synthesize("handshake", takes=1, seed=seed)[0]
    camera = Camera.default(*size)
    clip = render_actor(take.a, camera, seed=seed, shadow=True, fps=RENDER_FPS)
    # The empty room as a clip recorded just before the take: same sensor, its own noise.
    rng = np.random.default_rng(seed + 1)
    background = np.stack([
        apply_sensor_effects(clip.background, (k - train_frames) / clip.fps, rng) for k in range(train_frames)
    ])
    visible = np.flatnonzero(clip.masks.any(axis=(1, 2)))
    return Sequence(
        name="rendered_shadows",
        background=background,
        frames=clip.frames,
        truth={int(i): clip.masks[i] for i in visible},
        parameters={"motion": f"synthesize('handshake', takes=1, seed={seed})[0].a", "camera": "Camera.default",
                    "size": list(size), "fps": clip.fps, "train_frames": train_frames, "run_frames": len(clip.frames),
                    "scored_frames": len(visible), "shadow": True, "render_seed": seed},
    )


def evaluate(sequence: Sequence, methods=tuple(METHODS)) -> dict[str, dict[str, float]]:
    """Fit each method on the sequence's background, run it over its frames, score and time it.

    Returns ``{method: {"f1", "precision", "recall", "false_positives", "false_negatives",
    "fps"}}``; F1 pools the pixel counts of all scored frames (the two counts are pixels, summed
    over them).
    """
    report = {}
    for method in methods:
        subtractor = make_subtractor(method).fit(sequence.background)
        hits = predicted = true = 0
        elapsed = 0.0
        for i, frame in enumerate(sequence.frames):
            start = time.perf_counter()
            mask = subtractor.apply(frame)
            elapsed += time.perf_counter() - start
            if i in sequence.truth:
                truth = sequence.truth[i]
                hits += np.count_nonzero(mask & truth)
                predicted += np.count_nonzero(mask)
                true += np.count_nonzero(truth)
        report[method] = {
            "f1": round(float(2 * hits / (predicted + true)), 5) if predicted + true else 0.0,
            "precision": round(float(hits / predicted), 5) if predicted else 0.0,
            "recall": round(float(hits / true), 5) if true else 0.0,
            "false_positives": int(predicted - hits),
            "false_negatives": int(true - hits),
            "fps": round(len(sequence.frames) / elapsed, 1),
        }
    return report


#: The frames of one-by-one-person-detection.mp4 with only the background (its SOURCES.md).
ONE_BY_ONE_EMPTY = ((0, 60), (203, 227), (452, 501), (702, 744), (874, 920), (1206, 1234), (1366, 1393))
#: Frames within this many of an empty stretch are left out of the person frames (people entering, leaving).
ONE_BY_ONE_MARGIN = 5
#: Grey levels of change (after matching exposure) that make the pseudo-truth's person core.
PSEUDO_TRUTH_LEVEL = 40
#: Pixels around the core still counted as the person's neighbourhood (not false foreground).
PSEUDO_TRUTH_MARGIN = 10
REAL_VIDEO_VARIANTS = {
    "horprasert": ("horprasert", {}),
    "horprasert_no_exposure_or_noise": ("horprasert", {"compensate_exposure": False, "adapt_noise": False}),
    "mog2": ("mog2", {}),
}


def _pseudo_truth(frames: np.ndarray, empty: np.ndarray, person: np.ndarray, step: int) -> dict[int, tuple]:
    """Frame → (person core, neighbourhood), ``(H, W)`` bool each: the largest blob of strong
    change against the nearest empty frame, its exposure matched."""
    empties = np.flatnonzero(empty)
    grid = np.arange(0, frames.shape[1] * frames.shape[2], 7)
    truth = {}
    for i in np.flatnonzero(person)[::step]:
        near = frames[empties[np.argmin(np.abs(empties - i))]].astype(np.float32)
        frame = frames[i].astype(np.float32)
        m = fit_exposure(frame.reshape(-1, 3)[grid].T, near.reshape(-1, 3)[grid].T)
        change = np.abs(frame - (near * m.gain.astype(np.float32) + m.offset.astype(np.float32))).max(axis=2)
        core = cv2.morphologyEx((change > PSEUDO_TRUTH_LEVEL).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        count, labels, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=8)
        if count > 1 and stats[1:, cv2.CC_STAT_AREA].max() >= 300:
            blob = labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
            around = cv2.dilate(blob.astype(np.uint8), np.ones((2 * PSEUDO_TRUTH_MARGIN + 1,) * 2, np.uint8)).astype(bool)
            truth[int(i)] = (blob, around)
    return truth


def real_video_report(path: Path, frame_step: int = 2) -> tuple[dict, dict]:
    """``({background: {variant: scores}}, parameters)`` on one-by-one-person-detection.mp4 (see
    the module docstring); every ``frame_step``-th frame is run, in order."""
    info = video_io.probe(path)
    size = video_io.processing_size(info.width, info.height, 320)
    frames = np.stack(list(video_io.read_frames(path, size=size, strict=False)))
    empty = np.zeros(len(frames), bool)
    for first, last in ONE_BY_ONE_EMPTY:
        empty[first:last + 1] = True
    person = np.convolve(empty, np.ones(2 * ONE_BY_ONE_MARGIN + 1), "same") == 0
    truth = _pseudo_truth(frames, empty, person, step=3 * frame_step)

    sampled = frames[::auto_background_step(len(frames))]
    median = np.median(sampled, axis=0).astype(np.float32)  # the automatic background before estimate_background
    far = np.abs(sampled.astype(np.float32) - median).max(axis=-1, keepdims=True) > 25
    backgrounds = {
        "automatic": estimate_background(sampled).training,
        "median": np.where(far, median, sampled).astype(np.uint8),
        "first_50_frames": frames[:50],
    }
    report = {}
    for name, training in backgrounds.items():
        report[name] = {}
        for variant, (method, params) in REAL_VIDEO_VARIANTS.items():
            subtractor = make_subtractor(method, **params).fit(training)
            empty_fg, recall, outside = [], [], []
            elapsed = 0.0
            run = range(0, len(frames), frame_step)
            for i in run:
                start = time.perf_counter()
                mask = subtractor.apply(frames[i])
                elapsed += time.perf_counter() - start
                if empty[i]:
                    empty_fg.append(mask.mean())
                if i in truth:
                    core, around = truth[i]
                    recall.append(np.count_nonzero(mask & core) / np.count_nonzero(core))
                    outside.append(np.mean(mask & ~around))
            report[name][variant] = {
                "empty_fg": round(float(np.mean(empty_fg)), 4),
                "empty_frames_over_1pct": round(float(np.mean(np.array(empty_fg) > 0.01)), 3),
                "person_recall": round(float(np.mean(recall)), 3),
                "person_fg_outside": round(float(np.mean(outside)), 4),
                "fps": round(len(run) / elapsed, 1),
            }
    parameters = {"source": str(path), "size": list(size), "frames": len(frames), "frame_step": frame_step,
                  "empty_frames": [list(r) for r in ONE_BY_ONE_EMPTY], "person_frames_scored": len(truth),
                  "automatic_samples": len(sampled), "pseudo_truth": {"change_level": PSEUDO_TRUTH_LEVEL,
                                                                      "margin_px": PSEUDO_TRUTH_MARGIN}}
    return report, parameters
