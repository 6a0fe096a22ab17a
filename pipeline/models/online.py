"""Online fixed-lag trellis: the friend's frames while the input is still arriving.

A fixed-lag Viterbi over the same lattice and costs as
:class:`pipeline.models.trellis.TrellisGenerator` (``method="viterbi"``). Each pushed input
pose adds a column: its candidates, D4, the forward costs ``delta`` and backpointers into the
previous column. When frame ``t`` arrives, frame ``t - lag`` is decided by backtracking ``lag``
steps from the current best candidate and emitted (seam-blended, causally). Only the last
``lag + 1`` columns are kept, so a frame costs O(K² + lag) however long the stream has run.

With ``lag`` at least the sequence length nothing is decided before :meth:`OnlineTrellis.flush`,
which backtracks the whole sequence: the output is then exactly ``generate()``. With a shorter
lag a decision can differ from the offline one, because later input can no longer change it.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..errors import InputError
from .trellis import SeamBlender, TrellisGenerator, viterbi_step


class OnlineTrellis:
    """Streaming generation of person B with a fixed decision lag.

    Parameters
    ----------
    generator : a fitted :class:`TrellisGenerator` with ``method="viterbi"`` (the paper's
        backward pass needs the whole input, so it cannot run online). Its candidates, costs
        and blending are used unchanged.
    lag : frames between an input pose arriving and the friend's frame for it being emitted
        (0: decide each frame at once from the input so far).
    """

    def __init__(self, generator: TrellisGenerator, lag: int = 10):
        generator._check_fitted()
        if generator.method != "viterbi":
            raise InputError(
                "generator", f"expected method='viterbi' (the paper's backward pass needs the whole input), got {generator.method!r}"
            )
        if int(lag) != lag or lag < 0:
            raise InputError("lag", f"expected a non-negative integer, got {lag!r}")
        self.generator = generator
        self.lag = int(lag)
        self._blender = SeamBlender(generator)
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next :meth:`push` starts a new sequence at ``t = 0``."""
        self._columns: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.lag + 1)  # (rows, backpointers)
        self._delta: np.ndarray | None = None
        self._arrived = 0  # frames pushed
        self._emitted = 0  # frames emitted
        #: The training rows of the frames the last :meth:`push` or :meth:`flush` returned, in order.
        self.emitted_rows: list[int] = []
        self._blender.reset()

    def push(self, a_pose) -> list[tuple[int, np.ndarray]]:
        """Add input frame ``t``: ``a_pose (Da,)`` → ``[(t - lag, b (Db,))]`` once ``t >= lag``, else ``[]``."""
        dims = self.generator.a_frames_.shape[1]
        pose = np.asarray(a_pose, dtype=float)
        if pose.shape != (dims,):
            raise InputError("a_pose", f"expected one pose of shape ({dims},), got shape {pose.shape}")
        generator = self.generator
        whitened = generator.whiten(pose[None, :])
        rows, d4 = generator.nearest(whitened)
        rows, d4 = rows[0], d4[0]
        if self._delta is None:
            self._delta, backpointers = d4, np.zeros_like(rows)
        else:
            previous_rows = self._columns[-1][0]
            carried = generator.carried(previous_rows, self._delta)
            rows, d4 = generator.column(rows, d4, carried, whitened[0])
            self._delta, backpointers = viterbi_step(self._delta, generator.link_cost(previous_rows, rows), d4)
        self._columns.append((rows, backpointers))
        self._arrived += 1
        if self._arrived - 1 - self._emitted < self.lag:
            self.emitted_rows = []
            return []
        return self._emit(count=1)

    def flush(self) -> list[tuple[int, np.ndarray]]:
        """End of input: ``[(t, b)]`` for every frame not yet emitted, in order; then :meth:`reset`."""
        out = self._emit(count=self._arrived - self._emitted) if self._arrived else []
        rows = self.emitted_rows if out else []
        self.reset()
        self.emitted_rows = rows
        return out

    def _emit(self, count: int) -> list[tuple[int, np.ndarray]]:
        """Backtrack from the current best candidate and emit the ``count`` oldest undecided frames."""
        if count == 0:
            self.emitted_rows = []
            return []
        j = int(np.argmin(self._delta))
        chosen: list[int] = []
        # The ring holds the newest frames, newest last; walk back to the oldest undecided one.
        undecided = self._arrived - self._emitted
        for back, (rows, backpointers) in enumerate(reversed(self._columns)):
            if back >= undecided - count:
                chosen.append(int(rows[j]))
            if back == undecided - 1:
                break
            j = int(backpointers[j])
        chosen.reverse()
        self.emitted_rows = chosen
        out = []
        for row in chosen:
            out.append((self._emitted, self._blender.step(row)))
            self._emitted += 1
        return out
