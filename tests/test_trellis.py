"""Trellis generation of the friend (offline Viterbi, the paper's method) and the online fixed-lag window."""

import itertools

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from pipeline.errors import InputError
from pipeline.models.online import OnlineTrellis
from pipeline.models.trellis import TrellisGenerator

TRAINING_SPEEDS = (0.10, 0.12, 0.14, 0.11, 0.13)  # radians of gesture phase a frame, one take each
TAKE_FRAMES = 120


def _take(rng, frames, speed, start, noise):
    """One synthetic take: ``(a (frames, 4), b (frames, 3))``.

    A's arm goes out and back along almost the same path (the cosines are symmetric in the
    phase; only a weak sine tells the two halves apart), while B lags behind A, so B is not a
    function of A's current pose: the nearest A frame often belongs to the wrong half, and only
    continuity over time resolves it.
    """
    s = start + speed * np.arange(frames)
    a = np.stack([np.cos(s), np.cos(2 * s), 0.7 * np.cos(3 * s), 0.3 * np.sin(s)], axis=1)
    b = np.stack([np.cos(s - 0.6), np.sin(s - 0.6), 0.5 * np.sin(2 * s - 1.0)], axis=1)
    return a + noise * rng.normal(size=a.shape), b


def _training(seed=0):
    rng = np.random.default_rng(seed)
    takes = [_take(rng, TAKE_FRAMES, speed, start, 0.01) for start, speed in enumerate(TRAINING_SPEEDS)]
    a = np.concatenate([t[0] for t in takes])
    b = np.concatenate([t[1] for t in takes])
    return a, b, [TAKE_FRAMES] * len(takes)


def _held_out(seed, frames=300):
    """A new take at an unseen speed with tracking noise on A: ``(a_input, true_b)``."""
    return _take(np.random.default_rng(100 + seed), frames, 0.124, 0.5, 0.05)


def _rms(predicted, truth):
    return float(np.sqrt(np.mean(np.sum((predicted - truth) ** 2, axis=1))))


def _stream(online, a_input):
    out = []
    for pose in a_input:
        out += online.push(pose)
    return out + online.flush()


@pytest.fixture(scope="module")
def training():
    return _training()


# ---------------------------------------------------------------------------- training data


def test_fit_records_successors_within_takes_and_training_velocities():
    a = np.arange(12.0).reshape(6, 2) ** 1.5
    b = np.array([[0.0], [1.0], [3.0], [10.0], [20.0], [22.0]])
    g = TrellisGenerator().fit(a, b, lengths=[3, 1, 2])
    assert g.successor_.tolist() == [1, 2, -1, -1, 5, -1]
    # Inside a take the step to the next row; at a take's end the step into it; 0 for a one-frame take.
    assert g.velocity_[:, 0].tolist() == [1.0, 2.0, 2.0, 0.0, 2.0, 2.0]
    assert g.step_scale_ == pytest.approx(np.sqrt((1 + 4 + 4) / 3))


def test_candidates_are_the_nearest_a_frames_in_mahalanobis_distance(training):
    a, b, lengths = training
    g = TrellisGenerator(n_candidates=5).fit(a, b, lengths)
    a_input, _ = _held_out(0, frames=20)
    rows, d4 = g.candidates_with_distances(a_input)
    assert rows.shape == d4.shape == (20, 5)
    inverse = np.linalg.inv(np.cov(a, rowvar=False))
    expected = cdist(a_input, a, metric="mahalanobis", VI=inverse)
    np.testing.assert_array_equal(rows, np.argsort(expected, axis=1)[:, :5])
    np.testing.assert_allclose(d4, np.sort(expected, axis=1)[:, :5], rtol=1e-9)
    np.testing.assert_array_equal(g.candidates(a_input), rows)


def test_more_candidates_than_training_rows_uses_them_all():
    rng = np.random.default_rng(1)
    g = TrellisGenerator(n_candidates=50).fit(rng.normal(size=(7, 2)), rng.normal(size=(7, 3)))
    rows = g.candidates(rng.normal(size=(4, 2)))
    assert rows.shape == (4, 7)
    assert all(sorted(r) == list(range(7)) for r in rows.tolist())


# ---------------------------------------------------------------------------- the two methods


