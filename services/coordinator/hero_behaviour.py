"""The Hero's behaviour: choose where to play the ball, get behind it on that line, kick it (or dribble).

Frame: the agent's team frame (own goal at negative x, y to the left),
metres, seconds, radians; body frame = x forward, y left. The walk and kick
are the embedded server's effectors (:mod:`services.simulator.world`):
a kick needs the ball centre 0.12-0.30 m in front of the body centre and at
most 0.18 m to the side, may go up to 60 degrees off the body heading, gives
the ball at most 6 m/s (it then rolls ``v / k`` ~ 5.6 m, ``k`` = 1.05 /s)
and holds the kicker still for 0.6 s.

Where the ball will be (the intercept)
--------------------------------------
A rolling ball slows as ``dv/dt = -k v``, so from ``b`` with velocity ``v``
it is at ``b + v (1 - exp(-k t)) / k`` after ``t`` seconds. The Hero heads
for that point at ``t`` = its walking time there, found by
``intercept_iterations`` fixed-point steps ``t <- |p(t) - me| / walk_speed``
(capped at ``intercept_max_s``): chasing a kicked ball it walks to where the
ball stops instead of trailing behind it.

Aim, approach, kick
-------------------
``aim`` is the direction of the kick :func:`choose_kick` plans from the
(predicted) ball (toward the opponent goal's centre when it plans none),
``u`` its unit vector. The Hero kicks as soon as the ball, moved on by its
velocity over the kick's 0.2 s wind-up, lies in the kick window
(``kick_reach_*``, a little inside the server's for the pose error) and
:func:`choose_kick` finds a kick within ``kick_max_angle_rad`` of the body
heading: the kick direction relative to the body makes up the rest, so the
Hero does not have to square up first. A ball rolling faster than
``kick_max_ball_speed_mps`` is not kicked (the prediction is too uncertain);
a ball the Hero pushes along itself is.

Not in reach, it walks to the approach point ``ball - approach_behind_m u``
(the ball centre then sits in the middle of the kick window), via a point
beside the ball when it is in front of it and one diagonally behind it
(``clear_radius_m`` from the ball), so it never pushes the ball back
toward its own goal. The last stage closes at ``min(max_speed,
approach_gain_per_s * distance)``: the kick window is 0.16 m deep, so the
walk need not crawl onto a point.

Where to kick (:func:`choose_kick`)
-----------------------------------
A kicked ball rolls ``d(v) ~ v / k`` (5.6 m at 6 m/s): farther than
``shoot_range_m`` from the goal no kick scores, so the Hero plays the ball
where the team gets it next. The candidates, from the ball ``b``:

* *shot* (``|goal - b| <= shoot_range_m``): at full speed, at the point of
  the goal mouth (``shot_points`` points, ``shot_post_margin_m`` inside the
  posts) whose lane has the most room from the opponents (the goalie
  included): ``min |across|`` over the opponents ahead of the ball and
  before the goal line; ties to the goal's centre. Always taken.
* *forward*: at full speed toward the goal's centre when no opponent stands
  in the lane (within ``kick_lane_half_width_m`` of the whole roll), unless
  the best open kick scores ``open_gain_m`` more (by :func:`rate_kicks`,
  the forward kick rated without the margin's floor); beyond the kick
  angle the Hero then turns to it rather than kick elsewhere.
* *open*: the best of ``open_directions`` directions within
  ``+-open_max_offset_rad`` of the goal's at full, 3/4 and 1/2 speed, and a
  pass to each teammate ``pass_min_m`` to ``pass_max_m`` away (at the speed
  that stops the ball ``pass_short_m`` before it, ``v = k (D -
  pass_short_m) + pass_speed_floor_mps``), rated by :func:`rate_kicks`:
  a free lane, a rest point that is ours (a teammate nearer than every
  opponent by ``own_margin_m``), the most progress.
* *escape* (a duel: an opponent within ``duel_m`` of the ball): the open
  candidate whose lane has ``escape_clearance_m`` of room (the ball passes
  a foot disc of 0.10 m + its 0.04 m radius), going back at most
  ``escape_max_back_m``, whose rest point is the most ours (by the same
  score, without the margin's floor): dribbling would walk into the opponent, a collision that
  likely fells one of them.

Order: shot, forward, open, escape. None of them (the lane blocked, no
teammate free, no duel): dribble when the goal is farther than ``shoot_range_m``:
walk through the ball along the aim, steering back onto the aim line. At
the kick itself only the candidates within ``kick_max_angle_rad`` of the
body heading count; on the way to the ball all do, and the Hero lines up
behind the ball on the chosen line. Every candidate's rest point must lie
``field_margin_m`` inside the touch lines. In an opponent's set piece the
Hero waits ``set_piece_distance_m`` behind the ball.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from shared.field import FieldModel, wrap_angle
from shared.schemas import Action, AgentId, Pose
from services.coordinator.skeleton_behaviour import BehaviourParams, walk_to

__all__ = [
    "HeroParams",
    "KickChoice",
    "intercept_point",
    "rest_point",
    "lane_blocked",
    "lane_clearance",
    "pass_speed",
    "choose_kick",
    "follow_point",
    "around_ball",
    "hero_action",
]


@dataclass(frozen=True)
class HeroParams:
    """The Hero's gains and limits (m, m/s, s, rad; module docstring)."""

    #: the Hero goes round the ball at this radius when not behind it
    clear_radius_m: float = 0.45
    #: lined up, the ball centre is this far in front of the body centre (mid kick window)
    approach_behind_m: float = 0.2
    approach_gain_per_s: float = 3.0
    #: the kick window used (inside the server's 0.12-0.30 m, +-0.18 m, 60 degrees)
    kick_reach_min_m: float = 0.13
    kick_reach_max_m: float = 0.28
    kick_lateral_m: float = 0.14
    kick_max_angle_rad: float = 0.9
    kick_speed_mps: float = 6.0
    kick_windup_s: float = 0.2
    kick_max_ball_speed_mps: float = 2.0
    #: within this distance of the goal's centre the Hero always shoots (a 6 m/s kick rolls 5.6 m)
    shoot_range_m: float = 5.5
    #: shots aim this far inside the posts, at one of shot_points points across the goal mouth
    shot_post_margin_m: float = 0.3
    shot_points: int = 7
    #: an opponent within this of a kick's path (its whole roll) blocks it
    kick_lane_half_width_m: float = 0.5
    #: open kicks: open_directions directions within +-open_max_offset_rad of the goal's, at full,
    #: 3/4 and 1/2 speed, plus a pass to each teammate pass_min_m to pass_max_m away
    open_max_offset_rad: float = 1.0
    open_directions: int = 11
    pass_min_m: float = 1.5
    pass_max_m: float = 6.0
    #: a pass stops pass_short_m before the receiver (it then walks round the ball, not after it)
    pass_short_m: float = 0.5
    pass_speed_floor_mps: float = 0.3
    #: an open kick gains at least this (m of x) and its rest point is a teammate's by own_margin_m
    pass_min_progress_m: float = 0.5
    own_margin_m: float = 1.0
    own_margin_cap_m: float = 3.0
    #: an open kick replaces a free forward kick when it scores this much more (m)
    open_gain_m: float = 1.0
    #: an opponent this near the ball makes it a duel: kick past it (escape) rather than dribble,
    #: the ball going back at most escape_max_back_m (x)
    duel_m: float = 1.0
    escape_max_back_m: float = 1.0
    #: an escape's lane needs only this room: the ball passes a foot disc of 0.10 m + its 0.04 m radius
    escape_clearance_m: float = 0.25
    #: every kick's rest point keeps this inside the touch lines (a ball out is theirs)
    field_margin_m: float = 0.3
    dribble_speed_mps: float = 0.6
    #: dribble only this well aligned with the aim (rad) and this near the aim line (m)
    dribble_align_rad: float = 0.3
    dribble_lateral_m: float = 0.12
    dribble_reach_m: float = 0.6
    #: the ball's speed decay k (1/s), as the tracker's model and the server
    ball_decay_per_s: float = 1.05
    intercept_max_s: float = 4.0
    intercept_iterations: int = 3
    set_piece_distance_m: float = 2.0
    #: the nearest non-Hero follows a ball rolling faster than this, to follow_gap_m short of its rest point
    follow_min_speed_mps: float = 1.0
    follow_gap_m: float = 2.5

    def __post_init__(self) -> None:
        for name, v in vars(self).items():
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"HeroParams.{name} must be a finite number >= 0, got {v}")
        for name in ("shot_points", "open_directions", "intercept_iterations"):
            n = getattr(self, name)
            if n < 1 or n != int(n):
                raise ValueError(f"HeroParams.{name} must be an int >= 1, got {n}")
        if not self.pass_min_m < self.pass_max_m:
            raise ValueError("HeroParams.pass_min_m must be below pass_max_m")
        if not self.kick_reach_min_m < self.kick_reach_max_m:
            raise ValueError("HeroParams.kick_reach_min_m must be below kick_reach_max_m")
        if self.ball_decay_per_s <= 0.0:
            raise ValueError("HeroParams.ball_decay_per_s must be > 0")


