"""Procedural two-person interactions: the project's embedded default training data.

:func:`synthesize` makes takes of a handshake, a push or a pull between two people of random
stature in one world frame (metres, y up, floor y = 0): the initiator A stands near x < 0
facing +x, the partner B near x > 0 facing -x. Each take is an idle stance, A's approach and
reach, the interaction, and the recovery; B reacts to A, after A's cause.

Every pose is built by forward kinematics of a rigid trunk and analytic two-bone IK of the
limbs from fixed bone lengths (:mod:`pipeline.mocap.ik`), along smooth minimum-jerk curves
(:mod:`pipeline.mocap.curves`) authored per person (:mod:`pipeline.mocap.actor`), so bone
lengths are exactly constant, planted feet do not move and nothing pops.

Randomised by seed: both statures (1.55-1.95 m), start distance, timing and speed, the hand
used, reaction delays, postures, step lengths, postural sway and breathing.
"""

from __future__ import annotations

from numbers import Integral

import numpy as np

from .. import skeleton
from ..errors import InputError
from ..motion import Interaction, Motion
from .actor import SIDE_SIGN, SIDES, Actor, other
from .curves import minimum_jerk

ACTIONS = ("handshake", "push", "pull")
#: Length of a take when ``frames`` is not given, seconds (150 frames at 30 fps).
DEFAULT_DURATION = 5.0
STATURE_RANGE = (1.55, 1.95)
#: Probability that a take is right-handed.
RIGHT_HANDED = 0.8
#: Torso cones of the body model (what a pushing hand touches).
_TORSO = tuple(i for i, s in enumerate(skeleton.SEGMENTS)
               if s.name in ("left_trunk", "right_trunk", "left_flank", "right_flank", "left_clavicle", "right_clavicle"))
_WRIST_RADIUS = skeleton.SEGMENTS[[s.name for s in skeleton.SEGMENTS].index("right_forearm")].radius_end


def synthesize(action: str, takes: int = 4, seed: int = 0, frames: int | None = None, fps: float = 30.0) -> list[Interaction]:
    """Synthesise ``takes`` takes of a two-person ``action``.

    Parameters
    ----------
    action : one of :data:`ACTIONS`.
    takes : number of takes. Take ``k`` of a seed is the same whatever ``takes`` is.
    seed : non-negative integer; the same seed gives the same takes.
    frames : frames per take; default ``DEFAULT_DURATION × fps`` (150 at 30 fps). A take
        longer than its script idles at the end; a shorter one plays the script faster.
    fps : sampling rate. It changes the sampling, not the motion's real-time speed.

    Returns
    -------
    ``takes`` :class:`~pipeline.motion.Interaction` objects: ``a`` the initiator, ``b`` the
    partner, each ``(frames, 14, 3)`` over :data:`pipeline.skeleton.JOINTS`; ``label`` the
    action; ``name`` like ``"handshake/take_0"``; ``meta`` (JSON-serialisable) with ``seed``,
    ``take``, ``height_a``, ``height_b``, ``handedness``, ``contact_frame`` (first frame of
    contact), ``release_frame``, ``start_distance`` (pelvis to pelvis, metres), ``time_scale``
    (above 1 where a short take plays the script faster) and per-action facts.
    """
    if action not in ACTIONS:
        raise InputError("action", f"unknown action {action!r}; expected one of {', '.join(ACTIONS)}")
    if not isinstance(takes, Integral) or isinstance(takes, bool) or takes < 1:
        raise InputError("takes", f"expected a positive integer, got {takes!r}")
    if not isinstance(seed, Integral) or isinstance(seed, bool) or seed < 0:
        raise InputError("seed", f"expected a non-negative integer, got {seed!r}")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise InputError("fps", f"expected a positive number, got {fps!r}") from None
    if not np.isfinite(fps) or fps <= 0:
        raise InputError("fps", f"expected a positive number, got {fps!r}")
    if frames is None:
        frames = int(round(DEFAULT_DURATION * fps))
    elif not isinstance(frames, Integral) or isinstance(frames, bool) or frames < 2:
        raise InputError("frames", f"expected an integer of at least 2, got {frames!r}")
    frames = int(frames)
    return [_take(action, int(seed), k, frames, fps) for k in range(int(takes))]


