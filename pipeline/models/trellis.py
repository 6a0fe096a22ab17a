"""Trellis generation of the friend: pick person B's frames from the training data.

After Section 3.2 of the paper (itself after Cosker et al. 2004). The trellis has one *column*
per input frame ``t``; column ``t`` holds ``K`` *candidates*: training rows ``i`` whose
person-A frame is close to the tracked input pose. Choosing one candidate per column gives the
friend's motion: the person-B frames of the chosen rows, in order.

Everything works on plain feature vectors (the caller turns poses into features, e.g. the
flattened body-frame pose of A, and B's pose in A's body frame), so no joint count is assumed:
``Da`` and ``Db`` are whatever the caller's features have.

The four distances (how the paper's terse text is read here)
------------------------------------------------------------
For a candidate row ``i`` in column ``t`` and a candidate row ``i'`` in column ``t - 1``:

``D4(t, i)`` — input match
    The Mahalanobis distance between the input pose ``a_input[t]`` and ``a_frames[i]``, the
    person-A frame recorded at the same instant as the candidate's B frame, under the
    covariance of A's training frames (floored, see :class:`TrellisGenerator`). Unitless.
``D1(i', i)`` — pose distance
    ``|b[i] - b[i']| / s``: how far the friend moves between the two frames. ``s`` is the RMS
    frame-to-frame step of B inside the training takes, so an ordinary step costs about 1 and a
    pop to a distant pose costs many steps.
``D2(i', i)`` — velocity mismatch
    ``|(b[i] - b[i']) - v[i']| / s``: the displacement actually taken minus the displacement
    the training take made from ``i'`` (``v[i'] = b[i'+1] - b[i']``; at the last frame of a
    take the previous step is repeated). 0 for the training successor, about 1 for freezing on
    a frame, large for a jump.
``D3(i', i)`` — timeline jump
    0 when ``i`` is the training successor of ``i'`` (the next row of the same take), else 1.
    A *seam indicator*: how visible a seam is, is already measured by D1 and D2, so D3 only
    counts seams, and ``timeline_weight`` is the price of one seam. (A cost growing with the
    index jump would double-count what D2 measures.)

The paper writes the continuity distances between ``C_t^j`` and ``C_{t-1}^j`` — the same
superscript — but columns are not aligned by ``j`` in any meaningful way, so every pair of
candidates in consecutive columns is compared. The weighted continuity is
``L(i', i) = continuity_weight * D1 + velocity_weight * D2 + timeline_weight * D3``.

Candidates
----------
Column ``t`` holds the ``K = n_candidates`` training rows whose A frame is nearest the input
(D4), and, with ``n_carried = C > 0``, the training successors of the ``C`` cheapest candidates
of column ``t - 1`` (by the method's forward cost). Nearest neighbours alone do not make a
lattice in which a path can follow a take: on the real two-person data (hhi-butepage, 32
nearest of ~1300 frames) the next frame of 43% of the candidates is not among the next
column's candidates, so a path through them must seam, and the Viterbi path seamed about six
times a second, two thirds of the seams jumping back a few frames in the same take — the
friend replayed a fraction of a second over and over instead of moving on. Carried
successors keep the continuation of the best paths in the lattice, and D3 can then price a
seam against a continuation that is actually available. They depend only on the previous
column, so the online window builds the same columns as the offline search.

The two methods
---------------
``method="viterbi"`` (the default) minimises the additive cost
``C = sum_t D4(t, i_t) + sum_{t >= 2} L(i_{t-1}, i_t)`` exactly over the candidate lattice by
dynamic programming (``T x K x K``). ``method="paper"`` is the paper's procedure as written:
error ``E = D4`` at ``t = 1`` and ``E = (D1 + D2 + D3) x D4`` after, then a greedy backward
pass; see :meth:`TrellisGenerator.generate` for exactly how it is read and its weaknesses.

Blending
--------
A *seam* is a pair of consecutive output frames whose rows are not training successors. With
``blend_frames = n > 0`` each seam's pop is hidden by an offset that starts equal to the pop and
eases out to zero over ``n`` frames (raised-cosine weights), so the output continues the old
take's motion at the seam and settles onto the new take. The blend is *causal*: it needs only
the frames already output, so the online fixed-lag window (:mod:`pipeline.models.online`) gives
exactly the offline result. With ``blend_frames = 0`` every output row is a training row.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from ..errors import InputError
from .arrays import as_frames

METHODS = ("viterbi", "paper")




class TrellisGenerator:
    """Generate person B's frames for an input sequence of person A by trellis search.

    Parameters
    ----------
    method : ``"viterbi"`` (globally optimal additive cost) or ``"paper"`` (the paper's product
        error and greedy backward pass).
    n_candidates : K, candidates a column: the training rows whose A frame is nearest the input
        in Mahalanobis distance (all rows when K exceeds the training set).
    n_carried : the training successors of the previous column's ``n_carried`` cheapest
        candidates (lowest forward cost: ``delta`` for ``"viterbi"``, the element error ``E``
        for ``"paper"``) join each column after its K nearest, so a path that follows a take
        can go on following it where the take's next frame is not among the K nearest A
        frames (0: the K nearest only). See "Candidates" in the module docstring.
    continuity_weight, velocity_weight, timeline_weight : weights of D1, D2, D3.
    blend_frames : frames over which a seam's pop is eased out (0: output only training rows).
    covariance_floor : eigenvalues of A's covariance below ``covariance_floor`` times the
        largest are raised to it, so constant or collinear features cannot make D4 infinite.

    Attributes (after :meth:`fit`)
    ------------------------------
    a_frames_ : ``(N, Da)``, b_frames_ : ``(N, Db)``: the training rows.
    successor_ : ``(N,)`` int, the next row of the same take, -1 at a take's last frame.
    velocity_ : ``(N, Db)``, the training displacement of B from each row (``v`` above).
    step_scale_ : float, ``s``: the RMS frame-to-frame step of B inside takes.
    whitener_ : ``(Da, Da)``, ``mean_`` : ``(Da,)``: ``(a - mean_) @ whitener_`` has identity
        covariance, so Euclidean distance there is the Mahalanobis distance D4.

    Attributes (after :meth:`generate`)
    -----------------------------------
    indices_ : ``(T,)`` int, the chosen training row per input frame.
    columns_ : the lattice searched: ``T`` arrays of training rows, column ``t`` holding its K
        nearest (``candidates``) followed by the rows carried into it (``n_carried``).
    cost_ : float, the method's own objective for the chosen path: the additive cost ``C`` for
        ``"viterbi"``, the summed paper error ``sum E`` for ``"paper"``. :meth:`path_cost`
        gives the additive cost of any path, so the two methods can be compared.
    """

    def __init__(
        self,
        method: str = "viterbi",
        n_candidates: int = 32,
        n_carried: int = 0,
        continuity_weight: float = 1.0,
        velocity_weight: float = 1.0,
        timeline_weight: float = 1.0,
        blend_frames: int = 4,
        covariance_floor: float = 1e-6,
    ):
        if method not in METHODS:
            raise InputError("method", f"expected one of {METHODS}, got {method!r}")
        if int(n_candidates) != n_candidates or n_candidates < 1:
            raise InputError("n_candidates", f"expected a positive integer, got {n_candidates!r}")
        if int(n_carried) != n_carried or n_carried < 0:
            raise InputError("n_carried", f"expected a non-negative integer, got {n_carried!r}")
        if int(blend_frames) != blend_frames or blend_frames < 0:
            raise InputError("blend_frames", f"expected a non-negative integer, got {blend_frames!r}")
        for name, weight in (
            ("continuity_weight", continuity_weight),
            ("velocity_weight", velocity_weight),
            ("timeline_weight", timeline_weight),
        ):
            if not np.isfinite(weight) or weight < 0:
                raise InputError(name, f"expected a non-negative finite number, got {weight!r}")
        if not 0 < covariance_floor < 1:
            raise InputError("covariance_floor", f"expected a number in (0, 1), got {covariance_floor!r}")
        self.method = method
        self.n_candidates = int(n_candidates)
        self.n_carried = int(n_carried)
        self.continuity_weight = float(continuity_weight)
        self.velocity_weight = float(velocity_weight)
        self.timeline_weight = float(timeline_weight)
        self.blend_frames = int(blend_frames)
        self.covariance_floor = float(covariance_floor)

    # ------------------------------------------------------------------ training data

    def fit(self, a_frames, b_frames, lengths=None, a_covariance=None) -> "TrellisGenerator":
        """Store the paired training frames.

        a_frames : ``(N, Da)`` person A; b_frames : ``(N, Db)`` person B, row ``i`` of each
            recorded at the same instant of one take.
        lengths : frames per take, summing to N (default: one take). "The next training frame"
            is only defined inside a take.
        a_covariance : ``(Da, Da)`` covariance for D4 (default: the covariance of ``a_frames``).
            One covariance for all rows; it is floored like the default. Mahalanobis distance
            divides each direction by its training spread, so directions in which A barely varies
            in training but the tracked input is noisy dominate D4: feed PCA-reduced features
            (as the paper does, 95% of the energy) or pass ``cov(A) + the input noise covariance``.
        """
        a = as_frames(a_frames, "a_frames")
        b = as_frames(b_frames, "b_frames")
        n = a.shape[0]
        if b.shape[0] != n:
            raise InputError("b_frames", f"expected {n} rows, one per row of a_frames, got {b.shape[0]}")
        if lengths is None:
            lengths = np.array([n])
        else:
            lengths = np.asarray(lengths)
            if lengths.ndim != 1 or lengths.size == 0 or not np.issubdtype(lengths.dtype, np.integer):
                raise InputError("lengths", f"expected a 1-D sequence of integers, got {lengths!r}")
            if np.any(lengths < 1) or lengths.sum() != n:
                raise InputError("lengths", f"expected positive take lengths summing to {n}, got {lengths.tolist()}")

        # Successor within a take, and B's training displacement from each row.
        successor = np.arange(1, n + 1)
        take_ends = np.cumsum(lengths) - 1
        successor[take_ends] = -1
        velocity = np.zeros_like(b)
        inner = successor >= 0
        velocity[inner] = b[successor[inner]] - b[inner]
        # At a take's last frame repeat the step into it (zero for a one-frame take).
        has_previous = ~inner & (lengths > 1)[np.searchsorted(take_ends, np.arange(n))]
        last = np.flatnonzero(has_previous)
        velocity[last] = b[last] - b[last - 1]
        steps = velocity[inner]
        step_scale = float(np.sqrt(np.mean(np.sum(steps**2, axis=1)))) if steps.size else 0.0

        if a_covariance is None:
            covariance = np.cov(a, rowvar=False).reshape(a.shape[1], a.shape[1]) if n > 1 else np.eye(a.shape[1])
        else:
            covariance = as_frames(a_covariance, "a_covariance", n_dims=a.shape[1])
            if covariance.shape[0] != a.shape[1]:
                raise InputError("a_covariance", f"expected shape ({a.shape[1]}, {a.shape[1]}), got {covariance.shape}")
            covariance = 0.5 * (covariance + covariance.T)
        eigenvalues, eigenvectors = np.linalg.eigh(covariance)
        largest = eigenvalues.max()
        if not largest > 0:
            raise InputError(
                "a_covariance" if a_covariance is not None else "a_frames",
                "has no variance: every A frame is the same, so D4 cannot be measured",
            )
        eigenvalues = np.maximum(eigenvalues, self.covariance_floor * largest)

        self.a_frames_ = a
        self.b_frames_ = b
        self.lengths_ = lengths.astype(int)
        self.successor_ = successor
        self.velocity_ = velocity
        self.step_scale_ = step_scale if step_scale > 0 else 1.0
        self.mean_ = a.mean(axis=0)
        self.whitener_ = eigenvectors / np.sqrt(eigenvalues)
        self.a_whitened_ = self.whiten(a)
        self._tree = cKDTree(self.a_whitened_)
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "_tree"):
            raise RuntimeError("TrellisGenerator is not fitted: call fit(a_frames, b_frames) first")

    def whiten(self, a: np.ndarray) -> np.ndarray:
        """A features in D4's metric (Euclidean there is Mahalanobis here): ``(T, Da)`` →
        ``(T, Da)``, ``(a - mean_) @ whitener_``, bit-identical for every row whatever T.

        A BLAS product may sum in a different order for one row than for many, and a last-bit
        difference can flip a near-tie between candidates; the online window whitens one frame
        at a time and must reproduce ``generate()`` exactly, so accumulate feature by feature
        with element-wise operations, whose results do not depend on the array's shape.
        """
        centred = a - self.mean_
        z = np.zeros_like(centred)
        for d in range(centred.shape[1]):
            z += centred[:, d : d + 1] * self.whitener_[d]
        return z

    @property
    def n_columns_(self) -> int:
        """K actually used: ``min(n_candidates, N)``."""
        self._check_fitted()
        return min(self.n_candidates, self.a_frames_.shape[0])

    # ------------------------------------------------------------------ the lattice

    def candidates_with_distances(self, a_input) -> tuple[np.ndarray, np.ndarray]:
        """Each column's candidates and their D4.

        a_input : ``(T, Da)`` → ``(rows (T, K) int, d4 (T, K))``, each row sorted by D4
        ascending (the K training rows whose A frame is nearest the input).
        """
        self._check_fitted()
        return self.nearest(self.whiten(as_frames(a_input, "a_input", n_dims=self.a_frames_.shape[1])))

    def nearest(self, whitened: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`candidates_with_distances` of inputs already :meth:`whiten` -ed: ``(T, Da)`` →
        ``(rows (T, K) int, d4 (T, K))``."""
        self._check_fitted()
        d4, rows = self._tree.query(whitened, k=np.arange(1, self.n_columns_ + 1))
        return rows.astype(np.intp), d4

    def candidates(self, a_input) -> np.ndarray:
        """``(T, Da)`` → ``(T, K)`` training rows: each column's candidates, nearest first."""
        return self.candidates_with_distances(a_input)[0]

    def carried(self, previous_rows, previous_cost) -> np.ndarray:
        """The rows carried into the next column: the training successors of the ``n_carried``
        cheapest of ``previous_rows`` ``(K1,)`` by ``previous_cost`` ``(K1,)`` → ``(<= n_carried,)``
        (cheapest first; take ends, which have no successor, dropped)."""
        if self.n_carried == 0 or previous_rows is None:
            return np.empty(0, dtype=np.intp)
        cheapest = np.argsort(previous_cost, kind="stable")[: self.n_carried]
        successors = self.successor_[np.asarray(previous_rows)[cheapest]]
        return successors[successors >= 0].astype(np.intp)

    def column(self, rows, d4, carried, whitened_input) -> tuple[np.ndarray, np.ndarray]:
        """One column of the lattice: the K nearest ``rows`` ``(K,)`` with their ``d4`` ``(K,)``,
        followed by the ``carried`` rows not already among them with their D4 against the
        ``whitened_input`` row ``(Da,)`` → ``(rows (K + C,), d4 (K + C,))``."""
        extra = carried[~np.isin(carried, rows)]
        if extra.size == 0:
            return rows, d4
        extra_d4 = np.sqrt(np.sum((self.a_whitened_[extra] - whitened_input) ** 2, axis=1))
        return np.concatenate([rows, extra]), np.concatenate([d4, extra_d4])

    def continuity_terms(self, previous_rows, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unweighted ``(D1, D2, D3)``, each ``(K1, K2)``, from ``previous_rows`` ``(K1,)`` to ``rows`` ``(K2,)``."""
        self._check_fitted()
        previous_rows, rows = np.asarray(previous_rows, np.intp), np.asarray(rows, np.intp)
        b = self.b_frames_
        d1 = cdist(b[previous_rows], b[rows]) / self.step_scale_
        # (b[i] - b[i']) - v[i'] = b[i] - (b[i'] + v[i']): distance to where the take was going.
        d2 = cdist(b[previous_rows] + self.velocity_[previous_rows], b[rows]) / self.step_scale_
        d3 = (self.successor_[previous_rows][:, None] != rows[None, :]).astype(float)
        return d1, d2, d3

    def link_cost(self, previous_rows, rows) -> np.ndarray:
        """Weighted continuity ``L = w1 D1 + w2 D2 + w3 D3``: ``(K1,)``, ``(K2,)`` → ``(K1, K2)``."""
        d1, d2, d3 = self.continuity_terms(previous_rows, rows)
        return self.continuity_weight * d1 + self.velocity_weight * d2 + self.timeline_weight * d3

    def path_cost(self, a_input, indices) -> float:
        """The additive cost ``C`` of any path: ``(T, Da)`` input, ``(T,)`` training rows → float."""
        self._check_fitted()
        a = as_frames(a_input, "a_input", n_dims=self.a_frames_.shape[1])
        indices = np.asarray(indices)
        if indices.shape != (a.shape[0],) or not np.issubdtype(indices.dtype, np.integer):
            raise InputError("indices", f"expected {a.shape[0]} integer training rows, got shape {indices.shape}")
        if indices.min() < 0 or indices.max() >= self.a_frames_.shape[0]:
            raise InputError("indices", f"expected rows in [0, {self.a_frames_.shape[0]}), got {indices.min()}..{indices.max()}")
        d4 = np.linalg.norm(self.whiten(a) - self.a_whitened_[indices], axis=1)
        links = [self.link_cost(indices[t - 1 : t], indices[t : t + 1])[0, 0] for t in range(1, len(indices))]
        return float(d4.sum() + np.sum(links))

    # ------------------------------------------------------------------ generation

    def generate(self, a_input) -> np.ndarray:
        """Person B's frames for the input: ``(T, Da)`` → ``(T, Db)``; sets ``indices_`` and ``cost_``.

        ``method="viterbi"``: forward pass ``delta_t(i) = D4(t, i) + min_i' [delta_{t-1}(i') +
        L(i', i)]`` with backpointers, then backtrack from the best final candidate; the path
        minimises the additive cost ``C`` over all ``K^T`` candidate paths.

        ``method="paper"``, read as follows. (1) *Assign an error to each element*: column 1,
        ``E_1(i) = D4(1, i)``; column ``t >= 2``, ``E_t(i) = D4(t, i) x min_i' L(i', i)`` — the
        element's error with its most continuous predecessor (the product form of the paper's
        ``E = (D1 + D2 + D3) x D4``, with the weights applied to D1..D3). (2) *Work backwards,
        choosing the lowest error at each t*: the last column takes its lowest-error element;
        each earlier column ``t`` then takes the element minimising its own error plus the error
        of the link it makes to the element already chosen at ``t + 1``:
        ``E_t(i) + L(i, i_{t+1}) x D4(t + 1, i_{t+1})``. One greedy choice a column, no global
        optimisation. ``cost_`` is the paper error of that path,
        ``D4(1, i_1) + sum_t L(i_{t-1}, i_t) x D4(t, i_t)``.

        Weaknesses of the paper's form, which the Viterbi method avoids: the product lets a
        near-perfect input match (``D4 -> 0``) ignore continuity altogether, so a single
        well-matching frame far away in the data wins despite the pop, while poorly matched
        frames are dominated by continuity; the element errors in (1) use a predecessor that
        need not be the one finally chosen; the greedy backward pass cannot revise a choice, so
        one poor choice at the end propagates back through the take; and nothing is optimal
        for any stated objective.
        """
        self._check_fitted()
        a = as_frames(a_input, "a_input", n_dims=self.a_frames_.shape[1])
        whitened = self.whiten(a)
        nearest, nearest_d4 = self.nearest(whitened)
        if self.method == "viterbi":
            rows, path, self.cost_ = self._viterbi(nearest, nearest_d4, whitened)
        else:
            rows, path, self.cost_ = self._paper(nearest, nearest_d4, whitened)
        self.columns_ = rows
        self.indices_ = np.array([column[j] for column, j in zip(rows, path)], dtype=np.intp)
        blender = SeamBlender(self)
        return np.stack([blender.step(row) for row in self.indices_])

    def _viterbi(self, nearest, nearest_d4, whitened):
        """Forward pass column by column, then backtrack → ``(rows [T × (K_t,)], path (T,), cost)``."""
        n_frames = len(nearest)
        rows, backpointers = [nearest[0]], [np.zeros(len(nearest[0]), dtype=np.intp)]
        delta = nearest_d4[0]
        for t in range(1, n_frames):
            column, d4 = self.column(nearest[t], nearest_d4[t], self.carried(rows[-1], delta), whitened[t])
            delta, pointers = viterbi_step(delta, self.link_cost(rows[-1], column), d4)
            rows.append(column)
            backpointers.append(pointers)
        path = np.empty(n_frames, dtype=np.intp)
        path[-1] = np.argmin(delta)
        for t in range(n_frames - 1, 0, -1):
            path[t - 1] = backpointers[t][path[t]]
        return rows, path, float(delta[path[-1]])

    def _paper(self, nearest, nearest_d4, whitened):
        """Element errors column by column, then the greedy backward pass → ``(rows, path, cost)``."""
        n_frames = len(nearest)
        rows, d4s, errors = [nearest[0]], [nearest_d4[0]], [nearest_d4[0]]
        for t in range(1, n_frames):
            column, d4 = self.column(nearest[t], nearest_d4[t], self.carried(rows[-1], errors[-1]), whitened[t])
            errors.append(d4 * self.link_cost(rows[-1], column).min(axis=0))
            rows.append(column)
            d4s.append(d4)
        path = np.empty(n_frames, dtype=np.intp)
        path[-1] = np.argmin(errors[-1])
        cost = 0.0
        for t in range(n_frames - 2, -1, -1):
            chosen = path[t + 1]
            link = self.link_cost(rows[t], rows[t + 1][chosen : chosen + 1])[:, 0] * d4s[t + 1][chosen]
            path[t] = np.argmin(errors[t] + link)
            cost += link[path[t]]
        return rows, path, float(cost + d4s[0][path[0]])


def viterbi_step(previous_delta: np.ndarray, link: np.ndarray, d4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One forward step of the trellis Viterbi.

    previous_delta : ``(K1,)`` best cost of a path ending at each previous candidate;
    link : ``(K1, K2)`` continuity cost; d4 : ``(K2,)`` input match of the new candidates
    → ``(delta (K2,), backpointers (K2,) int into the previous column)``.
    """
    total = previous_delta[:, None] + link
    backpointers = np.argmin(total, axis=0)
    return total[backpointers, np.arange(total.shape[1])] + d4, backpointers