def _rolled(ball: tuple[float, float], velocity: tuple[float, float], t: float, k: float) -> tuple[float, float]:
    """Where a ball rolling with ``velocity`` from ``ball`` is after ``t`` s (speed decay ``k``)."""
    f = -math.expm1(-k * t) / k
    return (ball[0] + velocity[0] * f, ball[1] + velocity[1] * f)


def intercept_point(
    me: tuple[float, float], ball: tuple[float, float], velocity: tuple[float, float],
    walk_speed_mps: float, p: HeroParams | None = None,
) -> tuple[float, float]:
    """Where the ball will be when a player at ``me`` walking at ``walk_speed_mps`` gets there (module docstring)."""
    p = p or HeroParams()
    if not walk_speed_mps > 0.0:
        raise ValueError(f"walk speed must be > 0 m/s, got {walk_speed_mps}")
    point = ball
    for _ in range(p.intercept_iterations):
        t = min(math.hypot(point[0] - me[0], point[1] - me[1]) / walk_speed_mps, p.intercept_max_s)
        point = _rolled(ball, velocity, t, p.ball_decay_per_s)
    return point


def rest_point(
    ball: tuple[float, float], velocity: tuple[float, float], p: HeroParams | None = None
) -> tuple[float, float]:
    """Where a rolling ball will be after ``intercept_max_s`` (~ where it stops: ``b + v (1 - e^(-k T)) / k``)."""
    p = p or HeroParams()
    return _rolled(ball, velocity, p.intercept_max_s, p.ball_decay_per_s)


