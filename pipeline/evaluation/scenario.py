"""The demo scenario on the built-in synthesiser: a trained model and a rendered held-out take.

Used by ``vfriend demo`` and by ``bench/pipeline.py`` so both run the same thing: four
synthesised takes train the model; a take from other seeds is rendered as a video of person A
(procedural room, soft shadow, sensor noise, mp4 compression), with a second of the empty
room through the same sensor and encoder for the background model, the camera, and the truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..mocap.sources import SYNTH_TAKES, TEST_SEED_OFFSET, TRAIN_SEED
from ..mocap.synth import synthesize
from ..models.bundle import ModelBundle, train_model
from ..motion import Interaction
from ..vision.camera import Camera
from ..vision.render import render_actor
from ..vision.scene import empty_room_frames
from ..vision.video import VideoWriter

#: The scenario's held-out take (its training takes are ``TRAIN_SEED``'s).
TEST_SEED = TRAIN_SEED + TEST_SEED_OFFSET


@dataclass
class Scenario:
    """The files of a rendered scenario in ``folder`` and the take they show."""

    folder: Path
    take: Interaction
    video: Path
    background_clip: Path
    camera: Path
    truth: Path


def train_demo_model(action: str, takes: int = SYNTH_TAKES, seed: int = TRAIN_SEED) -> ModelBundle:
    """The model of ``action`` from ``takes`` synthesised takes."""
    return train_model(synthesize(action, takes=takes, seed=seed), seed=seed, source=f"synth:{action} seed {seed}")


def render_scenario(action: str, folder: str | Path, size: tuple[int, int] = (320, 240), seed: int = TEST_SEED,
                    frames: int | None = None) -> Scenario:
    """Render a held-out take of person A into ``folder``.

    Writes ``input.mp4`` (the video), ``background.mp4`` (the empty room), ``background.png``,
    ``camera.json`` (the default camera for ``size``) and ``truth.npz`` (``a``, ``b``: ``(T, 14, 3)``
    world metres; ``joints``).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    take = synthesize(action, takes=1, seed=seed, frames=frames)[0]
    camera = Camera.default(*size)
    clip = render_actor(take.a.positions, camera, seed=seed, fps=take.fps)
    with VideoWriter(folder / "input.mp4", take.fps, size) as writer:
        for frame in clip.frames:
            writer.write(frame)
    cv2.imwrite(str(folder / "background.png"), clip.background)
    rng = np.random.default_rng(seed)
    with VideoWriter(folder / "background.mp4", take.fps, size) as writer:
        for frame in empty_room_frames(clip.background, take.fps, rng):
            writer.write(frame)
    camera.save(folder / "camera.json")
    np.savez_compressed(folder / "truth.npz", a=take.a.positions, b=take.b.positions, joints=np.array(take.joints))
    return Scenario(folder, take, folder / "input.mp4", folder / "background.mp4", folder / "camera.json", folder / "truth.npz")
