"""Baum–Welch speed of pipeline.models.hmm.GaussianHMM against hmmlearn's GaussianHMM.

Both fit the same data from the same initial parameters (ours, ``init="random"``, copied
into hmmlearn) for a fixed number of EM iterations with neutral priors, so they compute the
same thing; the log-likelihoods after fitting are printed next to the times, and the script
exits with status 1 when ours and either of hmmlearn's differ by more than
``LOGLIK_TOLERANCE`` (relative).
With 30 full-covariance states in 10 dimensions some states soon own too few frames for a
full-rank covariance, so hmmlearn is given the same covariance floor as ours (eigenvalues
clipped after its M-step; ~0.1 ms an iteration) — without it hmmlearn's covariances collapse
and its likelihood goes down, so the two would no longer compute the same thing.
Time per iteration is the best of ``REPEATS`` timed fits (each ``N_ITER`` iterations,
``time.perf_counter``) after one warm-up fit.

Prints ONE JSON object: ``{"cases": [...], "parameters": {...}}``. ``ratio`` is our time /
hmmlearn's with ``implementation="scaling"`` (its scaled forward–backward in C: like for
like with our scaled recursion); ``ratio_log`` is against its default
``implementation="log"`` (log-space forward–backward, slower).

Run: ``.venv/bin/python bench/hmm.py``
"""

from __future__ import annotations

import json
import os
import time
import warnings

# Single-threaded BLAS for both: on a shared machine, threaded BLAS on these small matrices
# mostly waits for other processes (a (30, 6000) @ (6000, 30) product took 6 ms threaded,
# 0.4 ms on one thread). Set the variable yourself to override.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

# The repository first: this folder's bench/pipeline.py would otherwise shadow the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from hmmlearn import hmm as hmmlearn_hmm  # noqa: E402

from pipeline.models.hmm import GaussianHMM, floor_covariances  # noqa: E402

N_STATES = 30
N_DIMS = 10
N_ITER = 10
REPEATS = 3
SEED = 0
#: Largest relative difference allowed between our log-likelihood and hmmlearn's after fitting.
LOGLIK_TOLERANCE = 1e-6
#: (total frames, number of equal-length sequences)
CASES = ((600, 1), (6000, 1), (6000, 10))


def make_data(n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """Frames from a sticky 30-state HMM with well separated 10-D Gaussians (like pose PCA)."""
    truth = GaussianHMM(n_states=N_STATES, covariance_type="full")
    truth.startprob_ = np.full(N_STATES, 1.0 / N_STATES)
    transmat = 0.1 * rng.random((N_STATES, N_STATES)) / N_STATES
    transmat[np.arange(N_STATES), (np.arange(N_STATES) + 1) % N_STATES] += 0.1
    transmat[np.diag_indices(N_STATES)] += 0.9 - transmat.sum(axis=1) + np.diag(transmat)
    truth.transmat_ = transmat / transmat.sum(axis=1, keepdims=True)
    truth.means_ = 3.0 * rng.standard_normal((N_STATES, N_DIMS))
    factors = rng.standard_normal((N_STATES, N_DIMS, N_DIMS)) * 0.3
    truth.covars_ = factors @ factors.transpose(0, 2, 1) + 0.2 * np.eye(N_DIMS)
    return truth.sample(n_frames, random_state=rng)[0]


class FlooredReference(hmmlearn_hmm.GaussianHMM):
    """hmmlearn's GaussianHMM with our covariance floor applied after each M-step."""

    def _do_mstep(self, stats):
        super()._do_mstep(stats)
        self._covars_ = floor_covariances(self._covars_, COVARIANCE_FLOOR, "full")


COVARIANCE_FLOOR = GaussianHMM().covariance_floor  # our default


def best_time_per_iter(fit) -> float:
    fit()  # warm-up
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        fit()
        times.append((time.perf_counter() - start) / N_ITER)
    return min(times)


def run_case(n_frames: int, n_sequences: int, rng: np.random.Generator) -> dict:
    X = make_data(n_frames, rng)
    lengths = [n_frames // n_sequences] * n_sequences
    initial = GaussianHMM(n_states=N_STATES, covariance_type="full", n_iter=0, random_state=SEED).fit(X, lengths)

    def ours_fit():
        model = GaussianHMM(n_states=N_STATES, covariance_type="full", n_iter=N_ITER, tol=-np.inf, warm_start=True)
        model.startprob_, model.transmat_ = initial.startprob_.copy(), initial.transmat_.copy()
        model.means_, model.covars_ = initial.means_.copy(), initial.covars_.copy()
        return model.fit(X, lengths)

    def reference_fit(implementation: str):
        model = FlooredReference(
            n_components=N_STATES, covariance_type="full", n_iter=N_ITER, tol=-np.inf,
            init_params="", params="stmc", covars_prior=0.0, min_covar=0.0, implementation=implementation,
        )
        model.startprob_, model.transmat_ = initial.startprob_.copy(), initial.transmat_.copy()
        model.means_, model.covars_ = initial.means_.copy(), initial.covars_.copy()
        return model.fit(X, lengths)

    ours_s = best_time_per_iter(ours_fit)
    scaling_s = best_time_per_iter(lambda: reference_fit("scaling"))
    log_s = best_time_per_iter(lambda: reference_fit("log"))
    ours_loglik = ours_fit().score(X, lengths)
    return {
        "frames": n_frames,
        "dims": N_DIMS,
        "states": N_STATES,
        "sequences": n_sequences,
        "ours_s_per_iter": ours_s,
        "hmmlearn_scaling_s_per_iter": scaling_s,
        "hmmlearn_log_s_per_iter": log_s,
        "ratio": ours_s / scaling_s,
        "ratio_log": ours_s / log_s,
        "ours_loglik": ours_loglik,
        "hmmlearn_scaling_loglik": float(reference_fit("scaling").score(X, lengths)),
        "hmmlearn_log_loglik": float(reference_fit("log").score(X, lengths)),
    }


def loglik_mismatches(cases: list[dict]) -> list[str]:
    """Cases whose hmmlearn log-likelihood differs from ours by more than ``LOGLIK_TOLERANCE`` relative."""
    return [f"{case['frames']} frames / {case['sequences']} sequences, {key}: {case[key]} vs ours {case['ours_loglik']}"
            for case in cases for key in ("hmmlearn_scaling_loglik", "hmmlearn_log_loglik")
            if not abs(case[key] - case["ours_loglik"]) <= LOGLIK_TOLERANCE * abs(case["ours_loglik"])]


def main() -> int:
    rng = np.random.default_rng(SEED)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # hmmlearn's convergence-monitor chatter
        cases = [run_case(n_frames, n_sequences, rng) for n_frames, n_sequences in CASES]
    parameters = {
        "covariance_type": "full", "em_iterations": N_ITER, "repeats": REPEATS, "seed": SEED,
        "init": "ours random init copied into hmmlearn", "hmmlearn_priors": "neutral (covars_prior=0)", "covariance_floor": COVARIANCE_FLOOR,
        "hmmlearn_floor": "ours (eigenvalue clip) applied after its M-step",
        "timing": "best of repeats, seconds per EM iteration",
        "blas_threads": os.environ["OPENBLAS_NUM_THREADS"], "loglik_tolerance": LOGLIK_TOLERANCE,
    }
    mismatches = loglik_mismatches(cases)
    print(json.dumps({"cases": cases, "parameters": parameters, "logliks_agree": not mismatches}))
    if mismatches:
        print("bench: the fits differ: " + "; ".join(mismatches), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
