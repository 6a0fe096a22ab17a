"""One synthetic person: a choreography of smooth curves turned into joint positions.

An :class:`Actor` is authored in its own ground frame — ``u`` metres forward and ``v`` metres to
the right of where it first stands, facing ``heading`` — with curves (see
:mod:`pipeline.mocap.curves`) for the pelvis, the feet, the trunk's lean and turn, the head's
nod and each hand's resting place. Hands can *grip* a goal that moves in the world (a point of
the partner's body, a meeting point): the wrist blends from its resting place to the goal and
back. :meth:`Actor.pose` samples everything at times ``t`` and solves the body with
:mod:`pipeline.mocap.ik`, so every bone keeps its length and a planted foot stays exactly
where it was put.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import skeleton
from . import ik
from .curves import Curve, add_sway

I = skeleton.INDEX
SIDES = ik.SIDES
SIDE_SIGN = ik.SIDE_SIGN

#: A world trajectory: ``(T,)`` seconds → ``(T, 3)`` metres.
Goal = Callable[[np.ndarray], np.ndarray]


def other(side: str) -> str:
    return "right" if side == "left" else "left"


def arc_blend(start: np.ndarray, end: np.ndarray, weight: np.ndarray, longest: float) -> np.ndarray:
    """Blend two vectors from a common root (``(T, 3)``, weight ``(T,)`` in [0, 1]) by turning the
    direction (spherical interpolation) and scaling the length linearly: a hand moved this way
    swings in an arc about its shoulder instead of cutting the corner towards it. The length
    is softly kept under ``longest`` (a goal still out of reach does not straighten the arm)."""
    len_a = np.linalg.norm(start, axis=-1)
    len_b = np.linalg.norm(end, axis=-1)
    dir_a = start / np.maximum(len_a, 1e-9)[:, None]
    dir_b = end / np.maximum(len_b, 1e-9)[:, None]
    angle = np.arccos(np.clip(np.sum(dir_a * dir_b, axis=-1), -1.0, 1.0))
    sin = np.sin(angle)
    safe = sin > 1e-6
    ka = np.where(safe, np.sin((1.0 - weight) * angle) / np.where(safe, sin, 1.0), 1.0 - weight)
    kb = np.where(safe, np.sin(weight * angle) / np.where(safe, sin, 1.0), weight)
    direction = ka[:, None] * dir_a + kb[:, None] * dir_b
    direction /= np.maximum(np.linalg.norm(direction, axis=-1), 1e-9)[:, None]
    length = ik.soft_minimum(np.stack([(1.0 - weight) * len_a + weight * len_b, np.full_like(len_a, longest)]), 0.01)
    return direction * length[:, None]


@dataclass
class Grip:
    """A hand holding on to ``goal`` with weight rising 0 → 1 over ``[start, arrive]`` and falling
    back over ``[release, release + letting_go]``. From ``release`` on the hand stops following
    the goal: it lets go where it was relative to its own shoulder (see :meth:`Actor.pose`)."""

    goal: Goal
    start: float
    arrive: float
    release: float
    letting_go: float
    #: Own-frame ``(forward, up, right)`` offset from the goal that the hand comes in from and
    #: withdraws to: the offset shrinks as the grip closes, so the last of the approach is straight in.
    approach: np.ndarray = field(default_factory=lambda: np.array([-0.08, 0.0, 0.0]))

    def weight(self, t: np.ndarray) -> np.ndarray:
        rise = Curve([0.0]).move(1.0, self.start, self.arrive - self.start)
        return rise.move(-1.0, self.release, self.letting_go)(t)[..., 0]

    @property
    def end_time(self) -> float:
        return self.release + self.letting_go


@dataclass
class State:
    """The trunk of an actor sampled at ``T`` times (see :meth:`Actor.state`)."""

    pelvis: np.ndarray  # (T, 3) world
    rotation: np.ndarray  # (T, 3, 3) trunk orientation
    heading: np.ndarray  # (T,) radians: facing of the pelvis (the actor's heading plus its turn)
    joints: np.ndarray  # (T, 14, 3) trunk joints filled
    ankles: np.ndarray  # (T, 2, 3) ankle targets (left, right), world


class Actor:
    """One person's motion, authored as curves in the person's own ground frame.

    Parameters
    ----------
    stature : metres.
    heading : facing direction, radians about +y (0 faces +x).
    rng : randomises stance, sway, breathing and arm posture.
    origin : ``(x, z)`` world position of the own frame's origin (may be set later).

    Curves (all public, all functions of time in seconds):

    - ``pelvis``: ``(u, v)`` floor position of the pelvis, metres;
    - ``lowering``: how far the pelvis drops below standing height (knee bend), metres;
    - ``pitch``, ``roll``, ``turn``: trunk lean forward / to the right and turn to the left
      relative to ``heading``, radians; ``nod``: head tilt forward on the neck, radians;
    - ``feet[side]``: ``(u, v)`` ankle floor position; ``lift[side]``: ankle height above its
      planted height, metres;
    - ``arms[side]``: resting wrist relative to its shoulder, ``(forward, up, outward)`` metres
      in the frame of the pelvis' facing (gravity-aligned, so a leaning body's arms hang down).
    """

    def __init__(self, stature: float, heading: float, rng: np.random.Generator, origin=(0.0, 0.0)) -> None:
        self.body = ik.Body.of_stature(stature)
        self.heading = float(heading)
        self.origin = np.asarray(origin, dtype=float)
        h = self.body.stature
        self.pelvis = Curve([0.0, 0.0])
        self.lowering = Curve([0.0])
        self.pitch = Curve([0.0])
        self.roll = Curve([0.0])
        self.turn = Curve([0.0])
        self.nod = Curve([0.0])
        half_width = skeleton.HIP_HALF_WIDTH * h + rng.uniform(-0.01, 0.015)
        stagger = rng.uniform(-0.03, 0.03)
        self.feet = {
            "left": Curve([0.5 * stagger, -half_width]),
            "right": Curve([-0.5 * stagger, half_width]),
        }
        self.lift = {side: Curve([0.0]) for side in SIDES}
        self.arms = {side: Curve(self.hanging_arm(rng)) for side in SIDES}
        self.grips: dict[str, list[Grip]] = {side: [] for side in SIDES}
        # Quiet standing: postural sway of the pelvis, small turns and nods, breathing.
        add_sway(self.pelvis, rng, rng.uniform(0.004, 0.008))
        add_sway(self.turn, rng, np.radians(rng.uniform(0.5, 1.5)))
        add_sway(self.roll, rng, np.radians(rng.uniform(0.3, 0.8)))
        add_sway(self.nod, rng, np.radians(rng.uniform(1.0, 3.0)))
        self.pitch.oscillate(np.radians(rng.uniform(0.3, 0.6)), rng.uniform(0.2, 0.33), rng.uniform(0, 2 * np.pi))
        for side in SIDES:
            add_sway(self.arms[side], rng, 0.004 * h)

    # ---- frames ---------------------------------------------------------------------------

    @property
    def forward(self) -> np.ndarray:
        """``(2,)`` world ``(x, z)`` of the own frame's forward axis."""
        return np.array([np.cos(self.heading), -np.sin(self.heading)])

    @property
    def right(self) -> np.ndarray:
        """``(2,)`` world ``(x, z)`` of the own frame's right axis."""
        return np.array([np.sin(self.heading), np.cos(self.heading)])

    def to_world(self, own: np.ndarray) -> np.ndarray:
        """Own-frame points ``(..., 3)`` as ``(u, y, v)`` → world ``(..., 3)``."""
        own = np.asarray(own, dtype=float)
        xz = self.origin + own[..., :1] * self.forward + own[..., 2:3] * self.right
        return np.stack([xz[..., 0], own[..., 1], xz[..., 1]], axis=-1)

    def to_own(self, world: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` → own-frame ``(u, y, v)``."""
        world = np.asarray(world, dtype=float)
        d = world[..., [0, 2]] - self.origin
        return np.stack([d @ self.forward, world[..., 1], d @ self.right], axis=-1)

    def hanging_arm(self, rng: np.random.Generator) -> np.ndarray:
        """A relaxed resting wrist: below the shoulder, a little forward and out, elbow soft."""
        h = self.body.stature
        forward, out = rng.uniform(0.02, 0.05) * h, 0.025 * h
        down = np.sqrt((0.975 * self.body.arm) ** 2 - forward**2 - out**2)
        return np.array([forward, -down, out])

    # ---- authoring ------------------------------------------------------------------------

    def step(self, side: str, delta, start: float, duration: float, lift: float | None = None) -> "Actor":
        """Step the ``side`` foot by ``delta = (du, dv)`` metres over ``[start, start + duration]``.

        The foot lifts first and moves over the middle 60% of the swing, so it leaves and
        lands vertically; the pelvis shifts its weight over the other foot meanwhile.
        """
        h = self.body.stature
        lift = 0.045 * h if lift is None else lift
        self.feet[side].move(delta, start + 0.2 * duration, 0.6 * duration)
        self.lift[side].bump(lift, start, duration)
        self.pelvis.bump([0.0, -SIDE_SIGN[side] * 0.012 * h], start - 0.15 * duration, 1.2 * duration)
        return self

    def walk(self, distance: float, lead: str, start: float, duration: float, together: bool,
             lean: float = 0.0) -> "Actor":
        """Move the pelvis ``distance`` metres forward (backward if negative) over
        ``[start, start + duration]``.

        ``together``: both feet step by ``distance`` (lead first), ending in the same stance;
        otherwise only the ``lead`` foot steps, by ``2 (distance - lean)``, ending in a
        staggered stance with the pelvis ``lean`` metres ahead of the feet's midpoint.
        Distances under 2 cm shift the weight without stepping.
        """
        self.pelvis.move([distance, 0.0], start, duration)
        if abs(distance) < 0.02:
            return self
        if together:
            self.step(lead, [distance, 0.0], start, 0.55 * duration)
            self.step(other(lead), [distance, 0.0], start + 0.45 * duration, 0.55 * duration)
        else:
            self.step(lead, [2.0 * (distance - lean), 0.0], start, 0.8 * duration)
        return self

    def grip(self, side: str, goal: Goal, start: float, arrive: float, release: float, letting_go: float,
             approach=(-0.08, 0.0, 0.0)) -> "Actor":
        """Take hold of a world ``goal`` with the ``side`` hand (see :class:`Grip`)."""
        self.grips[side].append(Grip(goal, start, arrive, release, letting_go, np.asarray(approach, dtype=float)))
        return self

    @property
    def end_time(self) -> float:
        """When the last authored move ends."""
        curves = [self.pelvis, self.lowering, self.pitch, self.roll, self.turn, self.nod,
                  *self.feet.values(), *self.lift.values(), *self.arms.values()]
        ends = [c.end_time for c in curves] + [g.end_time for gs in self.grips.values() for g in gs]
        return max(ends, default=0.0)

    # ---- planning helpers -----------------------------------------------------------------

    def shoulder_offset(self, side: str, time: float) -> np.ndarray:
        """``(3,)`` own-frame ``(u, y, v)`` of the ``side`` shoulder relative to the pelvis' floor
        point at ``time``, at the standing pelvis height (an estimate for planning)."""
        rot = ik.trunk_rotation(self.turn.at(time), self.pitch.at(time), self.roll.at(time))[0]
        offset = rot @ self.body.trunk[I[f"{side}_shoulder"]]
        offset[1] += self.body.standing_pelvis_height() - float(self.lowering.at(time)[0])
        return offset

    def pelvis_to_reach(self, side: str, time: float, target_own: np.ndarray, extension: float) -> float:
        """Forward pelvis position ``u`` at ``time`` that puts the ``side`` shoulder
        ``extension`` × arm length from ``target_own`` (``(u, y, v)``), reaching forward."""
        shoulder = self.shoulder_offset(side, time)
        pelvis_v = self.pelvis.settled(time)[1]
        dy = target_own[1] - shoulder[1]
        dv = target_own[2] - (pelvis_v + shoulder[2])
        du = np.sqrt(max((extension * self.body.arm) ** 2 - dy**2 - dv**2, (0.05 * self.body.stature) ** 2))
        return float(target_own[0] - shoulder[0] - du)

    # ---- sampling -------------------------------------------------------------------------

    def state(self, t: np.ndarray) -> State:
        """The trunk and ankle targets at times ``t`` (``(T,)`` seconds)."""
        t = np.asarray(t, dtype=float)
        body = self.body
        heading = self.heading + self.turn(t)[:, 0]
        rotation = ik.trunk_rotation(heading, self.pitch(t)[:, 0], self.roll(t)[:, 0])
        ankles = np.stack([
            self.to_world(np.concatenate([
                self.feet[side](t)[:, :1], body.ankle_height + self.lift[side](t), self.feet[side](t)[:, 1:]], axis=-1))
            for side in SIDES], axis=1)
        pelvis_uv = self.pelvis(t)
        pelvis_xz = self.origin + pelvis_uv[:, :1] * self.forward + pelvis_uv[:, 1:] * self.right
        height = ik.pelvis_height(body, pelvis_xz, rotation, ankles,
                                  body.standing_pelvis_height() - self.lowering(t)[:, 0])
        pelvis = np.stack([pelvis_xz[:, 0], height, pelvis_xz[:, 1]], axis=-1)
        joints = ik.trunk_joints(body, pelvis, rotation, self.nod(t)[:, 0])
        return State(pelvis, rotation, heading, joints, ankles)

    def point(self, local: np.ndarray, t: np.ndarray) -> np.ndarray:
        """``(T, 3)`` world positions of a point fixed to the trunk, ``local`` = ``(3,)`` body-frame
        offset from the pelvis (forward, up, right)."""
        s = self.state(t)
        return s.pelvis + s.rotation @ np.asarray(local, dtype=float)

    def resting_wrist(self, side: str, t: np.ndarray, state: State | None = None) -> np.ndarray:
        """``(T, 3)`` world position of the ``side`` wrist's resting place (shoulder plus ``arms``)."""
        state = self.state(t) if state is None else state
        local = self.arms[side](t) * np.array([1.0, 1.0, SIDE_SIGN[side]])
        return state.joints[:, I[f"{side}_shoulder"]] + np.einsum(
            "tij,tj->ti", skeleton.heading_rotation(state.heading), local)

    def _grip_target(self, grip: Grip, side: str, t: np.ndarray, state: State) -> np.ndarray:
        """``(T, 3)``: the grip's goal until its release, then the place the hand had at the
        release, carried along with the shoulder (so a body moving away does not stretch the arm)."""
        target = grip.goal(t)
        after = t > grip.release
        if after.any():
            at = np.array([grip.release])
            then = self.state(at)
            shoulder = f"{side}_shoulder"
            offset = skeleton.heading_rotation(then.heading[0]).T @ (grip.goal(at)[0] - then.joints[0, I[shoulder]])
            carried = state.joints[:, I[shoulder]] + skeleton.heading_rotation(state.heading) @ offset
            target = np.where(after[:, None], carried, target)
        return target

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, dict]:
        """``(T, 14, 3)`` joint positions at times ``t`` and the limbs' extensions
        (see :func:`pipeline.mocap.ik.solve_limbs`)."""
        t = np.asarray(t, dtype=float)
        state = self.state(t)
        wrists = []
        for side in SIDES:
            shoulder = state.joints[:, I[f"{side}_shoulder"]]
            wrist = self.resting_wrist(side, t, state)
            for g in self.grips[side]:
                weight = g.weight(t)
                target = self._grip_target(g, side, t, state) + (1.0 - weight)[:, None] * (
                    skeleton.heading_rotation(state.heading) @ g.approach)
                wrist = shoulder + arc_blend(wrist - shoulder, target - shoulder, weight, 0.985 * self.body.arm)
            wrists.append(wrist)
        return ik.solve_limbs(self.body, state.joints, state.rotation, state.heading,
                              np.stack(wrists, axis=1), state.ankles)