def lane_clearance(
    ball: tuple[float, float], direction: float, opponents: Sequence[tuple[float, float]], length_m: float
) -> float:
    """The smallest ``|across|`` (m) of the opponents ahead of ``ball`` along ``direction`` (``0 < along < length_m``).

    ``inf`` when no opponent is in that stretch.
    """
    if not opponents:
        return math.inf
    rel = np.asarray(opponents, dtype=float).reshape(-1, 2) - np.asarray(ball, dtype=float)
    along = rel[:, 0] * math.cos(direction) + rel[:, 1] * math.sin(direction)
    across = np.abs(-rel[:, 0] * math.sin(direction) + rel[:, 1] * math.cos(direction))
    ahead = (along > 0.0) & (along < length_m)
    return float(across[ahead].min()) if np.any(ahead) else math.inf


def lane_blocked(
    ball: tuple[float, float], aim: float, opponents: Sequence[tuple[float, float]], length_m: float, half_width_m: float
) -> bool:
    """An opponent within ``half_width_m`` of the first ``length_m`` of the ball's path along ``aim``."""
    if not opponents:
        return False
    rel = np.asarray(opponents, dtype=float).reshape(-1, 2) - np.asarray(ball)
    along = rel[:, 0] * math.cos(aim) + rel[:, 1] * math.sin(aim)
    across = -rel[:, 0] * math.sin(aim) + rel[:, 1] * math.cos(aim)
    return bool(np.any((along > 0.0) & (along < length_m) & (np.abs(across) < half_width_m)))


@dataclass(frozen=True)
class KickChoice:
    """A kick: ``direction`` (rad, team frame, not body-relative), ``speed_mps``, ``kind``.

    ``kind``: "shot", "forward", "open" or "escape" (module docstring).
    """

    direction: float
    speed_mps: float
    kind: str


def _roll_m(speed_mps: float, p: HeroParams) -> float:
    """How far a ball kicked at ``speed_mps`` rolls under the drag ``k`` (the rolling friction neglected)."""
    return speed_mps / p.ball_decay_per_s


