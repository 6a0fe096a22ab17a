"""Background subtraction: Horprasert's shadow classes on a synthetic scene, the common interface
of all four methods, input errors, and F1 on the real Wallflower "Camouflage" sequence."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.evaluation.masks import mask_scores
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
    empty_scene,
    estimate_background,
    fit_exposure,
    make_subtractor,
    noise_thresholds,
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
    gain, offset, _ = model.exposure(frame)  # the distortions are of the frame with its exposure map undone
    rows, cols = np.random.default_rng(0).integers(0, [HEIGHT, WIDTH], (50, 2)).T
    for r, c in zip(rows, cols):
        colour, mean, std = (frame[r, c] - offset) / gain, model.mean_[r, c].astype(float), model.std_[r, c].astype(float)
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


def test_thresholds_hold_their_false_alarm_rate_on_new_frames():
    """Spreads learnt from 20 frames are often too small; the threshold allows for that, so
    that a new frame of background noise crosses τ_CD at about the rate 1 − r, where the
    asymptotic sqrt(−ln(1 − r)) lets through more than 1.5 times as many."""
    rng = np.random.default_rng(7)
    background = np.full((HEIGHT, WIDTH, 3), (120.0, 130.0, 110.0))
    model = HorprasertSubtractor(detection_rate=0.99, min_std=0.5).fit(
        np.stack([_noisy(background, rng) for _ in range(20)]))
    assert model.tau_cd_ == pytest.approx(noise_thresholds(0.99, 20)[0])
    new = [model.normalized_distortions(_noisy(background, rng))[1] for _ in range(20)]
    rate = np.mean([np.mean(cd_hat > model.tau_cd_) for cd_hat in new])
    asymptotic = np.mean([np.mean(cd_hat > np.sqrt(-np.log(0.01))) for cd_hat in new])
    assert 0.007 < rate < 0.016 and asymptotic > 1.5 * rate
    tau_cd, tau_alpha = noise_thresholds(0.999, 10**6)
    assert tau_cd == pytest.approx(np.sqrt(-np.log(0.001)), rel=1e-4) and tau_alpha == pytest.approx(3.2905, rel=1e-4)
    assert noise_thresholds(0.999, None) == pytest.approx((tau_cd, tau_alpha), rel=1e-4)


def test_one_clean_image_keeps_the_asymptotic_thresholds():
    """Identical training frames (one background image) measure no spread: the spreads are
    their lower bounds, not small-sample estimates, and a modest change is still found."""
    background = _texture()
    image = np.clip(background, 0, 255).astype(np.uint8)
    model = HorprasertSubtractor().fit([image, image])
    assert (model.tau_cd_, model.tau_alpha2_) == pytest.approx(noise_thresholds(0.999, None))
    patch = _ellipse(64, 48, 20, 20)
    changed = background.copy()
    changed[patch] += (-12.0, 0.0, 12.0)  # a slight colour change, no brighter or darker
    mask = model.apply(_noisy(changed, np.random.default_rng(2)))
    assert mask_scores(mask, patch)["f1"] > 0.9


def test_highlight_and_too_dark_pixels(scene):
    training, _ = scene
    model = HorprasertSubtractor(min_shadow_brightness=0.4).fit(training)
    background = _texture()
    rng = np.random.default_rng(5)
    # A patch of the scene (not the whole frame: that would be the camera's exposure) lit 20%
    # more brightly is a highlight; at 25% of its brightness, same chromaticity, it is darker
    # than any shadow, so foreground. The rest stays background.
    patch = _ellipse(40, 48, 26, 30)
    for gain, label in ((1.2, HIGHLIGHT), (0.25, FOREGROUND)):
        image = background.copy()
        image[patch] *= gain
        labels = model.classify(_noisy(image, rng))
        assert np.mean(labels[patch] == label) > 0.9
        assert np.mean(labels[~patch] == FOREGROUND) < 0.005


def test_exposure_change_with_a_colour_cast_is_not_foreground(scene):
    """The camera re-balances: 15% brighter in red, 3% darker in blue, lifted by 6 levels, with
    an object in view. Undone by the exposure fit; without it most of the frame is foreground."""
    training, tests = scene
    _, obj, _ = tests[1]
    gain, offset = np.array([0.97, 1.07, 1.15]), np.array([6.0, 6.0, 6.0])  # BGR
    rng = np.random.default_rng(7)
    image = _texture() * gain + offset
    image[obj] = (60, 190, 40)
    frame = _noisy(image, rng)
    assert np.any(frame[..., 2] == 255)  # the brightest reds clip
    model = HorprasertSubtractor().fit(training)
    fitted = model.exposure(frame)
    assert fitted.gain == pytest.approx(gain, abs=0.02)
    assert fitted.gain * 128 + fitted.offset == pytest.approx(gain * 128 + offset, abs=1.5)
    mask = model.raw_mask(frame)
    assert np.mean(mask[~obj]) < 0.005
    assert mask_scores(model.apply(frame), obj)["f1"] > 0.95
    plain = HorprasertSubtractor(compensate_exposure=False, adapt_noise=False).fit(training)
    assert np.mean(plain.raw_mask(frame)[~obj]) > 0.5


def test_fit_exposure_ignores_a_foreground_larger_than_the_background():
    """60% of the pixels are one flat colour (a person close to the camera): the map comes
    from the 40% that one map explains, not from the median."""
    rng = np.random.default_rng(3)
    reference = rng.uniform(40, 220, (3, 2000)).astype(np.float32)
    gain, offset = np.array([0.9, 1.05, 1.1]), np.array([12.0, -4.0, 3.0])
    observed = reference * gain[:, None] + offset[:, None] + rng.normal(0, 1.5, reference.shape)
    covered = rng.random(2000) < 0.6
    observed[:, covered] = np.array([[40.0], [35.0], [30.0]])
    fitted = fit_exposure(observed, reference)
    assert fitted.gain == pytest.approx(gain, abs=0.01) and fitted.offset == pytest.approx(offset, abs=1.5)
    assert not fitted.inliers[covered].any() and np.mean(fitted.inliers[~covered]) > 0.95
    # Too few usable pixels (all clipped): the identity, with no inliers.
    clipped = fit_exposure(np.full((3, 100), 255.0), reference[:, :100])
    assert np.array_equal(clipped.gain, np.ones(3)) and not clipped.inliers.any()


def test_noise_scale_follows_the_frames_noise(scene):
    """A frame three times as noisy as the training frames (a compressed video's background
    while someone moves): the thresholds widen with it, so the noise does not become foreground."""
    training, _ = scene
    background = _texture()
    noisy = np.clip(background + np.random.default_rng(11).normal(0, 3 * NOISE, background.shape), 0, 255).astype(np.uint8)
    model = HorprasertSubtractor().fit(training)
    assert model.noise_scale(_noisy(background, np.random.default_rng(12))) < 1.15
    assert 2.0 < model.noise_scale(noisy) < 4.0
    assert np.mean(model.raw_mask(noisy)) < 0.01
    fixed = HorprasertSubtractor(adapt_noise=False).fit(training)
    assert fixed.noise_scale(noisy) == 1.0 and np.mean(fixed.raw_mask(noisy)) > 0.1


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
    assert scores["f1"] > 0.9  # measured 0.983


def test_eval_scores_every_method_on_a_sequence(scene):
    from pipeline.evaluation.background import Sequence, evaluate

    training, tests = scene
    frames = np.stack([frame for frame, _, _ in tests])
    truth = {i: obj for i, (_, obj, _) in enumerate(tests) if i != 0}  # frame 0 run but not scored
    report = evaluate(Sequence("synthetic", training, frames, truth))
    assert set(report) == set(METHODS)
    for scores in report.values():
        assert set(scores) == {"f1", "precision", "recall", "false_positives", "false_negatives", "fps"}
        assert scores["fps"] > 0 and 0 <= scores["f1"] <= 1
        assert scores["false_positives"] >= 0 and scores["false_negatives"] >= 0
        if scores["precision"] == 1:
            assert scores["false_positives"] == 0
    assert report["horprasert"]["f1"] > 0.9


def test_wallflower_sequence_follows_the_protocol(shared_data):
    from pipeline.evaluation.background import wallflower_sequence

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
    # Measured 0.99996 for Horprasert (12 false pixels, 2 missed, over 150 frames), 0.99990
    # for MOG2 (33 / 0) with its shadow detection, 0.9998 for KNN, 0.85 for GSOC.
    assert rendered["horprasert"]["f1"] > 0.999
    assert rendered["horprasert"]["f1"] >= rendered["mog2"]["f1"]
    assert report["sequences"]["wallflower_camouflage"]["horprasert"]["f1"] > 0.9
    # The real recording: no ghost in the empty frames with the automatic background (measured
    # 0.0003 of the frame; the per-pixel median it replaced left 0.03 in every empty frame).
    real = report["real_video"]["one_by_one"]
    assert real["automatic"]["horprasert"]["empty_fg"] < 0.005 < real["median"]["horprasert"]["empty_fg"]
    assert real["automatic"]["horprasert"]["person_fg_outside"] < 0.01
    # Dark clothes before the light wall are not taken for shadow (measured 0.80; 0.73 when
    # anything down to 0.4 of the background's brightness could be shadow).
    assert real["automatic"]["horprasert"]["person_recall"] > 0.77


@pytest.mark.slow
def test_shadow_class_is_what_keeps_the_rendered_shadow_out():
    from pipeline.evaluation.background import rendered_shadows_sequence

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


# --- the empty scene from a clip with people in it ------------------------------------------

EMPTY_FRAMES = [*range(0, 6), *range(28, 32), *range(56, 60)]  # 14 of 60: three short empty stretches
PEOPLE = [((40, 40, 50), range(6, 28)), ((30, 36, 30), range(32, 46)), ((150, 70, 170), range(46, 56))]


def _standing_clip(seed: int = 0):
    """60 frames: three people in turn stand at one spot (77% of the frames; two of them
    in dark clothes, so the per-pixel median there is dark), swaying a little, with the camera
    re-balancing (±5% gain, a colour cast) and noise. Returns (frames, person masks)."""
    rng = np.random.default_rng(seed)
    background = _texture()
    frames, masks = [], []
    for t in range(60):
        image = background.copy()
        mask = np.zeros((HEIGHT, WIDTH), bool)
        for colour, frames_in_view in PEOPLE:
            if t in frames_in_view:
                mask = _ellipse(64 + 2 * np.sin(t), 50, 14, 30)
                image[mask] = colour + rng.normal(0, 4, 3)
        gain = 1 + rng.uniform(-0.05, 0.05) + rng.uniform(-0.02, 0.02, 3)
        frames.append(_noisy(image * gain, rng))
        masks.append(mask)
    return np.stack(frames), np.stack(masks)


def test_estimate_background_finds_the_empty_frames_under_a_standing_person():
    frames, masks = _standing_clip()
    estimate = estimate_background(frames)
    assert np.array_equal(np.flatnonzero(estimate.empty), EMPTY_FRAMES)
    spot = _ellipse(64, 50, 16, 32)
    truth = _texture()
    assert np.abs(estimate.image[spot].astype(float) - truth[spot]).mean() < 6
    assert estimate.from_empty[spot].mean() > 0.95 and estimate.from_empty.mean() < 0.3
    model = HorprasertSubtractor().fit(estimate.training)
    for t in EMPTY_FRAMES:
        assert np.mean(model.apply(frames[t])) < 0.005
    for t in (10, 40, 50):
        assert mask_scores(model.apply(frames[t]), masks[t])["f1"] > 0.9
    # What the estimate avoids: the per-pixel median keeps a dark ghost at the spot.
    median = np.median(frames, axis=0)
    assert np.abs(median[spot] - truth[spot]).mean() > 40


def test_estimate_background_keeps_the_median_when_no_frame_is_empty(monkeypatch):
    """A person is in every frame, walking across and pausing for 8 frames half-way: the
    paused frames are the largest agreeing set, but the room where they paused is seen whole
    in far more frames, so the median is kept there."""
    rng = np.random.default_rng(4)
    background = _texture()
    frames = []
    for t in range(50):
        image = background.copy()
        image[_ellipse(12 + 2 * (min(t, 20) + max(t - 27, 0)), 48, 10, 26)] = (40, 160, 200)
        frames.append(_noisy(image, rng))
    frames = np.stack(frames)
    estimate = estimate_background(frames)
    assert np.array_equal(np.flatnonzero(estimate.empty), range(20, 28))
    error = np.abs(estimate.image.astype(float) - background).max(axis=2)
    assert error.mean() < 3 and np.percentile(error, 99.5) < 15
    # Without the arbitration the paused person would be taken for the room.
    monkeypatch.setattr(empty_scene, "_regions_shown_whole", lambda frames, median, empty, *_: np.ones(median.shape[:2], bool))
    error = np.abs(estimate_background(frames).image.astype(float) - background).max(axis=2)
    assert np.mean(error > 40) > 0.05


def test_estimate_background_input_errors():
    with pytest.raises(InputError, match="at least 2"):
        estimate_background(np.zeros((1, 8, 8, 3), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        estimate_background(np.zeros((3, 8, 8, 3), np.float32))


def test_weak_spurs_beside_the_outline_are_removed(scene):
    training, _ = scene
    model = HorprasertSubtractor(remove_spurs=True).fit(training)
    tau = model.tau_cd_
    alpha = np.ones((HEIGHT, WIDTH), np.float32)
    cd_hat = np.zeros((HEIGHT, WIDTH), np.float32)
    cd_hat[30:60, 40:80] = 10 * tau  # the person: strong evidence
    cd_hat[45, 80] = 1.2 * tau  # noise just over the threshold, sticking out of the right edge
    cd_hat[59, 60] = 1.2 * tau  # a weak pixel on the bottom edge itself: 5 of 8 neighbours foreground
    cd_hat[29, 50] = 2.0 * tau  # a strong pixel sticking out: not a weak detection
    cd_hat[40, 39] = 1.2 * tau  # weak by ĈD, but much darker than a shadow: foreground by α
    alpha[40, 39] = 0.2
    kept = model._supported_foreground(alpha, cd_hat, 1.0)
    assert not kept[45, 80]
    assert kept[59, 60] and kept[29, 50] and kept[40, 39] and kept[30:60, 40:80].all()
    plain = HorprasertSubtractor(remove_spurs=False).fit(training)._supported_foreground(alpha, cd_hat, 1.0)
    assert plain[45, 80] and np.count_nonzero(plain & ~kept) == 1
    # Within a cast shadow (darker neighbours, same colour) noise sticks out the same way and goes.
    shaded = alpha.copy()
    shaded[40:50, 81:90] = 0.6
    assert not model._supported_foreground(shaded, cd_hat, 1.0)[45, 80]
    # The noise scale k widens "weak" with the threshold.
    cd_hat[45, 80] = 2.0 * tau
    assert model._supported_foreground(alpha, cd_hat, 1.0)[45, 80]
    assert not model._supported_foreground(alpha, cd_hat, 1.8)[45, 80]  # 1.8 τ < ĈD < 1.8 sqrt(2) τ


def test_holes_that_look_like_background_noise_stay_open(scene):
    training, _ = scene
    model = HorprasertSubtractor(test_holes=True).fit(training)
    rng = np.random.default_rng(3)
    mask = np.zeros((HEIGHT, WIDTH), bool)
    for x in (10, 50, 90):  # three rings, each around a 10x10 hole
        mask[20:44, x:x + 24] = True
        mask[27:37, x + 7:x + 17] = False
    # The distortions of a new frame of the background: noise, as the holes will see it.
    alpha_hat, cd_hat = model.normalized_distortions(_noisy(_texture(), rng))
    cd_hat[27:37, 57:67] = 0.02  # far quieter than the background ever was: a still, camouflaged surface
    cd_hat[27:37, 97:107] = 0.8 * model.tau_cd_  # weak everywhere, but too strong for noise together
    alpha = (1.0 + alpha_hat * model.alpha_rms_).astype(np.float32)
    judge = model._background_holes(alpha, cd_hat, 1.0)
    cleaned = MaskCleanup()(mask, judge)
    assert not cleaned[27:37, 17:27].any()
    assert cleaned[27:37, 57:67].all() and cleaned[27:37, 97:107].all()
    assert MaskCleanup()(mask)[27:37, 17:27].all()  # without a judge every hole is filled
    # A hole smaller than the smallest blob kept (20 px) is filled, however background-like.
    pinhole = mask.copy()
    pinhole[27:37, 17:27] = True
    pinhole[30:34, 20:24] = False  # 16 px
    assert MaskCleanup(min_blob_area=20)(pinhole, judge)[30:34, 20:24].all()
    assert not MaskCleanup(min_blob_area=16)(pinhole, judge)[30:34, 20:24].any()
    # With the frame twice as noisy (k = 2), the strong hole's ĈD/k is noise-like again.
    louder = cd_hat.copy()
    louder[27:37, 97:107] = np.sqrt(rng.exponential(4.0, (10, 10)))
    loud_alpha = alpha.copy()
    loud_alpha[27:37, 97:107] = 1.0 + 2.0 * rng.standard_normal((10, 10)) * model.alpha_rms_[27:37, 97:107]
    assert not MaskCleanup()(mask, model._background_holes(loud_alpha, louder, 2.0))[27:37, 97:107].any()
    # A hole of background colour but all of it darker (a grey shirt before a white wall, or a
    # shadow): its brightness is not noise, and it is filled.
    darker = alpha.copy()
    darker[27:37, 7:27] = 0.7
    assert MaskCleanup()(mask, model._background_holes(darker, cd_hat, 1.0))[27:37, 17:27].all()


def test_spur_and_hole_tests_keep_the_object(scene):
    training, tests = scene
    plain = HorprasertSubtractor(test_holes=False, remove_spurs=False).fit(training)
    tested = HorprasertSubtractor(test_holes=True, remove_spurs=True).fit(training)
    for frame, obj, shadow in tests:
        mask = tested.apply(frame)
        assert mask_scores(mask, obj)["f1"] >= mask_scores(plain.apply(frame), obj)["f1"] - 0.005
        assert mask_scores(mask, obj)["recall"] > 0.99
        assert np.count_nonzero(mask & shadow) <= 0.01 * np.count_nonzero(shadow)


def test_a_grey_shirt_before_a_white_wall_is_body_and_a_shadow_beside_it_is_not():
    """The wall's colour a third darker is SHADOW to the per-pixel test: the shirt between the
    person's arms joins the body; the same darkening cast on the wall beside them, or on the
    floor at their feet, stays out."""
    rng = np.random.default_rng(3)
    wall = np.full((HEIGHT, WIDTH, 3), 220.0)
    training = np.stack([_noisy(wall, rng) for _ in range(30)])
    image = wall.copy()
    person = np.zeros((HEIGHT, WIDTH), bool)
    person[10:90, 50:54] = person[10:90, 70:74] = True  # arms (dark sleeves), legs below
    person[10:20, 56:68] = True  # head
    image[person] = (40, 30, 30)
    shirt = np.zeros_like(person)
    shirt[20:60, 54:70] = True
    image[shirt] *= 0.65
    beside = np.zeros_like(person)
    beside[25:55, 80:100] = True  # the person's shadow on the wall to their right
    floor = np.zeros_like(person)
    floor[84:94, 40:90] = True  # and at their feet
    image[(beside | floor) & ~person] *= 0.65
    frame = _noisy(image, rng)
    plain = HorprasertSubtractor(body_shadow=0.0, cleanup=NO_CLEANUP).fit(training)
    body = HorprasertSubtractor(cleanup=NO_CLEANUP).fit(training)
    assert (plain.classify(frame)[shirt] == SHADOW).mean() >= 0.9
    assert plain.apply(frame)[shirt].mean() < 0.1
    mask = body.apply(frame)
    assert mask[shirt].mean() > 0.95
    assert mask[beside & ~person].mean() < 0.05 and mask[floor & ~person].mean() < 0.05
    with pytest.raises(InputError, match="body_shadow"):
        HorprasertSubtractor(body_shadow=1.0)
