"""The generation evaluation: report keys, figures that make sense, folds."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.evaluation.generation import (
    METHODS,
    cross_validate,
    evaluate_generation,
    group_of,
    summarise,
    train_models,
)
from pipeline.evaluation.metrics import mpjpe
from pipeline.mocap.synth import ACTIONS, synthesize
from pipeline.models.bundle import TrainingParameters
from pipeline.motion import Interaction

FAST = TrainingParameters(n_iter=10)
METRICS = {"mpjpe_mm", "root_relative_mpjpe_mm", "placement_error_mm", "fd", "contact_hit", "contact_onset_error_s",
           "penetration_frames", "contact_error_mm", "contact_abs_error_mm", "jerk_ratio", "recognised"}


def _takes(seed: int, takes: int, frames: int = 60):
    return [t for action in ACTIONS for t in synthesize(action, takes=takes, seed=seed, frames=frames)]


@pytest.fixture(scope="module")
def train():
    return _takes(seed=0, takes=3)


@pytest.fixture(scope="module")
def test():
    return _takes(seed=500, takes=1)


@pytest.fixture(scope="module")
def result(train, test):
    return evaluate_generation(train, test, seed=0, n_states=4, lag=5, parameters=FAST)


def _check_report(report, takes):
    assert set(report) == {"takes", "frames", "real", "methods"}
    assert report["takes"] == len(takes) and report["frames"] == sum(t.frames for t in takes)
    assert set(report["real"]) == {"recognised", "fd_real_vs_real", "contact_hit", "contact_onset_error_s",
                                   "penetration_frames"}
    assert set(report["methods"]) == set(METHODS)
    for figures in report["methods"].values():
        assert set(figures) == METRICS
        assert figures["mpjpe_mm"] > 0 and figures["jerk_ratio"] > 0
        assert 0.0 <= figures["recognised"] <= 1.0
        assert figures["fd"] >= 0 and 0.0 <= figures["penetration_frames"] <= 1.0
        assert figures["root_relative_mpjpe_mm"] > 0 and figures["placement_error_mm"] > 0


def test_report_keys(result, test):
    assert set(result) == {"actions", "overall", "parameters"}
    assert set(result["actions"]) == set(ACTIONS)
    _check_report(result["overall"], test)
    for action, report in result["actions"].items():
        _check_report(report, [t for t in test if t.label == action])
    assert result["parameters"]["n_states"] == 4 and result["parameters"]["lag"] == 5


def test_real_partners_are_recognised(result):
    assert result["overall"]["real"]["recognised"] >= 2 / 3


def test_the_trellis_friend_beats_the_baselines(result):
    """What generation promises, on the small fixture (measured: the trellis 113 mm, jerk 2.4x the
    real partner's with the contact correction, recognised 1.0; nearest-neighbour copy 135 mm and
    17x the real partner's jerk, state means 126 mm, mean pose 132 mm): the friend is closer to
    the real partner than every baseline, far smoother than copying the nearest frames, online
    within 1.5x of offline, and recognised as the action it answers."""
    methods = result["overall"]["methods"]
    viterbi = methods["trellis_viterbi"]
    for baseline in ("nearest_neighbour", "state_mean", "mean_pose"):
        assert viterbi["mpjpe_mm"] < methods[baseline]["mpjpe_mm"]
    assert viterbi["mpjpe_mm"] < 170
    assert viterbi["jerk_ratio"] < 3.7 and methods["nearest_neighbour"]["jerk_ratio"] > 3 * viterbi["jerk_ratio"]
    assert methods["online_viterbi"]["mpjpe_mm"] < 1.5 * viterbi["mpjpe_mm"]
    assert viterbi["recognised"] == 1.0


def test_trellis_beats_a_random_partner(train, test):
    """The trellis's friend is far closer to the real partner than random training frames."""
    models = train_models(train, n_states=4, parameters=FAST)
    rng = np.random.default_rng(0)
    for take in test:
        bundle = models[take.label]
        a = take.a.positions
        random = bundle._place(bundle.b_poses[rng.integers(0, len(bundle.b_poses), size=len(a))], *bundle.reference_frame(a))
        assert mpjpe(bundle.generate(a), take.b.positions) < 0.8 * mpjpe(random, take.b.positions)


def test_overall_is_the_frame_weighted_mean(result):
    overall = result["overall"]["methods"]["trellis_viterbi"]["mpjpe_mm"]
    per_action = [(r["methods"]["trellis_viterbi"]["mpjpe_mm"], r["frames"]) for r in result["actions"].values()]
    assert overall == pytest.approx(np.average([m for m, _ in per_action], weights=[n for _, n in per_action]))


def test_no_contact_figure_without_contact(train):
    """An action without contact (waving, say) reports no contact error."""
    def as_waving(takes):
        return [Interaction(t.a, t.b, "waving", t.name, dict(t.meta)) for t in takes]
    train = as_waving([t for t in train if t.label == "handshake"]) + [t for t in train if t.label == "push"]
    test = as_waving(synthesize("handshake", takes=1, seed=9, frames=60))
    result = evaluate_generation(train, test, n_states=3, lag=3, parameters=FAST)
    for figures in result["overall"]["methods"].values():
        assert figures["contact_error_mm"] is None and figures["contact_abs_error_mm"] is None


def test_one_action_means_no_classifier():
    train = synthesize("pull", takes=2, seed=0, frames=50)
    test = synthesize("pull", takes=1, seed=3, frames=50)
    report = evaluate_generation(train, test, n_states=3, lag=3, parameters=FAST)["overall"]
    assert report["real"]["recognised"] is None
    assert all(m["recognised"] is None for m in report["methods"].values())
    assert report["methods"]["trellis_viterbi"]["contact_error_mm"] is not None


def test_untrained_action_is_refused(train):
    with pytest.raises(InputError, match="no training takes"):
        evaluate_generation([t for t in train if t.label != "pull"], synthesize("pull", takes=1, seed=3, frames=50),
                            n_states=3, parameters=FAST)


def test_summarise_signed_contact_error():
    touch = {"penetration": 0.0, "contact_hits": None, "contact_frames": None, "onset_error": None}
    split = {"root_relative_mpjpe": 0.05, "placement_error": 0.05, "features": None}
    record = {"label": "push", "frames": 10, "space": 0,
              "real": {"jerk": 2.0, "recognised": True, "features": None, **touch},
              "methods": {"trellis_viterbi": {"mpjpe": 0.1, "contact": 0.05, "jerk": 4.0, "recognised": False,
                                              **split, **touch}}}
    other = {**record, "methods": {"trellis_viterbi": {"mpjpe": 0.3, "contact": -0.01, "jerk": 2.0, "recognised": True,
                                                       **split, **touch, "contact_hits": 3, "contact_frames": 4,
                                                       "onset_error": 0.5, "penetration": 0.5}}}
    figures = summarise([record, other])["methods"]["trellis_viterbi"]
    assert figures["contact_hit"] == 0.75 and figures["contact_onset_error_s"] == 0.5
    assert figures["penetration_frames"] == pytest.approx(0.25) and figures["fd"] is None
    assert figures["mpjpe_mm"] == pytest.approx(200.0)
    assert figures["contact_error_mm"] == pytest.approx(20.0)
    assert figures["contact_abs_error_mm"] == pytest.approx(30.0)
    assert figures["jerk_ratio"] == pytest.approx(1.5)
    assert figures["recognised"] == 0.5


def test_groups():
    take = synthesize("push", takes=2, seed=4, frames=30)[1]
    assert group_of(take) == "seed 4 take 1"
    paired = Interaction(take.a, take.b, "shaking", "x", {"pair": 3, "rec": 1})
    assert group_of(paired) == 3


def test_leave_one_out_folds():
    data = [t for action in ("handshake", "push") for t in synthesize(action, takes=3, seed=0, frames=50)]
    result = cross_validate(data, seed=0, n_states=3, lag=3, parameters=FAST)
    assert [f["held_out"] for f in result["folds"]] == [f"seed 0 take {k}" for k in range(3)]
    assert all(f["takes"] == 2 for f in result["folds"])
    assert result["overall"]["takes"] == len(data)
    assert result["parameters"]["folds"] == "leave-one-pair-out"
    with pytest.raises(InputError, match="folds"):
        cross_validate(data, folds="k-fold")
    with pytest.raises(InputError, match="two"):
        cross_validate(data[:1], n_states=3, parameters=FAST)


@pytest.mark.slow
def test_synthesised_targets():
    """Handshake, push, pull: train seed 0, test seed 1000 (4 takes each, default length and states)."""
    train = _takes(seed=0, takes=4, frames=150)
    test = _takes(seed=1000, takes=4, frames=150)
    overall = evaluate_generation(train, test, seed=0)["overall"]
    methods = overall["methods"]
    viterbi = methods["trellis_viterbi"]["mpjpe_mm"]
    assert viterbi < methods["nearest_neighbour"]["mpjpe_mm"]
    assert viterbi < methods["state_mean"]["mpjpe_mm"]
    assert methods["online_viterbi"]["mpjpe_mm"] <= 1.05 * viterbi  # lag 10: at most 5% worse
    assert methods["trellis_viterbi"]["recognised"] >= overall["real"]["recognised"]


@pytest.mark.slow
@pytest.mark.needs_shared_data
def test_real_pairs_targets(shared_data):
    """hhi-butepage, all four actions: train on pairs 1-3, test on pair 4."""
    from pipeline.mocap.sources import load_interactions_from

    folder = str(shared_data / "hhi-butepage")
    train = load_interactions_from([folder], pairs=[1, 2, 3])
    test = load_interactions_from([folder], pairs=[4])
    result = evaluate_generation(train, test, seed=0, n_states=20)
    methods = result["overall"]["methods"]
    viterbi = methods["trellis_viterbi"]["mpjpe_mm"]
    assert viterbi < methods["nearest_neighbour"]["mpjpe_mm"]
    assert viterbi < methods["state_mean"]["mpjpe_mm"]
    assert methods["online_viterbi"]["mpjpe_mm"] <= 1.05 * viterbi  # lag 10: at most 5% worse
    assert methods["trellis_viterbi"]["recognised"] >= result["overall"]["real"]["recognised"]
    assert result["actions"]["waving"]["methods"]["trellis_viterbi"]["contact_error_mm"] is None


@pytest.mark.slow
@pytest.mark.needs_shared_data
def test_carried_successors_let_the_real_friend_follow_the_fist_down(shared_data):
    """hhi-butepage parachute, pairs 1-3 → pair 4: after the fist bump both fists come down
    together. With the nearest candidates alone (32 of them, seam price 3: the earlier
    defaults) the trellis replayed a few training frames over and over, about five seams a
    second, holding B's fist up while A's came down 55-60 cm; with the successors of the
    best paths carried into each column it follows takes down with A."""
    from pipeline.mocap.sources import load_interactions_from
    from pipeline.models.bundle import TrainingParameters, train_model

    folder = str(shared_data / "hhi-butepage")
    train = load_interactions_from([folder], action="parachute", pairs=[1, 2, 3])
    test = load_interactions_from([folder], action="parachute", pairs=[4])
    carried = TrainingParameters(n_candidates=64, n_carried=8, timeline_weight=10.0, velocity_frames=1)
    bundle = train_model(train, n_states=20, parameters=carried)
    trellis = bundle.generator("viterbi")
    for take in test:
        hand = take.joints.index("right_wrist")
        b = bundle.generate(take.a.positions)
        rows = trellis.indices_
        assert np.sum(trellis.successor_[rows[:-1]] != rows[1:]) < 2 * take.frames / bundle.fps  # < 2 seams a second
        bump = int(np.argmax(take.a.positions[:, hand, 1]))  # A's fist at its highest
        a_height, b_height = take.a.positions[bump:, hand, 1], b[bump:, hand, 1]
        assert np.corrcoef(a_height, b_height)[0, 1] > 0.85
        last = len(a_height) // 5
        a_drop = a_height.max() - a_height[-last:].mean()
        assert b_height.max() - b_height[-last:].mean() > 0.8 * a_drop