def pass_speed(distance_m: float, p: HeroParams | None = None) -> float:
    """The kick speed (m/s) that stops the ball ``pass_short_m`` short of a receiver ``distance_m`` away.

    ``v = k (distance - pass_short_m) + pass_speed_floor_mps``, at most ``kick_speed_mps``.
    """
    p = p or HeroParams()
    if not (math.isfinite(distance_m) and distance_m >= 0.0):
        raise ValueError(f"pass distance must be a finite number >= 0 m, got {distance_m}")
    v = p.ball_decay_per_s * max(distance_m - p.pass_short_m, 0.0) + p.pass_speed_floor_mps
    return min(v, p.kick_speed_mps)


def rate_kicks(
    ball: tuple[float, float],
    kicks: np.ndarray,
    opponents: Sequence[tuple[float, float]],
    teammates: Sequence[tuple[float, float]],
    p: HeroParams | None = None,
    min_margin_m: float | None = None,
    min_progress_m: float | None = None,
    half_width_m: float | None = None,
) -> np.ndarray:
    """Each kick's score (``-inf``: not playable) for ``kicks`` (K, 2) of (direction rad, speed m/s) from ``ball``.

    The ball stops at ``R = b + (v / k) (cos d, sin d)``. Not playable when
    an opponent stands in its lane (within ``half_width_m``, default
    ``kick_lane_half_width_m``, of the roll), when it gains less than
    ``min_progress_m`` (x; default ``pass_min_progress_m``), or when the
    nearest teammate to ``R`` is not ``min_margin_m`` (default
    ``own_margin_m``) nearer than the nearest opponent (``margin = d_opp(R)
    - d_mate(R)``; no opponent: ``inf``, no teammate: ``-inf``). Score: ``R_x + min(margin, own_margin_cap_m)``
    (progress, and how surely it is ours).
    """
    p = p or HeroParams()
    kicks = np.asarray(kicks, dtype=float).reshape(-1, 2)
    b = np.asarray(ball, dtype=float)
    roll = kicks[:, 1] / p.ball_decay_per_s
    u = np.column_stack((np.cos(kicks[:, 0]), np.sin(kicks[:, 0])))
    rest = b + roll[:, None] * u
    opp = np.asarray(opponents, dtype=float).reshape(-1, 2)
    mates = np.asarray(teammates, dtype=float).reshape(-1, 2)
    if len(opp):
        rel = opp[None, :, :] - b  # (1, O, 2)
        along = rel[..., 0] * u[:, None, 0] + rel[..., 1] * u[:, None, 1]
        across = np.abs(-rel[..., 0] * u[:, None, 1] + rel[..., 1] * u[:, None, 0])
        half_width = p.kick_lane_half_width_m if half_width_m is None else half_width_m
        blocked = np.any((along > 0.0) & (along < roll[:, None]) & (across < half_width), axis=1)
        d_opp = np.min(np.hypot(rest[:, None, 0] - opp[None, :, 0], rest[:, None, 1] - opp[None, :, 1]), axis=1)
    else:
        blocked = np.zeros(len(kicks), dtype=bool)
        d_opp = np.full(len(kicks), np.inf)
    if len(mates):
        d_mate = np.min(np.hypot(rest[:, None, 0] - mates[None, :, 0], rest[:, None, 1] - mates[None, :, 1]), axis=1)
    else:
        d_mate = np.full(len(kicks), np.inf)
    with np.errstate(invalid="ignore"):
        margin = np.where(np.isinf(d_opp), np.inf, d_opp - d_mate)  # no opponent: ours, however far
    min_margin_m = p.own_margin_m if min_margin_m is None else min_margin_m
    min_progress_m = p.pass_min_progress_m if min_progress_m is None else min_progress_m
    ok = ~blocked & (rest[:, 0] >= b[0] + min_progress_m) & (margin >= min_margin_m)
    with np.errstate(invalid="ignore"):
        score = rest[:, 0] + np.minimum(margin, p.own_margin_cap_m)
    return np.where(ok, score, -np.inf)