def take_rng(action: str, seed: int, take: int) -> np.random.Generator:
    """The random generator of one take: derived from ``(seed, action, take)`` alone."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(ACTIONS.index(action), take)))


def _take(action: str, seed: int, take: int, frames: int, fps: float) -> Interaction:
    rng = take_rng(action, seed, take)
    a, b, events, facts = _CHOREOGRAPHIES[action](rng)
    duration = frames / fps
    script = max(a.end_time, b.end_time, *events.values()) + 0.3
    time_scale = max(1.0, script / duration)
    t = np.arange(frames) / fps * time_scale  # script time of each frame
    name = f"{action}/take_{take}"
    pose_a, _ = a.pose(t)
    pose_b, _ = b.pose(t)
    start_distance = float(np.linalg.norm(skeleton.pelvis(pose_b[0]) - skeleton.pelvis(pose_a[0])))

    def frame_of(time: float) -> int:
        return int(min(frames - 1, round(time / time_scale * fps)))

    meta = {
        "seed": seed,
        "take": take,
        "height_a": a.body.stature,
        "height_b": b.body.stature,
        "contact_frame": frame_of(events["contact"]),
        "release_frame": frame_of(events["release"]),
        "start_distance": round(start_distance, 4),
        "time_scale": round(time_scale, 4),
        "source": "synth",
        **facts,
    }
    return Interaction(
        a=Motion(pose_a, skeleton.JOINTS, fps, f"{name}/a"),
        b=Motion(pose_b, skeleton.JOINTS, fps, f"{name}/b"),
        label=action, name=name, meta=meta,
    )


# ---- shared draws --------------------------------------------------------------------------


def _cast(rng: np.random.Generator):
    """Two actors facing each other, the hand used, a speed factor and the idle time before A acts."""
    statures = rng.uniform(*STATURE_RANGE, 2)
    hand = "right" if rng.random() < RIGHT_HANDED else "left"
    speed = rng.uniform(0.85, 1.15)  # multiplies durations
    idle = rng.uniform(0.3, 0.8)
    a = Actor(statures[0], 0.0, rng, origin=(-0.5, rng.uniform(-0.04, 0.04)))
    b = Actor(statures[1], np.pi, rng, origin=(0.5, rng.uniform(-0.04, 0.04)))
    return a, b, hand, speed, idle


def _place(a: Actor, b: Actor, a_at: float, a_offset: float, b_at: float = 0.0, b_offset: float = 0.0) -> float:
    """Move the actors' origins along their facing so A's pelvis is at own ``u = a_offset`` where
    the plan needs ``a_at`` (likewise B), then centre the start positions on x = 0.

    Returns the x shift that the centring applied to both (world points planned before it,
    such as a meeting point, must move by it too)."""
    a.origin = a.origin + (a_at - a_offset) * a.forward
    b.origin = b.origin + (b_at - b_offset) * b.forward
    centre = 0.5 * (a.origin[0] + b.origin[0])
    a.origin = a.origin - [centre, 0.0]
    b.origin = b.origin - [centre, 0.0]
    return -centre


def _shoulder_height(actor: Actor) -> float:
    """Shoulder height of an actor standing upright, metres."""
    return float(actor.body.trunk[skeleton.INDEX["left_shoulder"], 1] + actor.body.standing_pelvis_height())


def _deg(rng: np.random.Generator, low: float, high: float) -> float:
    return float(np.radians(rng.uniform(low, high)))


# ---- handshake -----------------------------------------------------------------------------


def _handshake(rng: np.random.Generator):
    """A reaches out and steps in; B answers after a reaction delay; the right (or left) hands
    meet, pump two or three times, let go and return; both lean and turn into the shake."""
    a, b, hand, speed, t0 = _cast(rng)
    reach = 0.75 * speed
    contact = t0 + reach
    delay = rng.uniform(0.15, 0.3)
    pumps = int(rng.integers(2, 4))
    period = rng.uniform(0.36, 0.48) * speed
    amplitude = rng.uniform(0.025, 0.04)
    pump_start = contact + 0.12 * speed
    release = pump_start + pumps * period + 0.08 * speed
    letting_go = 0.6 * speed

    for actor, start in ((a, t0), (b, t0 + delay)):
        recover = rng.uniform(0.8, 1.0) * speed
        lean, nod = _deg(rng, 4, 10), _deg(rng, 4, 10)
        twist = SIDE_SIGN[hand] * _deg(rng, 5, 12)  # turning left brings the right shoulder forward
        actor.pitch.move(lean, start, contact - start).move(-lean, release, recover)
        actor.turn.move(twist, start, contact - start).move(-twist, release, recover)
        actor.nod.move(nod, start, contact - start).move(-nod, release, recover)

    # The meeting point: mid-way across, high enough for both arms to reach it bent.
    extension = {a: rng.uniform(0.84, 0.9), b: rng.uniform(0.84, 0.9)}
    mz = 0.5 * (a.origin[1] + b.origin[1]) + rng.uniform(-0.02, 0.02)
    lowest = []
    for actor in (a, b):
        shoulder = actor.to_world(actor.shoulder_offset(hand, contact) + [0.0, 0.0, actor.pelvis.settled(contact)[1]])
        dz = mz - shoulder[2]
        drop = (extension[actor] * actor.body.arm) ** 2 - dz**2 - (0.1 * actor.body.stature) ** 2
        lowest.append(shoulder[1] - np.sqrt(max(drop, 0.0)))
    my = max(rng.uniform(0.57, 0.61) * 0.5 * (a.body.stature + b.body.stature), max(lowest) + 0.01)
    grip = rng.uniform(0.008, 0.015)  # each wrist sits this far on its own side of the meeting point
    meeting = np.array([0.0, my, mz])
    at = {actor: actor.pelvis_to_reach(hand, contact, actor.to_own(meeting) - [grip, 0.0, 0.0], extension[actor])
          for actor in (a, b)}
    approach = {a: rng.uniform(0.05, 0.14) * a.body.stature, b: rng.uniform(0.0, 0.07) * b.body.stature}
    meeting[0] += _place(a, b, at[a], approach[a], at[b], approach[b])

    def pump(t: np.ndarray) -> np.ndarray:
        phase = (t - pump_start) / period
        envelope = minimum_jerk(2.0 * phase) * minimum_jerk(2.0 * (pumps - phase))
        return amplitude * envelope * np.sin(2.0 * np.pi * phase)

    def joined(actor: Actor):
        own_side = -grip * actor.forward  # towards the actor
        offset = np.array([own_side[0], 0.0, own_side[1]])
        return lambda t: meeting + offset + pump(t)[:, None] * [0.0, 1.0, 0.0]

    starts = {a: t0 - rng.uniform(0.0, 0.1), b: t0 + delay}
    for actor in (a, b):
        lead = hand if rng.random() < 0.7 else other(hand)
        duration = max(contact - starts[actor] + 0.05, 0.45)
        together = rng.random() < 0.35 and duration > 0.75  # two steps need the time
        actor.walk(approach[actor], lead, starts[actor], duration, together=together,
                   lean=rng.uniform(0.0, 0.25) * approach[actor])
    a.grip(hand, joined(a), t0, contact, release, letting_go)
    b.grip(hand, joined(b), t0 + delay, contact, release + rng.uniform(0.0, 0.06), letting_go)
    facts = {"handedness": hand, "pumps": pumps, "pump_period_s": round(period, 4), "b_reaction_delay_s": round(delay, 4)}
    return a, b, {"contact": contact, "release": release}, facts


# ---- push ----------------------------------------------------------------------------------


def _chest_point(b: Actor, up: float, right: float, clearance: float) -> np.ndarray:
    """``(3,)`` body-frame point (from B's pelvis) in front of B's torso at height ``up`` and
    lateral ``right`` whose distance outside the torso cones is ``clearance`` metres."""
    h = b.body.stature
    trunk = b.body.trunk
    start, end = trunk[skeleton.SEGMENT_START[list(_TORSO)]], trunk[skeleton.SEGMENT_END[list(_TORSO)]]
    radii = skeleton.SEGMENT_RADII[list(_TORSO)] * h
    forward = np.linspace(0.0, 0.25 * h, 501)
    points = np.stack([forward, np.full_like(forward, up), np.full_like(forward, right)], axis=-1)  # (N, 3)
    axis = end - start  # (S, 3)
    s = np.clip(np.einsum("nsk,sk->ns", points[:, None] - start, axis) / np.sum(axis**2, axis=-1), 0.0, 1.0)
    nearest = start + s[..., None] * axis
    gap = np.linalg.norm(points[:, None] - nearest, axis=-1) - (radii[:, 0] + s * (radii[:, 1] - radii[:, 0]))
    outside = gap.min(axis=1) >= clearance
    return points[int(np.argmax(outside))]


def _push(rng: np.random.Generator):
    """A lunges in and shoves B's upper chest with both hands; B is driven back (trunk thrown
    back, head lagging, arms flung forward), catches itself with a step back, maybe a second,
    and straightens up; A lets go, leaning into the push, and recovers."""
    a, b, hand, speed, t0 = _cast(rng)
    ha, hb = a.body.stature, b.body.stature
    reach = rng.uniform(0.55, 0.7) * speed
    contact = t0 + reach
    stroke = rng.uniform(0.25, 0.32) * speed  # how long A's hands drive B's chest at most
    letting_go = 0.5 * speed

    # B's response: it is all after the contact.
    lean_back = _deg(rng, 6, 12)
    b.pitch.move(-lean_back, contact, 0.35 * speed).move(lean_back, contact + 0.5 * speed, rng.uniform(0.8, 1.0) * speed)
    b.nod.bump(_deg(rng, 6, 12), contact, 0.45 * speed)
    shove = rng.uniform(0.03, 0.06) * hb
    b.pelvis.move([-shove, 0.0], contact, 0.35 * speed)
    foot = SIDES[int(rng.integers(2))]
    step = rng.uniform(0.18, 0.26) * hb
    step_start = contact + rng.uniform(0.08, 0.15)
    step_time = rng.uniform(0.45, 0.55) * speed
    b.step(foot, [-step, 0.0], step_start, step_time, lift=0.035 * hb)
    b.lowering.bump(rng.uniform(0.01, 0.02) * hb, step_start, 2.0 * step_time)  # absorbing the shove
    b.pelvis.move([-(0.5 * step - shove), 0.0], step_start, 0.9 * step_time)
    second = rng.uniform(0.6, 1.0) * step if rng.random() < 0.5 else 0.0
    if second:
        b.step(other(foot), [-second, 0.0], step_start + 0.85 * step_time, step_time, lift=0.035 * hb)
        b.pelvis.move([-0.5 * second, 0.0], step_start + 0.75 * step_time, step_time)
    for side in SIDES:
        b.arms[side].bump([rng.uniform(0.06, 0.1) * hb, rng.uniform(0.03, 0.06) * hb, 0.02 * hb],
                          contact + 0.03, rng.uniform(0.7, 0.9) * speed)

    # Where A's hands land: B's chest on the same world side (A's right meets B's left), a
    # little below A's shoulders, so a short A pushes a tall B lower on the chest.
    level = _shoulder_height(a) - rng.uniform(0.06, 0.12) * ha
    height = float(np.clip(level, 0.66 * hb, rng.uniform(0.785, 0.81) * hb)) - b.body.standing_pelvis_height()
    press = rng.uniform(0.005, 0.015)
    targets = {}
    for side in SIDES:
        lateral = -SIDE_SIGN[side] * rng.uniform(0.05, 0.07) * hb
        local = _chest_point(b, height, lateral, _WRIST_RADIUS * ha - press)
        targets[side] = (lambda local: (lambda t: b.point(local, t)))(local)

    lean, follow = _deg(rng, 6, 12), _deg(rng, 2, 5)
    a.pitch.move(lean, t0, reach).move(follow, contact, stroke).move(-(lean + follow), contact + stroke, rng.uniform(0.8, 1.0) * speed)
    extension_contact, extension_end = rng.uniform(0.72, 0.8), rng.uniform(0.88, 0.93)

    def needed(time: float, extension: float) -> float:
        return float(np.mean([a.pelvis_to_reach(s, time, a.to_own(targets[s](np.array([time]))[0]), extension)
                              for s in SIDES]))

    at_contact = needed(contact, extension_contact)
    # A's pelvis follows through by at most `most`: A lets go at the end of the stroke, or
    # earlier where B's chest would be out of reach by then.
    most = 0.07 * ha
    release = next((t for t in contact + stroke * np.linspace(1.0, 0.5, 11)
                    if needed(t, extension_end) - at_contact <= most), contact + 0.5 * stroke)
    follow_through = float(np.clip(needed(release, extension_end) - at_contact, 0.0, most))
    approach = rng.uniform(0.05, 0.1) * ha
    _place(a, b, at_contact, approach)
    # A lunges with the lead foot, landing where the follow-through will carry the pelvis.
    ahead = rng.uniform(0.1, 0.4) * (approach + follow_through)  # pelvis ahead of the feet's midpoint
    start = t0 - rng.uniform(0.05, 0.15)
    a.pelvis.move([approach, 0.0], start, contact - start)
    a.step(hand, [2.0 * (approach + follow_through - ahead), 0.0], start, contact - start + 0.1)
    a.lowering.bump(rng.uniform(0.01, 0.02) * ha, contact - 0.2, 0.9 * speed)  # sinking into the lunge
    a.pelvis.move([follow_through, 0.0], contact, release - contact)
    a.pelvis.move([-0.5 * follow_through, 0.0], release + 0.1, 0.9 * speed)
    for side in SIDES:
        a.grip(side, targets[side], t0, contact, release, letting_go)
    facts = {"handedness": hand, "b_step_foot": foot, "b_steps": 2 if second else 1,
             "b_displacement_m": round(0.5 * (step + second), 4)}
    return a, b, {"contact": contact, "release": release}, facts


# ---- pull ----------------------------------------------------------------------------------


def _pull(rng: np.random.Generator):
    """B stands with a forearm held forward; A steps in and grips B's wrist with its hand on
    the same side, then leans back and steps back pulling; B's arm is drawn out, B leans in
    and is drawn forward with a step (maybe a second); A lets go and both recover."""
    a, b, hand, speed, t0 = _cast(rng)
    ha, hb = a.body.stature, b.body.stature
    held = other(hand)  # B's wrist on the same world side as A's hand
    reach = rng.uniform(0.65, 0.75) * speed
    grip_time = t0 + reach
    pull_start = grip_time + rng.uniform(0.1, 0.15) * speed
    pull = rng.uniform(0.55, 0.65) * speed
    pull_end = pull_start + pull
    release = pull_end + rng.uniform(0.05, 0.15)
    letting_go = 0.5 * speed

    # B: the held forearm forward, the wrist at a height A reaches comfortably (a short B
    # facing a tall A holds it higher); drawn out straighter and towards A by the pull, back
    # to hanging after the release.
    wrist = float(np.clip(_shoulder_height(a) - rng.uniform(0.19, 0.24) * ha, 0.52 * hb, 0.66 * hb))
    down = _shoulder_height(b) - wrist
    forward = np.sqrt(max((rng.uniform(0.78, 0.84) * b.body.arm) ** 2 - down**2, (0.08 * hb) ** 2))
    b.arms[held].start[:] = [forward, -down, 0.0]
    drawn_out = np.array([forward + rng.uniform(0.06, 0.09) * hb, -down + rng.uniform(0.0, 0.03) * hb, -0.03 * hb])
    drawn_out *= 0.92 * b.body.arm / np.linalg.norm(drawn_out)
    b.arms[held].move_to(drawn_out, pull_start, 0.45 * speed)
    b.arms[held].move_to(b.hanging_arm(rng), release + 0.05, 0.7 * speed)
    lean_in = _deg(rng, 6, 11)
    b.pitch.move(lean_in, pull_start + 0.06, 0.45 * speed).move(-lean_in, release + 0.1, rng.uniform(0.8, 1.0) * speed)
    drawn = rng.uniform(0.08, 0.12) * hb  # how far B's pelvis is drawn forward in all
    # B steps first with the foot away from A's lead foot (which is on the held side).
    foot = other(held)
    step_start = pull_start + rng.uniform(0.15, 0.25)
    second = rng.random() < 0.4
    if second:  # a step of the lead foot, then the other joins it: feet together again
        b.pelvis.move([0.5 * drawn, 0.0], pull_start + 0.08, 0.6 * speed)
        b.step(foot, [drawn, 0.0], step_start, 0.5 * speed)
        b.step(other(foot), [drawn, 0.0], step_start + 0.45 * speed, 0.5 * speed)
        b.pelvis.move([0.5 * drawn, 0.0], step_start + 0.4 * speed, 0.55 * speed)
    else:  # one step, ending staggered with the weight a little forward
        ahead = rng.uniform(0.0, 0.03) * hb
        b.pelvis.move([drawn, 0.0], pull_start + 0.08, 0.6 * speed)
        b.step(foot, [2.0 * (drawn - ahead), 0.0], step_start, 0.5 * speed)

    offset = np.array([-0.02, 0.01, 0.0])  # A's wrist beside B's, on A's side (world -x)

    def held_wrist(t: np.ndarray) -> np.ndarray:
        return b.resting_wrist(held, t) + offset

    # A: lean in and step in to grip, then lean back and step back pulling.
    lean, lean_back = _deg(rng, 8, 14), _deg(rng, 4, 8)
    a.pitch.move(lean, t0, reach).move(-(lean + lean_back), pull_start, pull).move(lean_back, release, rng.uniform(0.8, 1.0) * speed)
    at_grip = a.pelvis_to_reach(hand, grip_time, a.to_own(held_wrist(np.array([grip_time]))[0]), rng.uniform(0.82, 0.9))
    held_at_end = a.to_own(held_wrist(np.array([pull_end]))[0])

    def back_for(extension: float) -> float:
        """How far A's pelvis must retreat during the pull to end with this arm extension."""
        return at_grip - a.pelvis_to_reach(hand, pull_end, held_at_end, extension)

    approach = rng.uniform(0.05, 0.12) * ha
    # A retreats at least to where it started (its lead foot out of B's way) and enough to
    # keep its distance from B once B has been drawn in, keeping the pulling arm between 0.6
    # and 0.9 of its length, and at most 0.16 statures.
    apart = b.to_world([b.pelvis.settled(grip_time)[0], 0.0, 0.0])[0] - (a.origin[0] + at_grip)
    keep = 0.16 * (ha + hb) - (apart - drawn)
    wanted = max(back_for(rng.uniform(0.65, 0.75)), rng.uniform(0.9, 1.2) * approach, keep)
    back = float(np.clip(wanted, max(back_for(0.6), 0.0), min(back_for(0.9), 0.16 * ha)))
    _place(a, b, at_grip, approach)
    start = t0 - rng.uniform(0.0, 0.08)
    a.pelvis.move([approach, 0.0], start, reach)
    lean_in_a = rng.uniform(0.0, 0.25) * approach
    a.step(hand, [2.0 * (approach - lean_in_a), 0.0], start, 0.8 * reach)
    a.pelvis.move([-back, 0.0], pull_start + 0.05, 0.7 * speed)
    # The lead foot steps back so the pelvis ends a little behind the feet's midpoint.
    behind = rng.uniform(0.0, 0.03) * ha
    trailing = a.feet[other(hand)].settled(release)[0]
    lead_now = a.feet[hand].settled(pull_start)[0]
    lead_end = 2.0 * (approach - back + behind) - trailing
    a.step(hand, [lead_end - lead_now, 0.0], pull_start + 0.05, 0.55 * speed)
    a.grip(hand, held_wrist, t0, grip_time, release, letting_go)
    facts = {"handedness": hand, "b_hand": held, "b_step_foot": foot, "b_steps": 2 if second else 1,
             "a_step_back_m": round(back, 4)}
    return a, b, {"contact": grip_time, "release": release}, facts


_CHOREOGRAPHIES = {"handshake": _handshake, "push": _push, "pull": _pull}
