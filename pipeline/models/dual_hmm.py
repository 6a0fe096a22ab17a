"""The dual HMM: two people's poses explained by one hidden state sequence.

The paper's model of interactive behaviour: person A (the real person) and person B (the
partner) share one transition matrix and initial distribution,

    λ_A = (T_A, B_A, π_A)   and   λ_S = (T_A, B_S, π_A),

A's model is trained by Baum–Welch (random initialisation, then iterative re-estimation);
B's Gaussians are then the means and covariances of B's frames weighted by A's state
posteriors, so state ``s`` of B describes what B does while A is in state ``s``. Given a
new sequence of A, A's hidden states can be decoded and B's emissions read along them.

The number of states can be chosen with :func:`select_n_states` (re-exported from
:mod:`pipeline.models.hmm`).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .arrays import array_key, as_frames, get_array
from .hmm import GaussianHMM, check_lengths, floor_covariances, select_n_states

__all__ = ["DualHMM", "select_n_states"]


class DualHMM:
    """Dual hidden Markov model: A's HMM plus B's Gaussians on A's states.

    Parameters are those of :class:`~pipeline.models.hmm.GaussianHMM` (for A's model); the
    ``covariance_type`` and ``covariance_floor`` apply to B's Gaussians too.

    Attributes (after :meth:`fit`)
    ------------------------------
    hmm_a_ : the fitted :class:`GaussianHMM` of person A (``startprob_``, ``transmat_`` shared).
    means_b_ : (S, Db) B's mean in each of A's states.
    covars_b_ : (S, Db, Db) for ``"full"``, (S, Db) for ``"diag"``: B's covariances, floored.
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
    ):
        self.n_states = n_states
        self.covariance_type = covariance_type
        self.n_iter = n_iter
        self.tol = tol
        self.init = init
        self.covariance_floor = covariance_floor
        self.random_state = random_state

    def fit(self, XA, XB, lengths=None) -> "DualHMM":
        """Baum–Welch on ``XA (N, Da)``, then B's Gaussians from ``XB (N, Db)`` (frame-paired)."""
        XA, XB = as_frames(XA, "XA"), as_frames(XB, "XB")
        if len(XA) != len(XB):
            raise InputError("XB", f"has {len(XB)} frames but XA has {len(XA)}; the two people must be frame-paired")
        lengths = check_lengths(lengths, len(XA))
        self.hmm_a_ = GaussianHMM(
            n_states=self.n_states, covariance_type=self.covariance_type, n_iter=self.n_iter, tol=self.tol,
            init=self.init, covariance_floor=self.covariance_floor, random_state=self.random_state,
        ).fit(XA, lengths)
        posteriors = self.hmm_a_.predict_proba(XA, lengths)
        self.means_b_, self.covars_b_ = self._weighted_gaussians(XB, posteriors)
        return self

    def _weighted_gaussians(self, XB: np.ndarray, posteriors: np.ndarray):
        """B's per-state mean and covariance under A's posteriors ``(N, S)``.

        A state that owns (almost) no frame gets B's overall mean and covariance.
        """
        occupancy = posteriors.sum(axis=0)
        live = occupancy > 1e-10
        means = np.repeat(XB.mean(axis=0)[None], self.n_states, axis=0)
        means[live] = (posteriors[:, live].T @ XB) / occupancy[live, None]
        diff = XB[None, :, :] - means[:, None, :]  # (S, N, Db)
        weighted = diff * posteriors.T[:, :, None]
        if self.covariance_type == "full":
            overall = np.atleast_2d(np.cov(XB.T, bias=True))
            covars = np.repeat(overall[None], self.n_states, axis=0)
            scatter = weighted[live].transpose(0, 2, 1) @ diff[live]
            covars[live] = scatter / occupancy[live, None, None]
            covars = 0.5 * (covars + covars.transpose(0, 2, 1))
        else:
            covars = np.repeat(XB.var(axis=0)[None], self.n_states, axis=0)
            covars[live] = np.einsum("snd,snd->sd", weighted[live], diff[live]) / occupancy[live, None]
        return means, floor_covariances(covars, self.covariance_floor, self.covariance_type)

    # -- using the model --------------------------------------------------------------------

    def hmm_b(self) -> GaussianHMM:
        """B's model λ_S: B's Gaussians with A's ``startprob_``/``transmat_`` (the same arrays)."""
        hmm_a = self._fitted()
        model = GaussianHMM(
            n_states=hmm_a.n_states, covariance_type=self.covariance_type, covariance_floor=self.covariance_floor
        )
        model.startprob_ = hmm_a.startprob_
        model.transmat_ = hmm_a.transmat_
        model.means_ = self.means_b_
        model.covars_ = self.covars_b_
        return model

    def state_posteriors(self, XA, lengths=None) -> np.ndarray:
        """A's state posteriors ``(N, S)`` for a sequence of A."""
        return self._fitted().predict_proba(XA, lengths)

    def decode_states(self, XA, lengths=None) -> np.ndarray:
        """A's Viterbi state path ``(N,)``."""
        return self._fitted().predict(XA, lengths)

    def state_mean_sequence(self, XA, lengths=None) -> np.ndarray:
        """B's means along A's Viterbi path: ``(N, Db)`` (the "state-mean" baseline)."""
        states = self.decode_states(XA, lengths)
        return self.means_b_[states]

    # -- serialisation ----------------------------------------------------------------------

    def to_arrays(self, prefix: str = "dual") -> dict[str, np.ndarray]:
        """A's model under ``"{prefix}.a.*"``, B's Gaussians as ``"{prefix}.means_b"``/``"{prefix}.covars_b"``."""
        arrays = self._fitted().to_arrays(array_key(prefix, "a"))
        arrays[array_key(prefix, "means_b")] = self.means_b_
        arrays[array_key(prefix, "covars_b")] = self.covars_b_
        return arrays

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "dual") -> "DualHMM":
        """Rebuild a model saved by :meth:`to_arrays` (``arrays``: a dict or an ``NpzFile``)."""
        hmm_a = GaussianHMM.from_arrays(arrays, array_key(prefix, "a"))
        model = cls(
            n_states=hmm_a.n_states, covariance_type=hmm_a.covariance_type, covariance_floor=hmm_a.covariance_floor
        )
        model.hmm_a_ = hmm_a
        model.means_b_ = get_array(arrays, prefix, "means_b").astype(float)
        model.covars_b_ = get_array(arrays, prefix, "covars_b").astype(float)
        n_states = hmm_a.n_states
        if model.means_b_.ndim != 2 or model.means_b_.shape[0] != n_states:
            raise InputError(array_key(prefix, "means_b"), f"expected shape ({n_states}, Db), got {model.means_b_.shape}")
        db = model.means_b_.shape[1]
        expected = (n_states, db, db) if model.covariance_type == "full" else (n_states, db)
        if model.covars_b_.shape != expected:
            raise InputError(array_key(prefix, "covars_b"), f"expected shape {expected}, got {model.covars_b_.shape}")
        return model

    def _fitted(self) -> GaussianHMM:
        if not hasattr(self, "hmm_a_"):
            raise RuntimeError("DualHMM is not fitted yet; call fit(XA, XB) first")
        return self.hmm_a_