def choose_kick(
    ball: tuple[float, float],
    field: FieldModel,
    opponents: Sequence[tuple[float, float]],
    teammates: Sequence[tuple[float, float]] = (),
    heading: float | None = None,
    p: HeroParams | None = None,
) -> KickChoice | None:
    """The kick to play from ``ball`` (module docstring: shot, forward, open, escape), or None (dribble).

    ``heading``: the kicker's body heading (rad); when given, only kicks
    within ``kick_max_angle_rad`` of it count. ``opponents`` /
    ``teammates``: (x, y) in the team frame, the kicker not among them.
    """
    p = p or HeroParams()
    bx, by = float(ball[0]), float(ball[1])
    if not (math.isfinite(bx) and math.isfinite(by)):
        raise ValueError(f"ball position must be finite, got ({bx}, {by})")
    gx = field.opponent_goal_x
    lim_y = field.half_width - p.field_margin_m

    def reachable(direction: float) -> bool:
        return heading is None or abs(wrap_angle(direction - heading)) < p.kick_max_angle_rad

    def stays_in(direction: float, roll: float) -> bool:
        return abs(by + roll * math.sin(direction)) <= lim_y

    if math.hypot(gx - bx, by) <= p.shoot_range_m:
        post = max(field.goal_half_width - p.shot_post_margin_m, 0.0)
        best: tuple[float, float, float] | None = None  # (-clearance, |y|, direction)
        for y in np.linspace(-post, post, int(p.shot_points)):
            direction = math.atan2(float(y) - by, gx - bx)
            if not reachable(direction):
                continue
            length = math.hypot(gx - bx, float(y) - by)
            key = (-lane_clearance((bx, by), direction, opponents, length), abs(float(y)), direction)
            if best is None or key < best:
                best = key
        if best is not None:
            return KickChoice(best[2], p.kick_speed_mps, "shot")

    forward = math.atan2(-by, gx - bx)
    roll = _roll_m(p.kick_speed_mps, p)
    forward_free = stays_in(forward, roll) and not lane_blocked(
        (bx, by), forward, opponents, roll, p.kick_lane_half_width_m)

    # Passes into space or to a teammate: the open kick that gains most.
    directions = [forward + float(o) for o in np.linspace(-p.open_max_offset_rad, p.open_max_offset_rad,
                                                            int(p.open_directions))]
    candidates = [(d, v) for d in directions for v in (p.kick_speed_mps, 0.75 * p.kick_speed_mps,
                                                       0.5 * p.kick_speed_mps)]
    for tx, ty in teammates:
        distance = math.hypot(tx - bx, ty - by)
        if p.pass_min_m <= distance <= p.pass_max_m:
            candidates.append((math.atan2(ty - by, tx - bx), pass_speed(distance, p)))
    candidates = [(d, v) for d, v in candidates if reachable(d) and stays_in(d, _roll_m(v, p))]
    best_open: tuple[float, KickChoice] | None = None
    if candidates:
        scores = rate_kicks((bx, by), np.array(candidates), opponents, teammates, p)
        best = int(np.argmax(scores))
        if np.isfinite(scores[best]):
            best_open = (float(scores[best]), KickChoice(float(candidates[best][0]), float(candidates[best][1]), "open"))
    if forward_free:
        # The lane to the goal is free: kick there unless an open kick is clearly better (its rest point
        # ours, the forward one not); beyond the kick angle, turn to it first (None).
        forward_score = float(rate_kicks((bx, by), np.array([[forward, p.kick_speed_mps]]), opponents, teammates,
                                         p, -math.inf)[0])
        if best_open is not None and best_open[0] > forward_score + p.open_gain_m:
            return best_open[1]
        return KickChoice(forward, p.kick_speed_mps, "forward") if reachable(forward) else None
    if best_open is not None:
        return best_open[1]

    # A duel: an opponent at the ball. Dribbling would walk into it (a collision, likely a fall):
    # kick past it instead, the free lane whose rest point is least theirs.
    opp = np.asarray(opponents, dtype=float).reshape(-1, 2)
    if candidates and len(opp) and float(np.min(np.hypot(opp[:, 0] - bx, opp[:, 1] - by))) <= p.duel_m:
        scores = rate_kicks((bx, by), np.array(candidates), opponents, teammates, p, -math.inf,
                            -p.escape_max_back_m, p.escape_clearance_m)
        best = int(np.argmax(scores))
        if np.isfinite(scores[best]):
            return KickChoice(float(candidates[best][0]), float(candidates[best][1]), "escape")
    return None


