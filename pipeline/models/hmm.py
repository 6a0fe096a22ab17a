"""Hidden Markov model with Gaussian emissions, trained by Baum–Welch.

The model of dynamics of the paper: λ = (A, B, π) with ``S`` hidden states, a transition
matrix ``A`` (``transmat_``), initial distribution ``π`` (``startprob_``) and one Gaussian
per state (``means_``, ``covars_``). The interface follows hmmlearn's ``GaussianHMM``
(``fit``/``score``/``predict``/``decode``/``sample``, ``lengths`` for many sequences) and
gives the same numbers on the same parameters; it adds array serialisation for ``.npz``
model files.

How the numbers are computed: :mod:`pipeline.models.hmm_inference` (emissions, scaled
forward–backward, Viterbi).

Training
--------
* ``init="random"`` (the paper: "we initialise the transition probabilities and the
  observation probabilities using random numbers"): random row-stochastic ``transmat_`` and
  ``startprob_`` (uniform draws, normalised), means from ``S`` distinct randomly chosen
  frames, every covariance the data covariance. ``init="kmeans"``: means from the best of
  10 runs of ``scipy.cluster.vq.kmeans2`` (k-means++ seeding), transitions counted along
  the k-means label sequence (plus one), covariances the data covariance. Both are reproducible from
  ``random_state``. ``warm_start=True`` skips initialisation when parameters are already set
  (by hand, by :meth:`GaussianHMM.from_arrays` or by an earlier fit).
* **Covariance floor** (absolute, in squared data units): after every re-estimation, each
  state's covariance has any eigenvalue below ``covariance_floor`` raised to it (for
  ``"diag"``: each variance clipped from below). This is the maximum-likelihood covariance
  under the constraint "no direction has variance below the floor", so it keeps every state
  non-degenerate *and* keeps EM monotone. It changes nothing where the data already has
  more variance than the floor, unlike adding the floor to the diagonal of every state
  (which would shift every covariance and can lower the likelihood). Because it is absolute
  it should be chosen for the units of the data: for PCA coefficients of poses in metres,
  the default ``1e-4`` m² is a 1 cm standard deviation.
* **Convergence** as in hmmlearn: stop when the total log-likelihood gains less than ``tol``
  (absolute, in nats) in one iteration, or after ``n_iter`` iterations.
  ``loglik_history_[i]`` is the log-likelihood of the parameters entering iteration ``i``.
* States that receive no posterior mass in an iteration keep their previous Gaussian, and a
  state never left keeps its transition row, so no NaN can appear.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable

import numpy as np
from scipy.cluster.vq import kmeans2

from ..errors import InputError
from .arrays import array_key, as_frames, get_array
from .hmm_inference import forward_backward, log_gaussian_diag, log_gaussian_full, viterbi

COVARIANCE_TYPES = ("full", "diag")
INITS = ("random", "kmeans")
#: A state with less posterior mass than this (in frames) keeps its previous parameters.
_EMPTY_STATE = 1e-10
#: k-means initialisation keeps the best of this many k-means++ runs.
_KMEANS_RUNS = 10
#: Cache the per-frame outer products for the M-step up to this many numbers (64 MB) ...
_PRODUCTS_LIMIT = 1 << 23
#: ... beyond it, form the weighted second moments this many frames at a time.
_CHUNK = 2048


# -- input checks -----------------------------------------------------------------------------


def check_lengths(lengths, n_frames: int) -> np.ndarray:
    """Sequence lengths as an int array summing to ``n_frames`` (``None``: one sequence)."""
    if lengths is None:
        return np.array([n_frames])
    raw = np.asarray(lengths)
    if raw.ndim != 1 or raw.size == 0:
        raise InputError("lengths", f"expected a non-empty 1-D list of sequence lengths, got shape {raw.shape}")
    if not np.issubdtype(raw.dtype, np.number) or np.any(raw != np.round(raw)):
        raise InputError("lengths", "expected whole numbers of frames")
    lengths = raw.astype(int)
    if np.any(lengths < 1):
        raise InputError("lengths", f"every sequence needs at least 1 frame, got {lengths.min()}")
    if lengths.sum() != n_frames:
        raise InputError("lengths", f"sum to {lengths.sum()} but X has {n_frames} frames")
    return lengths


# -- the model -------------------------------------------------------------------------------


class _Moments:
    """Per-frame products of the data, computed once per fit, for the M-step's weighted sums.

    Frames are taken relative to the data mean (``centre``) so that the second moments minus
    the squared means lose no precision to a large offset.
    """

    def __init__(self, X: np.ndarray, covariance_type: str):
        self.centre = X.mean(axis=0)
        self.X = X - self.centre
        n_frames, n_dims = X.shape
        self.full = covariance_type == "full"
        if not self.full:
            self.products = self.X**2
        elif n_frames * n_dims * n_dims <= _PRODUCTS_LIMIT:
            self.products = (self.X[:, :, None] * self.X[:, None, :]).reshape(n_frames, n_dims * n_dims)
        else:
            self.products = None  # computed chunk by chunk instead

    def weighted(self, weights: np.ndarray):
        """``weights (N, S)`` → ``(sum_t w x_t (S, D), sum_t w x_t x_t^T (S, D, D) or sum_t w x_t^2 (S, D))``."""
        X, n_dims = self.X, self.X.shape[1]
        sums = weights.T @ X
        if not self.full:
            return sums, weights.T @ self.products
        if self.products is not None:
            return sums, (weights.T @ self.products).reshape(-1, n_dims, n_dims)
        second = np.zeros((weights.shape[1] * n_dims, n_dims))
        for lo in range(0, len(X), _CHUNK):
            x, w = X[lo : lo + _CHUNK], weights[lo : lo + _CHUNK]
            second += (w[:, :, None] * x[:, None, :]).reshape(len(x), -1).T @ x
        return sums, second.reshape(-1, n_dims, n_dims)


class GaussianHMM:
    """Hidden Markov model with one Gaussian per state.

    Parameters
    ----------
    n_states : number of hidden states ``S``.
    covariance_type : ``"full"`` (``covars_`` is ``(S, D, D)``) or ``"diag"`` (``(S, D)``).
    n_iter : most Baum–Welch iterations.
    tol : stop when one iteration gains less than this total log-likelihood (nats).
    init : ``"random"`` or ``"kmeans"`` (see the module notes).
    covariance_floor : smallest variance allowed in any direction, absolute, squared data units.
    random_state : seed (int) or ``numpy.random.Generator`` for the initialisation.
    warm_start : start EM from parameters already set instead of initialising.

    Attributes (after :meth:`fit`, or set by hand)
    ----------------------------------------------
    startprob_ : (S,) initial state distribution.
    transmat_ : (S, S) transition probabilities, rows sum to one.
    means_ : (S, D) state means.
    covars_ : (S, D, D) for ``"full"``, (S, D) for ``"diag"``.
    loglik_history_ : list of the total log-likelihood entering each EM iteration.
    n_iter_ : iterations run; converged_ : whether ``tol`` stopped it.
    """

    def __init__(
        self,
        n_states: int = 30,
        covariance_type: str = "full",
        n_iter: int = 100,
        tol: float = 1e-4,
        init: str = "random",
        covariance_floor: float = 1e-4,
        random_state=None,
        warm_start: bool = False,
    ):
        self.n_states = n_states
        self.covariance_type = covariance_type
        self.n_iter = n_iter
        self.tol = tol
        self.init = init
        self.covariance_floor = covariance_floor
        self.random_state = random_state
        self.warm_start = warm_start
        self.loglik_history_: list[float] = []

    @property
    def n_features(self) -> int:
        """Dimension ``D`` of the observations."""
        return self._parameters()[2].shape[1]

    # -- training ---------------------------------------------------------------------------

    def fit(self, X, lengths=None) -> "GaussianHMM":
        """Baum–Welch on ``X (N, D)``: the concatenation of sequences of the given ``lengths``."""
        self._check_hyperparameters()
        X = as_frames(X)
        lengths = check_lengths(lengths, len(X))
        if self.warm_start and hasattr(self, "means_"):
            self.startprob_, self.transmat_, self.means_, self.covars_ = self._parameters(n_dims=X.shape[1])
        else:
            if len(X) < self.n_states:
                raise InputError("X", f"has {len(X)} frames, fewer than n_states={self.n_states}")
            self._initialize(X, lengths)

        self.loglik_history_ = []
        self.converged_ = False
        self.n_iter_ = 0
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        moments = _Moments(X, self.covariance_type)
        for _ in range(self.n_iter):
            logliks, posteriors, xi_sum = forward_backward(
                self._log_emission(X), lengths, self.startprob_, self.transmat_
            )
            self.loglik_history_.append(float(logliks.sum()))
            self._m_step(moments, posteriors, xi_sum, posteriors[starts].sum(axis=0))
            self.n_iter_ += 1
            history = self.loglik_history_
            if len(history) >= 2 and history[-1] - history[-2] < self.tol:
                self.converged_ = True
                break
        return self

    def _initialize(self, X: np.ndarray, lengths: np.ndarray) -> None:
        rng = np.random.default_rng(self.random_state)
        n_states, (n_frames, n_dims) = self.n_states, X.shape
        if self.init == "random":
            self.startprob_ = _normalize(rng.random(n_states))
            self.transmat_ = _normalize(rng.random((n_states, n_states)))
            self.means_ = X[rng.choice(n_frames, size=n_states, replace=False)].copy()
        else:
            centroids, labels = _kmeans(X, n_states, rng)
            self.means_ = centroids.astype(float)
            starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
            follows = np.ones(n_frames, dtype=bool)
            follows[starts] = False
            counts = np.ones((n_states, n_states))
            np.add.at(counts, (labels[:-1][follows[1:]], labels[1:][follows[1:]]), 1.0)
            self.transmat_ = _normalize(counts)
            self.startprob_ = _normalize(np.bincount(labels[starts], minlength=n_states) + 1.0)
        data_cov = np.atleast_2d(np.cov(X.T)) if n_frames > 1 else np.zeros((n_dims, n_dims))
        if self.covariance_type == "full":
            self.covars_ = self._floor(np.repeat(data_cov[None], n_states, axis=0))
        else:
            self.covars_ = self._floor(np.repeat(np.diag(data_cov)[None], n_states, axis=0))

    def _m_step(self, moments: "_Moments", posteriors, xi_sum, start_counts) -> None:
        self.startprob_ = _normalize(start_counts)
        rows = xi_sum.sum(axis=1)
        visited = rows > 0
        transmat = self.transmat_.copy()
        transmat[visited] = xi_sum[visited] / rows[visited, None]
        self.transmat_ = transmat

        occupancy = posteriors.sum(axis=0)
        live = occupancy > _EMPTY_STATE
        sums, second = moments.weighted(posteriors[:, live])
        means = sums / occupancy[live, None]  # relative to the data mean
        if self.covariance_type == "full":
            covars = second / occupancy[live, None, None] - means[:, :, None] * means[:, None, :]
            covars = 0.5 * (covars + covars.transpose(0, 2, 1))
        else:
            covars = np.maximum(second / occupancy[live, None] - means**2, 0.0)
        means += moments.centre
        new_means, new_covars = self.means_.copy(), self.covars_.copy()
        new_means[live] = means
        new_covars[live] = self._floor(covars)
        self.means_, self.covars_ = new_means, new_covars

    def _floor(self, covars: np.ndarray) -> np.ndarray:
        return floor_covariances(covars, self.covariance_floor, self.covariance_type)

    # -- inference --------------------------------------------------------------------------

    def log_emission(self, X) -> np.ndarray:
        """Log-density of every frame under every state: ``X (N, D)`` → ``(N, S)``."""
        X = as_frames(X, n_dims=self._parameters()[2].shape[1])
        return self._log_emission(X)

    def _log_emission(self, X: np.ndarray) -> np.ndarray:
        if self.covariance_type == "full":
            return log_gaussian_full(X, self.means_, self.covars_)
        return log_gaussian_diag(X, self.means_, self.covars_)

    def _prepare(self, X, lengths):
        X = as_frames(X, n_dims=self._parameters()[2].shape[1])
        return X, check_lengths(lengths, len(X))

    def score_samples(self, X, lengths=None) -> tuple[float, np.ndarray]:
        """Total log-likelihood and state posteriors ``(N, S)``."""
        X, lengths = self._prepare(X, lengths)
        logliks, posteriors, _ = forward_backward(self._log_emission(X), lengths, self.startprob_, self.transmat_)
        return float(logliks.sum()), posteriors

    def score(self, X, lengths=None) -> float:
        """Total log-likelihood of the sequences (nats)."""
        return self.score_samples(X, lengths)[0]

    def predict_proba(self, X, lengths=None) -> np.ndarray:
        """State posteriors ``P(state_t = s | sequence)``: ``(N, S)``."""
        return self.score_samples(X, lengths)[1]

    def decode(self, X, lengths=None) -> tuple[float, np.ndarray]:
        """Viterbi: ``(log-probability of the best paths, states (N,))``."""
        X, lengths = self._prepare(X, lengths)
        log_b = self._log_emission(X)
        total, paths, start = 0.0, [], 0
        for n in lengths:
            logprob, states = viterbi(log_b[start : start + n], self.startprob_, self.transmat_)
            total += logprob
            paths.append(states)
            start += n
        return total, np.concatenate(paths)

    def predict(self, X, lengths=None) -> np.ndarray:
        """The Viterbi state path ``(N,)``."""
        return self.decode(X, lengths)[1]

    def sample(self, n_samples: int = 1, random_state=None) -> tuple[np.ndarray, np.ndarray]:
        """One sequence drawn from the model: ``(X (n_samples, D), states (n_samples,))``."""
        startprob, transmat, means, covars = self._parameters()
        if int(n_samples) < 1:
            raise InputError("n_samples", f"must be at least 1, got {n_samples!r}")
        n_samples = int(n_samples)
        rng = np.random.default_rng(random_state)
        start_cdf, trans_cdf = np.cumsum(startprob), np.cumsum(transmat, axis=1)
        u = rng.random(n_samples)
        states = np.empty(n_samples, dtype=int)
        states[0] = np.searchsorted(start_cdf, u[0] * start_cdf[-1], side="right")
        for t in range(1, n_samples):  # a Markov chain is sequential by nature
            row = trans_cdf[states[t - 1]]
            states[t] = min(np.searchsorted(row, u[t] * row[-1], side="right"), len(row) - 1)
        noise = rng.standard_normal((n_samples, means.shape[1]))
        if self.covariance_type == "full":
            offsets = np.einsum("nde,ne->nd", np.linalg.cholesky(covars)[states], noise)
        else:
            offsets = np.sqrt(covars[states]) * noise
        return means[states] + offsets, states

    def n_parameters(self) -> int:
        """Free parameters: ``(S - 1) + S (S - 1) + S D`` plus ``S D (D + 1) / 2`` (full) or ``S D`` (diag)."""
        n_states, n_dims = self._parameters()[2].shape
        per_state = n_dims * (n_dims + 1) // 2 if self.covariance_type == "full" else n_dims
        return (n_states - 1) + n_states * (n_states - 1) + n_states * (n_dims + per_state)

    def bic(self, X, lengths=None) -> float:
        """Bayesian information criterion ``-2 log L + p log N`` (lower is better)."""
        X = as_frames(X)
        return -2.0 * self.score(X, lengths) + self.n_parameters() * np.log(len(X))

    # -- parameters and serialisation --------------------------------------------------------

    def _check_hyperparameters(self) -> None:
        if int(self.n_states) != self.n_states or self.n_states < 1:
            raise InputError("n_states", f"must be a positive integer, got {self.n_states!r}")
        if self.covariance_type not in COVARIANCE_TYPES:
            raise InputError("covariance_type", f"must be one of {COVARIANCE_TYPES}, got {self.covariance_type!r}")
        if self.init not in INITS:
            raise InputError("init", f"must be one of {INITS}, got {self.init!r}")
        if not self.covariance_floor >= 0:
            raise InputError("covariance_floor", f"must be >= 0, got {self.covariance_floor!r}")
        if int(self.n_iter) != self.n_iter or self.n_iter < 0:
            raise InputError("n_iter", f"must be a non-negative integer, got {self.n_iter!r}")

    def _parameters(self, n_dims: int | None = None):
        """The parameters as float arrays, shapes checked against each other (and ``n_dims``)."""
        if not hasattr(self, "means_"):
            raise RuntimeError("GaussianHMM has no parameters yet; call fit() or set them")
        startprob = np.asarray(self.startprob_, dtype=float)
        transmat = np.asarray(self.transmat_, dtype=float)
        means = np.asarray(self.means_, dtype=float)
        covars = np.asarray(self.covars_, dtype=float)
        n_states = startprob.shape[0] if startprob.ndim == 1 else -1
        if n_states != self.n_states:
            raise InputError("startprob_", f"expected shape ({self.n_states},), got {startprob.shape}")
        if transmat.shape != (n_states, n_states):
            raise InputError("transmat_", f"expected shape ({n_states}, {n_states}), got {transmat.shape}")
        if means.ndim != 2 or means.shape[0] != n_states:
            raise InputError("means_", f"expected shape ({n_states}, D), got {means.shape}")
        d = means.shape[1]
        if n_dims is not None and d != n_dims:
            raise InputError("X", f"expected {d} columns (the model's dimension), got {n_dims}")
        expected = (n_states, d, d) if self.covariance_type == "full" else (n_states, d)
        if covars.shape != expected:
            raise InputError("covars_", f"expected shape {expected} for {self.covariance_type!r}, got {covars.shape}")
        return startprob, transmat, means, covars

    def to_arrays(self, prefix: str = "hmm") -> dict[str, np.ndarray]:
        """The parameters as named arrays ``"{prefix}.startprob"`` etc., for ``np.savez``."""
        startprob, transmat, means, covars = self._parameters()
        return {
            array_key(prefix, "startprob"): startprob,
            array_key(prefix, "transmat"): transmat,
            array_key(prefix, "means"): means,
            array_key(prefix, "covars"): covars,
            array_key(prefix, "covariance_type"): np.asarray(self.covariance_type),
            array_key(prefix, "covariance_floor"): np.asarray(float(self.covariance_floor)),
        }

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "hmm") -> "GaussianHMM":
        """Rebuild a model saved by :meth:`to_arrays` (``arrays``: a dict or an ``NpzFile``)."""
        covariance_type = str(get_array(arrays, prefix, "covariance_type"))
        if covariance_type not in COVARIANCE_TYPES:
            raise InputError(array_key(prefix, "covariance_type"), f"must be one of {COVARIANCE_TYPES}, got {covariance_type!r}")
        startprob = get_array(arrays, prefix, "startprob").astype(float)
        model = cls(
            n_states=len(startprob) if startprob.ndim == 1 else -1,
            covariance_type=covariance_type,
            covariance_floor=float(get_array(arrays, prefix, "covariance_floor")),
        )
        model.startprob_ = startprob
        model.transmat_ = get_array(arrays, prefix, "transmat").astype(float)
        model.means_ = get_array(arrays, prefix, "means").astype(float)
        model.covars_ = get_array(arrays, prefix, "covars").astype(float)
        try:
            model._parameters()
        except InputError as error:
            raise InputError(array_key(prefix, error.source.rstrip("_")), error.problem) from None
        return model


def floor_covariances(covars: np.ndarray, floor: float, covariance_type: str) -> np.ndarray:
    """Raise variances (``"diag"``, ``(S, D)``) or covariance eigenvalues (``"full"``, ``(S, D, D)``)
    below ``floor`` to it: the maximum-likelihood covariance with no direction below the floor."""
    if covariance_type == "diag":
        return np.maximum(covars, floor)
    eigenvalues, eigenvectors = np.linalg.eigh(covars)
    low = eigenvalues.min(axis=1) < floor
    if low.any():
        clipped = np.maximum(eigenvalues[low], floor)
        covars = covars.copy()
        covars[low] = np.einsum("sij,sj,skj->sik", eigenvectors[low], clipped, eigenvectors[low])
    return covars


def _kmeans(X: np.ndarray, k: int, rng: np.random.Generator, runs: int = _KMEANS_RUNS):
    """Best (lowest within-cluster squared error) of ``runs`` k-means++ runs: ``(centroids, labels)``."""
    best = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # kmeans2 warns about empty clusters; they keep their seed
        for _ in range(runs):
            try:
                centroids, labels = kmeans2(X, k, minit="++", rng=rng)
            except TypeError:  # scipy < 1.15 calls it seed
                centroids, labels = kmeans2(X, k, minit="++", seed=rng)
            error = np.sum((X - centroids[labels]) ** 2)
            if best is None or error < best[0]:
                best = (error, centroids, labels)
    return best[1], best[2]


def _normalize(a: np.ndarray) -> np.ndarray:
    """Rows of ``a`` (or the vector) scaled to sum to one."""
    return a / a.sum(axis=-1, keepdims=True)


# -- choosing the number of states -----------------------------------------------------------


def select_n_states(
    X,
    lengths=None,
    candidates: Iterable[int] = range(20, 41, 5),
    criterion: str = "bic",
    random_state=None,
    **hmm_params,
) -> tuple[int, dict[int, float]]:
    """Choose the number of states by BIC or by held-out log-likelihood.

    ``criterion="bic"``: fit each candidate on all of ``X`` and take the lowest
    ``-2 log L + p log N`` (``p`` from :meth:`GaussianHMM.n_parameters`). ``"heldout"``: fit on
    all sequences but the last fifth (at least one; with a single sequence, its first 80%)
    and take the highest log-likelihood of the held-out frames. ``hmm_params`` go to
    :class:`GaussianHMM` (``covariance_type``, ``n_iter``, ...). Returns
    ``(best n_states, {n_states: score})``.
    """
    X = as_frames(X)
    lengths = check_lengths(lengths, len(X))
    candidates = [int(n) for n in candidates]
    if not candidates:
        raise InputError("candidates", "is empty")
    if criterion == "bic":
        train_x, train_len, test_x, test_len = X, lengths, None, None
    elif criterion == "heldout":
        if len(lengths) >= 2:
            n_test = max(1, len(lengths) // 5)
            split = int(lengths[:-n_test].sum())
            train_len, test_len = lengths[:-n_test], lengths[-n_test:]
        else:
            split = int(round(0.8 * len(X)))
            if not 1 <= split < len(X):
                raise InputError("X", f"has too few frames ({len(X)}) to hold any out")
            train_len, test_len = np.array([split]), np.array([len(X) - split])
        train_x, test_x = X[:split], X[split:]
    else:
        raise InputError("criterion", f"must be 'bic' or 'heldout', got {criterion!r}")
    if max(candidates) > len(train_x):
        raise InputError("candidates", f"{max(candidates)} states need at least as many training frames, have {len(train_x)}")

    scores = {}
    for n in candidates:
        model = GaussianHMM(n_states=n, random_state=random_state, **hmm_params).fit(train_x, train_len)
        scores[n] = float(model.bic(train_x, train_len) if criterion == "bic" else model.score(test_x, test_len))
    pick = min if criterion == "bic" else max
    return pick(scores, key=scores.get), scores
