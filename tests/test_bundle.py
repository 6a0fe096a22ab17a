"""Model bundle: training on any joint set, generation, baselines, and the bundle file."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from pipeline import body_frame, skeleton
from pipeline.errors import InputError
from pipeline.evaluation.metrics import mpjpe
from pipeline.mocap.synth import synthesize
from pipeline.models.bundle import FORMAT, VERSION, ModelBundle, TrainingParameters, smooth_heading, train_model
from pipeline.motion import Interaction, Motion

FAST = TrainingParameters(n_iter=10)

#: The 8-joint upper body of the two-person text data, built here from the canonical body.
UPPER = ("head", "torso", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist")
UPPER_FROM = [skeleton.INDEX["neck" if n == "torso" else n] for n in UPPER]


def upper_body(take: Interaction) -> Interaction:
    """The take restricted to 8 upper-body joints (the neck standing in for the torso)."""
    a = Motion(take.a.positions[:, UPPER_FROM], UPPER, take.fps, take.a.name)
    b = Motion(take.b.positions[:, UPPER_FROM], UPPER, take.fps, take.b.name)
    return Interaction(a, b, take.label, take.name, dict(take.meta))


@pytest.fixture(scope="module")
def takes():
    return synthesize("handshake", takes=3, seed=0, frames=60)


@pytest.fixture(scope="module")
def bundle(takes):
    return train_model(takes, n_states=4, seed=0, parameters=FAST, source="synth:handshake seed 0")


@pytest.fixture(scope="module")
def test_take():
    return synthesize("handshake", takes=1, seed=7, frames=60)[0]


def _bundle_file(tmp_path, bundle):
    path = tmp_path / "model.npz"
    bundle.save(path)
    return path


def _rewrite(path, change_meta=None, drop=()):
    """Rewrite a bundle file with its metadata changed and/or arrays dropped."""
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files if k not in drop}
    meta = json.loads(str(arrays["meta.json"]))
    if change_meta:
        change_meta(meta)
    arrays["meta.json"] = np.array(json.dumps(meta))
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


# ---------------------------------------------------------------------- training


def test_training_keeps_the_paper_steps(bundle, takes):
    n = sum(t.frames for t in takes)
    assert bundle.action == "handshake" and bundle.joints == skeleton.JOINTS
    assert bundle.a_poses.shape == bundle.b_poses.shape == (n, 14, 3)
    assert bundle.lengths.tolist() == [60, 60, 60]
    assert bundle.pca_a.mean_.shape == bundle.pca_b.mean_.shape == (42,)
    assert bundle.pca_a.explained_variance_ratio_.sum() >= 0.95 - 1e-9
    assert bundle.pca_b.explained_variance_ratio_.sum() >= 0.95 - 1e-9
    assert bundle.hmm.n_states == bundle.dual.hmm_a_.n_states == 4
    assert bundle.hmm.means_.shape == (4, bundle.pca_a.n_components_)
    assert bundle.dual.means_b_.shape == (4, bundle.pca_b.n_components_)


def test_a_frames_are_body_frame_poses(bundle, takes):
    local = body_frame.to_body_frame(takes[0].a.positions)[0]
    np.testing.assert_allclose(bundle.a_poses[:60], local)


def test_placement_and_stature_facts(bundle, takes):
    stature = bundle.info["stature"]
    np.testing.assert_allclose(stature["per_take"], [skeleton.height(t.a.positions) for t in takes])
    assert bundle.stature == pytest.approx(np.mean(stature["per_take"]))
    forward, _ = bundle.info["b_root_offset"]
    assert 0.4 < forward < 1.5  # the partner stands in front of A
    assert abs(abs(bundle.info["b_heading_offset"]) - np.pi) < 0.5  # facing A


def test_placement_is_normalised_to_the_typical_offset(bundle):
    roots = body_frame.root_position(bundle.b_poses, bundle.joints)
    per_take = [r.mean(axis=0) for r in np.split(roots, np.cumsum(bundle.lengths)[:-1])]
    np.testing.assert_allclose(per_take, np.repeat([bundle.info["b_root_offset"]], 3, axis=0), atol=1e-9)


def test_training_rejects_mixed_actions(takes):
    push = synthesize("push", takes=1, seed=0, frames=60)
    with pytest.raises(InputError, match="one action"):
        train_model(takes + push, n_states=3, parameters=FAST)


def test_training_rejects_too_many_states(takes):
    with pytest.raises(InputError, match="n_states"):
        train_model(takes[:1], n_states=500, parameters=FAST)


# ---------------------------------------------------------------------- generation


def test_generation_shapes_and_methods(bundle, test_take):
    a = test_take.a.positions
    for out in (bundle.generate(a), bundle.generate(a, method="paper"), bundle.generate(a, lag=5),
                bundle.nearest_neighbour(a), bundle.state_mean(a), bundle.mean_pose(a)):
        assert out.shape == a.shape and np.isfinite(out).all()


def test_generating_a_training_take_gives_back_its_partner(bundle, takes):
    """A training take's own A leads the trellis along that take: its B comes back."""
    a = takes[1].a.positions
    expected = bundle._place(bundle.b_poses[60:120], *bundle.reference_frame(a))
    generated = bundle.generate(a)
    random_rows = np.random.default_rng(0).integers(0, len(bundle.b_poses), size=60)
    random = bundle._place(bundle.b_poses[random_rows], *bundle.reference_frame(a))
    assert mpjpe(generated, expected) < 0.02
    assert mpjpe(random, expected) > 5 * mpjpe(generated, expected)


