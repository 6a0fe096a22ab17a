"""The annealed particle filter on silhouettes rendered from known synthetic motion."""

import json
from dataclasses import asdict, replace
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from pipeline import body_frame, skeleton
from pipeline.errors import InputError
from pipeline.mocap.synth import synthesize
from pipeline.models.hmm import GaussianHMM
from pipeline.models.pca import PCA
from pipeline.vision.annealing import survival_beta, systematic_resample
from pipeline.vision.apf import (
    SURE_TRAVEL_M,
    SURE_WINDOW_S,
    AnnealedParticleFilter,
    TrackResult,
    stature_from_silhouette,
    transition_power,
)
from pipeline.vision.camera import Camera
from pipeline.vision.facing import Facing
from pipeline.vision.render import project_silhouette
from pipeline.vision.tracker_settings import TrackerSettings

STATURE = 1.75
FPS = 30.0
SMALL = TrackerSettings(margin=0.0, n_layers=6, n_particles=128)  # a smaller, faster filter for exact masks


def walk_in_place(n_frames: int, phase: float = 0.0, period: float = 1.0) -> np.ndarray:
    """Body-frame poses ``(T, 14, 3)`` of walking on the spot: legs and arms swing in antiphase, knees bend."""
    rest = skeleton.rest_pose(STATURE)
    angle = 2 * np.pi * np.arange(n_frames) / (FPS * period) + phase
    poses = np.repeat(rest[None], n_frames, axis=0)
    zero = np.zeros(n_frames)

    def limb(root, lengths, angles, side_offset=0.0):
        """Two bones hanging from ``root`` swung forward (+x) by ``angles`` (radians from straight down)."""
        joints, point = [], np.repeat(root[None], n_frames, axis=0)
        for length, a in zip(lengths, angles):
            point = point + np.stack([length * np.sin(a), -length * np.cos(a), zero + side_offset], axis=-1)
            joints.append(point)
            side_offset = 0.0
        return joints

    i = skeleton.INDEX
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip, shoulder = rest[i[f"{side}_hip"]], rest[i[f"{side}_shoulder"]]
        swing = 0.45 * sign * np.sin(angle)
        knee_bend = 0.55 * np.clip(np.cos(angle + (0.0 if sign > 0 else np.pi)), 0.0, None)
        legs = (np.linalg.norm(rest[i[f"{side}_knee"]] - hip), np.linalg.norm(rest[i[f"{side}_ankle"]] - rest[i[f"{side}_knee"]]))
        poses[:, i[f"{side}_knee"]], poses[:, i[f"{side}_ankle"]] = limb(hip, legs, (swing, swing - knee_bend))
        arms = (np.linalg.norm(rest[i[f"{side}_elbow"]] - shoulder), np.linalg.norm(rest[i[f"{side}_wrist"]] - rest[i[f"{side}_elbow"]]))
        arm_swing = -0.35 * sign * np.sin(angle)
        out = rest[i[f"{side}_elbow"], 2] - shoulder[2]
        poses[:, i[f"{side}_elbow"]], poses[:, i[f"{side}_wrist"]] = limb(shoulder, arms, (arm_swing, arm_swing + 0.4), out)
    lowest = np.minimum(poses[:, i["left_ankle"], 1], poses[:, i["right_ankle"], 1])
    poses[..., 1] += (skeleton.ANKLE_HEIGHT * STATURE - lowest)[:, None]
    return poses


@pytest.fixture(scope="module")
def models():
    """PCA and a 12-state HMM trained on eight seconds of walking on the spot.

    99 % of the energy (3 components): at 95 % (2 components) the knees are not represented
    and the model cannot fit the silhouettes to the accuracy this test asks for.
    """
    train = walk_in_place(240).reshape(240, -1)
    pca = PCA(0.99).fit(train)
    hmm = GaussianHMM(n_states=12, init="kmeans", random_state=0, n_iter=20).fit(pca.transform(train))
    return pca, hmm


@pytest.fixture(scope="module")
def camera():
    return Camera.default(320, 240)


def render(local: np.ndarray, root, heading: float, camera: Camera):
    """World poses ``(T, 14, 3)`` of body-frame ``local`` at ``root``/``heading``, and their silhouettes."""
    world = body_frame.from_body_frame(local, np.asarray(root, float), heading)
    return world, [project_silhouette(p, camera, STATURE) for p in world]


