"""Contact, interpenetration and realism: the metrics on inputs whose answer is known, the
contact model learnt from synthesised pairs, and the friend's correction."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline import body_frame, cones, skeleton
from pipeline.errors import InputError
from pipeline.evaluation.metrics import (
    contact_hits,
    contact_onset_error,
    frechet_distance,
    penetration_fraction,
    placement_error,
    root_relative_mpjpe,
)
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import ModelBundle, TrainingParameters, train_model
from pipeline.models.contact import ContactModel, checked_cone_pairs, eased, site_distances
from pipeline.two_bone import two_bone_ik

J = skeleton.JOINTS
FAST = TrainingParameters(n_iter=5)


def _standing(n: int, root=(0.0, 0.0), heading=0.0) -> np.ndarray:
    return np.repeat(skeleton.rest_pose(1.75, root, heading)[None], n, axis=0)


# ---------------------------------------------------------------------- metrics

def test_mpjpe_splits_into_placement_and_movement():
    truth = _standing(5)
    moved = truth + np.array([0.3, 0.0, 0.4])  # stands 0.5 m away, moves the same
    assert placement_error(moved, truth, J) == pytest.approx(0.5)
    assert root_relative_mpjpe(moved, truth, J) == pytest.approx(0.0, abs=1e-12)
    raised = truth.copy()
    raised[:, skeleton.INDEX["right_wrist"], 1] += 0.14  # same place, one joint 14 cm off
    assert placement_error(raised, truth, J) == pytest.approx(0.0)
    assert root_relative_mpjpe(raised, truth, J) == pytest.approx(0.01)


def test_frechet_distance_of_gaussians():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(20000, 2))
    assert frechet_distance(x, rng.normal(size=(20000, 2))) < 0.01
    # Shifted mean: |mu|^2; doubled spread in one axis: (2 - 1)^2.
    assert frechet_distance(x, rng.normal(size=(20000, 2)) + [3.0, 0.0]) == pytest.approx(9.0, abs=0.1)
    assert frechet_distance(x, rng.normal(size=(20000, 2)) * [2.0, 1.0]) == pytest.approx(1.0, abs=0.1)
    with pytest.raises(ValueError):
        frechet_distance(x, x[:, :1])


def test_contact_hits_and_onset():
    real = np.zeros((10, 1), bool)
    real[4:8] = True
    distance = np.full((10, 1), 0.2)
    distance[5:9] = 0.03
    assert contact_hits(real, distance) == (3, 4)  # frames 5, 6, 7 of the real 4..7
    generated = distance < 0.10
    assert contact_onset_error(real, generated, fps=10.0) == pytest.approx(0.1)
    assert contact_onset_error(real, np.zeros_like(real), fps=10.0) == pytest.approx(0.6)  # never: the end
    assert contact_onset_error(np.zeros_like(real), generated, fps=10.0) is None


def test_penetration_counts_overlapping_cones_except_at_contact():
    a = _standing(4)
    b = _standing(4, root=(1.5, 0.0), heading=np.pi)
    b[2:] = _standing(2, root=(0.15, 0.0), heading=np.pi)  # trunks inside each other on 2 of 4 frames
    everything = np.ones((skeleton.N_SEGMENTS, skeleton.N_SEGMENTS), bool)
    assert penetration_fraction(a, b, J, everything, 1.75, 1.75) == 0.5
    nothing = np.zeros_like(everything)
    assert penetration_fraction(a, b, J, nothing, 1.75, 1.75) == 0.0


def test_cone_overlap_of_two_parallel_cylinders():
    a = _standing(1)
    b = a + np.array([0.0, 0.0, 2.0])
    overlap, direction = cones.cone_overlap(a, b, J, 1.75, 1.75)
    k = [s.name for s in skeleton.SEGMENTS].index("left_shank")
    r = skeleton.cone_radii(1.75)[k]
    assert overlap[0, k, k] == pytest.approx(r.max() * 2 - 2.0, abs=1e-9)  # a gap: negative
    np.testing.assert_allclose(direction[0, k, k], [0.0, 0.0, 1.0], atol=1e-9)


def test_two_bone_ik_keeps_bones_and_reaches():
    root = np.zeros((3, 3))
    target = np.array([[0.3, 0.2, 0.0], [0.0, -0.5, 0.1], [2.0, 0.0, 0.0]])
    middle, end, extension = two_bone_ik(root, target, np.full(3, 0.3), np.full(3, 0.25), np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(np.linalg.norm(middle - root, axis=-1), 0.3)
    np.testing.assert_allclose(np.linalg.norm(end - middle, axis=-1), 0.25)
    np.testing.assert_allclose(end[:2], target[:2], atol=1e-6)
    assert extension[2] > 1 and np.allclose(end[2], [0.55, 0.0, 0.0], atol=1e-6)


# ---------------------------------------------------------------------- the contact model

@pytest.fixture(scope="module")
def handshakes():
    return synthesize("handshake", takes=3, seed=0, frames=90)


@pytest.fixture(scope="module")
def bundle(handshakes):
    return train_model(handshakes, n_states=4, parameters=FAST)


def test_the_handshake_contact_is_the_gripping_hands(bundle, handshakes):
    contact = bundle.contact
    hand = handshakes[0].meta["handedness"]
    assert f"{hand}_wrist -> {hand}_wrist" in contact.names()
    assert contact.weights_.shape == (len(bundle.b_poses), contact.n_pairs)
    # In contact exactly where the real hands are within 10 cm; the weights ease around it.
    takes = np.concatenate([np.linalg.norm(t.a.positions[:, skeleton.INDEX[f"{hand}_wrist"]]
                                           - t.b.positions[:, skeleton.INDEX[f"{hand}_wrist"]], axis=-1)
                            for t in handshakes])
    p = contact.names().index(f"{hand}_wrist -> {hand}_wrist")
    np.testing.assert_array_equal(contact.in_contact_[:, p], takes <= 0.10)
    assert np.all(contact.weights_[contact.in_contact_[:, p], p] == 1.0)
    assert 0 < np.sum((contact.weights_[:, p] > 0) & (contact.weights_[:, p] < 1))
    assert np.linalg.norm(contact.offsets_[p]) <= contact.max_gap + 1e-12


def test_push_contact_is_on_the_chest():
    bundle = train_model(synthesize("push", takes=2, seed=0, frames=90), n_states=3, parameters=FAST)
    assert any("cone:" in name and "trunk" in name for name in bundle.contact.names())


def test_eased_weights_ramp_in_and_out():
    flags = np.zeros((12, 1), bool)
    flags[5:7] = True
    w = eased(flags, 4)[:, 0]
    np.testing.assert_allclose(w[5:7], 1.0)
    np.testing.assert_allclose(w[[4, 3, 2, 1]], 0.5 * (1 + np.cos(np.pi * np.arange(1, 5) / 4)))
    assert w[0] == 0.0 and w[11] == 0.0


def test_contact_model_refuses_bad_settings():
    with pytest.raises(InputError, match="blend_s"):
        ContactModel(blend_s=-1)
    with pytest.raises(InputError, match="max_gap"):
        ContactModel(max_gap=float("nan"))


# ---------------------------------------------------------------------- the friend corrected

@pytest.fixture(scope="module")
def held_out():
    takes = synthesize("handshake", takes=3, seed=1000, frames=90)
    return [takes[0], takes[2]]  # take 1 shakes with the left hand, which no training take does


def test_the_friends_hand_meets_the_persons(bundle, held_out):
    plain = ModelBundle(bundle.action, bundle.joints, bundle.fps, bundle.pca_a, bundle.hmm, bundle.pca_b, bundle.dual,
                        bundle.a_poses, bundle.b_poses, bundle.lengths,
                        TrainingParameters(n_iter=5, contact=False), bundle.info, contact=bundle.contact)
    corrector = bundle.corrector()
    for take in held_out:
        a = take.a.positions
        corrected, uncorrected = bundle.generate(a), plain.generate(a)
        rows = bundle.generator().indices_
        weights = bundle.contact_weights(rows)
        full = weights.max(axis=1) == 1.0
        assert full.any()
        d_corrected = site_distances(a, corrected, bundle.contact.pairs_, J, 1.8)
        d_plain = site_distances(a, uncorrected, bundle.contact.pairs_, J, 1.8)
        on = weights == 1.0
        # On the hand wherever the arm (and a lean of at most 25 degrees) reaches; never farther.
        assert np.mean(d_corrected[on] <= 0.04) >= 0.75 and d_plain[on].mean() > 2 * d_corrected[on].mean()
        assert np.all(d_corrected[on] <= d_plain[on] + 0.01)
        # Bones keep their lengths and the legs (planted feet) do not move.
        for parent, child in skeleton.edges_for(J):
            np.testing.assert_allclose(np.linalg.norm(corrected[:, child] - corrected[:, parent], axis=-1),
                                       np.linalg.norm(uncorrected[:, child] - uncorrected[:, parent], axis=-1),
                                       atol=1e-3)
        legs = [skeleton.INDEX[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")]
        overlapping = corrector.overlap(a, uncorrected)[0] > 0.005
        np.testing.assert_allclose(corrected[~overlapping][:, legs], uncorrected[~overlapping][:, legs])
        # No interpenetration beyond 1 cm away from the contact joints.
        assert penetration_fraction(a, corrected, J, corrector.checked_pairs, corrector.a_stature,
                                    corrector.b_stature) == 0.0


def test_a_friend_pushed_into_the_person_is_moved_back(bundle):
    a = _standing(3)
    b = _standing(3, root=(0.1, 0.0), heading=np.pi)  # trunks through each other
    corrector = bundle.corrector()
    out = corrector.correct(a, b, np.zeros(3), np.zeros((3, bundle.contact.n_pairs)))
    assert corrector.overlap(a, b)[0].min() > 0.1
    assert corrector.overlap(a, out)[0].max() <= 0.005 + 1e-9
    moved = body_frame.root_position(out) - body_frame.root_position(b)
    assert np.all(moved[:, 0] > 0.1)  # away from A, along +x
    np.testing.assert_allclose(out - b, np.broadcast_to(out[:, :1] - b[:, :1], out.shape), atol=1e-12)  # rigidly


def test_online_contact_equals_offline_when_the_lag_covers_the_take(bundle, held_out):
    a = held_out[0].a.positions
    np.testing.assert_allclose(bundle.generate(a, lag=len(a)), bundle.generate(a), atol=1e-9)


def test_the_contact_model_is_saved_and_old_bundles_load_without_it(tmp_path, bundle, held_out):
    path = bundle.save(tmp_path / "m.npz")
    loaded = ModelBundle.load(path)
    np.testing.assert_array_equal(loaded.contact.weights_, bundle.contact.weights_)
    assert loaded.metadata()["contact"]["pairs"] == bundle.contact.names()
    a = held_out[0].a.positions
    np.testing.assert_array_equal(loaded.generate(a), bundle.generate(a))
    # A file from before contact: no contact arrays, no contact parameters.
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files if not k.startswith("contact.")}
    meta = json.loads(str(arrays["meta.json"]))
    meta.pop("contact")
    for name in ("contact", "phase_features", "contact_blend_s"):
        meta["parameters"].pop(name)
    arrays["meta.json"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **arrays)
    old = ModelBundle.load(tmp_path / "old.npz")
    assert old.contact is None and old.corrector() is None and not old.parameters.contact
    assert old.generate(a).shape == a.shape


def test_checked_cone_pairs_drop_only_the_contact_cones(bundle):
    checked = checked_cone_pairs(bundle.contact.pairs_, J)
    names = [s.name for s in skeleton.SEGMENTS]
    hand = bundle.contact.names()[0].split("_")[0]
    forearm = names.index(f"{hand}_forearm")
    assert not checked[forearm, forearm]
    assert checked[names.index("head"), names.index("head")]