def test_nearest_neighbour_copies_training_frames(bundle, test_take):
    a = test_take.a.positions
    out = bundle.nearest_neighbour(a)
    root, heading = bundle.reference_frame(a)
    local = skeleton.to_local(out, root, heading).reshape(len(a), -1)
    rows = bundle.b_poses.reshape(len(bundle.b_poses), -1)
    distance = np.linalg.norm(local[:, None, :] - rows[None], axis=-1).min(axis=1)
    assert distance.max() < 1e-9


def test_friend_moves_with_the_real_person(bundle, test_take):
    """Moving and turning A in the world moves and turns the friend the same way."""
    a = test_take.a.positions
    root0, heading0 = body_frame.root_position(a[0]), body_frame.heading(a[0])
    local = skeleton.to_local(a, root0, heading0)
    moved = skeleton.to_world(local, root0 + np.array([2.0, -1.0]), heading0 + 1.2)
    expected = skeleton.to_world(skeleton.to_local(bundle.generate(a), root0, heading0),
                                 root0 + np.array([2.0, -1.0]), heading0 + 1.2)
    np.testing.assert_allclose(bundle.generate(moved), expected, atol=1e-6)


def test_online_with_a_long_lag_is_offline(bundle, test_take):
    a = test_take.a.positions
    np.testing.assert_allclose(bundle.generate(a, lag=len(a) + 5), bundle.generate(a), atol=1e-9)


def test_online_friend_streams_one_pose_at_a_time(bundle, test_take):
    a = test_take.a.positions
    online = bundle.online(lag=4)
    emitted = []
    for t, pose in enumerate(a):
        out = online.push(pose)
        assert [frame for frame, _ in out] == ([t - 4] if t >= 4 else [])
        emitted += out
    emitted += online.flush()
    assert [frame for frame, _ in emitted] == list(range(len(a)))
    np.testing.assert_allclose(np.stack([b for _, b in emitted]), bundle.generate(a, lag=4))


def test_a_velocity_over_several_frames_is_causal_and_streams_identically(takes, test_take):
    bundle = train_model(takes, n_states=4, seed=0, parameters=dataclasses.replace(FAST, velocity_frames=3))
    local = np.concatenate([body_frame.to_body_frame(t.a.positions, bundle.joints)[0] for t in takes[:2]])
    lengths = [takes[0].frames, takes[1].frames]
    x = bundle.a_features(local, lengths)
    z, velocity = np.split(x, 2, axis=1)
    np.testing.assert_allclose(z, bundle.a_coefficients(local))
    start = lengths[0]  # the second take starts afresh: no velocity across the boundary
    for first in (0, start):
        np.testing.assert_array_equal(velocity[first], 0.0)
        np.testing.assert_allclose(velocity[first + 2], (z[first + 2] - z[first]) / 2)
        np.testing.assert_allclose(velocity[first + 7], (z[first + 7] - z[first + 4]) / 3)
    a = test_take.a.positions
    np.testing.assert_allclose(bundle.generate(a, lag=len(a)), bundle.generate(a), atol=1e-9)