def test_viterbi_finds_the_cheapest_path_through_the_lattice():
    rng = np.random.default_rng(2)
    a, b = np.cumsum(rng.normal(size=(12, 3)), axis=0), rng.normal(size=(12, 2))
    g = TrellisGenerator(n_candidates=3, blend_frames=0).fit(a, b, lengths=[5, 7])
    a_input = a[[2, 3, 9, 10, 4]] + 0.3 * rng.normal(size=(5, 3))
    g.generate(a_input)
    lattice = g.candidates(a_input)
    best = min(g.path_cost(a_input, lattice[np.arange(5), list(p)]) for p in itertools.product(range(3), repeat=5))
    assert g.cost_ == pytest.approx(best)
    assert g.path_cost(a_input, g.indices_) == pytest.approx(best)


def test_paper_cost_is_its_product_error_along_the_path(training):
    a, b, lengths = training
    g = TrellisGenerator(method="paper", continuity_weight=0.5, velocity_weight=2.0, timeline_weight=3.0).fit(a, b, lengths)
    a_input, _ = _held_out(0, frames=40)
    g.generate(a_input)
    rows = g.indices_
    d4 = np.linalg.norm(g.whiten(a_input) - g.whiten(a[rows]), axis=1)
    errors = [d4[0]]
    for t in range(1, len(rows)):
        d1, d2, d3 = (d[0, 0] for d in g.continuity_terms(rows[t - 1 : t], rows[t : t + 1]))
        errors.append((0.5 * d1 + 2.0 * d2 + 3.0 * d3) * d4[t])
    assert g.cost_ == pytest.approx(sum(errors))


def test_viterbi_path_costs_no_more_than_the_paper_path(training):
    a, b, lengths = training
    a_input, _ = _held_out(0)
    viterbi = TrellisGenerator(method="viterbi").fit(a, b, lengths)
    paper = TrellisGenerator(method="paper").fit(a, b, lengths)
    viterbi.generate(a_input)
    paper.generate(a_input)
    assert viterbi.path_cost(a_input, viterbi.indices_) == pytest.approx(viterbi.cost_)
    assert viterbi.cost_ < paper.path_cost(a_input, paper.indices_)


def test_generated_b_is_closer_to_the_truth_than_a_nearest_neighbour_copy(training):
    a, b, lengths = training
    g = TrellisGenerator().fit(a, b, lengths)
    generated, copied = [], []
    for seed in range(3):
        a_input, true_b = _held_out(seed)
        generated.append(_rms(g.generate(a_input), true_b))
        copied.append(_rms(b[g.candidates(a_input)[:, 0]], true_b))  # the B paired with the nearest A
    assert np.mean(generated) < 0.7 * np.mean(copied)
    assert np.mean(generated) < 0.1  # B's coordinates span about ±1


@pytest.mark.parametrize("method", ["viterbi", "paper"])
def test_without_blending_every_output_row_is_a_training_row(training, method):
    a, b, lengths = training
    g = TrellisGenerator(method=method, blend_frames=0).fit(a, b, lengths)
    a_input, _ = _held_out(1, frames=60)
    out = g.generate(a_input)
    assert out.shape == (60, 3)
    assert g.indices_.shape == (60,)
    np.testing.assert_array_equal(out, b[g.indices_])


def test_blending_eases_out_seams_and_leaves_clean_stretches_alone(training):
    a, b, lengths = training
    a_input, _ = _held_out(2)
    raw = TrellisGenerator(blend_frames=0).fit(a, b, lengths)
    blended = TrellisGenerator(blend_frames=4).fit(a, b, lengths)
    raw_out, out = raw.generate(a_input), blended.generate(a_input)
    rows = blended.indices_
    np.testing.assert_array_equal(rows, raw.indices_)
    seams = np.flatnonzero(blended.successor_[rows[:-1]] != rows[1:]) + 1
    assert len(seams) > 0
    since_seam = np.array([t - seams[seams <= t].max() if np.any(seams <= t) else 10**6 for t in range(len(rows))])
    clean = since_seam >= 4
    np.testing.assert_array_equal(out[clean], raw_out[clean])
    # At a seam the output carries on with the old take's motion instead of popping ...
    np.testing.assert_allclose(out[seams] - out[seams - 1], blended.velocity_[rows[seams - 1]], atol=1e-12)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    raw_steps = np.linalg.norm(np.diff(raw_out, axis=0), axis=1)
    assert steps.max() < raw_steps.max()
    # ... and the offset eases out: it shrinks over the frames after a seam.
    offset = np.linalg.norm(out - raw_out, axis=1)
    lone = [t for t in seams if np.all(np.abs(seams[seams != t] - t) > 4)]
    assert lone
    for t in lone:
        assert np.all(np.diff(offset[t : t + 5]) <= 1e-12)