class SeamBlender:
    """Causal seam blending of a stream of chosen training rows into output B frames.

    At a seam (row ``i`` after row ``i'`` with ``i != successor[i']``) the output would pop from
    ``out[t-1]`` to ``b[i]``. Instead the output continues the old motion,
    ``out[t] = out[t-1] + v[i']``, and the difference (the *jump*) is carried as an offset on the
    new take's frames, weighted ``w(k) = (1 + cos(pi k / n)) / 2`` at ``k`` frames after the
    seam and dropped at ``k = n`` (``n = blend_frames``). Several seams within ``n`` frames add
    their offsets. Only past output is used, so the result does not depend on how far ahead a
    caller could look. State is at most ``n`` offsets.
    """

    def __init__(self, generator: TrellisGenerator):
        generator._check_fitted()
        self._b = generator.b_frames_
        self._velocity = generator.velocity_
        self._successor = generator.successor_
        self._n = generator.blend_frames
        self.reset()

    def reset(self) -> None:
        self._previous_row: int | None = None
        self._previous_out: np.ndarray | None = None
        self._offsets: list[tuple[int, np.ndarray]] = []  # (frames since the seam, jump)

    def step(self, row: int) -> np.ndarray:
        """The output ``(Db,)`` for the next chosen training ``row``."""
        if self._n == 0:
            return self._b[row].copy()
        self._offsets = [(age + 1, jump) for age, jump in self._offsets if age + 1 < self._n]
        out = self._b[row].copy()
        for age, jump in self._offsets:
            out += 0.5 * (1.0 + np.cos(np.pi * age / self._n)) * jump
        previous = self._previous_row
        if previous is not None and row != self._successor[previous]:
            jump = self._previous_out + self._velocity[previous] - out
            self._offsets.append((0, jump))
            out = out + jump
        self._previous_row, self._previous_out = int(row), out
        return out