def test_online_paper_method_is_refused(bundle, test_take):
    with pytest.raises(InputError, match="viterbi"):
        bundle.generate(test_take.a.positions, method="paper", lag=3)


def test_generation_rejects_another_joint_set(bundle, test_take):
    with pytest.raises(InputError, match="joint set"):
        bundle.generate(test_take.a.positions[:, :8])


def test_smooth_heading_is_a_causal_low_pass():
    heading = np.r_[np.zeros(30), np.full(60, 1.0)]
    smooth = smooth_heading(heading, fps=30.0, time_constant_s=1.0)
    np.testing.assert_allclose(smooth[:30], 0.0)
    assert 0.55 < smooth[59] < 0.7  # one time constant after the step: 1 - 1/e
    np.testing.assert_allclose(smooth_heading(heading, 30.0, 0.0), heading)
    # unwrapped: a heading crossing ±pi is not filtered through zero
    wrapped = np.angle(np.exp(1j * np.linspace(3.0, 3.4, 20)))
    assert np.all(np.diff(smooth_heading(wrapped, 30.0, 0.5)) >= 0)


def test_smooth_heading_comes_back_from_a_front_back_flip():
    """A tracker's one-frame front/back flip, 7°, 162°, −20°: the jump back is more than half
    a turn, so unwrapping counts the flip as a full turn, and a filter of the unwrapped heading
    chases it for seconds (it carried the friend once around the person over 100 frames).
    Turning the short way each step, the filter hardly notices the flip."""
    heading = np.radians(np.r_[np.full(30, 7.0), 162.0, np.full(90, -20.0)])
    smooth = np.degrees(smooth_heading(heading, fps=30.0, time_constant_s=1.0))
    assert np.all((smooth > -21) & (smooth < 13))  # the flip moves it by 5° at most
    assert abs(smooth[-1] + 20) < 2
    unwrapped = np.degrees(np.unwrap(heading))
    assert unwrapped[-1] > 300  # what the filter would have chased


def test_online_friend_follows_the_same_heading_through_a_flip(bundle, test_take):
    from pipeline.models.bundle import OnlineFriend

    a = test_take.a.positions.copy()
    flipped = slice(20, 35)  # A turned half around for half a second, about its root
    root = a[flipped].mean(axis=1, keepdims=True)
    a[flipped] = root + (a[flipped] - root) * np.array([-1.0, 1.0, -1.0])
    online = OnlineFriend(bundle, lag=4)
    streamed = [pose for _, pose in sum((online.push(p) for p in a), [])] + [pose for _, pose in online.flush()]
    np.testing.assert_allclose(np.array(streamed), bundle.generate(a, lag=4), atol=1e-9)


@pytest.mark.parametrize("joint_set", ["canonical", "upper"])
def test_any_joint_set(joint_set):
    train = synthesize("push", takes=2, seed=1, frames=50)
    test = synthesize("push", takes=1, seed=2, frames=50)[0]
    if joint_set == "upper":
        train, test = [upper_body(t) for t in train], upper_body(test)
    bundle = train_model(train, n_states=3, parameters=FAST)
    assert bundle.joints == test.joints
    assert (bundle.info["stature"] is None) == (joint_set == "upper")
    for out in (bundle.generate(test.a.positions), bundle.generate(test.a.positions, lag=3),
                bundle.nearest_neighbour(test.a.positions), bundle.state_mean(test.a.positions)):
        assert out.shape == test.b.positions.shape and np.isfinite(out).all()
    # the friend is generated in front of A, not on top of them
    gap = np.linalg.norm(body_frame.root_position(bundle.generate(test.a.positions), test.joints)
                         - body_frame.root_position(test.a.positions, test.joints), axis=-1)
    assert gap.min() > 0.3


# ---------------------------------------------------------------------- the file


