"""Trellis speed: offline generate (viterbi, paper) and online per-frame cost vs a nearest-neighbour copy baseline.

Synthetic features (T input frames, N training frames in 4 takes, K candidates). Prints one JSON object.
"""
import json
import sys
import time
from pathlib import Path

# The repository first: this folder's bench/pipeline.py would otherwise shadow the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from pipeline.models.online import OnlineTrellis  # noqa: E402
from pipeline.models.trellis import TrellisGenerator  # noqa: E402

T, N, K, Da, Db, lag = 300, 600, 32, 24, 42, 10
rng = np.random.default_rng(0)
s = np.concatenate([0.1 * np.arange(150) + i for i in range(4)])
a = np.cos(np.outer(s, rng.uniform(0.5, 2, Da)) + rng.uniform(0, 6, Da)) + 0.01 * rng.normal(size=(N, Da))
b = np.sin(np.outer(s, rng.uniform(0.5, 2, Db)) + rng.uniform(0, 6, Db))
x = np.cos(np.outer(0.11 * np.arange(T), rng.uniform(0.5, 2, Da)) + rng.uniform(0, 6, Da))
def best(f, n=5):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter(); f(); ts.append(time.perf_counter() - t0)
    return min(ts)
g = TrellisGenerator(n_candidates=K).fit(a, b, lengths=[150] * 4)
p = TrellisGenerator(method="paper", n_candidates=K).fit(a, b, lengths=[150] * 4)
nn = best(lambda: b[g._tree.query(g.whiten(x), k=1)[1]])
vit = best(lambda: g.generate(x)); pap = best(lambda: p.generate(x))
def stream():
    o = OnlineTrellis(g, lag=lag)
    for pose in x: o.push(pose)
    o.flush()
onl = best(stream)
print(json.dumps({"T": T, "N": N, "K": K, "Da": Da, "Db": Db, "lag": lag, "blend_frames": g.blend_frames,
    "baseline_nearest_neighbour_copy_s": round(nn, 5), "viterbi_generate_s": round(vit, 4), "paper_generate_s": round(pap, 4),
    "online_per_frame_ms": round(onl / T * 1e3, 3), "online_frames_per_s": round(T / onl)}))
