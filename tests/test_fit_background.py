"""pipeline.vision.video_background.fit_background on small synthetic videos: the automatic background of a
clip in which people stand in one place for most of the time, the first-N-frames background
under a camera that re-balances its exposure later, and bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.evaluation.masks import mask_scores
from pipeline.vision.background import HorprasertSubtractor
from pipeline.vision.video import VideoWriter
from pipeline.vision.video_background import fit_background

WIDTH, HEIGHT = 160, 120
FRAMES = 60
EMPTY = [*range(0, 8), *range(30, 35), *range(54, 60)]  # 19 of 60 frames: three empty stretches
#: Three people in turn stand at the same spot, two of them in dark clothes (BGR, frames in view).
PEOPLE = [((40, 40, 50), range(8, 30)), ((30, 38, 30), range(35, 46)), ((150, 80, 170), range(46, 54))]


def _room() -> np.ndarray:
    """A static textured room, (H, W, 3) float in 50-220."""
    rng = np.random.default_rng(0)
    coarse = cv2.resize(rng.uniform(70, 200, (6, 8, 3)), (WIDTH, HEIGHT), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.normal(0, 10, (HEIGHT, WIDTH, 3)), (0, 0), 1.5)
    return np.clip(coarse + fine, 50, 220)


def _person(t: int) -> np.ndarray:
    y, x = np.mgrid[:HEIGHT, :WIDTH]
    return ((x - 80 - 2 * np.sin(t)) / 16) ** 2 + ((y - 62) / 38) ** 2 <= 1


def _write_clip(path, exposure_change_from: int | None = None):
    """The clip as an MP4 (lossy, as real input is); returns the person masks (T, H, W) bool.

    ``exposure_change_from``: from this frame on the camera is 10 % brighter in red and 4 %
    darker in blue (an automatic white balance), else ±3 % gain jitter throughout.
    """
    rng = np.random.default_rng(1)
    room = _room()
    masks = np.zeros((FRAMES, HEIGHT, WIDTH), bool)
    with VideoWriter(path, 10.0, (WIDTH, HEIGHT)) as video:
        for t in range(FRAMES):
            image = room.copy()
            for colour, in_view in PEOPLE:
                if t in in_view:
                    masks[t] = _person(t)
                    image[masks[t]] = np.add(colour, rng.normal(0, 3, 3))
            if exposure_change_from is not None and t >= exposure_change_from:
                gain = np.array([0.96, 1.0, 1.10])
            else:
                gain = 1 + rng.uniform(-0.03, 0.03)
            video.write(np.clip(image * gain + rng.normal(0, 2, image.shape), 0, 255).astype(np.uint8))
    return masks


def _decoded(path):
    from pipeline.vision.video import read_frames

    return np.stack(list(read_frames(path)))


def test_automatic_background_has_no_ghost_of_the_standing_people(tmp_path):
    path = tmp_path / "clip.mp4"
    masks = _write_clip(path)
    frames = _decoded(path)
    subtractor = fit_background(path, (WIDTH, HEIGHT))
    for t in EMPTY:
        assert np.mean(subtractor.apply(frames[t])) < 0.01, f"frame {t} is empty"
    for t in (15, 40, 50):
        mask = subtractor.apply(frames[t])
        assert mask_scores(mask, masks[t])["f1"] > 0.85
        _, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8))
        assert stats[1:, cv2.CC_STAT_AREA].max() > 0.8 * masks[t].sum()  # one person-sized blob
    # What it replaces: learnt from the per-pixel median, the people's dark clothes stay in the
    # background, as a ghost in every empty frame.
    median = np.median(frames[::2], axis=0).astype(np.uint8)
    ghosted = HorprasertSubtractor().fit([median, median])
    assert np.mean(ghosted.apply(frames[EMPTY[0]])) > 0.05


def test_first_frames_background_survives_a_white_balance_change(tmp_path):
    path = tmp_path / "clip.mp4"
    _write_clip(path, exposure_change_from=30)
    frames = _decoded(path)
    subtractor = fit_background(path, (WIDTH, HEIGHT), background_frames=8)
    for t in (30, 32, 56, 59):  # empty, after the change
        assert np.mean(subtractor.apply(frames[t])) < 0.01
    plain = HorprasertSubtractor(compensate_exposure=False, adapt_noise=False).fit(frames[:8])
    assert np.mean(plain.apply(frames[56])) > 0.3


def test_background_image_and_errors(tmp_path):
    path = tmp_path / "clip.mp4"
    _write_clip(path)
    image = tmp_path / "room.png"
    cv2.imwrite(str(image), _room().astype(np.uint8))
    subtractor = fit_background(path, (WIDTH, HEIGHT), background_image=str(image))
    assert np.mean(subtractor.apply(_decoded(path)[0])) < 0.02
    (tmp_path / "not-an-image.png").write_text("no")
    with pytest.raises(InputError, match="not an image"):
        fit_background(path, (WIDTH, HEIGHT), background_image=str(tmp_path / "not-an-image.png"))
    single = tmp_path / "single.mp4"
    with VideoWriter(single, 10.0, (WIDTH, HEIGHT)) as video:
        video.write(_room().astype(np.uint8))
    with pytest.raises(InputError, match="at least 2 frames"):
        fit_background(single, (WIDTH, HEIGHT))
