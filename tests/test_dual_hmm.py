import io

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.models.dual_hmm import DualHMM, select_n_states
from pipeline.models.hmm import GaussianHMM
from pipeline.models.pca import PCA


def paired_data(n_frames=1500, seed=0):
    """Person A from a 4-state HMM; person B = f(A's hidden state) + noise."""
    rng = np.random.default_rng(seed)
    truth = GaussianHMM(n_states=4, covariance_type="full")
    truth.startprob_ = np.full(4, 0.25)
    transmat = 0.02 * np.ones((4, 4)) + 0.9 * np.eye(4)
    truth.transmat_ = transmat / transmat.sum(axis=1, keepdims=True)
    truth.means_ = np.array([[4.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, 0.0, 4.0], [-3.0, -3.0, -3.0]])
    truth.covars_ = np.repeat(0.5 * np.eye(3)[None], 4, axis=0)
    XA, states = truth.sample(n_frames, random_state=rng)
    b_of_state = np.array([[1.0, 0.0], [0.0, 2.0], [-1.5, 0.5], [2.0, -2.0]])
    XB = b_of_state[states] + 0.1 * rng.standard_normal((n_frames, 2))
    return XA, XB, states, b_of_state


def test_state_mean_sequence_recovers_b_from_a():
    XA, XB, states, b_of_state = paired_data()
    lengths = [500, 700, 300]
    model = DualHMM(n_states=4, init="kmeans", n_iter=50, random_state=0).fit(XA, XB, lengths)
    predicted = model.state_mean_sequence(XA, lengths)
    assert predicted.shape == XB.shape
    # B's noise-free value is recovered from A alone
    assert np.sqrt(np.mean((predicted - b_of_state[states]) ** 2)) < 0.05
    r_squared = 1.0 - np.sum((predicted - XB) ** 2) / np.sum((XB - XB.mean(axis=0)) ** 2)
    assert r_squared > 0.95
    # and on a new take of A that the model has not seen
    XA_new, _, states_new, _ = paired_data(n_frames=400, seed=1)
    assert np.sqrt(np.mean((model.state_mean_sequence(XA_new) - b_of_state[states_new]) ** 2)) < 0.05


def test_transitions_are_shared_with_b():
    XA, XB, _, _ = paired_data(n_frames=600)
    model = DualHMM(n_states=4, covariance_type="diag", init="kmeans", n_iter=20, random_state=0).fit(XA, XB)
    hmm_b = model.hmm_b()
    assert hmm_b.transmat_ is model.hmm_a_.transmat_
    assert hmm_b.startprob_ is model.hmm_a_.startprob_
    assert hmm_b.means_ is model.means_b_ and hmm_b.covars_ is model.covars_b_
    assert hmm_b.covariance_type == "diag" and hmm_b.covars_.shape == (4, 2)
    assert np.isfinite(hmm_b.score(XB))


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_b_gaussians_are_posterior_weighted_averages(covariance_type):
    XA, XB, _, _ = paired_data(n_frames=500)
    floor = 0.02
    model = DualHMM(n_states=5, covariance_type=covariance_type, n_iter=15, covariance_floor=floor,
                    random_state=1).fit(XA, XB)
    gamma = model.state_posteriors(XA)
    for s in range(5):
        weights = gamma[:, s]
        mean = sum(w * x for w, x in zip(weights, XB)) / weights.sum()
        cov = sum(w * np.outer(x - mean, x - mean) for w, x in zip(weights, XB)) / weights.sum()
        assert model.means_b_[s] == pytest.approx(mean, rel=1e-9, abs=1e-12)
        if covariance_type == "full":
            values, vectors = np.linalg.eigh(cov)
            expected = vectors @ np.diag(np.maximum(values, floor)) @ vectors.T
        else:
            expected = np.maximum(np.diag(cov), floor)
        assert model.covars_b_[s] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_round_trip_through_npz():
    XA, XB, _, _ = paired_data(n_frames=400)
    model = DualHMM(n_states=3, n_iter=10, random_state=0).fit(XA, XB)
    buffer = io.BytesIO()
    np.savez(buffer, **model.to_arrays("friend"))
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as arrays:
        assert "friend.a.transmat" in arrays.files and "friend.means_b" in arrays.files
        loaded = DualHMM.from_arrays(arrays, "friend")
    assert np.array_equal(loaded.state_mean_sequence(XA), model.state_mean_sequence(XA))
    assert loaded.hmm_b().score(XB) == pytest.approx(model.hmm_b().score(XB), rel=1e-12)
    arrays = model.to_arrays("friend")
    arrays["friend.covars_b"] = arrays["friend.covars_b"][:2]
    with pytest.raises(InputError, match="friend.covars_b"):
        DualHMM.from_arrays(arrays, "friend")


def test_select_n_states_is_available_here():
    XA, _, _, _ = paired_data(n_frames=800)
    best, scores = select_n_states(XA, candidates=[2, 4], covariance_type="diag", init="kmeans", n_iter=20,
                                   random_state=0)
    assert best == 4 and scores[4] < scores[2]


def test_bad_input_is_reported():
    XA, XB, _, _ = paired_data(n_frames=100)
    with pytest.raises(InputError, match="frame-paired"):
        DualHMM(n_states=3).fit(XA, XB[:-1])
    with pytest.raises(InputError, match="XB"):
        DualHMM(n_states=3).fit(XA, XB[:, 0])
    with pytest.raises(InputError, match="lengths"):
        DualHMM(n_states=3).fit(XA, XB, lengths=[50, 49])
    with pytest.raises(RuntimeError, match="fit"):
        DualHMM().state_mean_sequence(XA)


@pytest.mark.needs_shared_data
def test_real_handshakes_b_follows_a(shared_data):
    """HHI handshakes (real two-person capture): B's state means read along A's decoded states
    predict held-out partners far better than B's average pose."""
    folder = shared_data / "hhi-butepage" / "shaking"
    takes = sorted(folder.glob("pair_*_user_1.txt"))
    if len(takes) < 3:
        pytest.skip(f"needs at least 3 handshake takes (pair_*_user_1.txt + _user_2.txt) in {folder}")
    pairs = []
    for a_file in takes:
        a = np.loadtxt(a_file)[:, 2:] / 1000.0  # drop time delta and joint count; mm -> m
        b = np.loadtxt(a_file.with_name(a_file.name.replace("_user_1", "_user_2")))[:, 2:] / 1000.0
        n = min(len(a), len(b))
        pairs.append((a[:n], b[:n]))
    train, test = pairs[:-2], pairs[-2:]
    XA, XB = np.concatenate([a for a, _ in train]), np.concatenate([b for _, b in train])
    pca_a, pca_b = PCA(0.95).fit(XA), PCA(0.95).fit(XB)
    model = DualHMM(n_states=8, init="kmeans", random_state=0, covariance_floor=1e-5)
    model.fit(pca_a.transform(XA), pca_b.transform(XB), [len(a) for a, _ in train])

    TA, TB = np.concatenate([a for a, _ in test]), np.concatenate([b for _, b in test])
    predicted = pca_b.inverse_transform(model.state_mean_sequence(pca_a.transform(TA), [len(a) for a, _ in test]))
    joint_error = np.linalg.norm((predicted - TB).reshape(len(TB), -1, 3), axis=-1).mean()
    baseline = np.linalg.norm((XB.mean(axis=0) - TB).reshape(len(TB), -1, 3), axis=-1).mean()
    assert joint_error < 0.6 * baseline
