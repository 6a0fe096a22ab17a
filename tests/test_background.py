"""Background subtraction: Horprasert's shadow classes on a synthetic scene, the common interface
of all four methods, input errors, and F1 on the real Wallflower "Camouflage" sequence."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.vision.background import (
    ALPHA_PRIOR,
    BACKGROUND,
    FOREGROUND,
    HIGHLIGHT,
    METHODS,
    NO_CLEANUP,
    SHADOW,
    HorprasertSubtractor,
    MaskCleanup,
    make_subtractor,
    mask_scores,
)

HEIGHT, WIDTH = 96, 128
NOISE = 3.0
SHADOW_GAIN = 0.6  # the cast shadow keeps 60% of the background's brightness, same chromaticity


def _texture(seed: int = 0) -> np.ndarray:
    """A static, textured, mid-brightness background (no dark pixels): (H, W, 3) float."""
    rng = np.random.default_rng(seed)
    coarse = cv2.resize(rng.uniform(70, 200, (6, 8, 3)), (WIDTH, HEIGHT), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.normal(0, 12, (HEIGHT, WIDTH, 3)), (0, 0), 1.0)
    return np.clip(coarse + fine, 50, 230)


def _noisy(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.clip(image + rng.normal(0, NOISE, image.shape), 0, 255).astype(np.uint8)


def _ellipse(cx: float, cy: float, rx: float, ry: float) -> np.ndarray:
    y, x = np.mgrid[:HEIGHT, :WIDTH]
    return ((x - cx) / rx) ** 2 + ((y - cy) / ry) ** 2 <= 1


def _scene(t: int, background: np.ndarray, rng: np.random.Generator):
    """Frame t: a green ellipse moving right, its shadow cast on the floor below-right of it.

    Returns (frame uint8, object mask, shadow mask (shadow pixels not covered by the object)).
    """
    cx = 30 + 6 * t
    obj = _ellipse(cx, 40, 12, 18)
    shadow = _ellipse(cx + 14, 66, 20, 9) & ~obj
    image = background.copy()
    image[shadow] *= SHADOW_GAIN
    image[obj] = (60, 190, 40)  # BGR: green, unlike the background's hues
    return _noisy(image, rng), obj, shadow


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(1)
    background = _texture()
    training = np.stack([_noisy(background, rng) for _ in range(40)])
    tests = [_scene(t, background, rng) for t in range(0, 12, 3)]
    return training, tests


def test_distortions_match_the_definition(scene):
    training, tests = scene
    model = HorprasertSubtractor().fit(training)
    frame = tests[0][0]
    alpha, cd = model.distortions(frame)
    rows, cols = np.random.default_rng(0).integers(0, [HEIGHT, WIDTH], (50, 2)).T
    for r, c in zip(rows, cols):
        colour, mean, std = frame[r, c].astype(float), model.mean_[r, c].astype(float), model.std_[r, c].astype(float)
        # α minimises Σ ((I − α E) / s)² + λ (α − 1)²: a one-parameter least-squares fit.
        design = np.append(mean / std, np.sqrt(ALPHA_PRIOR))[:, None]
        best = np.linalg.lstsq(design, np.append(colour / std, np.sqrt(ALPHA_PRIOR)), rcond=None)[0][0]
        assert alpha[r, c] == pytest.approx(best, rel=1e-4)
        plain = np.linalg.lstsq((mean / std)[:, None], colour / std, rcond=None)[0][0]
        assert alpha[r, c] == pytest.approx(plain, rel=2e-3)  # the prior is negligible here
        assert cd[r, c] == pytest.approx(np.linalg.norm((colour - best * mean) / std), rel=1e-3, abs=1e-3)


def test_thresholds_follow_the_detection_rate(scene):
    training, _ = scene
    model = HorprasertSubtractor(detection_rate=0.99).fit(training)
    assert model.tau_alpha1_ < 0 < model.tau_alpha2_ and model.tau_cd_ > 0
    strict = HorprasertSubtractor(detection_rate=0.999).fit(training)
    assert strict.tau_cd_ > model.tau_cd_ and strict.tau_alpha2_ > model.tau_alpha2_
    # On a fresh background frame about (1 − r) of the pixels leave the background class.
    fresh = _noisy(_texture(), np.random.default_rng(99))
    labels = model.classify(fresh)
    assert 0.002 < np.mean(labels != BACKGROUND) < 0.05
    assert np.mean(strict.classify(fresh) == FOREGROUND) < 0.005


def test_horprasert_labels_the_cast_shadow_shadow(scene):
    training, tests = scene
    model = HorprasertSubtractor().fit(training)
    for frame, obj, shadow in tests:
        labels = model.classify(frame)
        assert labels.shape == (HEIGHT, WIDTH) and labels.dtype == np.uint8
        assert np.mean(labels[shadow] == SHADOW) > 0.95
        assert np.mean(labels[shadow] == FOREGROUND) < 0.02
        assert np.mean(labels[obj] == FOREGROUND) > 0.95
        assert mask_scores(model.apply(frame), obj)["f1"] > 0.9


def test_highlight_and_too_dark_pixels(scene):
    training, _ = scene
    model = HorprasertSubtractor(min_shadow_brightness=0.4).fit(training)
    background = _texture()
    rng = np.random.default_rng(5)
    brighter = model.classify(_noisy(background * 1.2, rng))
    assert np.mean(brighter == HIGHLIGHT) > 0.9
    # Same chromaticity but at 25% brightness: darker than any shadow, so foreground.
    darker = model.classify(_noisy(background * 0.25, rng))
    assert np.mean(darker == FOREGROUND) > 0.95


def test_constant_background_has_zero_spread_and_no_false_foreground():
    background = np.full((HEIGHT, WIDTH, 3), (90, 120, 150), np.uint8)
    background[:, : WIDTH // 2] = 0  # black pixels: E = 0 as well
    model = HorprasertSubtractor().fit([background] * 5)
    assert np.all(model.std_ >= model.min_std)
    assert np.isfinite(model.tau_cd_) and np.isfinite(model.tau_alpha1_)
    assert not model.raw_mask(background).any()
    nudged = (background.astype(int) + 1).astype(np.uint8)
    assert not model.apply(nudged).any()
    obj = _ellipse(90, 50, 10, 10)
    frame = background.copy()
    frame[obj] = (200, 40, 40)
    assert mask_scores(model.apply(frame), obj)["f1"] > 0.95


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_through_the_interface(scene, method):
    training, tests = scene
    subtractor = make_subtractor(method)
    assert subtractor.fit(iter(training)) is subtractor  # any iterable of frames
    frame, obj, _ = tests[1]
    mask = subtractor.apply(frame)
    assert mask.shape == (HEIGHT, WIDTH) and mask.dtype == bool
    assert mask_scores(mask, obj)["recall"] > 0.8  # a saturated green object on a noisy texture
    with pytest.raises(InputError, match="learnt at 128x96"):
        subtractor.apply(frame[:50])


def test_opencv_shadow_value_counts_as_background(scene):
    training, tests = scene
    mog2 = make_subtractor("mog2", cleanup=NO_CLEANUP).fit(training)
    frame, obj, shadow = tests[2]
    raw = mog2._model.apply(frame, learningRate=0)
    assert np.any(raw == 127), "MOG2 marked no shadow at all on the cast shadow"
    mask = mog2.raw_mask(frame)
    assert not np.any(mask[raw == 127])


def test_fit_errors(scene):
    training, _ = scene
    for method in METHODS:
        with pytest.raises(InputError, match="at least"):
            make_subtractor(method).fit([])
        with pytest.raises(InputError, match=r"frames\[1\].*learnt at 128x96"):
            make_subtractor(method).fit([training[0], training[1][:, :100]])
        with pytest.raises(InputError, match="uint8"):
            make_subtractor(method).fit([training[0].astype(np.float32)])
        with pytest.raises(InputError, match="not been fitted"):
            make_subtractor(method).apply(training[0])
    with pytest.raises(InputError, match="at least 2"):
        HorprasertSubtractor().fit(training[:1])


def test_make_subtractor_errors():
    with pytest.raises(InputError, match="unknown background subtraction method 'vibe'"):
        make_subtractor("vibe")
    with pytest.raises(InputError, match="mog2 takes the parameters"):
        make_subtractor("mog2", detection_rate=0.9)
    with pytest.raises(InputError, match="detection_rate"):
        make_subtractor("horprasert", detection_rate=1.5)


def test_mask_cleanup():
    mask = np.zeros((60, 80), bool)
    mask[10:40, 10:40] = True
    mask[20:25, 20:25] = False  # a hole
    mask[50, 70] = True  # speckle
    mask[45:48, 60:63] = True  # a small blob (9 px)
    cleaned = MaskCleanup(open_radius=0, close_radius=0, min_blob_area=20)(mask)
    assert cleaned[22, 22] and not cleaned[50, 70] and not cleaned[46, 61]
    assert cleaned[10:40, 10:40].all() and cleaned.sum() == 900
    kept_hole = MaskCleanup(open_radius=0, close_radius=0, min_blob_area=0, max_hole_area=10)(mask)
    assert not kept_hole[22, 22] and kept_hole[50, 70]
    assert np.array_equal(NO_CLEANUP(mask), mask)
    opened = MaskCleanup(open_radius=1, close_radius=0, min_blob_area=0, max_hole_area=0)(mask)
    assert not opened[50, 70] and opened[30, 30]
    # A mask touching the border is not glued to it by closing, and an open notch is not a hole.
    edge = np.zeros((60, 80), bool)
    edge[0:30, 0:30] = True
    edge[0:10, 12:16] = False
    closed = MaskCleanup(open_radius=0, close_radius=0, min_blob_area=0)(edge)
    assert not closed[0:10, 12:16].any()
    with pytest.raises(InputError, match="open_radius"):
        MaskCleanup(open_radius=-1)


def test_mask_scores():
    truth = np.zeros((4, 4), bool)
    truth[:2] = True
    predicted = np.zeros((4, 4), bool)
    predicted[:1] = True
    predicted[3, 3] = True
    scores = mask_scores(predicted, truth)
    assert scores == pytest.approx({"precision": 4 / 5, "recall": 4 / 8, "f1": 2 * 4 / 13})
    assert mask_scores(np.zeros((4, 4), bool), np.zeros((4, 4), bool))["f1"] == 0.0
    with pytest.raises(InputError, match="mask"):
        mask_scores(predicted, truth[:3])


def test_wallflower_camouflage_f1(shared_data):
    from pipeline.vision.video import read_image_sequence

    folder = shared_data / "video" / "wallflower-camouflage"
    frames = np.stack(list(read_image_sequence(folder / "input", max_frames=252)))
    truth = cv2.imread(str(folder / "groundtruth" / "hand_segmented_00251.png"), cv2.IMREAD_GRAYSCALE) >= 128
    model = HorprasertSubtractor().fit(frames[:200])  # the dataset's protocol: train 0-199
    for frame in frames[200:252]:  # run 200-251
        mask = model.apply(frame)
    scores = mask_scores(mask, truth)  # evaluate 251
    print(f"Wallflower Camouflage, Horprasert at frame 251: {scores}")
    assert scores["f1"] > 0.9  # measured 0.986


def test_eval_scores_every_method_on_a_sequence(scene):
    from service.commands.background import Sequence, evaluate

    training, tests = scene
    frames = np.stack([frame for frame, _, _ in tests])
    truth = {i: obj for i, (_, obj, _) in enumerate(tests) if i != 0}  # frame 0 run but not scored
    report = evaluate(Sequence("synthetic", training, frames, truth))
    assert set(report) == set(METHODS)
    for scores in report.values():
        assert set(scores) == {"f1", "precision", "recall", "fps"} and scores["fps"] > 0
        assert 0 <= scores["f1"] <= 1
    assert report["horprasert"]["f1"] > 0.9


def test_wallflower_sequence_follows_the_protocol(shared_data):
    from service.commands.background import wallflower_sequence

    sequence = wallflower_sequence(shared_data / "video" / "wallflower-camouflage")
    assert sequence.background.shape == (200, 120, 160, 3) and len(sequence.frames) == 52
    assert list(sequence.truth) == [51] and 0.5 < sequence.truth[51].mean() < 0.6  # about 54% foreground


@pytest.mark.slow
def test_eval_background_command(capsys, shared_data):
    import json

    from service.cli import main

    assert main(["eval", "background", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["sequences"]) == {"rendered_shadows", "wallflower_camouflage"}
    for results in report["sequences"].values():
        assert set(results) == set(METHODS)
        assert all(0 <= r["f1"] <= 1 and r["fps"] > 0 for r in results.values())
    rendered = report["sequences"]["rendered_shadows"]
    # Measured 0.999 for Horprasert, MOG2 and KNN (both with shadow detection), 0.86 for GSOC.
    assert rendered["horprasert"]["f1"] > 0.98
    assert rendered["horprasert"]["f1"] > rendered["mog2"]["f1"] - 0.01
    assert report["sequences"]["wallflower_camouflage"]["horprasert"]["f1"] > 0.9


@pytest.mark.slow
def test_shadow_class_is_what_keeps_the_rendered_shadow_out():
    from service.commands.background import rendered_shadows_sequence

    sequence = rendered_shadows_sequence()
    model = HorprasertSubtractor().fit(sequence.background)
    with_shadow, without_shadow = np.zeros(3), np.zeros(3)
    for i, truth in sequence.truth.items():
        labels = model.classify(sequence.frames[i])
        for mask, counts in ((labels == FOREGROUND, with_shadow), (np.isin(labels, (FOREGROUND, SHADOW)), without_shadow)):
            mask = model.cleanup(mask)
            counts += (np.count_nonzero(mask & truth), np.count_nonzero(mask), np.count_nonzero(truth))
    f1 = lambda c: 2 * c[0] / (c[1] + c[2])  # noqa: E731
    print(f"rendered shadows: Horprasert F1 {f1(with_shadow):.4f}, shadow counted as foreground {f1(without_shadow):.4f}")
    assert f1(with_shadow) > 0.98 and f1(without_shadow) < f1(with_shadow) - 0.05
