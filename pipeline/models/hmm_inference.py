"""Inference in a hidden Markov model from per-frame Gaussian emissions: the emission
log-densities, the scaled forward–backward recursion and Viterbi (used by
:class:`pipeline.models.hmm.GaussianHMM`, which trains on them).

How the numbers are computed
----------------------------
* **Emissions** for all frames and states at once: one batched Cholesky factorisation of
  the ``S`` covariances, then a single matrix product whitens every frame for every state
  (no loop over frames).
* **Forward–backward** runs in the *scaled* probability domain (Rabiner's scaling), which is
  equivalent to the log domain and much faster: each frame's log-emissions have their
  maximum over states subtracted before exponentiating (so the best state has emission 1
  and nothing overflows), and the forward variables are renormalised to sum to one at
  every frame; the log-likelihood is the sum of the logs of those normalisers plus the
  subtracted maxima. Several sequences are advanced together: frames are *packed* by time
  step (sequences sorted longest first, as in a packed RNN batch), so each time step is one
  contiguous ``(k, S) @ (S, S)`` product over the ``k`` sequences still running — no padding.
  If a normaliser ever underflows to zero (possible only with zeros in ``transmat_`` and
  emissions hundreds of nats apart), that sequence is recomputed with a log-domain
  forward–backward, so results stay exact.
* **Viterbi** runs in the log domain.
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from ..errors import InputError

_LOG_2PI = np.log(2.0 * np.pi)


# -- emissions -------------------------------------------------------------------------------


def log_gaussian_full(X: np.ndarray, means: np.ndarray, covars: np.ndarray) -> np.ndarray:
    """Gaussian log-densities of ``X (N, D)`` under ``S`` full-covariance states: ``(N, S)``."""
    n_states, n_dims = means.shape
    try:
        chol = np.linalg.cholesky(covars)
    except np.linalg.LinAlgError:
        raise InputError("covars_", "a state covariance is not positive definite (raise covariance_floor)") from None
    # With covars = L L^T, y = (x - mu) L^{-T} has |y|^2 = the Mahalanobis distance. Stacking
    # the S whitening matrices side by side, with a row of -mu L^{-T} matched by a column of
    # ones on the frames, whitens every frame for every state in one matrix product.
    whiten = np.linalg.inv(chol).transpose(0, 2, 1)
    centre = means.mean(axis=0)  # shifting both sides keeps the difference well conditioned
    stacked = np.empty((n_dims + 1, n_states * n_dims))
    stacked[:n_dims] = whiten.transpose(1, 0, 2).reshape(n_dims, n_states * n_dims)
    stacked[n_dims] = -np.einsum("sd,sde->se", means - centre, whiten).reshape(-1)
    frames = np.empty((len(X), n_dims + 1))
    np.subtract(X, centre, out=frames[:, :n_dims])
    frames[:, n_dims] = 1.0
    y = (frames @ stacked).reshape(len(X), n_states, n_dims)
    mahalanobis = np.einsum("nsd,nsd->ns", y, y)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    return -0.5 * (n_dims * _LOG_2PI + log_det + mahalanobis)


def log_gaussian_diag(X: np.ndarray, means: np.ndarray, variances: np.ndarray) -> np.ndarray:
    """Gaussian log-densities of ``X (N, D)`` under ``S`` diagonal states ``(S, D)``: ``(N, S)``."""
    if np.any(variances <= 0):
        raise InputError("covars_", "variances must be positive (raise covariance_floor)")
    inv_std = 1.0 / np.sqrt(variances)
    y = X[:, None, :] * inv_std - means * inv_std
    mahalanobis = np.einsum("nsd,nsd->ns", y, y)
    return -0.5 * (means.shape[1] * _LOG_2PI + np.log(variances).sum(axis=1) + mahalanobis)


# -- forward-backward ------------------------------------------------------------------------


class _Packing:
    """Frames of several sequences packed by time step (longest sequence first).

    Packed row ``offset[t] + r`` holds frame ``t`` of the ``r``-th longest sequence; at time
    ``t`` the ``count[t]`` sequences still running are the contiguous rows
    ``offset[t] : offset[t] + count[t]``, and row ``r`` of time ``t`` follows row ``r`` of
    time ``t - 1``.
    """

    def __init__(self, lengths: np.ndarray):
        by_length = np.argsort(-lengths, kind="stable")
        sorted_lengths = lengths[by_length]
        self.n_steps = int(sorted_lengths[0])
        steps = np.arange(self.n_steps)
        self.count = (sorted_lengths[None, :] > steps[:, None]).sum(axis=1)
        self.offset = np.concatenate([[0], np.cumsum(self.count)[:-1]])

        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        rank = np.empty_like(by_length)
        rank[by_length] = np.arange(len(lengths))
        sequence = np.repeat(np.arange(len(lengths)), lengths)
        time = np.arange(lengths.sum()) - starts[sequence]
        #: packed row -> original frame index
        self.order = np.argsort(time * len(lengths) + rank[sequence], kind="stable")
        #: packed row -> sequence index (original numbering)
        self.sequence = sequence[self.order]
        #: packed rows that have a successor frame in their sequence; successors are rows count[0]:
        self.has_next = (time + 1 < lengths[sequence])[self.order]
        #: first time step at which only one sequence is still running (n_steps if never)
        self.single_from = int(np.argmax(self.count == 1)) if self.count[-1] == 1 else self.n_steps


def _scaled_forward(b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray, pack: _Packing):
    """Normalised forward variables ``(N, S)`` and their normalisers ``(N,)`` (packed rows)."""
    count, offset, n_steps, single = pack.count, pack.offset, pack.n_steps, pack.single_from
    alpha = np.empty_like(b)
    scale = np.empty((len(b), 1))
    ones = np.ones((b.shape[1], 1))
    np.multiply(b[: count[0]], startprob, out=alpha[: count[0]])
    np.matmul(alpha[: count[0]], ones, out=scale[: count[0]])
    alpha[: count[0]] /= scale[: count[0]]
    for t in range(1, min(single + 1, n_steps)):  # several sequences: one (k, S) @ (S, S) a step
        lo, hi, prev = offset[t], offset[t] + count[t], offset[t - 1]
        cur, s = alpha[lo:hi], scale[lo:hi]
        np.matmul(alpha[prev : prev + count[t]], transmat, out=cur)
        cur *= b[lo:hi]
        np.matmul(cur, ones, out=s)
        cur /= s
    if single < n_steps:  # one sequence left: consecutive rows, 1-D arithmetic is cheapest
        rows, b_rows, scales = list(alpha[offset[single] :]), list(b[offset[single] :]), scale[offset[single] :, 0]
        ones = ones[:, 0]
        for i in range(1, len(rows)):
            cur = rows[i]
            np.matmul(rows[i - 1], transmat, out=cur)
            cur *= b_rows[i]
            s = cur @ ones
            scales[i] = s
            cur /= s
    return alpha, scale[:, 0]


def _scaled_backward(g: np.ndarray, transmat: np.ndarray, pack: _Packing) -> np.ndarray:
    """Backward variables scaled like the forward ones (packed rows).

    ``g`` enters as ``b / scale`` and leaves as the backward message ``b * beta / scale`` on
    every row that has a predecessor (rows ``count[0]:``).
    """
    count, offset, n_steps, single = pack.count, pack.offset, pack.n_steps, pack.single_from
    beta = np.empty_like(g)
    beta[offset[-1] :] = 1.0
    transmat_t = np.ascontiguousarray(transmat.T)
    if single < n_steps:  # the stretch where one sequence runs alone
        beta_rows, g_rows = list(beta[offset[single] :]), list(g[offset[single] :])
        for i in range(len(beta_rows) - 2, -1, -1):
            message = g_rows[i + 1]
            message *= beta_rows[i + 1]
            np.matmul(message, transmat_t, out=beta_rows[i])
    for t in range(min(single, n_steps - 1) - 1, -1, -1):
        lo, k, nxt, k_next = offset[t], count[t], offset[t + 1], count[t + 1]
        message = g[nxt : nxt + k_next]
        message *= beta[nxt : nxt + k_next]
        np.matmul(message, transmat_t, out=beta[lo : lo + k_next])
        beta[lo + k_next : lo + k] = 1.0  # sequences whose last frame is t
    return beta


def forward_backward(log_b: np.ndarray, lengths: np.ndarray, startprob: np.ndarray, transmat: np.ndarray):
    """Posteriors and expected transition counts for every sequence.

    ``log_b``: ``(N, S)`` log-emissions of the concatenated sequences; ``lengths``: ``(M,)``.
    Returns ``(loglik (M,), posteriors (N, S), xi_sum (S, S))`` where ``xi_sum[i, j]`` is the
    expected number of ``i -> j`` transitions summed over all frames and sequences.
    """
    pack = _Packing(lengths)
    count = pack.count
    frame_max = log_b.max(axis=1)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        b = np.exp(log_b[pack.order] - frame_max[pack.order, None])
        alpha, scale = _scaled_forward(b, startprob, transmat, pack)
        b /= scale[:, None]
        beta = _scaled_backward(b, transmat, pack)  # b now holds the backward messages

        posteriors = alpha * beta
        bad = ~(np.isfinite(scale) & (scale > 0))
        if bad.any():
            failed = np.unique(pack.sequence[bad])
            rows = np.isin(pack.sequence, failed)
            alpha[rows] = 0.0
            b[rows] = 0.0
            posteriors[rows] = 0.0
        xi_sum = transmat * (alpha[pack.has_next].T @ b[count[0] :])
        loglik = np.bincount(pack.sequence, weights=np.log(scale) + frame_max[pack.order], minlength=len(lengths))
    posteriors /= np.maximum(posteriors.sum(axis=1, keepdims=True), np.finfo(float).tiny)
    out = np.empty_like(posteriors)
    out[pack.order] = posteriors

    if bad.any():
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        for m in failed:
            frames = slice(starts[m], starts[m] + lengths[m])
            loglik[m], out[frames], xi = _forward_backward_log(log_b[frames], startprob, transmat)
            xi_sum = xi_sum + xi
    return loglik, out, xi_sum


def _forward_backward_log(log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray):
    """Log-domain forward–backward of one sequence: ``(loglik, posteriors (T, S), xi_sum (S, S))``."""
    n_frames, n_states = log_b.shape
    with np.errstate(divide="ignore"):
        log_start, log_trans = np.log(startprob), np.log(transmat)
    log_alpha = np.empty((n_frames, n_states))
    log_beta = np.zeros((n_frames, n_states))
    log_alpha[0] = log_start + log_b[0]
    for t in range(1, n_frames):
        log_alpha[t] = logsumexp(log_alpha[t - 1][:, None] + log_trans, axis=0) + log_b[t]
    for t in range(n_frames - 2, -1, -1):
        log_beta[t] = logsumexp(log_trans + (log_b[t + 1] + log_beta[t + 1])[None, :], axis=1)
    loglik = logsumexp(log_alpha[-1])
    log_gamma = log_alpha + log_beta
    posteriors = np.exp(log_gamma - logsumexp(log_gamma, axis=1, keepdims=True))
    if n_frames > 1:
        log_xi = (log_alpha[:-1, :, None] + log_trans[None] + (log_b[1:] + log_beta[1:])[:, None, :]) - loglik
        xi_sum = np.exp(logsumexp(log_xi, axis=0))
    else:
        xi_sum = np.zeros((n_states, n_states))
    return loglik, posteriors, xi_sum


def viterbi(log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray) -> tuple[float, np.ndarray]:
    """Most likely state path of one sequence: ``(log-probability, states (T,))``."""
    n_frames, n_states = log_b.shape
    with np.errstate(divide="ignore"):
        log_start, log_trans = np.log(startprob), np.log(transmat)
    backpointer = np.empty((n_frames, n_states), dtype=int)
    delta = log_start + log_b[0]
    columns = np.arange(n_states)
    for t in range(1, n_frames):
        scores = delta[:, None] + log_trans
        backpointer[t] = scores.argmax(axis=0)
        delta = scores[backpointer[t], columns] + log_b[t]
    states = np.empty(n_frames, dtype=int)
    states[-1] = delta.argmax()
    for t in range(n_frames - 1, 0, -1):
        states[t - 1] = backpointer[t, states[t]]
    return float(delta.max()), states