def follow_point(
    me: tuple[float, float],
    ball: tuple[float, float],
    velocity: tuple[float, float],
    teammates: Sequence[tuple[float, float]],
    p: HeroParams | None = None,
) -> tuple[float, float] | None:
    """Where a field player that is not the Hero follows a rolling ball, or None (it keeps its slot).

    After a kick the Hero passes to the teammate nearest where the ball will
    stop (the vote scores that point), and the kicker, still the nearest to
    the ball, would turn away to its slot while the new Hero is yet far: a
    moment with nobody on the ball. So while the ball rolls faster than
    ``follow_min_speed_mps`` and this player is the team's nearest to it
    (``teammates``: the others, the Hero included), it walks after it, to
    ``follow_gap_m`` short of its rest point ``R`` along its path: ``R -
    follow_gap_m v / |v|``, or nowhere when it already stands nearer the
    rest point than that (it would walk into the Hero's way).
    """
    p = p or HeroParams()
    vx, vy = float(velocity[0]), float(velocity[1])
    speed = math.hypot(vx, vy)
    if speed < p.follow_min_speed_mps:
        return None
    if vx * (ball[0] - me[0]) + vy * (ball[1] - me[1]) <= 0.0:
        return None  # it comes toward this player: the vote decides who meets it
    d_me = math.hypot(me[0] - ball[0], me[1] - ball[1])
    if any(math.hypot(tx - ball[0], ty - ball[1]) < d_me for tx, ty in teammates):
        return None
    rx, ry = rest_point(ball, (vx, vy), p)
    if math.hypot(rx - me[0], ry - me[1]) <= p.follow_gap_m:
        return None
    return (rx - p.follow_gap_m * vx / speed, ry - p.follow_gap_m * vy / speed)


def around_ball(
    start: tuple[float, float], goal: tuple[float, float], ball: tuple[float, float], radius: float
) -> tuple[float, float]:
    """``goal``, or a waypoint beside the ball when the segment start -> goal passes within ``radius`` of it.

    The waypoint is ``ball + 1.2 radius n``, ``n`` the unit normal of the
    segment on the side where the segment passes (left on an exact hit). A
    goal or a start within ``radius`` of the ball is taken as is (someone
    has to go there; from inside, the straight way out is the shortest).
    """
    s, g, b = np.asarray(start, dtype=float), np.asarray(goal, dtype=float), np.asarray(ball, dtype=float)
    d = g - s
    length2 = float(d @ d)
    if length2 < 1e-12 or np.hypot(*(g - b)) < radius or np.hypot(*(s - b)) < radius:
        return goal
    t = min(max(float((b - s) @ d) / length2, 0.0), 1.0)
    off = s + t * d - b
    if np.hypot(*off) >= radius:
        return goal
    normal = np.array([-d[1], d[0]]) / math.sqrt(length2)
    if float(off @ normal) < 0.0:
        normal = -normal
    w = b + 1.2 * radius * normal
    return (float(w[0]), float(w[1]))


