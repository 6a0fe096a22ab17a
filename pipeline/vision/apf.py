"""Annealed particle filter (Deutscher, Blake & Reid 2000) over the cone body, with HMM dynamics.

State of a particle: the floor position of the root ``(x, z)`` (metres), the heading (radians
about +y, 0 faces +x), the single-person PCA coefficients ``c`` of the body-frame pose
(:mod:`pipeline.body_frame`: forward +x, up +y, the person's left -z, heights absolute),
and a state ``s`` of the single-person HMM. Its world pose is::

    body_frame.from_body_frame(pca.inverse_transform(c).reshape(14, 3), (x, z), heading)

One frame:

1. **Predict.** Resample the particles by their last weights; move each particle's HMM state
   along ``transmat_`` (or, with probability ``state_jump``, to any state); pull the
   coefficients toward the new state's mean and add noise with that state's covariance,
   ``c' = c + κ(μ_s - c) + σ_dyn L_s z``; move root and heading by the tracker's current
   velocity plus noise.
2. **Anneal.** For layers ``m = 1 … M``: weight every particle by ``exp(-β_m cost)`` where
   ``cost`` is :class:`~pipeline.vision.body_model.Likelihood`'s silhouette cost (plus, while
   the person walks, a prior that they face the way they go, and when the frame shows where
   they face, :class:`~pipeline.vision.facing.Facing`, a prior toward that) and ``β_m``
   is chosen so that the effective number of particles, ``(Σw)² / Σw²``, is
   ``survival_rate × n_particles`` (Deutscher's survival rate α; solved by a vectorised
   section search over log β). Between layers, resample and diffuse with the dynamics'
   noise, shrinking geometrically layer by layer.
3. **Estimate.** The final layer's weighted mean pose (world, metres), root, heading (circular
   mean), coefficients, the most-weighted HMM state, and a confidence: for the estimated pose,
   the fraction of the silhouette's cells it covers × the fraction of its points that lie on
   the silhouette.

Initialisation (the first frame, a person seen again after ``recover_after`` empty frames,
and recovery) searches ``init_headings`` heading sectors, one annealing run each, and keeps
the run with the lowest cost. In each, the root starts around the silhouette's bottom centre
back-projected onto the floor (the silhouette's height against a person of ``stature``
standing there is a sanity check: an implausible height widens the spread); HMM states are
drawn from an even mix of ``startprob_`` and the uniform distribution (a person may enter
mid-motion), coefficients from those states' Gaussians; and the diffusion adds noise of
``init_wide_noise`` × the whole motion's spread, because a trained HMM's state covariances
are often tiny and the person's pose may lie between or beyond them.

Recovery: after ``recover_after`` frames in a row whose estimate is poor (confidence below
``recover_below``, or cost above ``recover_rise`` × the track's usual cost) the tracker
re-initialises on the current silhouette and keeps whichever estimate fits it better. A
frame whose silhouette is empty gives a NaN pose with confidence 0; the particles only follow
the dynamics through it.

Heading modes: a silhouette often fits two headings (the mirror image, facing the other way)
about equally. When an initialisation finds a second mode nearly as good, or a recovery finds
a better fit in a mode other than the track's, both particle sets are tracked side by side for
``contest_frames`` frames and the one with the lower summed cost stays; turning the person
round on a recovery must beat the track's mode by ``rival_ratio``.

World position: the silhouettes are opened (spurs and contact-shadow trails would move the
bottom edge, the main cue to the distance from the camera) and the cones widened by the
silhouette's margin, estimated from the track (:func:`~pipeline.vision.body_model.outline_offset`):
background subtraction makes a person look about a pixel wider, hence nearer and turned
toward the camera. Optionally (``scale=None``) the person's size against the model's is
estimated the same way, from the silhouette's height above the floor point under it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .. import body_frame, skeleton
from ..errors import InputError
from .annealing import circular_mean, survival_beta, systematic_resample
from .body_model import ConeBodyModel, Likelihood, Observation, open_silhouette, outline_offset
from .camera import Camera
from .facing import Facing
from .render import project_silhouette
from .tracker_settings import TrackerSettings


@dataclass
class TrackResult:
    """The tracker's estimate for one frame.

    Attributes
    ----------
    pose : ``(14, 3)`` world pose, metres; NaN when no person was seen.
    root : ``(2,)`` floor position ``(x, z)``, metres; NaN when no person was seen.
    heading : radians about +y (0 faces +x); NaN when no person was seen.
    coefficients : ``(K,)`` PCA coefficients of the body-frame pose; NaN when no person was seen.
    state : the most probable single-person HMM state; -1 when no person was seen.
    confidence : in [0, 1]; 0 when no person was seen.
    """

    pose: np.ndarray
    root: np.ndarray
    heading: float
    coefficients: np.ndarray
    state: int
    confidence: float


@dataclass
class _Hypothesis:
    """One particle set with its motion memory: what a contest between two headings keeps of each."""

    particles: tuple  # root (P, 2), heading (P,), coefficients (P, K), states (P,), weights (P,)
    velocity: np.ndarray  # (2,) root change carried into the next frame, metres
    turn: float  # heading change carried into the next frame, radians
    last: TrackResult | None  # the last estimate
    cost: float  # the last estimate's cost


def stature_from_silhouette(silhouette: np.ndarray, camera: Camera) -> float:
    """Height in metres of an upright person whose silhouette ``(H, W)`` bool the camera saw.

    The bottom centre of the silhouette, back-projected onto the floor, is where the person
    stands; the stature is the height above that point at which a vertical line projects to
    the silhouette's top edge. NaN when the silhouette is empty. Take the median over frames
    where the person stands upright and is fully in view.
    """
    obs = Observation.from_silhouette(silhouette, camera)
    if obs.empty:
        return float("nan")
    return height_above_floor(camera, obs.bottom_centre, obs.bbox[1] - 0.5)


def height_above_floor(camera: Camera, bottom: np.ndarray, top: float) -> float:
    """Height in metres, above the floor point seen at pixel ``bottom`` ``(2,)``, of the point
    straight above it that projects to image row ``top`` (continuous pixels)."""
    foot = camera.back_project_floor(np.asarray(bottom, float))
    # v(h) = fy (a + b h) / (c + d h) + cy for the point foot + (0, h, 0): solve v(h) = top.
    a, c = camera.to_camera(foot)[1:]
    b, d = camera.rotation[1:, 1]
    dv = top - camera.cy
    return float((camera.fy * a - dv * c) / (dv * d - camera.fy * b))


def _silhouette_stature(mask: np.ndarray, camera: Camera, margin: float = 0.0) -> float:
    """:func:`stature_from_silhouette` of a silhouette ``(H, W)`` bool without its ``margin``
    (pixels it reaches beyond the body at the top and bottom); NaN when empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if len(rows) == 0:
        return float("nan")
    lowest = np.flatnonzero(mask[rows[-1]])
    bottom = np.array([np.median(lowest), rows[-1] - margin])
    return height_above_floor(camera, bottom, rows[0] - 0.5 + margin)


