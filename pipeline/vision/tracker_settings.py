"""The annealed particle filter's tuning (:class:`TrackerSettings`): one frozen value, defaults in
one place, checked when made, passed unchanged to a tracker in another process."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class TrackerSettings:
    """The tracker's tuning: how it anneals, moves its particles, recovers and reads silhouettes.

    One value for a whole tracking run; what belongs to the video or the person being tracked
    (camera, stature, random seed, body model) is an argument of :class:`AnnealedParticleFilter`.
    Override fields with :func:`dataclasses.replace`. Validated when made (:class:`InputError`);
    the values are stored as the types below (``walk_speeds`` and ``scale_range`` as tuples).

    Attributes
    ----------
    n_layers, n_particles : annealing layers and particles per layer (the paper: 10 × 256).
    survival_rate : fraction of particles each layer keeps (Deutscher's α), in (0, 1).
    pull : κ, how far a particle's coefficients move toward its HMM state's mean per frame
        (fraction of the distance).
    dynamics_noise : σ_dyn, the per-frame coefficient noise in units of the state's std.
    root_noise : per-frame noise of the root, metres.
    heading_noise : per-frame noise of the heading, radians.
    diffusion : layer-1 diffusion, as a multiple of the per-frame noises above.
    diffusion_decay : factor by which the diffusion shrinks from one layer to the next.
    velocity_damping : fraction of the last frame's root and heading change carried forward.
    state_jump : probability that a particle's HMM state jumps to any state (by the entry
        distribution) instead of following ``transmat_``.
    init_layers : layers of each annealing run when (re-)initialising (None: ``n_layers``).
    init_headings : heading sectors searched when (re-)initialising, one annealing run each.
    init_root_spread : std of the initial root around the back-projected foot point, metres.
    init_wide_noise : extra coefficient noise in the layers' diffusion when (re-)initialising
        (scaled like it), as a multiple of the whole motion's standard deviation: the states'
        own covariances are often tiny, and a pose beyond them must stay reachable.
    recover_below, recover_rise, recover_after : try re-initialising after ``recover_after``
        frames in a row whose confidence (in [0, 1]) is below ``recover_below`` or whose cost
        is above ``recover_rise`` × this track's usual cost (10th percentile over the last 30
        frames); keep the re-initialised particles only if their estimate fits the silhouette
        better, else wait twice as long before the next try. ``recover_after`` empty frames
        in a row also make the next person seen start afresh.
    mode_separation, rival_ratio, contest_frames : two headings more than ``mode_separation``
        radians apart are different modes (mirror image, front/back). When an initialisation
        finds a second mode whose cost is within ``rival_ratio`` × the best's, or a recovery
        finds a better fit in a mode other than the track's, both are tracked side by side
        for ``contest_frames`` frames and the one with the lower summed cost is kept.
    working_width : width in pixels of the likelihood's internal maps (see :class:`Observation`).
    opening : side in pixels of the square the silhouettes are opened with (``open_size`` of
        :meth:`Observation.from_silhouette`; 0: not opened).
    margin : how far (pixels of the silhouettes) they reach beyond the body's outline (see
        :attr:`Observation.margin`); None (the default) estimates it from the track: the
        median :func:`~pipeline.vision.body_model.outline_offset` of the last
        ``margin_window`` trusted estimates, measured every ``margin_every`` frames, starting
        from ``margin_start``, within [0, ``max_margin``] (pixels). Background subtraction on
        compressed video leaves about 0.5–1.5 px; an exact mask 0.
    scale : the person's size against the model's poses and ``stature`` (the pose, cones and
        stature are all multiplied by it; default 1: the model's size); None estimates it from
        the track like the margin: every ``margin_every`` frames with a trusted estimate, the height of
        the silhouette (without its margin) above the floor point under it, over the same
        height of the estimated pose drawn as the cone body, times the scale in use; the
        median of the last ``margin_window`` measurements, within ``scale_range``
        ``(low, high)``, ``low <= 1 <= high``. A model trained on one person and a camera
        watching another sees a taller or shorter body, which otherwise looks nearer or
        farther and fits worse.
    walk_prior, walk_speeds : when the tracked root has moved faster than ``walk_speeds[0]``
        m/s over the last 0.5 s (fully from ``walk_speeds[1]`` m/s), the annealing cost gains
        ``walk_prior × ((1 − c) (1 − cos Δ) / 2 + c sin² Δ)``, ``Δ`` the heading's difference
        from the direction of travel and ``c`` the |cosine| between travel and line of sight:
        people face the way they walk, which a silhouette seen from the side hardly shows (the
        ``sin²`` form alone let the tracked person walk backwards across the image); toward or
        away from the camera the tracked depth is too unsure to tell which, so there it only
        says "along the line of travel".
    face_prior : when the frame shows where the person faces (a frontal face: the camera; a
        face seen from the side: image right or left; :class:`~pipeline.vision.facing.FacingCue`),
        the annealing cost gains ``face_prior × (1 − cos(heading − that direction)) / 2``.
    fps, model_fps : the frame rate of the silhouettes and the one the dynamics (the HMM) were
        learnt at, frames per second. Each frame advances the dynamics ``model_fps / fps``
        steps: the HMM's transition matrix to that power, the pull compounded and the
        per-frame noises grown by its square root, so a 10 fps video moves as far per frame
        as three frames of the 30 fps training motion.
    """

    n_layers: int = 10
    n_particles: int = 256
    survival_rate: float = 0.5
    pull: float = 0.3
    dynamics_noise: float = 0.5
    root_noise: float = 0.03
    heading_noise: float = 0.06
    diffusion: float = 1.5
    diffusion_decay: float = 0.75
    velocity_damping: float = 0.7
    state_jump: float = 0.02
    init_layers: int | None = None
    init_headings: int = 8
    init_root_spread: float = 0.15
    init_wide_noise: float = 0.3
    recover_below: float = 0.45
    recover_rise: float = 1.4
    recover_after: int = 3
    mode_separation: float = np.pi / 3
    rival_ratio: float = 1.15
    contest_frames: int = 8
    working_width: int = 160
    opening: int = 3
    margin: float | None = None
    margin_start: float = 0.5
    margin_every: int = 3
    margin_window: int = 15
    max_margin: float = 3.0
    scale: float | None = 1.0
    scale_range: tuple[float, float] = (0.85, 1.2)
    walk_prior: float = 0.3
    walk_speeds: tuple[float, float] = (0.6, 0.9)
    face_prior: float = 1.5
    fps: float = 30.0
    model_fps: float = 30.0

    def __post_init__(self):
        if self.n_layers < 1:
            raise InputError("n_layers", f"must be at least 1, got {self.n_layers}")
        if self.n_particles < 2:
            raise InputError("n_particles", f"must be at least 2, got {self.n_particles}")
        if not 0.0 < self.survival_rate < 1.0:
            raise InputError("survival_rate", f"must be between 0 and 1 (exclusive), got {self.survival_rate}")
        if self.init_headings < 1:
            raise InputError("init_headings", f"must be at least 1, got {self.init_headings}")
        if not 0.0 <= self.state_jump <= 1.0:
            raise InputError("state_jump", f"must be a probability, got {self.state_jump}")
        if self.contest_frames < 1:
            raise InputError("contest_frames", f"must be at least 1, got {self.contest_frames}")
        if self.margin_every < 1 or self.margin_window < 1:
            raise InputError("margin_every/margin_window",
                             f"must be at least 1, got {self.margin_every} and {self.margin_window}")
        if len(self.walk_speeds) != 2 or not 0 <= self.walk_speeds[0] < self.walk_speeds[1]:
            raise InputError("walk_speeds", f"expected two speeds 0 <= low < high in m/s, got {self.walk_speeds!r}")
        if not self.fps > 0:
            raise InputError("fps", f"must be a positive frame rate, got {self.fps}")
        if not self.model_fps > 0:
            raise InputError("model_fps", f"must be a positive frame rate, got {self.model_fps}")
        if self.scale is not None and not self.scale > 0:
            raise InputError("scale", f"must be a positive factor, got {self.scale!r}")
        if len(self.scale_range) != 2 or not 0 < self.scale_range[0] <= 1.0 <= self.scale_range[1]:
            raise InputError("scale_range", f"expected (low, high) with 0 < low <= 1 <= high, got {self.scale_range!r}")
        # Store every value as its field's type (a JSON round trip gives lists, callers ints).
        for field in fields(self):
            value = getattr(self, field.name)
            if value is None and field.type.endswith(" | None"):
                continue
            object.__setattr__(self, field.name, _AS_TYPE[field.type.removesuffix(" | None")](value))

    @property
    def steps_per_frame(self) -> float:
        """How many steps of the dynamics one frame of the silhouettes spans: ``model_fps / fps``."""
        return self.model_fps / self.fps

    @property
    def initial_layers(self) -> int:
        """Layers of each annealing run when (re-)initialising: ``init_layers``, else ``n_layers``."""
        return self.n_layers if self.init_layers is None else self.init_layers


_AS_TYPE = {"int": int, "float": float, "tuple[float, float]": lambda pair: tuple(map(float, pair))}