def _body(pose: Pose, x: float, y: float) -> tuple[float, float]:
    """(x, y) in the body frame of ``pose`` (forward, left)."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    dx, dy = x - pose.x, y - pose.y
    return c * dx + s * dy, -s * dx + c * dy


def _look_at(pose: Pose, x: float, y: float, tilt: float) -> tuple[float, float]:
    pan = wrap_angle(math.atan2(y - pose.y, x - pose.x) - pose.theta)
    return (max(-1.5, min(1.5, pan)), tilt)


def _close_in(pose: Pose, tx: float, ty: float, face: float, b: BehaviourParams, gain: float) -> tuple[float, float, float]:
    """An omnidirectional walk onto (tx, ty) at ``min(max_speed, gain * distance)``, turning to ``face``."""
    rx, ry = _body(pose, tx, ty)
    dist = math.hypot(rx, ry)
    speed = min(b.max_speed, gain * dist)
    vx, vy = (speed * rx / dist, speed * ry / dist) if dist > 1e-6 else (0.0, 0.0)
    omega = max(-b.max_turn, min(b.max_turn, b.turn_gain * wrap_angle(face - pose.theta)))
    return vx, vy, omega


def hero_action(
    agent: AgentId,
    cycle: int,
    field: FieldModel,
    pose: Pose,
    ball: tuple[float, float],
    ball_velocity: tuple[float, float],
    opponents: Sequence[tuple[float, float]],
    opponent_set_piece: bool,
    p: HeroParams | None = None,
    b: BehaviourParams | None = None,
    teammates: Sequence[tuple[float, float]] = (),
) -> Action:
    """The Hero's action this cycle (module docstring); ``ball`` and ``ball_velocity`` from the tracker.

    ``opponents`` / ``teammates``: the tracker's players, (x, y) team frame, this agent not among them.
    """
    p = p or HeroParams()
    b = b or BehaviourParams()
    gx = field.opponent_goal_x
    head = _look_at(pose, ball[0], ball[1], -0.6)
    if opponent_set_piece:
        aim = math.atan2(-ball[1], gx - ball[0])
        wx, wy = ball[0] - p.set_piece_distance_m * math.cos(aim), ball[1] - p.set_piece_distance_m * math.sin(aim)
        wx, wy = around_ball((pose.x, pose.y), (wx, wy), ball, p.set_piece_distance_m * 0.9)
        face = math.atan2(ball[1] - pose.y, ball[0] - pose.x)
        return Action(agent, cycle, walk=walk_to(pose, wx, wy, face, b), head=head)

    # The kick: the ball as it will be when the foot meets it.
    speed = math.hypot(*ball_velocity)
    at_foot = _rolled(ball, ball_velocity, p.kick_windup_s, p.ball_decay_per_s)
    rel_x, rel_y = _body(pose, *at_foot)
    in_window = p.kick_reach_min_m < rel_x < p.kick_reach_max_m and abs(rel_y) < p.kick_lateral_m
    if in_window and speed < p.kick_max_ball_speed_mps:
        kick = choose_kick(at_foot, field, opponents, teammates, pose.theta, p)
        if kick is not None:
            return Action(agent, cycle, kick=(kick.speed_mps, wrap_angle(kick.direction - pose.theta)),
                          walk=(0.0, 0.0, 0.0), head=head)

    # Where to meet the ball, and the line to play it along (to the goal when there is no kick).
    bx, by = intercept_point((pose.x, pose.y), ball, ball_velocity, b.max_speed, p)
    plan = choose_kick((bx, by), field, opponents, teammates, None, p)
    aim = plan.direction if plan is not None else math.atan2(-by, gx - bx)
    ux, uy = math.cos(aim), math.sin(aim)
    along = (pose.x - bx) * ux + (pose.y - by) * uy  # negative: behind the ball
    across = -(pose.x - bx) * uy + (pose.y - by) * ux
    heading_error = wrap_angle(aim - pose.theta)
    if plan is None and math.hypot(gx - bx, by) > p.shoot_range_m and along < -0.05 \
            and abs(across) < p.dribble_lateral_m and -along < p.dribble_reach_m \
            and abs(heading_error) < p.dribble_align_rad:
        # Dribble: walk through the ball along the aim, steering back onto the aim line.
        vy = max(-0.3, min(0.3, -2.0 * across))
        omega = max(-b.max_turn, min(b.max_turn, b.turn_gain * heading_error))
        c, s = math.cos(heading_error), math.sin(heading_error)
        return Action(agent, cycle, walk=(p.dribble_speed_mps * c, vy + p.dribble_speed_mps * s, omega), head=head)

    # Approach: beside the ball when in front of it, then diagonally behind it, then the approach point
    # (each waypoint lies in the next stage, so the walk always progresses).
    r = p.clear_radius_m
    side = 1.0 if across >= 0.0 else -1.0
    nx, ny = -uy * side, ux * side  # unit normal of the aim on the player's side
    if along > 0.05:
        wx, wy = bx + r * nx, by + r * ny
    elif along > -p.approach_behind_m and abs(across) > 0.1:
        k = r / math.sqrt(2.0)
        wx, wy = bx + k * (nx - ux), by + k * (ny - uy)
    else:
        wx, wy = bx - p.approach_behind_m * ux, by - p.approach_behind_m * uy
        if math.hypot(wx - pose.x, wy - pose.y) < 1.0:
            return Action(agent, cycle, walk=_close_in(pose, wx, wy, aim, b, p.approach_gain_per_s), head=head)
    return Action(agent, cycle, walk=walk_to(pose, wx, wy, aim, b), head=head)