def per_frame_error(results: list[TrackResult], truth: np.ndarray) -> np.ndarray:
    """Mean per-joint position error of each frame, millimetres."""
    return np.linalg.norm(np.array([r.pose for r in results]) - truth, axis=-1).mean(axis=-1) * 1000


def test_survival_beta_keeps_the_requested_fraction():
    cost = np.random.default_rng(1).gamma(2.0, 0.05, 256)
    for rate in (0.2, 0.5, 0.8):
        beta = survival_beta(cost, rate)
        w = np.exp(-beta * cost)
        assert w.sum() ** 2 / (w * w).sum() / len(cost) == pytest.approx(rate, abs=0.01)
    assert survival_beta(np.full(10, 0.3), 0.5) == 0.0


def test_systematic_resampling_follows_the_weights():
    weights = np.array([0.5, 0.3, 0.2, 0.0])
    counts = np.bincount(systematic_resample(np.repeat(weights / 250, 250), np.random.default_rng(0)) // 250, minlength=4)
    np.testing.assert_allclose(counts, weights * 1000, atol=1)


def test_tracks_a_walk_on_the_spot(models, camera):
    pca, hmm = models
    truth, silhouettes = render(walk_in_place(45, phase=1.3), (0.3, -0.2), 0.6, camera)
    # the paper's 10 x 256
    tracker = AnnealedParticleFilter(pca, hmm, camera, STATURE, TrackerSettings(margin=0.0), random_state=0)
    results = tracker.track(silhouettes)
    error = per_frame_error(results, truth)
    assert error.mean() < 80.0, error.round()
    assert np.median(error) < 70.0
    headings = np.array([r.heading for r in results])
    assert np.abs(np.angle(np.exp(1j * (headings - 0.6)))).mean() < 0.2
    assert all(r.confidence > 0.7 for r in results)
    assert all(r.pose.shape == (14, 3) and r.coefficients.shape == (pca.n_components_,) for r in results)
    assert all(0 <= r.state < hmm.n_states for r in results)


@pytest.mark.slow
def test_tracks_person_a_of_a_synthetic_handshake(camera):
    # Models from three takes of person A, tracking the first two seconds of a fourth.
    takes = synthesize("handshake", takes=4, seed=0)
    local = [body_frame.to_body_frame(t.a.positions)[0].reshape(len(t.a.positions), -1) for t in takes[:3]]
    pca = PCA(0.95).fit(np.concatenate(local))
    hmm = GaussianHMM(n_states=20, init="kmeans", random_state=0).fit(
        pca.transform(np.concatenate(local)), lengths=[len(x) for x in local])
    truth = takes[3].a.positions[:60]
    stature = skeleton.height(truth)
    tracker = AnnealedParticleFilter(pca, hmm, camera, stature, TrackerSettings(margin=0.0), random_state=0)
    results = tracker.track([project_silhouette(p, camera, stature) for p in truth])
    error = per_frame_error(results, truth)
    assert error.mean() < 80.0 and np.median(error) < 60.0, error.round()


@pytest.mark.slow
def test_world_position_and_heading_on_the_demo_video(tmp_path):
    # The demo's job end to end up to the tracker: a held-out handshake take rendered as an mp4
    # of a room (shadow, sensor noise), Horprasert silhouettes, the demo's model. Before the
    # silhouette opening, margin and heading contests: 140-320 mm, root 12-28 cm too near,
    # heading within 20 degrees in 20-80 % of frames (depending on the background subtraction).
    from pipeline.evaluation.scenario import render_scenario, train_demo_model
    from pipeline.vision import video as video_io
    from pipeline.vision.video_background import fit_background

    bundle = train_demo_model("handshake")
    scenario = render_scenario("handshake", tmp_path)
    camera = Camera.load(scenario.camera)
    subtractor = fit_background(scenario.video, (camera.width, camera.height), background_clip=scenario.background_clip)
    silhouettes = [subtractor.apply(f) for f in video_io.read_frames(scenario.video, size=(camera.width, camera.height))]
    tracker = AnnealedParticleFilter(bundle.pca_a, bundle.hmm, camera, float(bundle.info["stature"]["mean"]), random_state=0)
    results = tracker.track(silhouettes)
    truth = scenario.take.a.positions
    root, heading = root_and_heading_errors(results, truth)
    assert per_frame_error(results, truth).mean() < 100.0
    assert root.mean() < 8.0, root.round()
    assert np.mean(heading < 20.0) > 0.85, heading.round()


def like_background_subtraction(mask: np.ndarray) -> np.ndarray:
    """What background subtraction on compressed video makes of an exact mask: one pixel wider all
    round, and a one-pixel trail (a contact shadow) under the lowest foot."""
    out = cv2.dilate(mask.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    bottom = np.flatnonzero(out.any(axis=1))[-1]
    out[bottom + 1:bottom + 7, np.flatnonzero(out[bottom])[0]] = True
    return out


def root_and_heading_errors(results: list[TrackResult], truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: floor-position error of the root (cm) and absolute heading error (degrees)."""
    poses = np.array([r.pose for r in results])
    root = 100 * np.linalg.norm(body_frame.root_position(poses) - body_frame.root_position(truth), axis=1)
    turn = np.angle(np.exp(1j * (body_frame.heading(poses) - body_frame.heading(truth))))
    return root, np.degrees(np.abs(turn))


def test_root_depth_and_heading_on_inflated_silhouettes(models, camera):
    # Seen in profile, as person A of an interaction is, through silhouettes as wide as background
    # subtraction leaves them: without the opening the trail under the foot put the root 30 cm
    # too near the camera; without the margin the wider silhouette put it 7-8 cm too near.
    pca, hmm = models
    truth, silhouettes = render(walk_in_place(30, phase=0.7), (-0.4, 0.0), 0.0, camera)
    tracker = AnnealedParticleFilter(pca, hmm, camera, STATURE, random_state=0)
    root, heading = root_and_heading_errors(tracker.track([like_background_subtraction(s) for s in silhouettes]), truth)
    assert root.mean() < 6.5 and root.max() < 15.0, root.round()
    assert np.all(heading < 20.0), heading.round()
    assert tracker.current_margin == pytest.approx(1.0, abs=0.3)  # the margin it estimated


def test_estimates_the_size_of_a_person_taller_than_the_model(models, camera):
    # A model trained on one person watching another: the silhouettes are of a body 8 % taller
    # than the model's poses and cones.
    pca, hmm = models
    size = 1.08
    truth = body_frame.from_body_frame(size * walk_in_place(24, phase=0.9), np.array([0.2, 0.1]), 0.5)
    silhouettes = [project_silhouette(p, camera, size * STATURE) for p in truth]
    settings = TrackerSettings(margin=0.0, n_layers=6, n_particles=128)
    estimated = AnnealedParticleFilter(pca, hmm, camera, STATURE, replace(settings, scale=None), random_state=4)
    results = estimated.track(silhouettes)
    assert estimated.current_scale == pytest.approx(size, abs=0.03)
    poses = np.array([r.pose for r in results])
    assert skeleton.height(poses[12:]) == pytest.approx(size * STATURE, rel=0.03)
    assert estimated.body.stature == pytest.approx(estimated.current_scale * STATURE)
    fixed = AnnealedParticleFilter(pca, hmm, camera, STATURE, settings, random_state=4)  # default: the model's size
    fixed.track(silhouettes)
    assert fixed.current_scale == 1.0 and fixed.body.stature == STATURE
    with pytest.raises(InputError, match="scale"):
        TrackerSettings(scale=-1.0)
    with pytest.raises(InputError, match="scale_range"):
        TrackerSettings(scale_range=(1.1, 1.3))


def test_a_small_filter_tracks_too(models, camera):
    pca, hmm = models
    truth, silhouettes = render(walk_in_place(15, phase=0.4), (-0.4, 0.3), 0.9, camera)
    tracker = AnnealedParticleFilter(pca, hmm, camera, STATURE, SMALL, random_state=1)
    error = per_frame_error(tracker.track(silhouettes), truth)
    assert error.mean() < 100.0, error.round()


def test_empty_frames_give_nan_and_tracking_resumes(models, camera):
    pca, hmm = models
    truth, silhouettes = render(walk_in_place(14), (0.0, 0.0), 0.6, camera)
    blank = np.zeros_like(silhouettes[0])
    silhouettes[5] = silhouettes[6] = blank
    tracker = AnnealedParticleFilter(pca, hmm, camera, STATURE, SMALL, random_state=2)
    results = tracker.track([blank] + silhouettes)
    for r in (results[0], results[6], results[7]):
        assert r.confidence == 0.0 and r.state == -1
        assert np.isnan(r.pose).all() and np.isnan(r.root).all() and np.isnan(r.heading)
    error = per_frame_error(results[1:], truth)
    assert np.all(error[[0, 1, 2, 3, 4, 7, 8, 9, 10, 11, 12, 13]] < 150.0), error.round()


def test_recovers_after_the_person_jumps(models, camera):
    pca, hmm = models
    local = walk_in_place(20)
    first, before = render(local[:8], (-0.7, 0.0), 0.6, camera)
    second, after = render(local[8:], (0.7, 0.0), 0.6, camera)
    tracker = AnnealedParticleFilter(pca, hmm, camera, STATURE, SMALL, random_state=3)
    results = tracker.track(before + after)
    roots = np.array([r.root for r in results])
    assert np.linalg.norm(roots[7] - [-0.7, 0.0]) < 0.2
    confidence = np.array([r.confidence for r in results])
    assert confidence[8] < tracker.settings.recover_below  # lost at the jump ...
    recovered = 8 + tracker.settings.recover_after + 1
    assert np.all(np.linalg.norm(roots[recovered:] - [0.7, 0.0], axis=1) < 0.3), roots.round(2)
    assert np.all(confidence[recovered:] > 0.7)  # ... and found again


def test_stature_from_a_silhouette():
    for size, root, height in (((320, 240), (0.3, -0.5), 1.62), ((640, 480), (-0.8, 0.6), 1.85)):
        camera = Camera.default(*size)
        pose = skeleton.rest_pose(height, root=root, heading=0.4)
        assert stature_from_silhouette(project_silhouette(pose, camera, height), camera) == pytest.approx(height, rel=0.03)
    assert np.isnan(stature_from_silhouette(np.zeros((240, 320), bool), Camera.default(320, 240)))


def test_reset_reproduces_the_track(models, camera):
    pca, hmm = models
    _, silhouettes = render(walk_in_place(4), (0.0, 0.0), 0.6, camera)
    tracker = AnnealedParticleFilter(pca, hmm, camera, STATURE, replace(SMALL, n_layers=3, n_particles=64), random_state=5)
    first = tracker.track(silhouettes)
    tracker.reset()
    second = tracker.track(silhouettes)
    np.testing.assert_array_equal(np.array([r.pose for r in first]), np.array([r.pose for r in second]))


def test_diagonal_covariances_and_bad_models(models, camera):
    pca, hmm = models
    diagonal = SimpleNamespace(startprob_=hmm.startprob_, transmat_=hmm.transmat_, means_=hmm.means_,
                               covars_=np.diagonal(hmm.covars_, axis1=1, axis2=2).copy())
    # An HMM with diagonal covariances ((K, d) variances) tracks as a full one does: measured 69 mm
    # (full: 70 mm; tracker seeds 0-4: 65-103 mm, full 65-116 mm).
    truth, silhouettes = render(walk_in_place(20, phase=1.3), (0.3, -0.2), 0.6, camera)
    tracker = AnnealedParticleFilter(pca, diagonal, camera, STATURE, SMALL, random_state=0)
    results = tracker.track(silhouettes)
    assert per_frame_error(results, truth).mean() < 105.0
    assert all(0 <= r.state < hmm.n_states for r in results)

    wrong_k = SimpleNamespace(**{**vars(diagonal), "means_": np.zeros((hmm.n_states, pca.n_components_ + 1))})
    with pytest.raises(InputError, match="hmm.means_"):
        AnnealedParticleFilter(pca, wrong_k, camera, STATURE)
    wrong_d = SimpleNamespace(mean_=np.zeros(30), components_=np.zeros((pca.n_components_, 30)))
    with pytest.raises(InputError, match="pca"):
        AnnealedParticleFilter(wrong_d, hmm, camera, STATURE)
    with pytest.raises(InputError, match="stature"):
        AnnealedParticleFilter(pca, hmm, camera, 0.0)


def test_settings_are_checked_once_and_keep_their_types():
    with pytest.raises(InputError, match="survival_rate"):
        TrackerSettings(survival_rate=1.5)
    with pytest.raises(InputError, match="walk_speeds"):
        TrackerSettings(walk_speeds=(1.0, 0.5))
    with pytest.raises(InputError, match="contest_frames"):
        TrackerSettings(contest_frames=0)
    with pytest.raises(InputError, match="n_particles"):
        replace(TrackerSettings(), n_particles=1)
    settings = TrackerSettings(n_layers=6, pull=0, walk_speeds=[0.5, 1], margin=None)
    assert settings.pull == 0.0 and isinstance(settings.pull, float) and settings.walk_speeds == (0.5, 1.0)
    assert settings.initial_layers == 6 and replace(settings, init_layers=2).initial_layers == 2
    assert TrackerSettings(**json.loads(json.dumps(asdict(settings)))) == settings  # as the tracker process sends it


def test_transition_power_steps_the_chain():
    rng = np.random.default_rng(0)
    transmat = rng.random((4, 4))
    transmat /= transmat.sum(axis=1, keepdims=True)
    assert transition_power(transmat, 1.0) is transmat
    np.testing.assert_allclose(transition_power(transmat, 3.0), np.linalg.matrix_power(transmat, 3))
    half = transition_power(transmat, 0.5)
    np.testing.assert_allclose(half, 0.5 * np.eye(4) + 0.5 * transmat)
    for steps in (0.5, 1.5, 2.25, 3.0):
        np.testing.assert_allclose(transition_power(transmat, steps).sum(axis=1), 1.0)


def test_the_frame_rate_sets_the_steps_of_the_dynamics(models, camera):
    pca, hmm = models
    same = AnnealedParticleFilter(pca, hmm, camera, STATURE, TrackerSettings(n_particles=32, fps=30.0), random_state=0)
    slow = AnnealedParticleFilter(pca, hmm, camera, STATURE, TrackerSettings(n_particles=32, fps=10.0), random_state=0)
    moves = np.diff(same._cumulative, axis=1, prepend=0.0)  # one step of the chain
    np.testing.assert_allclose(slow._cumulative, np.cumsum(np.linalg.matrix_power(moves, 3), axis=1), atol=1e-12)
    assert TrackerSettings(fps=10.0).steps_per_frame == 3.0 and same._pull == TrackerSettings().pull
    assert slow._pull == pytest.approx(1 - (1 - 0.3) ** 3) and slow._noise_growth == pytest.approx(np.sqrt(3))
    with pytest.raises(InputError, match="model_fps"):
        TrackerSettings(model_fps=0.0)


def test_what_the_pixels_show_turns_the_tracked_person(models, camera):
    """A person standing still, arms hanging, seen from the side: facing image right or image
    left gives the same silhouette, so only the facing cue can tell (and the tracker, seeded
    alike, would answer the same for both without it)."""
    local = np.repeat(skeleton.rest_pose(STATURE)[None], 10, axis=0)
    for facing, truth in ((Facing.IMAGE_RIGHT, 0.0), (Facing.IMAGE_LEFT, np.pi)):  # image right is world +x
        _, silhouettes = render(local, (0.0, 0.0), truth, camera)
        tracker = AnnealedParticleFilter(*models, camera, STATURE, random_state=1)
        headings = np.array([tracker.step(s, facing).heading for s in silhouettes])
        errors = np.degrees(np.abs(body_frame.wrap_angle(headings[3:] - truth)))
        assert errors.max() < 30, (facing, errors)
    towards = float(np.arctan2(-camera.position[2], camera.position[0]))
    _, silhouettes = render(local, (0.0, 0.0), towards + np.pi, camera)  # seen from behind: the same outline
    tracker = AnnealedParticleFilter(*models, camera, STATURE, random_state=1)
    headings = np.array([tracker.step(s, Facing.CAMERA).heading for s in silhouettes])
    assert np.degrees(np.abs(body_frame.wrap_angle(headings[3:] - towards))).max() < 30


def test_walking_along_the_line_of_sight_counts_once_it_is_sure(models, camera):
    """Toward or away from the camera the prior stays two-sided (sin²) until the person has moved
    SURE_TRAVEL_M along the line of sight over SURE_WINDOW_S; then it favours facing forward."""
    def walked(metres: float) -> AnnealedParticleFilter:
        tracker = AnnealedParticleFilter(*models, camera, STATURE, random_state=0)
        away = -camera.position[[0, 2]] / np.linalg.norm(camera.position[[0, 2]])  # from the camera past the origin
        frames = round(SURE_WINDOW_S * FPS)
        for i in range(frames):
            root = away * metres * i / (frames - 1)
            tracker._update_walk(TrackResult(np.zeros((14, 3)), root, 0.0, np.zeros(3), 0, 1.0))
        return tracker

    unsure = walked(0.5 * SURE_TRAVEL_M)
    assert unsure._walk_along_sight > 0.99  # a short walk along the line of sight: sign unsure
    sure = walked(3.0 * SURE_TRAVEL_M)  # 0.8 m/s: walking, by walk_speeds
    assert sure._walk_along_sight == 0.0 and sure._walk_weight > 0
    away = -camera.position[[0, 2]]
    assert abs(body_frame.wrap_angle(sure._walk_direction - np.arctan2(-away[1], away[0]))) < 1e-6
