"""The Hero's behaviour: get behind the ball, then kick it (or dribble it) toward the opponent goal.

Frame: the agent's team frame (own goal at negative x, y to the left),
metres, seconds, radians; body frame = x forward, y left. The walk and kick
are the embedded server's effectors (:mod:`services.simulator.world`):
a kick needs the ball centre 0.12-0.30 m in front of the body centre and at
most 0.18 m to the side, may go up to 60 degrees off the body heading, gives
the ball at most 6 m/s (it then rolls ``v / k`` ~ 5.7 m, ``k`` = 1.05 /s)
and holds the kicker still for 0.6 s.

Where the ball will be (the intercept)
--------------------------------------
A rolling ball slows as ``dv/dt = -k v``, so from ``b`` with velocity ``v``
it is at ``b + v (1 - exp(-k t)) / k`` after ``t`` seconds. The Hero heads
for the point where it can first be when the ball is
(:func:`shared.ball_roll.meeting_points`, looking ``intercept_max_s``
ahead on a grid of ``intercept_step_s``): chasing a kicked ball it walks
to where the ball stops instead of trailing behind it, and a ball rolling
at it is met on its way.

Aim, approach, kick
-------------------
``aim`` is the direction from the (predicted) ball to the opponent goal's
centre, ``u`` its unit vector. The Hero kicks as soon as the ball, moved on
by its velocity over the kick's 0.2 s wind-up, lies in the kick window
(``kick_reach_*``, a little inside the server's for the pose error) and
``|aim - heading| < kick_max_angle_rad``: the kick direction relative to
the body makes up the rest, so the Hero does not have to square up to the
goal first. A ball rolling faster than ``kick_max_ball_speed_mps`` is not
kicked (the prediction is too uncertain); a ball the Hero pushes along
itself is, so it does not dribble into the opponents by accident.

Not in reach, it walks to the approach point ``ball - approach_behind_m u``
(the ball centre then sits in the middle of the kick window), via a point
beside the ball when it is in front of it and one diagonally behind it
(``clear_radius_m`` from the ball), so it never pushes the ball back
toward its own goal. The last stage closes at ``min(max_speed,
approach_gain_per_s * distance)``: the kick window is 0.16 m deep, so the
walk need not crawl onto a point.

Going round the ball, a robot can stand in the way: in a traced 60 s game
two Heroes of both sides, each in front of the ball for its own attack,
went round it on the same side toward each other's place and pushed
against each other for 36 s (contact avoidance lets neither close). So a
robot within ``pass_by_radius_m`` of the walk's first ``pass_by_radius_m``
ahead moves the waypoint ``pass_by_offset_m`` to the walker's right
(:func:`keep_right`): two robots meeting head-on both keep right, so they
pass each other whatever their frames, like traffic. A robot walking our
way faster than ``pass_by_max_along_mps`` is left out: in traced games the
Hero stepped aside for an opponent going for the same ball, 0.35-0.45 m
off, and so walked off the ball for up to 0.8 s.

Dribble instead of kicking when an opponent stands in the kick's lane
(within ``kick_lane_half_width_m`` of its first ``kick_lane_length_m``) and
the goal is farther than ``shoot_range_m``: walk through the ball along
the aim, steering back onto the aim line. In an opponent's set piece the
Hero waits ``set_piece_distance_m`` behind the ball.

The escape kick (a contested ball)
----------------------------------
Dribbling into an opponent who stands at the ball is a scrum: two Heroes
push the ball between them, neither gets it into a kick window facing a
free lane, and the ball crawls (in a traced 60 s game one Hero held the
ball 0.14 m from its feet against the other for 17 s while it moved 3 m).
So when an opponent is within ``press_radius_m`` of the ball
and the kick at the target is not on (its lane blocked, or the goal in
dribbling range), a Hero with the ball in its kick window kicks it past the
opponents instead (:func:`escape_direction`): the first of ``aim + d``, ``d``
in 0, +-``escape_step_rad``, ... up to +-``escape_max_rad`` (smallest turn
first, then the side of the field's centre line), whose first
``kick_lane_length_m`` are clear, that the body can kick (within
``kick_max_angle_rad`` of the heading), that goes forward (within
``escape_max_heading_rad`` of +x) and whose roll (``kick_speed / k``) stays
in the field or ends in the goal. The escape lane is narrower than the
aim's and widens with the distance: the ball passes an opponent whose feet
(0.10 m, plus the ball's 0.04 m radius) it misses, and one metre out the
opponent has had about 0.2 s to step 0.13 m into its way, to which the
kick's 4 degree direction noise adds 0.07 m (``escape_lane_base_m +
escape_lane_growth * along``). No such direction: it dribbles as before.

The pass
--------
A kick into the defence is a ball given away (in two traced 60 s games
half the kicks were collected by the other side), and dribbling is slow. A
Hero with the ball in its kick window therefore passes to a teammate when
one is open (:func:`pass_option`): the ball is played to the *receive
point* ``pass_lead_m`` in front of the teammate, on its line to the
opponent goal's centre, so the receiver meets it walking forward and is
behind it, lined up, when it gets there. The kick's speed ``k (d +
pass_overrun_m)`` (``d`` the distance, ``k`` the ball's speed decay) lets
the ball roll ``pass_overrun_m`` beyond the point if nothing stops it. A
teammate qualifies when the receive point is ``pass_min_m`` to
``pass_max_m`` away, within the body's kick angle, in the field, gains at
least the minimum ground toward the goal (``pass_min_gain_m``;
``pass_min_gain_pressed_m`` when an opponent presses, so a pressed Hero may
also pass square or back), the lane to it is clear (the escape kick's
widening lane) and every opponent is at least ``pass_open_margin_m``
farther from the receive point than the receiver. The best scores ``gain +
0.5 min(margin, 3 m)`` plus ``pass_shot_bonus_m`` when the receive point
lies within ``shoot_range_m`` of the goal.

The pass comes first when the Hero would otherwise dribble or kick the ball
past the opponents; a free long kick at the goal (beyond ``dribble_range_m``)
gives way to it only when an opponent is nearer than every teammate to where
that kick would stop. The vote, costing every teammate where it meets the
rolling ball, hands the Hero's role to the receiver as the ball leaves.
``pass_max_m = 0`` turns passing off.

A ball rolling at the Hero
--------------------------
A ball coming at the Hero (:func:`ball_coming`: faster than
``receive_min_ball_speed_mps``, its path passing within ``receive_lane_m``
of the Hero, ahead of it) reaches it sooner than the Hero could walk
anywhere, so the meeting point is where the Hero stands. The approach
above then had it stand still on its line waiting (the ball coming from
the opponent side), or step sideways out of the way to a point beside
the ball (the ball coming from behind, a pass or a clearance), in
traced games about half a second per such ball in which the Hero did not
go for it. With ``receive_lane_m`` > 0 (0, off, is the default: in 16
games it gained voting nothing measurable) it does instead:

* from the front (the Hero behind the meeting point for its aim) it walks
  at the ball, facing its aim: the foot meets the ball sooner, the ball
  bounces off it (restitution 0.3) and lies in front of the Hero;
* from behind, when the ball will roll well past it (its rest point
  ``ball + v / k`` lies more than ``clear_radius_m + approach_behind_m``
  beyond the Hero along the path), it heads for the approach
  point behind the rest point, ``clear_radius_m`` to its own side of the
  path: it makes room for the ball and is on its way to where the ball
  stops, behind it, when the ball has passed. A ball that stops short of
  that is gone round as any other.

Meeting the ball where the Hero stands. The approach's waypoints are
placed about the meeting point, ``clear_radius_m`` beside it or
``approach_behind_m`` behind it; when the ball rolls toward the Hero and
that point is within half a metre or so, those waypoints lie at 45-90
degrees from the ball, and the Hero steps aside or back while the ball
closes in (in the in-process scenarios of ``bench scenarios``, most of
the cycles without a Hero were this). With ``meet_radius_m`` > 0 (0.8 m
by default; 0 is the approach alone, as before session 15), a ball
faster than ``receive_min_ball_speed_mps`` rolling toward the Hero
(the Hero ahead of it along its velocity) whose meeting point lies within
``meet_radius_m`` of the Hero is met instead, from either side: the Hero
walks at the ball, facing its aim, and the ball stops against it. The
approach then takes over round a ball that lies still or nearly so.

The shot
--------
A full kick slows by ``k`` per metre rolled (``dv/dx = -k``): from 6 m/s it
crosses the line at ``6 - k d`` m/s, about 2.9 m/s from 3 m and 0.2 m/s
from 5.5 m, so a shot from far rolls into the goalie's hands. Between
``shoot_range_m`` and ``dribble_range_m`` from the goal the Hero therefore
dribbles on instead of kicking; within ``shoot_range_m`` it shoots at
:func:`shot_target`: of the goal mouth's centre and its two inner corners
(``shot_post_margin_m`` inside the posts), the point whose line from the
ball passes farthest from every opponent ahead of the ball -- the corner
away from the goalie.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from shared import ball_roll
from shared.field import FieldModel, wrap_angle
from shared.schemas import Action, AgentId, Pose
from services.coordinator.skeleton_behaviour import BehaviourParams, walk_to

__all__ = [
    "HeroParams", "intercept_point", "ball_coming", "lane_blocked", "escape_direction", "pass_option", "around_ball", "keep_right",
    "shot_target", "hero_action",
]


#: HeroParams fields that may be below zero
_MAY_BE_NEGATIVE = frozenset({"pass_min_gain_m", "pass_min_gain_pressed_m"})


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
    #: a kick with a foot: the ball lies this far beside the body axis, in front of the kicking foot (m;
    #: 0: the body's centre kicks, as in the embedded world; the T1's from its measured motion profile)
    kick_foot_offset_m: float = 0.0
    #: within this distance of the goal the Hero always shoots (at :func:`shot_target`)
    shoot_range_m: float = 4.0
    #: between shoot_range_m and this distance of the goal it dribbles on instead of kicking
    dribble_range_m: float = 8.5
    shot_post_margin_m: float = 0.3
    kick_lane_length_m: float = 3.0
    kick_lane_half_width_m: float = 0.5
    dribble_speed_mps: float = 0.6
    #: dribble only this well aligned with the aim (rad) and this near the aim line (m)
    dribble_align_rad: float = 0.3
    dribble_lateral_m: float = 0.12
    dribble_reach_m: float = 0.6
    #: the ball's speed decay k (1/s), as the tracker's model and the server
    ball_decay_per_s: float = ball_roll.BALL_DECAY_PER_S
    intercept_max_s: float = 4.0
    intercept_step_s: float = 0.05
    set_piece_distance_m: float = 2.0
    #: an opponent this near the ball presses the Hero: it kicks past the opponents rather than dribble
    press_radius_m: float = 1.2
    escape_step_rad: float = 0.3
    escape_max_rad: float = 1.2
    #: an escape kick goes at most this far off +x (the attack), rad
    escape_max_heading_rad: float = 1.3
    #: the escape lane's half width at the ball (m) and its growth per metre along it
    escape_lane_base_m: float = 0.16
    escape_lane_growth: float = 0.18
    #: the roll of an escape kick must stay this far inside the side and goal lines (m)
    escape_field_margin_m: float = 0.3
    #: a robot this near the walk's path ahead (m) makes the Hero keep right by pass_by_offset_m (0: off)
    pass_by_radius_m: float = 0.5
    pass_by_offset_m: float = 0.4
    #: a robot walking along the Hero's way faster than this (m/s) is not one to keep right of (10: every robot)
    pass_by_max_along_mps: float = 0.15
    #: the pass (module docstring): receive-point distance range (m; pass_max_m = 0: no passes)
    pass_min_m: float = 1.5
    pass_max_m: float = 5.0
    #: the receive point lies this far in front of the teammate, toward the opponent goal (m)
    pass_lead_m: float = 0.8
    #: the ball would roll this far beyond the receive point (m): it arrives at about k times this (m/s)
    pass_overrun_m: float = 0.5
    #: every opponent this much farther from the receive point than the receiver (m)
    pass_open_margin_m: float = 1.0
    #: the least ground gained toward the opponent goal (m), unpressed and pressed (may be negative)
    pass_min_gain_m: float = 1.5
    pass_min_gain_pressed_m: float = -1.0
    #: added to a pass's score when the receive point is within shoot_range_m of the goal (m)
    pass_shot_bonus_m: float = 2.0
    #: a ball faster than this (m/s) whose path passes within receive_lane_m of the Hero ahead of it is
    #: one coming at it (:func:`ball_coming`; module docstring, "A ball rolling at the Hero"; lane 0: off,
    #: the default: 0.5 m gained voting nothing measurable in 16 games, ``experiments/hero-60s-c74375e/``)
    receive_min_ball_speed_mps: float = 0.5
    receive_lane_m: float = 0.0
    #: a ball faster than receive_min_ball_speed_mps rolling toward the Hero, its intercept point within this
    #: of the Hero (m), is met: the Hero walks at the ball (0: off; module docstring, "A ball rolling at the Hero")
    meet_radius_m: float = 0.8

    def __post_init__(self) -> None:
        for name, v in vars(self).items():
            if not (math.isfinite(v) and (v >= 0.0 or name in _MAY_BE_NEGATIVE)):
                raise ValueError(f"HeroParams.{name} must be a finite number >= 0, got {v}")
        if not self.kick_reach_min_m < self.kick_reach_max_m:
            raise ValueError("HeroParams.kick_reach_min_m must be below kick_reach_max_m")
        if self.ball_decay_per_s <= 0.0:
            raise ValueError("HeroParams.ball_decay_per_s must be > 0")
        if self.intercept_step_s <= 0.0:
            raise ValueError("HeroParams.intercept_step_s must be > 0")
        if self.escape_step_rad <= 0.0:
            raise ValueError("HeroParams.escape_step_rad must be > 0")
        if self.pass_max_m and not self.pass_min_m < self.pass_max_m:
            raise ValueError("HeroParams.pass_min_m must be below pass_max_m (or pass_max_m = 0: no passes)")
        if not self.escape_max_heading_rad < math.pi / 2.0:
            raise ValueError("HeroParams.escape_max_heading_rad must be below pi/2 (an escape kick goes forward)")


def _rolled(ball: tuple[float, float], velocity: tuple[float, float], t: float, k: float) -> tuple[float, float]:
    """Where a ball rolling with ``velocity`` from ``ball`` is after ``t`` s (speed decay ``k``)."""
    x, y = ball_roll.rolled(np.asarray(ball), np.asarray(velocity), t, k)
    return (float(x), float(y))


def intercept_point(
    me: tuple[float, float], ball: tuple[float, float], velocity: tuple[float, float],
    walk_speed_mps: float, p: HeroParams | None = None,
) -> tuple[float, float]:
    """Where the ball will be when a player at ``me`` walking at ``walk_speed_mps`` gets there (module docstring)."""
    p = p or HeroParams()
    (x, y), = ball_roll.meeting_points(np.asarray([me]), np.asarray(ball), np.asarray(velocity), walk_speed_mps,
                                       p.ball_decay_per_s, p.intercept_max_s, p.intercept_step_s)
    return (float(x), float(y))


def ball_coming(
    me: tuple[float, float], ball: tuple[float, float], velocity: tuple[float, float], p: HeroParams | None = None,
) -> bool:
    """Whether the ball rolls at ``me`` (team frame, m, m/s): faster than ``p.receive_min_ball_speed_mps``,
    ``me`` ahead of it on its path and within ``p.receive_lane_m`` of that path (module docstring)."""
    p = p or HeroParams()
    speed = math.hypot(*velocity)
    if speed <= p.receive_min_ball_speed_mps:
        return False
    dx, dy = me[0] - ball[0], me[1] - ball[1]
    ahead = (dx * velocity[0] + dy * velocity[1]) / speed
    beside = abs(dx * velocity[1] - dy * velocity[0]) / speed
    return ahead > 0.0 and beside < p.receive_lane_m


def lane_blocked(
    ball: tuple[float, float], aim: float, opponents: Sequence[tuple[float, float]], length_m: float, half_width_m: float,
    growth_per_m: float = 0.0, behind_m: float = 0.0,
) -> bool:
    """An opponent within the lane of the first ``length_m`` of the ball's path along ``aim``.

    The lane's half width is ``half_width_m + growth_per_m * along`` at
    ``along`` metres down the path (a constant ``half_width_m`` by default);
    it starts ``behind_m`` behind the ball.
    """
    if len(opponents) == 0:
        return False
    rel = np.asarray(opponents, dtype=float).reshape(-1, 2) - np.asarray(ball)
    along = rel[:, 0] * math.cos(aim) + rel[:, 1] * math.sin(aim)
    across = -rel[:, 0] * math.sin(aim) + rel[:, 1] * math.cos(aim)
    half = half_width_m + growth_per_m * np.maximum(along, 0.0)
    return bool(np.any((along > -behind_m) & (along < length_m) & (np.abs(across) < half)))


def _stays_in_play(field: FieldModel, ball: tuple[float, float], direction: float, roll_m: float, margin: float) -> bool:
    """The ball rolled ``roll_m`` from ``ball`` along ``direction`` ends in the field (``margin`` in) or in the goal."""
    ex, ey = ball[0] + roll_m * math.cos(direction), ball[1] + roll_m * math.sin(direction)
    if abs(ey) > field.half_width - margin or ex < -field.half_length + margin:
        return False
    if ex <= field.half_length - margin:
        return True
    # Beyond the opponent goal line: in play only through the goal mouth (the kick goes forward, ex > ball x).
    if ball[0] >= field.half_length or ex <= ball[0]:
        return False
    t = (field.half_length - ball[0]) / (ex - ball[0])
    return abs(ball[1] + t * (ey - ball[1])) < field.goal_half_width


def escape_direction(
    field: FieldModel, ball: tuple[float, float], aim: float, heading: float,
    opponents: Sequence[tuple[float, float]], p: HeroParams | None = None,
) -> float | None:
    """The direction (team frame, rad) to kick a contested ball past the opponents, None if there is none.

    Module docstring, "The escape kick": ``aim`` is the direction at the
    target, ``heading`` the kicker's body heading (both team frame, rad,
    counter-clockwise from +x).
    """
    p = p or HeroParams()
    opp = np.asarray(opponents, dtype=float).reshape(-1, 2)
    roll_m = p.kick_speed_mps / p.ball_decay_per_s
    toward_centre = -1.0 if ball[1] > 0.0 else 1.0
    steps = int(p.escape_max_rad / p.escape_step_rad + 1e-9)
    offsets = [0.0]
    for i in range(1, steps + 1):
        offsets += [toward_centre * i * p.escape_step_rad, -toward_centre * i * p.escape_step_rad]
    for d in offsets:
        direction = wrap_angle(aim + d)
        if abs(direction) > p.escape_max_heading_rad or abs(wrap_angle(direction - heading)) >= p.kick_max_angle_rad:
            continue
        if not lane_blocked(ball, direction, opp, p.kick_lane_length_m, p.escape_lane_base_m,
                            p.escape_lane_growth, behind_m=0.05) \
                and _stays_in_play(field, ball, direction, roll_m, p.escape_field_margin_m):
            return direction
    return None


def pass_option(
    field: FieldModel, ball: tuple[float, float], heading: float, teammates: Sequence[tuple[float, float]],
    opponents: Sequence[tuple[float, float]], min_gain_m: float, p: HeroParams | None = None,
) -> tuple[float, float] | None:
    """The best pass from ``ball``: ``(speed m/s, direction rad, team frame)``, None when no teammate is open.

    Module docstring, "The pass". ``heading``: the kicker's body heading
    (team frame, rad); ``teammates`` and ``opponents``: positions (team
    frame, m), the own goalie left out by the caller; ``min_gain_m``: the
    least ground the receive point must gain toward the opponent goal.
    """
    p = p or HeroParams()
    if not p.pass_max_m or not teammates:
        return None
    opp = np.asarray(opponents, dtype=float).reshape(-1, 2)
    gx = field.opponent_goal_x
    best: tuple[float, float, float] | None = None  # (score, speed, direction)
    for tx, ty in teammates:
        to_goal = math.hypot(gx - tx, ty)
        if to_goal < 1e-6:
            continue
        rx, ry = tx + p.pass_lead_m * (gx - tx) / to_goal, ty - p.pass_lead_m * ty / to_goal
        if abs(ry) > field.half_width - p.escape_field_margin_m or abs(rx) > field.half_length - p.escape_field_margin_m:
            continue
        d = math.hypot(rx - ball[0], ry - ball[1])
        gain = rx - ball[0]
        speed = p.ball_decay_per_s * (d + p.pass_overrun_m)
        if not (p.pass_min_m <= d <= p.pass_max_m) or gain < min_gain_m or speed > p.kick_speed_mps:
            continue
        direction = math.atan2(ry - ball[1], rx - ball[0])
        if abs(wrap_angle(direction - heading)) >= p.kick_max_angle_rad:
            continue
        margin = math.inf
        if len(opp):
            margin = float(np.min(np.hypot(opp[:, 0] - rx, opp[:, 1] - ry))) - p.pass_lead_m
            if margin < p.pass_open_margin_m or lane_blocked(ball, direction, opp, d, p.escape_lane_base_m,
                                                              p.escape_lane_growth, behind_m=0.05):
                continue
        score = gain + 0.5 * min(margin, 3.0) + (p.pass_shot_bonus_m if math.hypot(gx - rx, ry) <= p.shoot_range_m else 0.0)
        if best is None or score > best[0]:
            best = (score, speed, direction)
    return None if best is None else (best[1], best[2])


def _kick_lost(
    ball: tuple[float, float], direction: float, roll_m: float, teammates: Sequence[tuple[float, float]],
    opponents: Sequence[tuple[float, float]],
) -> bool:
    """An opponent is nearer than every teammate to where a kick along ``direction`` from ``ball`` stops."""
    if not len(opponents):
        return False
    ex, ey = ball[0] + roll_m * math.cos(direction), ball[1] + roll_m * math.sin(direction)
    nearest_opp = min(math.hypot(x - ex, y - ey) for x, y in opponents)
    return all(math.hypot(x - ex, y - ey) > nearest_opp for x, y in teammates)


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


def keep_right(
    start: tuple[float, float], waypoint: tuple[float, float], robots: Sequence[tuple[float, float]],
    radius_m: float, offset_m: float, velocities: Sequence[tuple[float, float]] | None = None,
    max_along_mps: float = math.inf,
) -> tuple[float, float]:
    """``waypoint`` moved ``offset_m`` to the right of the way from ``start`` when a robot stands in the way.

    In the way: within ``radius_m`` of the segment's first ``radius_m``
    beyond ``start`` plus the robot's own ``radius_m`` (team frame, metres),
    ahead of ``start``, and -- with ``velocities`` (m/s, one per robot) --
    not walking along the way faster than ``max_along_mps``: a robot going
    our way (an opponent going for the same ball) moves out of it by
    itself, and stepping aside for it only turns the walk off the ball. The
    right is the right of the travel direction, so two walkers meeting
    head-on move to opposite sides and pass.
    """
    d = np.asarray(waypoint, dtype=float) - np.asarray(start, dtype=float)
    length = float(np.hypot(*d))
    if length < 1e-6 or not len(robots) or offset_m <= 0.0:
        return waypoint
    u = d / length
    rel = np.asarray(robots, dtype=float).reshape(-1, 2) - np.asarray(start, dtype=float)
    along = rel @ u
    across = rel[:, 0] * u[1] - rel[:, 1] * u[0]
    in_way = (along > 0.0) & (along < min(length, radius_m) + radius_m) & (np.abs(across) < radius_m)
    if velocities is not None and len(velocities) == len(rel):
        in_way &= np.asarray(velocities, dtype=float).reshape(-1, 2) @ u <= max_along_mps
    if not np.any(in_way):
        return waypoint
    right = np.array([u[1], -u[0]])
    return (float(waypoint[0] + offset_m * right[0]), float(waypoint[1] + offset_m * right[1]))


def shot_target(
    field: FieldModel, ball: tuple[float, float], opponents: Sequence[tuple[float, float]], margin_m: float = 0.3
) -> tuple[float, float]:
    """The point on the opponent goal line to shoot at from ``ball`` (module docstring, "The shot").

    Candidates in order: the centre, the left and the right inner corner
    (``margin_m`` inside the posts); each is scored by the smallest distance
    (m) of an opponent ahead of the ball to the line ball -> candidate (no
    opponent ahead: infinite); the best wins, ties to the earlier candidate.
    """
    gx = field.opponent_goal_x
    corner = max(field.goal_half_width - margin_m, 0.0)
    candidates = [(gx, 0.0), (gx, corner), (gx, -corner)]
    if not opponents:
        return candidates[0]
    rel = np.asarray(opponents, dtype=float).reshape(-1, 2) - np.asarray(ball, dtype=float)
    best, best_clear = candidates[0], -1.0
    for tx, ty in candidates:
        d = np.array([tx - ball[0], ty - ball[1]])
        length = float(np.hypot(*d))
        if length < 1e-9:
            return (tx, ty)
        u = d / length
        along = rel @ u
        across = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
        ahead = (along > 0.0) & (along < length + 0.5)
        clear = float(across[ahead].min()) if np.any(ahead) else math.inf
        if clear > best_clear:
            best, best_clear = (tx, ty), clear
    return best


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


def _pressed(ball: tuple[float, float], opponents: Sequence[tuple[float, float]], radius_m: float) -> bool:
    """An opponent within ``radius_m`` of ``ball``."""
    return any(math.hypot(x - ball[0], y - ball[1]) < radius_m for x, y in opponents)


def _target(
    field: FieldModel, ball: tuple[float, float], opponents: Sequence[tuple[float, float]], p: HeroParams
) -> tuple[float, float]:
    """Where the Hero plays the ball from ``ball``: the shot target within shoot range, else the goal's centre."""
    if math.hypot(field.opponent_goal_x - ball[0], ball[1]) <= p.shoot_range_m:
        return shot_target(field, ball, opponents, p.shot_post_margin_m)
    return (field.opponent_goal_x, 0.0)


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
    opponent_velocities: Sequence[tuple[float, float]] | None = None,
    teammate_velocities: Sequence[tuple[float, float]] | None = None,
) -> Action:
    """The Hero's action this cycle (module docstring); ``ball`` and ``ball_velocity`` from the tracker.

    ``teammates``: the field players it may pass to (team frame, m; the own goalie left out);
    ``opponent_velocities``, ``teammate_velocities``: theirs (m/s, the same order; None: unknown).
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
    target = _target(field, at_foot, opponents, p)
    aim_now = math.atan2(target[1] - at_foot[1], target[0] - at_foot[0])
    rel_x, rel_y = _body(pose, *at_foot)
    kick_dir = wrap_angle(aim_now - pose.theta)
    in_window = p.kick_reach_min_m < rel_x < p.kick_reach_max_m and abs(abs(rel_y) - p.kick_foot_offset_m) < p.kick_lateral_m
    foot = ("left" if rel_y >= 0.0 else "right") if p.kick_foot_offset_m > 0.0 else None
    to_goal = math.hypot(gx - at_foot[0], at_foot[1])
    blocked = to_goal > p.shoot_range_m and (to_goal < p.dribble_range_m or lane_blocked(
        at_foot, aim_now, opponents, p.kick_lane_length_m, p.kick_lane_half_width_m))
    kickable = in_window and speed < p.kick_max_ball_speed_mps
    pressed = kickable and _pressed(at_foot, opponents, p.press_radius_m)
    if kickable and abs(kick_dir) < p.kick_max_angle_rad and not blocked:
        # A shot, or a long kick at the goal: a pass beats the long one when the other side would collect it.
        if to_goal <= p.dribble_range_m or not _kick_lost(at_foot, aim_now, p.kick_speed_mps / p.ball_decay_per_s,
                                                         teammates, opponents):
            return Action(agent, cycle, kick=(p.kick_speed_mps, kick_dir), walk=(0.0, 0.0, 0.0), head=head,
                          kick_foot=foot)
    if kickable and (blocked or abs(kick_dir) < p.kick_max_angle_rad):
        pas = pass_option(field, at_foot, pose.theta, teammates, opponents,
                          p.pass_min_gain_pressed_m if pressed else p.pass_min_gain_m, p)
        if pas is not None:
            return Action(agent, cycle, kick=(pas[0], wrap_angle(pas[1] - pose.theta)), walk=(0.0, 0.0, 0.0),
                          head=head, kick_foot=foot)
        if not blocked:  # the long kick, after all: nobody to pass to
            return Action(agent, cycle, kick=(p.kick_speed_mps, kick_dir), walk=(0.0, 0.0, 0.0), head=head,
                          kick_foot=foot)
    if kickable and blocked and pressed:
        escape = escape_direction(field, at_foot, aim_now, pose.theta, opponents, p)
        if escape is not None:
            return Action(agent, cycle, kick=(p.kick_speed_mps, wrap_angle(escape - pose.theta)),
                          walk=(0.0, 0.0, 0.0), head=head, kick_foot=foot)

    # Where to meet the ball, and the line from there to the goal.
    bx, by = intercept_point((pose.x, pose.y), ball, ball_velocity, b.max_speed, p)
    tx, ty = _target(field, (bx, by), opponents, p)
    aim = math.atan2(ty - by, tx - bx)
    ux, uy = math.cos(aim), math.sin(aim)
    along = (pose.x - bx) * ux + (pose.y - by) * uy  # negative: behind the ball
    across = -(pose.x - bx) * uy + (pose.y - by) * ux
    heading_error = wrap_angle(aim - pose.theta)
    if blocked and along < -0.05 and abs(across) < p.dribble_lateral_m and -along < p.dribble_reach_m \
            and abs(heading_error) < p.dribble_align_rad:
        # Dribble: walk through the ball along the aim, steering back onto the aim line.
        vy = max(-0.3, min(0.3, -2.0 * across))
        omega = max(-b.max_turn, min(b.max_turn, b.turn_gain * heading_error))
        c, s = math.cos(heading_error), math.sin(heading_error)
        return Action(agent, cycle, walk=(p.dribble_speed_mps * c, vy + p.dribble_speed_mps * s, omega), head=head)

    # A ball rolling at the Hero (module docstring): meet it from the front, make room for it from behind.
    if ball_coming((pose.x, pose.y), ball, ball_velocity, p):
        if along <= 0.05:
            return Action(agent, cycle, walk=walk_to(pose, ball[0], ball[1], aim, b), head=head)
        rx, ry = _rolled(ball, ball_velocity, math.inf, p.ball_decay_per_s)
        dx, dy = ball_velocity[0] / speed, ball_velocity[1] / speed
        if (rx - pose.x) * dx + (ry - pose.y) * dy > p.clear_radius_m + p.approach_behind_m:
            tx, ty = _target(field, (rx, ry), opponents, p)
            aim_rest = math.atan2(ty - ry, tx - rx)
            side = 1.0 if dx * (pose.y - ball[1]) - dy * (pose.x - ball[0]) >= 0.0 else -1.0
            wx = rx - p.approach_behind_m * math.cos(aim_rest) - side * p.clear_radius_m * dy
            wy = ry - p.approach_behind_m * math.sin(aim_rest) + side * p.clear_radius_m * dx
            return Action(agent, cycle, walk=walk_to(pose, wx, wy, aim_rest, b), head=head)

    # The ball arrives where the Hero stands: meet it (module docstring).
    if p.meet_radius_m > 0.0 and speed > p.receive_min_ball_speed_mps \
            and (pose.x - ball[0]) * ball_velocity[0] + (pose.y - ball[1]) * ball_velocity[1] > 0.0 \
            and math.hypot(bx - pose.x, by - pose.y) < p.meet_radius_m:
        return Action(agent, cycle, walk=walk_to(pose, ball[0], ball[1], aim, b), head=head)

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
        # behind the ball, beside the aim line by the foot's offset on the player's side: the ball comes
        # to lie in front of the foot nearer the line
        f = p.kick_foot_offset_m * side
        wx, wy = bx - p.approach_behind_m * ux - f * uy, by - p.approach_behind_m * uy + f * ux
        if math.hypot(wx - pose.x, wy - pose.y) < 1.0:
            return Action(agent, cycle, walk=_close_in(pose, wx, wy, aim, b, p.approach_gain_per_s), head=head)
    velocities = None
    if opponent_velocities is not None and teammate_velocities is not None:
        velocities = list(opponent_velocities) + list(teammate_velocities)
    wx, wy = keep_right((pose.x, pose.y), (wx, wy), list(opponents) + list(teammates), p.pass_by_radius_m,
                        p.pass_by_offset_m, velocities, p.pass_by_max_along_mps)
    return Action(agent, cycle, walk=walk_to(pose, wx, wy, aim, b), head=head)