def test_feature_sizes_of_different_joint_sets():
    """A: 8 upper-body joints (24 features); B: the 14-vertex body (42 features)."""
    rng = np.random.default_rng(3)
    s = np.concatenate([0.1 * np.arange(80), 0.12 * np.arange(70) + 1.0])
    a = np.cos(np.outer(s, rng.uniform(0.5, 2, 24)) + rng.uniform(0, 6, 24)) + 0.01 * rng.normal(size=(150, 24))
    b = np.sin(np.outer(s, rng.uniform(0.5, 2, 42)) + rng.uniform(0, 6, 42))
    g = TrellisGenerator(n_candidates=8, blend_frames=0).fit(a, b, lengths=[80, 70])
    a_input = a[10:50] + 0.02 * rng.normal(size=(40, 24))
    out = g.generate(a_input)
    assert out.shape == (40, 42)
    np.testing.assert_array_equal(out, b[g.indices_])
    online = np.stack([frame for _, frame in _stream(OnlineTrellis(g, lag=40), a_input)])
    np.testing.assert_array_equal(online, out)


# ---------------------------------------------------------------------------- carried successors


def _seams(g):
    rows = g.indices_
    return int(np.sum(g.successor_[rows[:-1]] != rows[1:]))


@pytest.mark.parametrize("method", ["viterbi", "paper"])
def test_carried_successors_join_the_nearest_candidates(training, method):
    a, b, lengths = training
    g = TrellisGenerator(method=method, n_candidates=6, n_carried=3).fit(a, b, lengths)
    a_input, _ = _held_out(0, frames=50)
    g.generate(a_input)
    nearest = g.candidates(a_input)
    np.testing.assert_array_equal(g.columns_[0], nearest[0])
    extra_rows = 0
    for t in range(1, len(a_input)):
        column = g.columns_[t]
        np.testing.assert_array_equal(column[:6], nearest[t])
        extra = column[6:]
        assert len(extra) <= 3 and len(set(column.tolist())) == len(column)
        assert set(extra.tolist()) <= set(g.successor_[g.columns_[t - 1]].tolist())
        extra_rows += len(extra)
    assert extra_rows > 0  # the nearest frames alone often miss a take's next frame


def test_viterbi_finds_the_cheapest_path_through_the_carried_lattice():
    rng = np.random.default_rng(2)
    a, b = np.cumsum(rng.normal(size=(12, 3)), axis=0), rng.normal(size=(12, 2))
    g = TrellisGenerator(n_candidates=2, n_carried=2, blend_frames=0).fit(a, b, lengths=[5, 7])
    a_input = a[[2, 3, 9, 10, 4]] + 0.3 * rng.normal(size=(5, 3))
    g.generate(a_input)
    best = min(g.path_cost(a_input, np.array(path)) for path in itertools.product(*g.columns_))
    assert g.cost_ == pytest.approx(best)
    assert g.path_cost(a_input, g.indices_) == pytest.approx(best)


def test_carrying_successors_keeps_to_the_takes(training):
    """The lattice with carried rows contains the nearest-only one: its best path costs no
    more, and with the timeline priced it follows takes instead of seaming between them."""
    a, b, lengths = training
    nearest_only = TrellisGenerator(n_candidates=8, timeline_weight=10.0).fit(a, b, lengths)
    carried = TrellisGenerator(n_candidates=8, n_carried=8, timeline_weight=10.0).fit(a, b, lengths)
    for seed in range(2):
        a_input, _ = _held_out(seed, frames=150)
        nearest_only.generate(a_input)
        carried.generate(a_input)
        assert carried.cost_ <= nearest_only.cost_ + 1e-9
        assert _seams(carried) < _seams(nearest_only)


# ---------------------------------------------------------------------------- online fixed lag


