"""Frames per second of the annealed particle filter against a per-particle likelihood, and its
world-frame accuracy on the demo's video before and after the depth/heading work.

``cases`` — speed: the tracker (``pipeline.vision.apf.AnnealedParticleFilter``, the paper's 10
layers × 256 particles) follows person A of a synthetic handshake (``synthesize("handshake")``,
take 3), rendered to exact silhouettes by ``pipeline.vision.render.project_silhouette`` through
the default camera at 320×240 and 640×480, with a PCA (95 % energy)
and a 20-state HMM trained on takes 0–2. Rendering and training are not timed.

- ``fps``: frames tracked per second after the first frame (``time.perf_counter`` over the
  whole ``step``: silhouette maps, prediction, 10 annealing layers, estimate, and any
  recovery search), the faster of ``REPEATS`` identical runs (the machine is shared);
  ``init_s`` is the first frame (the heading-sector search) on its own; ``cpu_fps`` counts
  this process's CPU time instead of the wall clock (what the frame rate would be with the
  cores to itself).
- ``baseline_fps``: the same tracker on the same frames after the same first frame, the
  faster of the same ``REPEATS`` runs, with the likelihood evaluated one particle at a time
  by ``body_model.cost_reference``: the plain one-pose numpy cost (vectorised over cones and
  sample points, the same sample points). Its costs are checked equal to the batched
  likelihood's (to ``COST_TOLERANCE``; the script stops otherwise), and ``same_track`` says
  whether both runs gave the same poses.
  The two alternate, run by run, so both meet the shared machine's load alike;
  ``baseline_cpu_fps`` counts CPU time as ``cpu_fps`` does.
- ``ratio``: ``fps / baseline_fps``; ``cpu_ratio``: ``cpu_fps / baseline_cpu_fps`` (steadier
  when other processes share the cores).
- ``likelihood_us``, ``baseline_us``, ``single_us``: the likelihood alone, microseconds per
  particle, for 256 particles at once, for ``cost_reference`` one pose at a time (the
  baseline's likelihood), and for the batched code called with one particle at a time.
- ``mpjpe_mm``: mean per-joint position error of the fast run against the rendered truth.

``demo`` — what ``vfriend demo`` tracks: the held-out handshake take of
``pipeline.evaluation.scenario.render_scenario`` (320×240 video of a procedural room, soft shadow, sensor
noise, mp4), silhouettes by Horprasert learnt from the clip of the empty room
(``pipeline.vision.video_background.fit_background``, as the pipeline does), the demo's model
(``train_demo_model``), tracked with the defaults (``after``) and with the three changes of
this work switched off (``before``: ``opening=0`` no silhouette opening, ``margin=0`` no
silhouette margin, ``mode_separation=2π`` no heading contests, ``walk_prior=0`` no
walking-direction prior), and with the optional person-size estimate (``estimated_size``:
``scale=None``, which draws the estimate every third frame), the three runs alternating
``REPEATS`` times in the same process. Per run: ``fps`` / ``cpu_fps`` (the faster repeat),
``world_mpjpe_mm``, ``body_frame_mpjpe_mm`` (root and heading removed),
``root_error_cm`` (floor position of the root), ``depth_error_cm`` (its signed component along
the camera's line of sight, negative = too near), ``heading_error_deg`` (mean absolute) and
``heading_within_20deg`` (fraction of frames), over all frames after the first.

Prints ONE JSON object: ``{"cases": [...], "demo": {...}, "parameters": {...}}``.

Run: ``.venv/bin/python bench/apf.py``
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

# Run as ``python bench/apf.py`` the script's folder comes first on the path, and
# bench/pipeline.py would shadow the pipeline package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline import (
    body_frame,  # noqa: E402
    skeleton,  # noqa: E402
)
from pipeline.evaluation import metrics as evaluate  # noqa: E402
from pipeline.evaluation.scenario import render_scenario, train_demo_model
from pipeline.mocap.synth import synthesize  # noqa: E402
from pipeline.models.hmm import GaussianHMM  # noqa: E402
from pipeline.models.pca import PCA  # noqa: E402
from pipeline.vision import video as video_io
from pipeline.vision.apf import AnnealedParticleFilter  # noqa: E402
from pipeline.vision.body_model import Likelihood, Observation, cost_reference  # noqa: E402
from pipeline.vision.camera import Camera  # noqa: E402
from pipeline.vision.render import project_silhouette  # noqa: E402
from pipeline.vision.tracker_settings import TrackerSettings  # noqa: E402
from pipeline.vision.video_background import fit_background

SIZES = ((320, 240), (640, 480))
N_LAYERS = 10
N_PARTICLES = 256
SETTINGS = TrackerSettings(n_layers=N_LAYERS, n_particles=N_PARTICLES)
FRAMES = 90
REPEATS = 2
#: Largest difference allowed between the batched and the one-pose cost of a particle.
COST_TOLERANCE = 1e-9
N_STATES = 20
SEED = 0
#: The tracker before this work: no silhouette opening, no margin, no heading contests, no walking prior.
BEFORE = {"opening": 0, "margin": 0.0, "mode_separation": 2 * np.pi, "walk_prior": 0.0}


class PerParticleLikelihood:
    """The same cost as :class:`Likelihood`, one particle at a time (``cost_reference`` in a loop)."""

    def __init__(self, likelihood: Likelihood):
        self._likelihood = likelihood

    @property
    def body(self):
        return self._likelihood.body

    @body.setter
    def body(self, body):  # the tracker swaps the body when it rescales the person
        self._likelihood.body = body

    def __call__(self, poses: np.ndarray, obs: Observation) -> np.ndarray:
        return np.array([cost_reference(pose, obs, self.body) for pose in poses])

    def terms(self, poses: np.ndarray, obs: Observation):
        # Only the confidence of the one estimated pose per frame asks for the separate terms.
        return self._likelihood.terms(poses, obs)


def train_models(takes):
    local = [body_frame.to_body_frame(t.a.positions)[0].reshape(len(t.a.positions), -1) for t in takes]
    pca = PCA(0.95).fit(np.concatenate(local))
    hmm = GaussianHMM(n_states=N_STATES, init="kmeans", random_state=SEED)
    hmm.fit(pca.transform(np.concatenate(local)), lengths=[len(x) for x in local])
    return pca, hmm


def track_once(tracker, silhouettes, fast, likelihood):
    """One run from a reset tracker (``reset`` re-seeds: the same track each time), the first frame
    weighed by ``fast``, the others by ``likelihood`` → (poses, init_s, fps, cpu_fps), the rates
    over the frames after the first."""
    tracker.likelihood = fast
    tracker.reset()
    start = time.perf_counter()
    results = [tracker.step(silhouettes[0])]
    init_s = time.perf_counter() - start
    tracker.likelihood = likelihood
    start, cpu = time.perf_counter(), time.process_time()
    results += [tracker.step(s) for s in silhouettes[1:]]
    frames = len(silhouettes) - 1
    fps, cpu_fps = frames / (time.perf_counter() - start), frames / (time.process_time() - cpu)
    tracker.likelihood = fast
    return np.array([r.pose for r in results]), init_s, fps, cpu_fps


def microseconds_per_pose(cost, poses, repeats):
    """Best-of-``REPEATS`` time of ``repeats`` calls of ``cost()``, microseconds per pose of ``poses``."""
    best = np.inf
    for _ in range(REPEATS):
        start = time.perf_counter()
        for _ in range(repeats):
            cost()
        best = min(best, (time.perf_counter() - start) / repeats / len(poses) * 1e6)
    return best


def run_case(size, pca, hmm, truth, stature):
    camera = Camera.default(*size)
    silhouettes = [project_silhouette(pose, camera, stature) for pose in truth]
    tracker = AnnealedParticleFilter(pca, hmm, camera, stature, SETTINGS, random_state=SEED)
    fast = tracker.likelihood
    baseline = PerParticleLikelihood(fast)
    # The tracker and its baseline alternate, so both meet the shared machine's load alike; the
    # fastest of REPEATS runs of each is kept.
    best = {"fast": (0.0, 0.0), "baseline": (0.0, 0.0)}
    init_s = np.inf
    for _ in range(REPEATS):
        for name, likelihood in (("fast", fast), ("baseline", baseline)):
            track, first_s, fps, cpu_fps = track_once(tracker, silhouettes, fast, likelihood)
            best[name] = (max(best[name][0], fps), max(best[name][1], cpu_fps))
            if name == "fast":
                poses, init_s = track, min(init_s, first_s)
            else:
                baseline_poses = track
    (fps, cpu_fps), (baseline_fps, baseline_cpu_fps) = best["fast"], best["baseline"]
    error = np.linalg.norm(poses - truth, axis=-1).mean() * 1000

    obs = Observation.from_silhouette(silhouettes[1], camera, working_width=SETTINGS.working_width,
                                      open_size=SETTINGS.opening, margin=tracker.current_margin)
    particles = tracker.poses(tracker.root, tracker.heading, tracker.coefficients)
    difference = np.abs(fast(particles, obs) - baseline(particles, obs)).max()
    if not difference <= COST_TOLERANCE:
        raise SystemExit(f"bench: the one-pose baseline's cost differs from the batched likelihood's by {difference:.3g}")
    likelihood_us = microseconds_per_pose(lambda: fast(particles, obs), particles, 50)
    baseline_us = microseconds_per_pose(lambda: baseline(particles, obs), particles, 1)
    single_us = microseconds_per_pose(lambda: [fast(p[None], obs) for p in particles], particles, 1)
    return {
        "size": f"{size[0]}x{size[1]}", "layers": N_LAYERS, "particles": N_PARTICLES,
        "fps": round(fps, 1), "cpu_fps": round(cpu_fps, 1), "baseline_fps": round(baseline_fps, 2),
        "baseline_cpu_fps": round(baseline_cpu_fps, 2), "ratio": round(fps / baseline_fps, 1),
        "cpu_ratio": round(cpu_fps / baseline_cpu_fps, 1), "init_s": round(init_s, 2),
        "likelihood_us": round(likelihood_us, 2), "baseline_us": round(baseline_us, 1), "single_us": round(single_us, 1),
        "cost_difference": float(difference), "same_track": bool(np.array_equal(poses, baseline_poses)),
        "mpjpe_mm": round(float(error), 1), "frames": len(silhouettes),
    }


def world_errors(poses: np.ndarray, truth: np.ndarray, camera: Camera) -> dict:
    """World-frame errors of tracked ``poses`` ``(T, 14, 3)`` against ``truth`` ``(T, 14, 3)`` (see the module docstring)."""
    root, true_root = body_frame.root_position(poses), body_frame.root_position(truth)
    sight = true_root - camera.position[[0, 2]]
    sight /= np.linalg.norm(sight, axis=1, keepdims=True)
    heading = np.degrees(np.abs(body_frame.wrap_angle(body_frame.heading(poses) - body_frame.heading(truth))))
    return {
        "world_mpjpe_mm": round(1000 * evaluate.mpjpe(poses, truth), 1),
        "body_frame_mpjpe_mm": round(1000 * evaluate.mpjpe(body_frame.to_body_frame(poses)[0], body_frame.to_body_frame(truth)[0]), 1),
        "root_error_cm": round(float(100 * np.linalg.norm(root - true_root, axis=1).mean()), 1),
        "depth_error_cm": round(float(100 * ((root - true_root) * sight).sum(axis=1).mean()), 1),
        "heading_error_deg": round(float(heading.mean()), 1),
        "heading_within_20deg": round(float((heading < 20).mean()), 3),
    }


def run_demo() -> dict:
    """The demo's take through Horprasert, tracked before and after (see the module docstring)."""
    bundle = train_demo_model("handshake")
    with tempfile.TemporaryDirectory() as folder:
        scenario = render_scenario("handshake", folder)
        camera = Camera.load(scenario.camera)
        subtractor = fit_background(scenario.video, (camera.width, camera.height), background_clip=scenario.background_clip)
        silhouettes = [subtractor.apply(frame) for frame in video_io.read_frames(scenario.video, size=(camera.width, camera.height))]
    truth = scenario.take.a.positions
    stature = bundle.stature
    runs = {}
    for _ in range(REPEATS):
        for name, settings in (("before", BEFORE), ("after", {}), ("estimated_size", {"scale": None})):
            tracker = AnnealedParticleFilter(bundle.pca_a, bundle.hmm, camera, stature, replace(SETTINGS, **settings),
                                             random_state=SEED)
            tracker.step(silhouettes[0])
            start, cpu = time.perf_counter(), time.process_time()
            poses = np.array([tracker.step(s).pose for s in silhouettes[1:]])
            fps = (len(silhouettes) - 1) / (time.perf_counter() - start)
            cpu_fps = (len(silhouettes) - 1) / (time.process_time() - cpu)
            best = runs.get(name, {"fps": 0.0, "cpu_fps": 0.0})
            runs[name] = {"fps": round(max(fps, best["fps"]), 1), "cpu_fps": round(max(cpu_fps, best["cpu_fps"]), 1),
                          **world_errors(poses, truth[1:], camera)}
    return {**runs, "frames": len(silhouettes), "size": f"{camera.width}x{camera.height}", "stature_m": round(stature, 3),
            "true_stature_m": round(skeleton.height(truth), 3), "before_settings": {k: round(v, 4) for k, v in BEFORE.items()}}


def main() -> None:
    takes = synthesize("handshake", takes=4, seed=SEED)
    pca, hmm = train_models(takes[:3])
    truth = takes[3].a.positions[:FRAMES]
    stature = skeleton.height(truth)
    cases = [run_case(size, pca, hmm, truth, stature) for size in SIZES]
    demo = run_demo()
    print(json.dumps({
        "cases": cases,
        "demo": demo,
        "parameters": {
            "motion": "synthesize('handshake', takes=4, seed=0): train takes 0-2, track take 3 person A",
            "pca_components": int(pca.n_components_), "hmm_states": N_STATES, "stature_m": round(stature, 3),
            "tracker_settings": asdict(SETTINGS), "repeats": REPEATS, "seed": SEED,
            "load_average_1min": round(os.getloadavg()[0], 2),
            "cpu_count": os.cpu_count(), "machine": platform.machine(), "python": platform.python_version(),
            "numpy": np.__version__,
        },
    }))


if __name__ == "__main__":
    main()
