"""The procedural interaction synthesiser: its API, and the physical and causal guarantees of
its takes, checked numerically per action over several seeds."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import find_peaks

from pipeline import skeleton
from pipeline.errors import InputError
from pipeline.evaluation import metrics as evaluate
from pipeline.mocap import synth

I = skeleton.INDEX
J = skeleton.JOINTS
SEEDS = range(5)
TAKES = 2
EDGES = skeleton.edges_for(J)
FPS = 30.0


@pytest.fixture(scope="module")
def corpus() -> dict[str, list]:
    """``{action: takes}``: ``TAKES`` takes for each seed of ``SEEDS``."""
    return {action: [it for seed in SEEDS for it in synth.synthesize(action, takes=TAKES, seed=seed)]
            for action in synth.ACTIONS}


# ---- helpers -------------------------------------------------------------------------------


def _segment_distance(p1, q1, p2, q2):
    """Closest distance between segments p1q1 and p2q2 (broadcast ``(..., 3)``), and the
    parameters ``s``, ``t`` in [0, 1] of the closest points (Ericson, Real-Time Collision Detection)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    b, c, f = np.sum(d1 * d2, -1), np.sum(d1 * r, -1), np.sum(d2 * r, -1)
    denom = a * e - b * b
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.maximum(denom, 1e-12), 0.0, 1.0), 0.0)
    t = (b * s + f) / e
    a = np.maximum(a, 1e-12)  # a point for the first segment: any s will do
    s = np.where(t < 0.0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    gap = p1 + s[..., None] * d1 - (p2 + t[..., None] * d2)
    return np.linalg.norm(gap, axis=-1), s, t


def _capsules(positions, stature, shortened=()):
    """``(T, 16, 3)`` starts and ends and ``(16, 2)`` radii of a person's cones; segments named
    in ``shortened`` (the forearms of an intended contact) keep only their elbow half."""
    start = positions[:, skeleton.SEGMENT_START].copy()
    end = positions[:, skeleton.SEGMENT_END].copy()
    radii = skeleton.SEGMENT_RADII * stature
    for k, seg in enumerate(skeleton.SEGMENTS):
        if seg.name in shortened:
            end[:, k] = 0.5 * (start[:, k] + end[:, k])
            radii[k, 1] = radii[k].mean()
    return start, end, radii


def clearance(it, shortened_a=(), shortened_b=()) -> np.ndarray:
    """``(T,)`` smallest gap between any cone of A and any cone of B (negative: they overlap)."""
    sa, ea, ra = _capsules(it.a.positions, it.meta["height_a"], shortened_a)
    sb, eb, rb = _capsules(it.b.positions, it.meta["height_b"], shortened_b)
    d, s, t = _segment_distance(sa[:, :, None], ea[:, :, None], sb[:, None, :], eb[:, None, :])
    radius_a = ra[None, :, None, 0] + s * (ra[None, :, None, 1] - ra[None, :, None, 0])
    radius_b = rb[None, None, :, 0] + t * (rb[None, None, :, 1] - rb[None, None, :, 0])
    return (d - radius_a - radius_b).reshape(len(d), -1).min(axis=1)


def contact_forearms(it) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The forearms of each person that touch the other on purpose."""
    hand = it.meta["handedness"]
    if it.label == "handshake":
        return (f"{hand}_forearm",), (f"{hand}_forearm",)
    if it.label == "push":
        return ("left_forearm", "right_forearm"), ()
    return (f"{hand}_forearm",), (f"{it.meta['b_hand']}_forearm",)


def torso_gap(points, positions, stature) -> np.ndarray:
    """``(T,)`` distance of ``points`` ``(T, 3)`` outside the torso cones of ``positions``."""
    torso = [k for k, s in enumerate(skeleton.SEGMENTS)
             if s.name.endswith(("trunk", "flank", "clavicle"))]
    start = positions[:, skeleton.SEGMENT_START[torso]]
    end = positions[:, skeleton.SEGMENT_END[torso]]
    radii = skeleton.SEGMENT_RADII[torso] * stature
    d, _, t = _segment_distance(points[:, None], points[:, None], start, end)
    return (d - (radii[:, 0] + t * (radii[:, 1] - radii[:, 0]))).min(axis=1)


def onset(track: np.ndarray, threshold: float) -> int:
    """First frame where any point of ``track`` ``(T, ..., 3)`` is over ``threshold`` metres from
    where it started (``len(track)`` if never)."""
    moved = np.linalg.norm(track - track[:1], axis=-1).reshape(len(track), -1).max(axis=1) > threshold
    return int(np.argmax(moved)) if moved.any() else len(track)


def people(it):
    return ((it.a.positions, it.meta["height_a"]), (it.b.positions, it.meta["height_b"]))


# ---- API -----------------------------------------------------------------------------------


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_takes_have_the_documented_shape_and_meta(corpus, action):
    for it in corpus[action]:
        assert it.label == action and it.name == f"{action}/take_{it.meta['take']}"
        assert it.a.positions.shape == it.b.positions.shape == (150, 14, 3)
        assert it.joints == J and it.fps == FPS
        meta = json.loads(json.dumps(it.meta))
        for key in ("seed", "take", "height_a", "height_b", "handedness", "contact_frame", "release_frame"):
            assert key in meta
        assert meta["handedness"] in ("left", "right")
        assert 0 < meta["contact_frame"] < meta["release_frame"] < 150
        assert meta["time_scale"] == 1.0  # the default take holds the whole script in real time
        for positions, stature in people(it):
            assert 1.55 <= stature <= 1.95
            assert skeleton.height(positions) == pytest.approx(stature, abs=0.03)
    statures = [it.meta["height_a"] for it in corpus[action]] + [it.meta["height_b"] for it in corpus[action]]
    assert np.std(statures) > 0.05
    hands = {it.meta["handedness"] for a in synth.ACTIONS for it in corpus[a]}
    assert hands == {"left", "right"}


def test_four_default_takes_make_about_six_hundred_pose_vectors():
    takes = synth.synthesize("handshake")
    assert len(takes) == 4 and sum(it.frames for it in takes) == 600


def test_unknown_action_is_an_input_error_naming_the_field_and_the_choices():
    with pytest.raises(InputError) as err:
        synth.synthesize("hug")
    assert err.value.source == "action"
    for action in synth.ACTIONS:
        assert action in str(err.value)


@pytest.mark.parametrize("field, kwargs", [
    ("takes", {"takes": 0}), ("seed", {"seed": -1}), ("frames", {"frames": 1}), ("fps", {"fps": 0.0}),
    ("fps", {"fps": float("nan")}), ("takes", {"takes": 1.5}),
])
def test_bad_parameters_are_input_errors_naming_the_field(field, kwargs):
    with pytest.raises(InputError) as err:
        synth.synthesize("push", **kwargs)
    assert err.value.source == field


def test_a_seed_gives_the_same_takes_and_take_k_does_not_depend_on_the_count():
    one = synth.synthesize("pull", takes=1, seed=7)[0]
    three = synth.synthesize("pull", takes=3, seed=7)
    assert np.array_equal(one.a.positions, three[0].a.positions) and one.meta == three[0].meta
    again = synth.synthesize("pull", takes=3, seed=7)
    assert all(np.array_equal(x.b.positions, y.b.positions) for x, y in zip(three, again))
    assert not np.allclose(three[0].a.positions, three[1].a.positions)
    other_seed = synth.synthesize("pull", takes=1, seed=8)[0]
    assert not np.allclose(one.a.positions, other_seed.a.positions)


def test_fps_changes_the_sampling_not_the_speed():
    at30 = synth.synthesize("handshake", takes=1, seed=2)[0]
    at60 = synth.synthesize("handshake", takes=1, seed=2, fps=60.0)[0]
    assert at60.frames == 300 and at60.fps == 60.0
    np.testing.assert_allclose(at60.a.positions[::2], at30.a.positions, atol=1e-9)
    np.testing.assert_allclose(at60.b.positions[::2], at30.b.positions, atol=1e-9)
    assert abs(at60.meta["contact_frame"] - 2 * at30.meta["contact_frame"]) <= 1


def test_frames_overrides_the_length():
    base = synth.synthesize("push", takes=1, seed=4)[0]
    longer = synth.synthesize("push", takes=1, seed=4, frames=240)[0]
    assert longer.frames == 240 and longer.meta["time_scale"] == 1.0
    np.testing.assert_allclose(longer.a.positions[:150], base.a.positions, atol=1e-12)
    # A take shorter than its script plays the whole script faster: the push still happens.
    short = synth.synthesize("push", takes=1, seed=4, frames=60)[0]
    assert short.frames == 60 and short.meta["time_scale"] > 1.0
    c = short.meta["contact_frame"]
    assert torso_gap(short.a.positions[c:c + 1, I["right_wrist"]], short.b.positions[c:c + 1], short.meta["height_b"])[0] < 0.05


# ---- placement -----------------------------------------------------------------------------


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_two_people_face_each_other_along_x(corpus, action):
    for it in corpus[action]:
        pa, pb = skeleton.pelvis(it.a.positions), skeleton.pelvis(it.b.positions)
        assert pa[0, 0] < -0.2 and pb[0, 0] > 0.2
        assert (pa[:, 0] < pb[:, 0] - 0.4).all()
        assert (np.abs(pa[:, 2]) < 0.12).all() and (np.abs(pb[:, 2]) < 0.12).all()
        heading_a = skeleton.heading_angle(it.a.positions)
        heading_b = skeleton.heading_angle(it.b.positions)
        assert np.abs(heading_a).max() < np.radians(25)
        assert np.abs(np.angle(np.exp(1j * (heading_b - np.pi)))).max() < np.radians(25)


# ---- physical plausibility -----------------------------------------------------------------


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_bone_lengths_are_constant_and_match_the_stature(corpus, action):
    for it in corpus[action]:
        for positions, stature in people(it):
            assert evaluate.bone_length_cv(positions, EDGES) < 1e-9
            lengths = skeleton.bone_lengths(positions)  # all 16 cone segments
            assert (lengths.std(axis=0) / lengths.mean(axis=0)).max() < 1e-9
            np.testing.assert_allclose(lengths[0], skeleton.bone_lengths(skeleton.rest_pose(stature)), rtol=1e-9)


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_a_foot_supports_the_body_and_planted_feet_do_not_slide(corpus, action):
    for it in corpus[action]:
        for positions, stature in people(it):
            ankles = positions[:, [I["left_ankle"], I["right_ankle"]]]
            standing = skeleton.ANKLE_HEIGHT * stature
            assert (ankles[..., 1].min(axis=1) - standing < 0.02).all()  # always a foot on the ground
            assert ankles[..., 1].min() > standing - 0.005  # never through the floor
            # Measured: at most 0.45 mm over seeds 0-9 and 0.56 mm over seeds 0-299 (push; docs/synth.md).
            assert evaluate.foot_skating(positions, FPS)["max_slide_mm"] < 0.7
            for k in range(2):
                planted = evaluate.planted_mask(ankles[:, k], standing, FPS)
                runs = np.split(np.arange(len(planted)), np.flatnonzero(np.diff(planted.astype(int))) + 1)
                for run in runs:
                    if planted[run[0]]:
                        drift = np.linalg.norm(ankles[run, k][:, [0, 2]] - ankles[run[0], k, [0, 2]], axis=-1)
                        assert drift.max() < 0.0006  # measured: at most 0.39 mm over seeds 0-299


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_feet_move_only_while_lifted_and_land_smoothly(corpus, action):
    steps = 0
    for it in corpus[action]:
        for positions, stature in people(it):
            standing = skeleton.ANKLE_HEIGHT * stature
            for name in ("left_ankle", "right_ankle"):
                ankle = positions[:, I[name]]
                speed = np.linalg.norm(np.diff(ankle[:, [0, 2]], axis=0), axis=-1) * FPS
                height = 0.5 * (ankle[1:, 1] + ankle[:-1, 1]) - standing
                assert (height[speed > 0.1] > 0.01).all()  # a moving foot is off the ground
                if np.linalg.norm(ankle[-1, [0, 2]] - ankle[0, [0, 2]]) > 0.05:
                    steps += 1
                    assert height.max() > 0.03  # it lifted
                    assert abs(ankle[-1, 1] - standing) < 1e-6  # and landed
                vertical = np.abs(np.diff(ankle[:, 1])) * FPS
                assert vertical.max() < 1.5
    assert steps >= len(corpus[action])  # about a step per take at least


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_the_two_bodies_never_interpenetrate(corpus, action):
    for it in corpus[action]:
        forearms_a, forearms_b = contact_forearms(it)
        assert clearance(it, forearms_a, forearms_b).min() >= 0.0
        # Without the exclusion the hands really are in contact (the check can fail).
        if action != "push":
            assert clearance(it).min() < 0.0


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_knees_bend_forward_and_elbows_bend_naturally(corpus, action):
    for it in corpus[action]:
        for positions, _ in people(it):
            forward = skeleton.facing(positions)
            right = positions[:, I["right_shoulder"]] - positions[:, I["left_shoulder"]]
            right /= np.linalg.norm(right, axis=-1, keepdims=True)
            up = positions[:, I["neck"]] - skeleton.pelvis(positions)
            up /= np.linalg.norm(up, axis=-1, keepdims=True)
            for side, sign in (("left", -1.0), ("right", 1.0)):
                for root, middle, end, pole, low in (
                    ("hip", "knee", "ankle", forward, 120.0),
                    ("shoulder", "elbow", "wrist", -0.4 * forward - up + 0.35 * sign * right, 25.0),
                ):
                    r, m, e = (positions[:, I[f"{side}_{n}"]] for n in (root, middle, end))
                    line = (e - r) / np.linalg.norm(e - r, axis=-1, keepdims=True)
                    offset = (m - r) - np.sum((m - r) * line, axis=-1, keepdims=True) * line
                    assert (np.sum(offset * pole, axis=-1) > 0.0).all(), f"{side} {middle} bends backwards"
                    u, v = r - m, e - m
                    angle = np.degrees(np.arccos(np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)))
                    assert angle.min() > low and angle.max() < 179.9


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_motion_is_smooth(corpus, action):
    for it in corpus[action]:
        for positions, _ in people(it):
            speed = np.linalg.norm(np.diff(positions, axis=0), axis=-1) * FPS
            assert speed.max() < 5.0
            acceleration = np.linalg.norm(np.diff(positions, n=2, axis=0), axis=-1) * FPS**2
            assert acceleration.max() < 60.0
            assert evaluate.jerk(positions, FPS) < 30.0


@pytest.mark.parametrize("action", synth.ACTIONS)
def test_idle_stance_sways_and_breathes_a_little(action):
    # A long take idles for ~15 s after its script: watch the last 10 s.
    for it in synth.synthesize(action, takes=2, seed=11, frames=600):
        for positions, _ in people(it):
            still = positions[-300:]
            pelvis = skeleton.pelvis(still)
            assert 0.002 < np.ptp(pelvis, axis=0).max() < 0.02  # postural sway
            assert np.ptp(still[:, I["neck"]] - pelvis, axis=0).max() > 0.002  # breathing
            assert np.ptp(still[:, I["head"]] - still[:, I["neck"]], axis=0).max() > 0.002  # nods
            assert np.ptp(still[:, [I["left_ankle"], I["right_ankle"]]], axis=0).max() < 1e-9  # feet still
    for it in synth.synthesize(action, takes=2, seed=11):
        quiet = it.b.positions[:onset(it.a.positions, 0.05)]  # B before A acts
        assert len(quiet) > 5 and np.ptp(skeleton.pelvis(quiet), axis=0).max() < 0.02


# ---- the actions ---------------------------------------------------------------------------


def test_handshake_hands_meet_pump_and_release(corpus):
    for it in corpus["handshake"]:
        hand = it.meta["handedness"]
        wa, wb = it.a.joint(f"{hand}_wrist"), it.b.joint(f"{hand}_wrist")
        gap = np.linalg.norm(wa - wb, axis=-1)
        c, r = it.meta["contact_frame"], it.meta["release_frame"]
        assert gap[c:r + 1].max() < 0.04
        assert c <= evaluate.contact_frame(it.a.positions, it.b.positions, J) <= r + 3  # (the hands part slowly)
        assert (r - c) / FPS > 0.6
        # Both reached: each hand travelled from its side to the meeting point.
        assert np.linalg.norm(wa[c] - wa[0]) > 0.2 and np.linalg.norm(wb[c] - wb[0]) > 0.2
        # Two or three pumps: vertical oscillation of the joined hands.
        joined = 0.5 * (wa[c:r + 1, 1] + wb[c:r + 1, 1])
        troughs, _ = find_peaks(-joined, prominence=0.015)
        assert len(troughs) == it.meta["pumps"] and it.meta["pumps"] in (2, 3)
        # Release and return: the hands part and hang again.
        assert gap[-1] > 0.3
        for w, stature in ((wa, it.meta["height_a"]), (wb, it.meta["height_b"])):
            assert w[-1, 1] < 0.55 * stature
        # B answers after A starts: A's hand moves first.
        assert onset(wa, 0.05) < onset(wb, 0.05)
        assert onset(it.a.positions, 0.05) < onset(it.b.positions, 0.05)


def test_push_hands_reach_the_chest_then_b_is_driven_back_with_a_step(corpus):
    for it in corpus["push"]:
        pa, pb = it.a.positions, it.b.positions
        c, hb = it.meta["contact_frame"], it.meta["height_b"]
        for side in ("left", "right"):
            wrist = pa[:, I[f"{side}_wrist"]]
            touch = torso_gap(wrist, pb, hb) - skeleton.SEGMENT_RADII[6, 1] * it.meta["height_a"]
            assert -0.02 < touch[c] < 0.02  # the palm on B's chest
            assert 0.65 * hb < wrist[c, 1] < pb[c, I["left_shoulder"], 1]  # on the chest
        root_b = skeleton.pelvis(pb)
        assert onset(root_b, 0.02) > c  # B is displaced only after the contact
        assert onset(pb, 0.05) > c
        assert root_b[-1, 0] - root_b[0, 0] > 0.12  # away from A
        ankles = pb[:, [I["left_ankle"], I["right_ankle"]], 0]
        assert (ankles[-1] - ankles[0]).max() > 0.1  # a foot stepped back
        lead = pa[:, [I["left_ankle"], I["right_ankle"]], 0]
        assert (lead[-1] - lead[0]).max() > 0.05  # A stepped forward


def test_pull_grips_b_wrist_then_b_is_drawn_forward_with_a_step(corpus):
    for it in corpus["pull"]:
        pa, pb = it.a.positions, it.b.positions
        c, r = it.meta["contact_frame"], it.meta["release_frame"]
        grip = np.linalg.norm(pa[:, I[f"{it.meta['handedness']}_wrist"]] - pb[:, I[f"{it.meta['b_hand']}_wrist"]], axis=-1)
        assert grip[c:r + 1].max() < 0.04
        assert grip[0] > 0.2
        root_b = skeleton.pelvis(pb)
        assert onset(root_b, 0.02) > c
        assert root_b[0, 0] - root_b[-1, 0] > 0.12  # drawn towards A
        ankles = pb[:, [I["left_ankle"], I["right_ankle"]], 0]
        assert (ankles[0] - ankles[-1]).max() > 0.1  # a foot stepped forward
        root_a = skeleton.pelvis(pa)
        assert root_a[r, 0] < root_a[c, 0]  # A leaned and stepped back pulling