#: The walking direction and speed are measured over the roots of this many seconds of frames.
WALK_WINDOW_S = 0.5
#: Toward or away from the camera, the direction of travel counts only once the person has
#: moved this far along the line of sight (metres) over this long (seconds): the tracked depth
#: jitters by more than a 0.5 s walk.
SURE_WINDOW_S, SURE_TRAVEL_M = 1.5, 0.4


def transition_power(transmat: np.ndarray, steps: float) -> np.ndarray:
    """The row-stochastic ``(S, S)`` matrix of ``steps`` (> 0) steps of ``transmat``: its integer
    powers, interpolated linearly between the two around a fractional ``steps`` (``steps`` < 1:
    between staying put and one step)."""
    if steps == 1.0:
        return transmat
    low = int(np.floor(steps))
    below = np.linalg.matrix_power(transmat, low)
    fraction = steps - low
    return below if fraction == 0.0 else (1.0 - fraction) * below + fraction * (below @ transmat)


class AnnealedParticleFilter:
    """Track one person's 3D pose in a sequence of binary silhouettes from one camera.

    Parameters
    ----------
    pca : fitted single-person PCA of body-frame poses flattened to ``(42,)``: ``mean_ (42,)``,
        ``components_ (K, 42)``, ``inverse_transform(Z (N, K)) -> (N, 42)``.
    hmm : single-person Gaussian HMM in the PCA-coefficient space: ``startprob_ (S,)``,
        ``transmat_ (S, S)``, ``means_ (S, K)``, ``covars_ (S, K, K)`` (or ``(S, K)`` diagonal).
    camera : the camera that saw the silhouettes.
    stature : the person's height in metres (cone radii, initial sanity check).
    settings : the :class:`TrackerSettings` (default: the documented defaults).
    random_state : seed or ``numpy.random.Generator``.
    body : a :class:`ConeBodyModel` to use instead of the default one of ``stature``.

    Attributes
    ----------
    root, heading, coefficients, states, weights : the particles after the last frame:
        ``(P, 2)``, ``(P,)``, ``(P, K)``, ``(P,)`` HMM states, ``(P,)`` final-layer weights.
    likelihood : the :class:`Likelihood` the particles are weighed with.
    """

    def __init__(self, pca, hmm, camera: Camera, stature: float = 1.75, settings: TrackerSettings | None = None,
                 random_state=None, *, body: ConeBodyModel | None = None):
        if not stature > 0:
            raise InputError("stature", f"must be a positive height in metres, got {stature}")
        self.pca, self.hmm, self.camera = pca, hmm, camera
        self.stature = float(stature)
        self.settings = settings if settings is not None else TrackerSettings()
        self.random_state = random_state
        self._base_body = body if body is not None else ConeBodyModel(self.stature)
        self.body = self._base_body
        self.likelihood = Likelihood(self.body)
        self._check_models()
        self.reset()

    def _check_models(self) -> None:
        mean = np.asarray(self.pca.mean_, float)
        components = np.asarray(self.pca.components_, float)
        if mean.shape != (skeleton.N_JOINTS * 3,) or components.ndim != 2 or components.shape[1] != mean.size:
            raise InputError("pca", f"expected mean_ ({skeleton.N_JOINTS * 3},) and components_ (K, "
                                    f"{skeleton.N_JOINTS * 3}), got {mean.shape} and {components.shape}")
        k = components.shape[0]
        means = np.asarray(self.hmm.means_, float)
        n_states = means.shape[0]
        transmat = np.asarray(self.hmm.transmat_, float)
        startprob = np.asarray(self.hmm.startprob_, float)
        covars = np.asarray(self.hmm.covars_, float)
        if means.shape != (n_states, k):
            raise InputError("hmm.means_", f"expected (S, {k}) to match the PCA's {k} components, got {means.shape}")
        if transmat.shape != (n_states, n_states) or startprob.shape != (n_states,):
            raise InputError("hmm.transmat_", f"expected transmat_ ({n_states}, {n_states}) and startprob_ "
                                              f"({n_states},), got {transmat.shape} and {startprob.shape}")
        if covars.shape == (n_states, k):
            covars = covars[:, :, None] * np.eye(k)
        if covars.shape != (n_states, k, k):
            raise InputError("hmm.covars_", f"expected ({n_states}, {k}, {k}) or ({n_states}, {k}), got {covars.shape}")
        self._means = means
        # Covariance of the whole motion: the states' Gaussians mixed with equal weights (each
        # state stands for a similar share of the training frames; the stationary
        # distribution of a left-to-right chain would put all weight on its last state).
        spread = means - means.mean(axis=0)
        total = covars.mean(axis=0) + spread.T @ spread / n_states
        self._total_chol = np.linalg.cholesky(total + 1e-9 * np.trace(total) / k * np.eye(k))
        # Cholesky factors of the state covariances (tiny jitter keeps singular ones usable).
        jitter = 1e-9 * np.maximum(np.trace(covars, axis1=1, axis2=2) / k, 1e-12)
        self._chol = np.linalg.cholesky(covars + jitter[:, None, None] * np.eye(k))
        entry = 0.5 * startprob / startprob.sum() + 0.5 / n_states
        self._entry_cumulative = np.cumsum(entry)
        # Particles move along transmat_, or with probability state_jump to any state by the
        # entry distribution: a trained transmat_ is often nearly deterministic, and a track
        # that took a wrong branch would otherwise never reach the right states again.
        jump = self.settings.state_jump
        moves = (1.0 - jump) * transmat / transmat.sum(axis=1, keepdims=True) + jump * entry
        steps = self.settings.steps_per_frame
        self._cumulative = np.cumsum(transition_power(moves, steps), axis=1)
        # One frame of the video spans `steps` steps of the dynamics (1 at the model's own rate).
        if steps == 1.0:
            self._pull, self._noise_growth = self.settings.pull, 1.0
        else:
            self._pull, self._noise_growth = 1.0 - (1.0 - self.settings.pull) ** steps, float(np.sqrt(steps))
        self.n_components, self.n_states = k, n_states

    # -- public API --------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the track: the next frame initialises from its silhouette. Re-seeds the generator."""
        self._rng = np.random.default_rng(self.random_state)
        self._initialised = False
        self._low_frames = 0  # tracked frames in a row with a poor estimate
        self._cost = 1.0  # cost of the last estimate
        self._absent = 0  # empty frames in a row
        self._patience = self.settings.recover_after
        self._costs: deque[float] = deque(maxlen=30)  # cost of each frame's estimate
        self._velocity = np.zeros(2)
        self._turn = 0.0
        self._last: TrackResult | None = None
        self._rival: _Hypothesis | None = None  # the other heading of a contest, if one is on
        self._scores = [0.0, 0.0]  # summed costs of the current particles and the rival
        self._handicaps = [1.0, 1.0]  # factors on those sums when they are compared
        self._contest_left = 0  # frames left in the contest
        self._margin = self.settings.margin_start if self.settings.margin is None else self.settings.margin
        self._sizes: deque[float] = deque(maxlen=self.settings.margin_window)  # measured scales
        self._set_scale(1.0 if self.settings.scale is None else self.settings.scale)
        self._offsets: deque[float] = deque(maxlen=self.settings.margin_window)  # measured silhouette margins
        self._tracked_frames = 0
        # Roots of the last SURE_WINDOW_S; the walking speed and direction use the last WALK_WINDOW_S of them.
        self._walk_frames = max(3, round(WALK_WINDOW_S * self.settings.fps))
        self._roots: deque[np.ndarray] = deque(maxlen=max(self._walk_frames, round(SURE_WINDOW_S * self.settings.fps)))
        self._walk_weight, self._walk_direction, self._walk_along_sight = 0.0, 0.0, 0.0
        self._facing = Facing.UNKNOWN
        self.root = np.zeros((self.settings.n_particles, 2))
        self.heading = np.zeros(self.settings.n_particles)
        self.coefficients = np.zeros((self.settings.n_particles, self.n_components))
        self.states = np.zeros(self.settings.n_particles, dtype=np.intp)
        self.weights = np.full(self.settings.n_particles, 1.0 / self.settings.n_particles)

    def step(self, silhouette: np.ndarray, facing: Facing = Facing.UNKNOWN) -> TrackResult:
        """Track one frame: ``silhouette`` ``(H, W)`` bool at the camera's size → :class:`TrackResult`.

        ``facing``: where the frame shows the person facing (:class:`~pipeline.vision.facing.FacingCue`):
        headings that way are favoured (``face_prior``); :attr:`Facing.UNKNOWN` says nothing.
        """
        self._facing = Facing(facing)
        obs = Observation.from_silhouette(silhouette, self.camera, working_width=self.settings.working_width,
                                          open_size=self.settings.opening, margin=self.current_margin)
        if obs.empty:
            if self._initialised:
                self._predict()
            self._absent += 1
            self._last = None
            self._velocity[:] = 0.0
            self._turn = 0.0
            self._rival = None
            self._roots.clear()
            return self._nobody()
        if not self._initialised or self._absent >= self.settings.recover_after:
            self._costs.clear()
            self._roots.clear()
            result = self._initialise_on(obs)
        else:
            result = self._follow(obs)
            if self._rival is not None:
                result = self._contest(obs)
            else:
                self._low_frames = self._low_frames + 1 if self._is_low(result.confidence, self._cost) else 0
                if self._low_frames >= self._patience:
                    result = self._try_recovery(obs, result)
        self._absent = 0
        self._costs.append(self._cost)
        self._update_walk(result)
        self._tracked_frames += 1
        if self._tracked_frames % self.settings.margin_every == 0:
            if self.settings.margin is None:
                self._measure_margin(silhouette, obs, result)
            if self.settings.scale is None:
                self._measure_scale(silhouette, result)
        return result

    @property
    def current_scale(self) -> float:
        """The person's size against the model's in use (``scale``, or the running estimate)."""
        return self._scale

    @property
    def current_margin(self) -> float:
        """The silhouette margin in use, pixels of the silhouettes (``margin``, or the running estimate)."""
        return self._margin

    def track(self, silhouettes) -> list[TrackResult]:
        """Track a sequence: an iterable of ``(H, W)`` bool silhouettes → one result per frame."""
        return [self.step(s) for s in silhouettes]

    def poses(self, root: np.ndarray, heading: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
        """World poses ``(P, 14, 3)`` of particles: root ``(P, 2)``, heading ``(P,)``, coefficients ``(P, K)``."""
        local = self._scale * np.asarray(self.pca.inverse_transform(coefficients)).reshape(-1, skeleton.N_JOINTS, 3)
        # body_frame.from_body_frame written out for speed: rotate about +y, then shift.
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
        world = np.empty_like(local)
        world[..., 0] = c * local[..., 0] + s * local[..., 2] + root[:, 0, None]
        world[..., 1] = local[..., 1]
        world[..., 2] = c * local[..., 2] - s * local[..., 0] + root[:, 1, None]
        return world

    # -- the filter --------------------------------------------------------------------------

    def _initialise_on(self, obs: Observation, around: float | None = None) -> TrackResult:
        """Search ``init_headings`` heading sectors, each with its own annealing run; keep the best.

        Two headings more than ``mode_separation`` apart are different modes (the mirror
        image, facing the other way). On a first sight (``around`` None) the best run of
        another mode than the best becomes the rival of a contest (:meth:`_contest`) when its
        cost is within ``rival_ratio`` × the best's. On a recovery, ``around`` is the track's
        heading: when the best run is of another mode, the best run of the track's mode is
        its rival, so that a better fit in one frame does not turn the person round for good.
        """
        runs = []
        for centre in np.linspace(-np.pi, np.pi, self.settings.init_headings, endpoint=False):
            self._scatter(obs, centre, np.pi / self.settings.init_headings)
            cost = self._anneal(obs, self.settings.initial_layers, self.settings.init_wide_noise)
            runs.append((cost, circular_mean(self.heading, self.weights), self._particles()))
        runs.sort(key=lambda run: run[0])
        best_cost, best_heading, best = runs[0]
        separation = self.settings.mode_separation
        if around is None:
            others = [run for run in runs[1:] if abs(body_frame.wrap_angle(run[1] - best_heading)) > separation]
            others = [run for run in others[:1] if run[0] <= self.settings.rival_ratio * best_cost]
        elif abs(body_frame.wrap_angle(best_heading - around)) > separation:
            others = [run for run in runs[1:] if abs(body_frame.wrap_angle(run[1] - around)) <= separation][:1]
        else:
            others = []
        rival = None
        if others:
            self._restore(others[0][2])
            self._settle(obs)
            rival = self._save()
        self._restore(best)
        self._settle(obs)
        self._initialised = True
        self._low_frames = 0
        self._patience = self.settings.recover_after
        # Turning the person round on a recovery must pay for itself: the new mode's costs
        # count rival_ratio times.
        self._begin_contest(rival, 1.0 if around is None else self.settings.rival_ratio)
        return self._last

    def _settle(self, obs: Observation) -> TrackResult:
        """The estimate of freshly initialised particles, which have no motion yet."""
        self._velocity = np.zeros(2)
        self._turn = 0.0
        self._last = self._estimate(obs)
        return self._last

    def _follow(self, obs: Observation) -> TrackResult:
        """Track one frame with the current particles: predict, anneal, estimate."""
        self._predict()
        self._anneal(obs, self.settings.n_layers)
        result = self._estimate(obs)
        self._update_velocity(result)
        return result

    def _begin_contest(self, rival: _Hypothesis | None, handicap: float = 1.0) -> None:
        """Track ``rival`` alongside the current particles for ``contest_frames`` frames (None: no contest).

        ``handicap`` multiplies the current particles' summed cost in the comparison.
        """
        self._rival = rival
        if rival is not None:
            self._scores, self._handicaps = [self._cost, rival.cost], [handicap, 1.0]
            self._contest_left = self.settings.contest_frames
            self._take_lead()

    def _take_lead(self) -> bool:
        """Make the rival the current particles if its (handicapped) summed cost is lower."""
        if self._scores[1] * self._handicaps[1] >= self._scores[0] * self._handicaps[0]:
            return False
        mine = self._save()
        self._load(self._rival)
        self._rival = mine
        self._scores.reverse()
        self._handicaps.reverse()
        return True

    def _contest(self, obs: Observation) -> TrackResult:
        """Follow the rival hypothesis too; the one with the lower summed cost so far leads.

        Call after the current particles followed this frame. Returns the leader's estimate
        and makes the leader the current particles; when the contest is over the other is
        dropped. A single silhouette often fits two headings (mirror image, front
        and back) about equally; over a few frames of motion the wrong one fits worse.
        """
        mine = self._save()
        self._load(self._rival)
        self._follow(obs)
        self._rival = self._save()
        self._load(mine)
        self._scores[0] += self._cost
        self._scores[1] += self._rival.cost
        self._take_lead()
        self._contest_left -= 1
        if self._contest_left == 0:
            self._rival = None
        return self._last

    def _is_low(self, confidence: float, cost: float) -> bool:
        """Whether a frame's estimate is poor: low ``confidence``, or ``cost`` well above this track's usual."""
        if confidence < self.settings.recover_below:
            return True
        return len(self._costs) >= 5 and cost > self.settings.recover_rise * float(np.percentile(self._costs, 10))

    def _try_recovery(self, obs: Observation, tracked: TrackResult) -> TrackResult:
        """Re-initialise on ``obs``; keep whichever of the new and the tracked estimate fits better.

        After a re-initialisation that found nothing better the next attempt waits twice as
        long. A better fit with a heading of another mode than the track's does not replace
        the track's mode at once: the best re-initialisation in each runs on in a contest
        (:meth:`_contest`), as a wrong heading that happens to fit one frame better would
        otherwise stay for good.
        """
        kept = self._save()
        patience = self._patience
        found = self._initialise_on(obs, around=tracked.heading)
        if min(self._cost, self._rival.cost if self._rival is not None else np.inf) >= kept.cost:
            self._load(kept)
            self._rival = None
            self._low_frames = 0
            self._patience = 2 * patience
            return tracked
        self._roots.clear()
        return found

    def _save(self) -> _Hypothesis:
        return _Hypothesis(self._particles(), self._velocity.copy(), self._turn, self._last, self._cost)

    def _load(self, hypothesis: _Hypothesis) -> None:
        self._restore(hypothesis.particles)
        self._velocity, self._turn = hypothesis.velocity.copy(), hypothesis.turn
        self._last, self._cost = hypothesis.last, hypothesis.cost

    def _particles(self):
        return self.root, self.heading, self.coefficients, self.states, self.weights

    def _restore(self, particles) -> None:
        self.root, self.heading, self.coefficients, self.states, self.weights = particles

    def _scatter(self, obs: Observation, heading: float, heading_spread: float) -> None:
        """Spread the particles around the person the silhouette shows, facing ``heading ± heading_spread``."""
        n, rng = self.settings.n_particles, self._rng
        foot = self.camera.back_project_floor(obs.bottom_centre)
        spread = self.settings.init_root_spread
        if not self._plausible_height(foot, obs.pixel_height):
            spread *= 3.0
        self.root = foot[[0, 2]] + spread * rng.standard_normal((n, 2))
        self.heading = heading + rng.uniform(-heading_spread, heading_spread, n)
        self.states = np.minimum(np.searchsorted(self._entry_cumulative, rng.random(n)), self.n_states - 1)
        self.coefficients = self._means[self.states] + self._state_noise(self.states, 1.0)
        self.weights = np.full(n, 1.0 / n)

    def _plausible_height(self, foot: np.ndarray, pixel_height: float) -> bool:
        """Whether a silhouette ``pixel_height`` tall fits a person of ``stature`` standing at ``foot``."""
        top = foot + np.array([0.0, self._scale * self.stature, 0.0])
        uv, depth = self.camera.project(np.stack([foot, top]))
        if np.any(depth <= 0):
            return False
        expected = abs(uv[0, 1] - uv[1, 1])
        return 0.6 * expected <= pixel_height <= 1.4 * expected

    def _wide_noise(self, amount: float) -> np.ndarray | float:
        """Noise ``(P, K)`` with covariance ``amount²`` × the whole motion's covariance."""
        if amount == 0.0:
            return 0.0
        z = self._rng.standard_normal((self.settings.n_particles, self.n_components))
        return amount * (z @ self._total_chol.T)

    def _state_noise(self, states: np.ndarray, scale: float) -> np.ndarray:
        """Noise ``(P, K)`` with covariance ``scale² × covars_[state]`` for each particle."""
        z = self._rng.standard_normal((len(states), 1, self.n_components))
        return scale * (self._chol[states] * z).sum(axis=2)

    def _predict(self) -> None:
        """Resample by the last weights and move every particle one frame with the dynamics."""
        n, rng = self.settings.n_particles, self._rng
        keep = systematic_resample(self.weights, rng)
        self.root, self.heading = self.root[keep], self.heading[keep]
        self.coefficients, states = self.coefficients[keep], self.states[keep]
        # HMM transition: the first state whose cumulative probability exceeds a uniform draw.
        draw = rng.random(n)
        states = np.minimum(np.count_nonzero(self._cumulative[states] < draw[:, None], axis=1), self.n_states - 1)
        self.states = states
        growth = self._noise_growth
        self.coefficients = (self.coefficients + self._pull * (self._means[states] - self.coefficients)
                             + self._state_noise(states, growth * self.settings.dynamics_noise))
        self.root = self.root + self._velocity + growth * self.settings.root_noise * rng.standard_normal((n, 2))
        self.heading = self.heading + self._turn + growth * self.settings.heading_noise * rng.standard_normal(n)
        self.weights = np.full(n, 1.0 / n)

    def _diffuse(self, scale: float, wide: float) -> None:
        n, rng = self.settings.n_particles, self._rng
        self.coefficients = (self.coefficients + self._state_noise(self.states, scale * self.settings.dynamics_noise)
                             + self._wide_noise(scale * wide))
        self.root = self.root + (scale * self.settings.root_noise) * rng.standard_normal((n, 2))
        self.heading = self.heading + (scale * self.settings.heading_noise) * rng.standard_normal(n)

    def _anneal(self, obs: Observation, n_layers: int, wide: float = 0.0) -> float:
        """Run ``n_layers`` annealing layers on ``obs``; leaves the final layer's weights.

        ``wide``: the whole-motion noise of the layer-1 diffusion (``init_wide_noise`` when
        (re-)initialising; none while tracking).
        Returns the final layer's weighted mean cost.
        """
        scale = self.settings.diffusion
        for layer in range(n_layers):
            cost = self.likelihood(self.poses(self.root, self.heading, self.coefficients), obs)
            if self._walk_weight > 0:
                off = self.heading - self._walk_direction
                along = self._walk_along_sight  # toward or away from the camera: the sign is unsure
                cost = cost + self._walk_weight * ((1.0 - along) * 0.5 * (1.0 - np.cos(off)) + along * np.sin(off) ** 2)
            if self._facing != Facing.UNKNOWN and self.settings.face_prior > 0:
                shown = self._shown_heading(self._facing)
                cost = cost + self.settings.face_prior * 0.5 * (1.0 - np.cos(self.heading - shown))
            beta = survival_beta(cost, self.settings.survival_rate)
            w = np.exp(-beta * (cost - cost.min()))
            self.weights = w / w.sum()
            if layer < n_layers - 1:
                keep = systematic_resample(self.weights, self._rng)
                self.root, self.heading = self.root[keep], self.heading[keep]
                self.coefficients, self.states = self.coefficients[keep], self.states[keep]
                self._diffuse(scale, wide)
                scale *= self.settings.diffusion_decay
        return float(self.weights @ cost)

    def _estimate(self, obs: Observation) -> TrackResult:
        w = self.weights
        poses = self.poses(self.root, self.heading, self.coefficients)
        pose = np.einsum("p,pjk->jk", w, poses)
        root = w @ self.root
        heading = circular_mean(self.heading, w)
        coefficients = w @ self.coefficients
        state = int(np.argmax(np.bincount(self.states, weights=w, minlength=self.n_states)))
        terms = self.likelihood.terms(pose[None], obs)
        self._cost = float(terms.total[0])
        confidence = float(np.clip(terms.coverage[0] * (1.0 - terms.inside[0]), 0.0, 1.0))
        return TrackResult(pose, root, heading, coefficients, state, confidence)

    def _measure_margin(self, silhouette: np.ndarray, obs: Observation, result: TrackResult) -> None:
        """Update the margin estimate: the median of recent :func:`outline_offset` of good estimates.

        Only frames whose estimate is trusted count (confidence at least ``recover_below``, no
        contest on). The likelihood's fit shares the margin it is given between the cones'
        widening and a nearer, larger body, so the offset measured at the fitted pose lies
        between the margin in use and the true one; repeated, the estimate converges to it.
        """
        if result.confidence < self.settings.recover_below or self._rival is not None:
            return
        offset = outline_offset(silhouette, result.pose, self.camera, self._scale * self.stature, self.settings.opening,
                                obs.bbox)
        if np.isfinite(offset):
            self._offsets.append(offset)
            self._margin = float(np.clip(np.median(self._offsets), 0.0, self.settings.max_margin))

    def _measure_scale(self, silhouette: np.ndarray, result: TrackResult) -> None:
        """Update the scale estimate: the median of recent silhouette statures over the estimate's.

        Each stature is measured from its own silhouette's bottom (the floor point under it)
        to its top, so an error of the estimate along the line of sight does not enter; the
        margin is taken off the observed silhouette. Only trusted frames count, as for the margin.
        """
        if result.confidence < self.settings.recover_below or self._rival is not None:
            return
        seen = _silhouette_stature(open_silhouette(silhouette, self.settings.opening), self.camera, self._margin)
        drawn = _silhouette_stature(project_silhouette(result.pose, self.camera, self._scale * self.stature), self.camera)
        if np.isfinite(seen) and np.isfinite(drawn) and drawn > 0:
            self._sizes.append(self._scale * seen / drawn)
            self._set_scale(float(np.clip(np.median(self._sizes), *self.settings.scale_range)))

    def _set_scale(self, scale: float) -> None:
        """Use ``scale``: the poses and the cones (radii ∝ stature) of a person ``scale`` × the model's size."""
        self._scale = scale
        base = self._base_body
        self.body = self.likelihood.body = base if scale == 1.0 else base.with_stature(base.stature * scale)

    def _shown_heading(self, facing: Facing) -> np.ndarray:
        """``(P,)`` the heading each particle's root would have to face as ``facing`` shows:
        toward the camera, or across the line of sight to image right or left."""
        towards = self.camera.position[[0, 2]] - self.root  # (P, 2) floor (x, z) toward the camera
        if facing != Facing.CAMERA:
            across = np.stack([towards[:, 1], -towards[:, 0]], axis=-1)  # perpendicular on the floor
            image_right = self.camera.rotation[0, [0, 2]]
            sign = np.sign(across @ image_right)
            towards = across * np.where(sign == 0, 1.0, sign)[:, None] * (1.0 if facing == Facing.IMAGE_RIGHT else -1.0)
        return body_frame.floor_heading(towards)

    def _update_walk(self, result: TrackResult) -> None:
        """Update the walking-direction prior from the last :data:`WALK_WINDOW_S` of estimated roots (see ``walk_prior``)."""
        self._roots.append(result.root)
        self._walk_weight = 0.0
        if len(self._roots) >= self._walk_frames:
            travel = self._roots[-1] - self._roots[-self._walk_frames]
            speed = np.linalg.norm(travel) / (self._walk_frames - 1) * self.settings.fps
            low, high = self.settings.walk_speeds
            self._walk_weight = self.settings.walk_prior * float(np.clip((speed - low) / (high - low), 0.0, 1.0))
            self._walk_direction = float(body_frame.floor_heading(travel))
            sight = self._roots[-1] - self.camera.position[[0, 2]]
            self._walk_along_sight = float(abs(travel @ sight) / (np.linalg.norm(travel) * np.linalg.norm(sight) + 1e-12))
            if len(self._roots) == self._roots.maxlen:
                long_travel = self._roots[-1] - self._roots[0]
                if abs(long_travel @ sight) / (np.linalg.norm(sight) + 1e-12) >= SURE_TRAVEL_M:
                    # Far enough along the line of sight to be sure which way: face the way of travel.
                    self._walk_direction = float(body_frame.floor_heading(long_travel))
                    self._walk_along_sight = 0.0

    def _update_velocity(self, result: TrackResult) -> None:
        if self._last is not None:
            self._velocity = self.settings.velocity_damping * (result.root - self._last.root)
            self._turn = self.settings.velocity_damping * float(body_frame.wrap_angle(result.heading - self._last.heading))
        self._last = result

    def _nobody(self) -> TrackResult:
        nan = np.full((skeleton.N_JOINTS, 3), np.nan)
        return TrackResult(nan, np.full(2, np.nan), float("nan"), np.full(self.n_components, np.nan), -1, 0.0)