def test_round_trip_gives_identical_generation(tmp_path, bundle, test_take):
    loaded = ModelBundle.load(_bundle_file(tmp_path, bundle))
    a = test_take.a.positions
    for name, kwargs in (("generate", {}), ("generate", {"method": "paper"}), ("generate", {"lag": 6}),
                         ("nearest_neighbour", {}), ("state_mean", {}), ("mean_pose", {})):
        np.testing.assert_array_equal(getattr(loaded, name)(a, **kwargs), getattr(bundle, name)(a, **kwargs))
    assert loaded.metadata() == bundle.metadata()


def test_metadata(tmp_path, bundle):
    meta = ModelBundle.load(_bundle_file(tmp_path, bundle)).metadata()
    assert meta["format"] == FORMAT and meta["version"] == VERSION
    assert meta["joints"] == list(skeleton.JOINTS) and meta["fps"] == 30.0 and meta["action"] == "handshake"
    assert meta["n_states"] == 4
    assert meta["components"] == {"a": bundle.pca_a.n_components_, "b": bundle.pca_b.n_components_}
    assert meta["source"] == "synth:handshake seed 0" and meta["created"]
    assert meta["parameters"]["n_iter"] == 10


def test_a_file_without_the_newer_parameters_generates_as_it_was_made(tmp_path, bundle):
    path = _bundle_file(tmp_path, bundle)
    _rewrite(path, lambda meta: [meta["parameters"].pop(k) for k in ("n_carried", "velocity_frames")])
    loaded = ModelBundle.load(path)
    assert loaded.parameters.n_carried == 0 and loaded.parameters.velocity_frames == 1


def test_a_file_with_a_dropped_training_parameter_still_loads(tmp_path, bundle):
    path = _bundle_file(tmp_path, bundle)
    _rewrite(path, lambda meta: meta["parameters"].update(normalise_stature=False))  # written before it was dropped
    assert ModelBundle.load(path).parameters == bundle.parameters


def test_file_is_loaded_without_pickle(tmp_path, bundle):
    with np.load(_bundle_file(tmp_path, bundle), allow_pickle=False) as npz:
        assert all(npz[k].dtype != object for k in npz.files)


def test_newer_version_is_refused(tmp_path, bundle):
    path = _bundle_file(tmp_path, bundle)
    _rewrite(path, lambda meta: meta.update(version=VERSION + 1))
    with pytest.raises(InputError, match="version") as error:
        ModelBundle.load(path)
    assert str(path) in str(error.value)


def test_other_format_is_refused(tmp_path, takes):
    from pipeline.mocap.native import save_interactions

    path = tmp_path / "takes.npz"
    save_interactions(path, takes)
    with pytest.raises(InputError, match="model bundle") as error:
        ModelBundle.load(path)
    assert str(path) in str(error.value)


@pytest.mark.parametrize("cut", [0.5, 0.9])
def test_truncated_file_is_refused(tmp_path, bundle, cut):
    path = _bundle_file(tmp_path, bundle)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(InputError) as error:
        ModelBundle.load(path)
    assert str(path) in str(error.value)


def test_garbage_and_missing_files_are_refused(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all" * 10)
    with pytest.raises(InputError, match="garbage.npz"):
        ModelBundle.load(garbage)
    with pytest.raises(InputError, match="not found"):
        ModelBundle.load(tmp_path / "absent.npz")


def test_missing_arrays_are_refused(tmp_path, bundle):
    path = _bundle_file(tmp_path, bundle)
    _rewrite(path, drop=("frames.b",))
    with pytest.raises(InputError, match="corrupt"):
        ModelBundle.load(path)
    path = _bundle_file(tmp_path, bundle)
    _rewrite(path, drop=("dual.means_b",))
    with pytest.raises(InputError, match="corrupt"):
        ModelBundle.load(path)


def test_inconsistent_frames_are_refused(tmp_path, bundle):
    path = _bundle_file(tmp_path, bundle)
    _rewrite(path, lambda meta: meta.update(joints=meta["joints"][:8]))
    with pytest.raises(InputError, match="corrupt"):
        ModelBundle.load(path)


def test_saving_into_a_missing_folder_is_refused(tmp_path, bundle):
    with pytest.raises(InputError, match="does not exist"):
        bundle.save(tmp_path / "no" / "such" / "model.npz")
