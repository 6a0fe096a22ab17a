import io
import warnings

import numpy as np
import pytest
from needs import dev_module
from scipy.optimize import linear_sum_assignment
from scipy.stats import multivariate_normal

from pipeline.errors import InputError
from pipeline.models import hmm as hmm_module
from pipeline.models.hmm import GaussianHMM, floor_covariances, select_n_states
from pipeline.models.hmm_inference import forward_backward


def known_model(covariance_type="full", n_states=4, n_dims=3, spread=4.0, seed=0) -> GaussianHMM:
    """A sticky HMM with well separated states."""
    rng = np.random.default_rng(seed)
    model = GaussianHMM(n_states=n_states, covariance_type=covariance_type)
    model.startprob_ = np.full(n_states, 1.0 / n_states)
    transmat = rng.random((n_states, n_states)) + 8.0 * np.eye(n_states)
    model.transmat_ = transmat / transmat.sum(axis=1, keepdims=True)
    model.means_ = spread * rng.standard_normal((n_states, n_dims))
    if covariance_type == "full":
        factors = 0.5 * rng.standard_normal((n_states, n_dims, n_dims))
        model.covars_ = factors @ factors.transpose(0, 2, 1) + 0.3 * np.eye(n_dims)
    else:
        model.covars_ = rng.uniform(0.3, 1.5, size=(n_states, n_dims))
    return model


def random_walk(n=500, d=3, seed=0):
    return np.random.default_rng(seed).standard_normal((n, d)).cumsum(axis=0) * 0.2


def reference(model: GaussianHMM, n_iter=1):
    """hmmlearn's GaussianHMM with the same parameters and neutral priors."""
    hmmlearn_hmm = dev_module("hmmlearn.hmm")  # the dev-only reference implementation
    ref = hmmlearn_hmm.GaussianHMM(
        n_components=model.n_states, covariance_type=model.covariance_type, n_iter=n_iter, tol=-np.inf,
        init_params="", params="stmc", covars_prior=0.0, min_covar=0.0,
    )
    ref.startprob_ = model.startprob_.copy()
    ref.transmat_ = model.transmat_.copy()
    ref.means_ = model.means_.copy()
    ref.covars_ = model.covars_.copy()
    return ref


