"""``vfriend eval background``: F1 and speed of every background subtraction method.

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

Printed (one JSON object)::

    {"sequences": {NAME: {METHOD: {"f1", "precision", "recall", "fps"}}},
     "parameters": {NAME: {...what each sequence ran with...}},
     "skipped": {NAME: "why"}}          # only when a sequence's data is missing

F1 pools the pixel counts of every scored frame (frames where the person is visible). ``fps``
is frames through :meth:`~pipeline.vision.background.BackgroundSubtractor.apply` (mask clean-up
included, learning excluded) per second of wall time on the machine it runs on.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import InputError
from pipeline.vision.background import METHODS, make_subtractor

#: The real data folder: $VFRIEND_SHARED_DATA, else ../shared/data beside the checkout.
SHARED_DATA = Path(os.environ.get("VFRIEND_SHARED_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"))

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
    from pipeline.vision.video import read_image_sequence

    frames = np.stack(list(read_image_sequence(Path(folder) / "input", max_frames=252)))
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
    from pipeline.mocap.synth import synthesize
    from pipeline.vision.camera import Camera
    from pipeline.vision.render import render_actor
    from pipeline.vision.scene import apply_sensor_effects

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

    Returns ``{method: {"f1", "precision", "recall", "fps"}}``; F1 pools the pixel counts of
    all scored frames.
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
            "f1": round(float(2 * hits / (predicted + true)), 4) if predicted + true else 0.0,
            "precision": round(float(hits / predicted), 4) if predicted else 0.0,
            "recall": round(float(hits / true), 4) if true else 0.0,
            "fps": round(len(sequence.frames) / elapsed, 1),
        }
    return report


def eval_background(args) -> int:
    """Print the JSON report of every method on every sequence whose data is available."""
    results, parameters, skipped = {}, {}, {}
    wallflower = SHARED_DATA / "video" / "wallflower-camouflage"
    makers = [("rendered_shadows", rendered_shadows_sequence)]
    if wallflower.is_dir():
        makers.append(("wallflower_camouflage", lambda: wallflower_sequence(wallflower)))
    else:
        skipped["wallflower_camouflage"] = f"data folder {wallflower} not found (set VFRIEND_SHARED_DATA)"
    for name, make in makers:
        sequence = make()
        results[name] = evaluate(sequence)
        parameters[name] = sequence.parameters
    report = {"sequences": results, "parameters": parameters}
    if skipped:
        report["skipped"] = skipped
    print(json.dumps(report, indent=2))
    return 0