@pytest.mark.parametrize("blend_frames", [0, 4])
@pytest.mark.parametrize("extra_lag", [0, 7])
@pytest.mark.parametrize("n_carried", [0, 8])
def test_online_equals_offline_when_the_lag_covers_the_input(training, blend_frames, extra_lag, n_carried):
    a, b, lengths = training
    g = TrellisGenerator(blend_frames=blend_frames, n_carried=n_carried).fit(a, b, lengths)
    a_input, _ = _held_out(3, frames=120)
    offline = g.generate(a_input)
    online = OnlineTrellis(g, lag=len(a_input) + extra_lag)
    assert all(online.push(pose) == [] for pose in a_input)
    emitted = online.flush()
    assert [t for t, _ in emitted] == list(range(len(a_input)))
    np.testing.assert_array_equal(np.stack([frame for _, frame in emitted]), offline)


def test_online_emits_each_frame_lag_frames_late_in_order(training):
    a, b, lengths = training
    online = OnlineTrellis(TrellisGenerator().fit(a, b, lengths), lag=3)
    a_input, _ = _held_out(4, frames=20)
    counts = [[t for t, _ in online.push(pose)] for pose in a_input]
    assert counts[:3] == [[], [], []]
    assert counts[3:] == [[t] for t in range(17)]
    rest = online.flush()
    assert [t for t, _ in rest] == [17, 18, 19]
    assert all(frame.shape == (3,) for _, frame in rest)
    assert online.flush() == []


@pytest.mark.parametrize("n_carried", [0, 8])
def test_online_with_a_short_lag_is_about_as_good_as_offline(training, n_carried):
    a, b, lengths = training
    g = TrellisGenerator(n_carried=n_carried).fit(a, b, lengths)
    offline, online = [], []
    for seed in range(4):
        a_input, true_b = _held_out(seed)
        offline.append(_rms(g.generate(a_input), true_b))
        online.append(_rms(np.stack([frame for _, frame in _stream(OnlineTrellis(g, lag=10), a_input)]), true_b))
    assert np.mean(online) <= 1.1 * np.mean(offline)


def test_online_keeps_only_the_window_and_starts_over_after_flush(training):
    a, b, lengths = training
    online = OnlineTrellis(TrellisGenerator().fit(a, b, lengths), lag=10)
    a_input, _ = _held_out(5, frames=200)
    first = _stream(online, a_input[:150])
    for pose in a_input[:150]:
        online.push(pose)
        assert len(online._columns) <= 11
    online.reset()
    second = _stream(online, a_input[:150])
    assert [t for t, _ in second] == list(range(150))
    for (_, x), (_, y) in zip(first, second):
        np.testing.assert_array_equal(x, y)


# ---------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"method": "beam"}, "method"),
        ({"n_candidates": 0}, "n_candidates"),
        ({"n_carried": -1}, "n_carried"),
        ({"blend_frames": -1}, "blend_frames"),
        ({"velocity_weight": -1.0}, "velocity_weight"),
        ({"covariance_floor": 0.0}, "covariance_floor"),
    ],
)
def test_bad_parameters_are_named(kwargs, name):
    with pytest.raises(InputError, match=name):
        TrellisGenerator(**kwargs)


def test_bad_training_and_input_arrays_are_named(training):
    a, b, lengths = training
    with pytest.raises(ValueError, match="a_frames"):
        TrellisGenerator().fit(a[:, 0], b)
    with pytest.raises(ValueError, match="b_frames"):
        TrellisGenerator().fit(a, b[:-1])
    with pytest.raises(ValueError, match="lengths"):
        TrellisGenerator().fit(a, b, lengths=[100, 100])
    with pytest.raises(ValueError, match="a_covariance"):
        TrellisGenerator().fit(a, b, a_covariance=np.eye(3))
    with pytest.raises(ValueError, match="a_frames"):
        TrellisGenerator().fit(np.nan * a, b)
    g = TrellisGenerator().fit(a, b, lengths)
    with pytest.raises(ValueError, match="a_input"):
        g.generate(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="a_input"):
        g.candidates(np.zeros(4))
    with pytest.raises(ValueError, match="a_pose"):
        OnlineTrellis(g).push(np.zeros((1, 4)))
    with pytest.raises(ValueError, match="lag"):
        OnlineTrellis(g, lag=-1)
    with pytest.raises(ValueError, match="generator"):
        OnlineTrellis(TrellisGenerator(method="paper").fit(a, b, lengths))
    with pytest.raises(RuntimeError, match="not fitted"):
        TrellisGenerator().generate(a)