LENGTHS = [180, 1, 95, 224]


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_inference_equals_hmmlearn(covariance_type):
    model = known_model(covariance_type)
    X = np.concatenate([model.sample(n, random_state=i)[0] for i, n in enumerate(LENGTHS)])
    X[300:310] += 3.0  # some frames poorly explained by every state
    ref = reference(model)

    assert model.score(X, LENGTHS) == pytest.approx(ref.score(X, LENGTHS), rel=1e-6)
    loglik, posteriors = model.score_samples(X, LENGTHS)
    ref_loglik, ref_posteriors = ref.score_samples(X, LENGTHS)
    assert loglik == pytest.approx(ref_loglik, rel=1e-6)
    assert posteriors == pytest.approx(ref_posteriors, rel=1e-6, abs=1e-9)
    logprob, states = model.decode(X, LENGTHS)
    ref_logprob, ref_states = ref.decode(X, LENGTHS)
    assert logprob == pytest.approx(ref_logprob, rel=1e-6)
    assert np.array_equal(states, ref_states)
    assert np.array_equal(model.predict(X, LENGTHS), ref_states)


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
def test_one_em_iteration_equals_hmmlearn(covariance_type):
    X = random_walk(n=sum(LENGTHS))
    model = GaussianHMM(n_states=5, covariance_type=covariance_type, n_iter=0, random_state=3).fit(X, LENGTHS)
    ref = reference(model, n_iter=1)
    model.n_iter, model.warm_start, model.covariance_floor = 1, True, 0.0
    model.fit(X, LENGTHS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref.fit(X, LENGTHS)
    assert model.loglik_history_[0] == pytest.approx(ref.monitor_.history[-1], rel=1e-10)
    assert model.startprob_ == pytest.approx(ref.startprob_, rel=1e-6, abs=1e-12)
    assert model.transmat_ == pytest.approx(ref.transmat_, rel=1e-6, abs=1e-12)
    assert model.means_ == pytest.approx(ref.means_, rel=1e-6)
    ref_covars = ref.covars_ if covariance_type == "full" else np.diagonal(ref.covars_, axis1=1, axis2=2)
    assert model.covars_ == pytest.approx(ref_covars, rel=1e-6)
    assert model.score(X, LENGTHS) == pytest.approx(ref.score(X, LENGTHS), rel=1e-6)


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
@pytest.mark.parametrize("init", ["random", "kmeans"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_em_never_decreases_the_likelihood(covariance_type, init, seed):
    if seed == 0:
        X, lengths = random_walk(n=400, seed=seed), [150, 250]
    else:
        X = known_model(covariance_type, seed=seed).sample(400, random_state=seed)[0]
        lengths = None
    model = GaussianHMM(n_states=6, covariance_type=covariance_type, init=init, n_iter=40, tol=-np.inf,
                        random_state=seed).fit(X, lengths)
    history = np.array(model.loglik_history_)
    assert len(history) == 40
    gains = np.diff(history)
    assert np.all(gains >= -1e-8 * np.abs(history[1:])), gains.min()
    assert history[-1] > history[0]


def test_refit_on_samples_recovers_the_means():
    truth = known_model("full", n_states=4, n_dims=2, spread=5.0, seed=4)
    X, states = truth.sample(3000, random_state=7)
    assert np.all(np.bincount(states, minlength=4) > 200)
    model = GaussianHMM(n_states=4, init="kmeans", n_iter=100, random_state=0).fit(X)
    distance = np.linalg.norm(truth.means_[:, None] - model.means_[None], axis=-1)
    rows, cols = linear_sum_assignment(distance)
    assert distance[rows, cols].max() < 0.15
    assert model.transmat_[np.ix_(cols, cols)] == pytest.approx(truth.transmat_, abs=0.05)
    assert np.mean(model.predict(X) == cols[states]) > 0.97


def test_m_step_without_the_product_cache_is_the_same(monkeypatch):
    X = random_walk(n=300)
    cached = GaussianHMM(n_states=4, n_iter=5, random_state=0).fit(X)
    monkeypatch.setattr(hmm_module, "_PRODUCTS_LIMIT", 0)
    monkeypatch.setattr(hmm_module, "_CHUNK", 64)
    chunked = GaussianHMM(n_states=4, n_iter=5, random_state=0).fit(X)
    assert chunked.covars_ == pytest.approx(cached.covars_, rel=1e-10)
    assert chunked.means_ == pytest.approx(cached.means_, rel=1e-10)


def test_log_emission_matches_scipy():
    for covariance_type in ("full", "diag"):
        model = known_model(covariance_type)
        X = np.random.default_rng(1).normal(size=(50, 3)) * 3
        log_b = model.log_emission(X)
        for s in range(model.n_states):
            cov = model.covars_[s] if covariance_type == "full" else np.diag(model.covars_[s])
            assert log_b[:, s] == pytest.approx(multivariate_normal(model.means_[s], cov).logpdf(X), rel=1e-10)


def test_sequences_are_independent():
    """Scoring many sequences at once (packed) equals scoring each on its own."""
    model = known_model("full")
    X = np.concatenate([model.sample(n, random_state=i)[0] for i, n in enumerate(LENGTHS)])
    loglik, posteriors = model.score_samples(X, LENGTHS)
    start, total = 0, 0.0
    for n in LENGTHS:
        part_loglik, part_posteriors = model.score_samples(X[start : start + n])
        assert posteriors[start : start + n] == pytest.approx(part_posteriors, abs=1e-12)
        total += part_loglik
        start += n
    assert loglik == pytest.approx(total, rel=1e-12)
    singles = [1] * 7  # no transitions at all: each frame scores under the initial distribution
    mixture = np.log(np.exp(model.log_emission(X[:7])) @ model.startprob_)
    assert model.score(X[:7], singles) == pytest.approx(mixture.sum(), rel=1e-12)


def test_underflowing_scaled_recursion_falls_back_to_the_log_domain():
    model = GaussianHMM(n_states=2, covariance_type="diag")
    model.startprob_ = np.array([1.0, 0.0])
    model.transmat_ = np.array([[1.0, 0.0], [0.5, 0.5]])  # state 1 is never reachable
    model.means_ = np.array([[0.0], [100.0]])
    model.covars_ = np.array([[1.0], [1.0]])
    X = np.array([[0.0], [0.5], [100.0], [0.2], [-0.1], [0.3]])  # frame 2 is 5000 nats away from state 0
    lengths = [3, 3]
    loglik, posteriors = model.score_samples(X, lengths)
    ref = reference(model)
    assert np.isfinite(loglik)
    assert loglik == pytest.approx(ref.score(X, lengths), rel=1e-9)
    assert posteriors == pytest.approx(ref.predict_proba(X, lengths), abs=1e-9)
    _, _, xi_sum = forward_backward(model.log_emission(X), np.array(lengths), model.startprob_, model.transmat_)
    assert xi_sum == pytest.approx(np.array([[4.0, 0.0], [0.0, 0.0]]), abs=1e-9)


def test_sample_draws_from_the_model():
    model = known_model("diag", n_states=3, n_dims=2)
    X, states = model.sample(4000, random_state=0)
    assert X.shape == (4000, 2) and states.shape == (4000,)
    for s in range(3):
        frames = X[states == s]
        assert frames.mean(axis=0) == pytest.approx(model.means_[s], abs=0.15)
        assert frames.var(axis=0) == pytest.approx(model.covars_[s], rel=0.2)
    counts = np.zeros((3, 3))
    np.add.at(counts, (states[:-1], states[1:]), 1)
    assert counts / counts.sum(axis=1, keepdims=True) == pytest.approx(model.transmat_, abs=0.05)
    assert np.array_equal(model.sample(50, random_state=5)[1], model.sample(50, random_state=5)[1])


def test_initialisation_is_reproducible_and_random_by_seed():
    X = random_walk()
    for init in ("random", "kmeans"):
        a = GaussianHMM(n_states=5, init=init, n_iter=0, random_state=11).fit(X)
        b = GaussianHMM(n_states=5, init=init, n_iter=0, random_state=11).fit(X)
        c = GaussianHMM(n_states=5, init=init, n_iter=0, random_state=12).fit(X)
        assert np.array_equal(a.means_, b.means_) and np.array_equal(a.transmat_, b.transmat_)
        assert not np.allclose(a.means_, c.means_)
        assert a.transmat_.sum(axis=1) == pytest.approx(np.ones(5))
        assert a.covars_ == pytest.approx(np.repeat(np.cov(X.T)[None], 5, axis=0))


def test_covariance_floor_keeps_degenerate_data_usable():
    rng = np.random.default_rng(0)
    flat = rng.standard_normal((300, 2)) @ rng.standard_normal((2, 3))  # all frames on a plane in 3-D
    for covariance_type in ("full", "diag"):
        model = GaussianHMM(n_states=4, covariance_type=covariance_type, n_iter=20, covariance_floor=1e-3,
                            random_state=0).fit(flat)
        smallest = np.linalg.eigvalsh(model.covars_).min() if covariance_type == "full" else model.covars_.min()
        assert smallest >= 1e-3 * (1 - 1e-9)
        assert np.isfinite(model.score(flat))


def test_floor_changes_nothing_above_it_and_clips_below():
    rng = np.random.default_rng(0)
    a = rng.standard_normal((2, 3, 3))
    covars = a @ a.transpose(0, 2, 1) + 0.5 * np.eye(3)
    assert floor_covariances(covars, 0.1, "full") is covars
    squashed = covars.copy()
    squashed[0] = np.diag([2.0, 1e-6, 1.0])
    floored = floor_covariances(squashed, 0.1, "full")
    assert floored[0] == pytest.approx(np.diag([2.0, 0.1, 1.0]))
    assert floored[1] == pytest.approx(covars[1])
    assert floor_covariances(np.array([[1e-6, 2.0]]), 0.1, "diag") == pytest.approx(np.array([[0.1, 2.0]]))


def test_round_trip_through_npz():
    model = known_model("full")
    X, _ = model.sample(100, random_state=0)
    buffer = io.BytesIO()
    np.savez(buffer, **model.to_arrays("dynamics"))
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as arrays:
        loaded = GaussianHMM.from_arrays(arrays, "dynamics")
    assert loaded.covariance_type == "full" and loaded.n_states == model.n_states
    assert loaded.score(X) == pytest.approx(model.score(X), rel=1e-12)
    arrays = model.to_arrays("dynamics")
    arrays["dynamics.transmat"] = np.eye(3)
    with pytest.raises(InputError, match="dynamics.transmat"):
        GaussianHMM.from_arrays(arrays, "dynamics")


def test_bic_counts_free_parameters():
    model = known_model("full", n_states=2, n_dims=3)
    assert model.n_parameters() == 1 + 2 + 2 * 3 + 2 * 6
    assert known_model("diag", n_states=2, n_dims=3).n_parameters() == 1 + 2 + 2 * 3 + 2 * 3
    X, _ = model.sample(200, random_state=0)
    assert model.bic(X) == pytest.approx(-2 * model.score(X) + 21 * np.log(200))


def test_select_n_states_prefers_the_true_number():
    truth = known_model("diag", n_states=3, n_dims=2, spread=4.0, seed=5)
    X, _ = truth.sample(1500, random_state=1)
    settings = dict(covariance_type="diag", init="kmeans", n_iter=30, random_state=0)
    best, scores = select_n_states(X, candidates=[1, 3, 8], criterion="bic", **settings)
    assert best == 3 and set(scores) == {1, 3, 8}
    assert scores[3] < scores[1]
    best, scores = select_n_states(X, lengths=[500, 500, 500], candidates=[1, 3], criterion="heldout", **settings)
    assert best == 3 and scores[3] > scores[1]
    with pytest.raises(InputError, match="criterion"):
        select_n_states(X, candidates=[2], criterion="aic")


@pytest.mark.parametrize(
    "X, lengths, message",
    [
        (np.zeros(10), None, "2-D"),
        (np.zeros((10, 2)), [4, 4], "sum to 8"),
        (np.zeros((10, 2)), [10, 0], "at least 1 frame"),
        (np.zeros((10, 2)), [[5, 5]], "1-D"),
        (np.zeros((3, 2)), None, "fewer than n_states"),
    ],
)
def test_bad_input_is_reported(X, lengths, message):
    with pytest.raises(InputError, match=message):
        GaussianHMM(n_states=4).fit(X, lengths)


def test_bad_parameters_and_shapes_are_reported():
    X = random_walk()
    with pytest.raises(InputError, match="covariance_type"):
        GaussianHMM(covariance_type="tied").fit(X)
    with pytest.raises(InputError, match="init"):
        GaussianHMM(init="spectral").fit(X)
    model = known_model("full")
    with pytest.raises(InputError, match="3 columns"):
        model.score(np.zeros((5, 4)))
    model.transmat_ = np.eye(3)
    with pytest.raises(InputError, match="transmat_"):
        model.predict(np.zeros((5, 3)))
    with pytest.raises(RuntimeError, match="fit"):
        GaussianHMM().score(X)
