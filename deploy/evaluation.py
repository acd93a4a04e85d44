"""Score the agents' estimates against the ground truth, for the game summary.

Inputs: the simulator's :class:`~shared.schemas.GroundTruth` (global frame,
one per cycle) and each agent's batched :class:`~shared.schemas.EstimateLog`
(its own team frame). The estimate of cycle k is compared with the truth of
cycle k, the state the percept of cycle k showed. Only PlayOn cycles count,
as in the league's evaluations: before kick-off agents are being beamed.

Figures (metres, degrees, m/s):

* ``localization``: ``rmse_m``, ``p95_m``, ``heading_rmse_deg`` over every
  agent and PlayOn cycle, ``lost_fraction`` (share of those with a
  position error above 0.5 m) and ``confident_wrong_fraction`` (share where
  the confidence was 0.5 or more but the pose off by more than 0.05 m or 1°);
* ``ball``: ``rmse_m`` while the agent sees the ball, ``rmse_unseen_m``
  while it does not (what the team channel buys), ``velocity_rmse_mps``;
* per side, :meth:`GameEvaluator.hero_summary`: ``single_hero_fraction``
  (share of PlayOn cycles where exactly one of the side's players acts as
  Hero, by :func:`acting_heroes`: measured from the truth, not
  self-declared) and ``mean_players_near_ball`` (the side's players within
  ``near_ball_m`` = 1 m of the ball, mean over PlayOn cycles);
* per side, :meth:`GameEvaluator.play_summary` (:class:`PlayTally`):
  ``kicks`` (a rise of the ball's speed by more than ``KICK_RISE_MPS`` from
  one PlayOn cycle to the next, credited to the side of the standing player
  nearest the ball the cycle before, :func:`kicker_side`), ``shots`` (kicks whose free roll
  reaches the opponent goal line, :func:`free_roll_shot`), ``on_target``
  (inside the goal mouth), ``attacking_third_fraction`` (PlayOn cycles with
  the ball beyond L/6 past the centre line toward the side's opponent goal)
  and ``mean_ball_advance_m`` (the ball's mean x toward that goal). Goals
  need shots and the ball in the attacking third: these say which a team
  lacked in a 0:0.

Who acts as Hero (:class:`HeroRule`; ground truth, global frame, the ball on
the ground plane). Only standing players (not fallen, not getting up) act;
one does when it

1. is *on the ball*: within ``contact_m`` (0.35 m) of it (dribbling,
   blocking, lining up a kick), or it was within ``contact_m`` in the last
   ``kick_hold_s`` (0.7 s, longer than the 0.6 s kick motion) and stands
   still (speed <= ``min_speed_mps``): it is kicking. Such a kicker whose
   ball has left it (beyond ``contact_m``) counts only when no other player
   acts (``kicker_yields``): the kick motion holds it still, so it is the
   Hero until a teammate goes for the ball, and never a second one at it;
2. is the side's standing player nearest the ball and within ``doorstep_m``
   (0.6 m): lining up behind it, going round it;
3. *closes on* the ball within ``approach_m`` (2 m): faster than
   ``min_speed_mps`` (0.15 m/s) with its velocity pointing at the ball, at
   the approach point ``approach_point_m`` (0.3 m) behind it on the line
   from the opponent goal's centre, at where the ball will stop
   (``ball + v / k``, ``k = ball_decay_per_s`` = 1.05 /s, the server's), or
   at where it meets the rolling ball (``b(t) = ball + v (1 - exp(-k t)) /
   k`` at the earliest ``t`` with ``|b(t) - player| <= walk_speed_mps t``,
   0.7 m/s, :func:`shared.ball_roll.meeting_points`: a player cutting off a
   ball that rolls past it walks neither at the ball nor at its rest point)
   -- ``cos > min_cos`` = 0.7, ~45 degrees;
4. is the side's standing player nearest the ball, within ``chase_m`` (6 m,
   a full kick's roll) and closing on it as in 3: the chase after a kick.
   When the nearest player is not closing, one other chaser counts instead:

   a. the *first to the ball*, the standing player with the earliest
      meeting time (as in 3; :func:`first_to_meet`, ties to the one nearest
      its meeting point), if it closes on the ball and is within
      ``chase_m`` (``first_to_ball``): a kicked ball rolls away from the
      nearest player, often the kicker, toward a teammate down its path,
      and that teammate walking to where it will meet the ball is the one
      going for it, however far it is from where the ball is now;
   b. else the nearest one that closes, if it is at most ``chase_slack_m``
      (1 m) farther: the vote may rightly send a player from behind the
      ball rather than one just in front of it, which must walk round the
      ball and turn (about a second, or 0.7 m of walking), and a chaser 1
      cm farther than a teammate walking sideways is still the one going
      for the ball.

   ``single_hero_fraction_nearest_chase`` scores the same cycles without
   4a and with the kicker always counted (the rule of sessions 5-7),
   ``single_hero_fraction_strict`` also without 4b (only the nearest
   counts, the rule of sessions 1-4).

A formation player keeps at least 2.5 m from the ball (the coordinator's
slots, :mod:`services.coordinator.formation`), so it is none of these unless
it really goes for the ball; two players closing on it from within 2 m are
two Heroes, whoever is nearer.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from shared import ball_roll
from shared.field import SIMSPARK_FIELD, FieldModel
from shared.schemas import EstimateLog, GroundTruth, SchemaError, TeamAgreement

#: the server's cycle (s)
CYCLE_S = 0.02
#: cycles of truth kept for late estimate batches
TRUTH_WINDOW_CYCLES = 1500
#: the longest step (m) a robot walks in one 20 ms cycle; a longer one is a beam or a placement
MAX_WALK_STEP_M = 0.1
LOST_ERROR_M = 0.5
#: the localizer's confidence at which it vouches for its pose within 0.05 m and 1 degree
CONFIDENT = 0.5


def _rms(values: list[float]) -> float | None:
    return round(float(math.sqrt(np.mean(np.square(values)))), 4) if values else None


def _pct(values: list[float], q: float) -> float | None:
    """The q-th percentile of |values| (RMSEs hide whether a few outliers or everything is off)."""
    return round(float(np.percentile(np.abs(values), q)), 4) if values else None


@dataclass(frozen=True)
class HeroRule:
    """Who acts as Hero from the truth (module docstring): metres, m/s, seconds, cosine."""

    approach_m: float = 2.0
    chase_m: float = 6.0
    doorstep_m: float = 0.6
    approach_point_m: float = 0.3
    min_speed_mps: float = 0.15
    min_cos: float = 0.7
    contact_m: float = 0.35
    kick_hold_s: float = 0.7
    ball_decay_per_s: float = ball_roll.BALL_DECAY_PER_S
    near_ball_m: float = 1.0
    #: the walking speed (the server's top speed) at which a player meets a rolling ball
    walk_speed_mps: float = 0.7
    intercept_max_s: float = 4.0
    intercept_step_s: float = 0.05
    #: rule 4 also takes the nearest *closing* player when it is at most this much farther than the
    #: nearest one (0: only the nearest counts, the rule of sessions 1-4)
    chase_slack_m: float = 1.0
    #: rule 4a: when the nearest player is not closing, the first to the ball counts if it closes
    first_to_ball: bool = True
    #: rule 1: a kicker held still by its kick, its ball gone, counts only when no other player acts
    kicker_yields: bool = True

    @classmethod
    def for_profile(cls, profile, **overrides) -> "HeroRule":
        """The rule for robots with this measured motion profile (:class:`shared.motion_profile.MotionProfile`):
        they meet a ball at their own top speed, a kicker stands still through its kick, and a kicker
        with a foot stands as far from the ball as its kick spot."""
        base = cls(**overrides)
        out = {"walk_speed_mps": profile.forward_mps}
        if profile.kick_duration_s is not None:
            out["kick_hold_s"] = max(base.kick_hold_s, profile.kick_duration_s)
        if profile.kick_spot_m is not None:
            out["contact_m"] = max(base.contact_m, math.hypot(*profile.kick_spot_m) + 0.05)
        return dataclasses.replace(base, **{k: v for k, v in out.items() if k not in overrides})

    def __post_init__(self) -> None:
        for name in ("approach_m", "chase_m", "doorstep_m", "approach_point_m", "min_speed_mps", "contact_m",
                     "kick_hold_s", "ball_decay_per_s", "near_ball_m", "walk_speed_mps", "intercept_max_s",
                     "chase_slack_m", "intercept_step_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if not -1.0 <= self.min_cos <= 1.0:
            raise ValueError(f"min_cos must be in [-1, 1], got {self.min_cos}")
        if self.walk_speed_mps <= 0.0 or self.ball_decay_per_s <= 0.0 or self.intercept_step_s <= 0.0:
            raise ValueError("walk_speed_mps, ball_decay_per_s and intercept_step_s must be > 0")
        for name in ("first_to_ball", "kicker_yields"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")


def _side_arrays(truth: GroundTruth, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """unums, positions (n, 2), velocities (n, 2) and fallen flags of ``side``'s players."""
    mine = [a for a in truth.agents if a.side == side]
    unums = np.array([a.unum for a in mine], dtype=int)
    xy = np.array([(a.x, a.y) for a in mine], dtype=float).reshape(-1, 2)
    v = np.array([(a.vx, a.vy) for a in mine], dtype=float).reshape(-1, 2)
    fallen = np.array([a.fallen for a in mine], dtype=bool)
    return unums, xy, v, fallen


def meeting_times(xy: np.ndarray, ball: np.ndarray, ball_v: np.ndarray, rule: HeroRule = HeroRule()) -> np.ndarray:
    """(n,): when each player at ``xy`` (n, 2), walking at ``rule.walk_speed_mps``, meets the rolling ball (s).

    :func:`shared.ball_roll.meeting_times` with the rule's walk, decay and
    look-ahead; ``intercept_max_s`` when it does not meet it that soon.
    """
    return ball_roll.meeting_times(xy, ball, ball_v, rule.walk_speed_mps, rule.ball_decay_per_s,
                                   rule.intercept_max_s, rule.intercept_step_s)


def meeting_points(xy: np.ndarray, ball: np.ndarray, ball_v: np.ndarray, rule: HeroRule = HeroRule()) -> np.ndarray:
    """(n, 2): where each player at ``xy`` (n, 2), walking at ``rule.walk_speed_mps``, meets the rolling ball.

    The ball slows as ``dv/dt = -k v``: after ``t`` s it is at ``ball + v (1 -
    exp(-k t)) / k``; ``t`` is :func:`meeting_times`. A ball lying still
    meets everyone where it lies.
    """
    return ball_roll.rolled(ball, ball_v, meeting_times(xy, ball, ball_v, rule), rule.ball_decay_per_s)


def first_to_meet(xy: np.ndarray, t_meet: np.ndarray, met: np.ndarray, eligible: np.ndarray) -> int:
    """The index of the eligible player with the earliest meeting time ``t_meet`` (n,), s.

    Ties, above all the players who cannot meet the ball within the
    look-ahead (all at ``intercept_max_s``), go to the one nearest its
    meeting point ``met`` (n, 2), then to the first in order.
    """
    idx = np.flatnonzero(eligible)
    gap = np.hypot(*(met[idx] - xy[idx]).T)
    return int(idx[np.lexsort((gap, t_meet[idx]))[0]])


def _closing(xy: np.ndarray, v: np.ndarray, target: np.ndarray, rule: HeroRule) -> np.ndarray:
    """Per player: walking faster than ``min_speed_mps`` with the velocity within ``acos(min_cos)`` of ``target``."""
    to = target - xy
    dist = np.hypot(to[:, 0], to[:, 1])
    speed = np.hypot(v[:, 0], v[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.nan_to_num(np.einsum("ij,ij->i", v, to) / (speed * dist))
    return (speed > rule.min_speed_mps) & (cos > rule.min_cos)


def closing_on_ball(xy: np.ndarray, v: np.ndarray, ball: np.ndarray, ball_v: np.ndarray, side: str,
                    rule: HeroRule = HeroRule(), met: np.ndarray | None = None) -> np.ndarray:
    """(n,) bool: which players at ``xy`` (n, 2), walking at ``v`` (n, 2), close on the ball (rule 3's test).

    Global frame, metres and m/s: faster than ``min_speed_mps`` and heading
    within ``acos(min_cos)`` of the ball, of the approach point
    ``approach_point_m`` behind it on the line from ``side``'s opponent goal
    (left attacks +x), of where it will stop, or of where each player meets
    it (``met`` (n, 2), :func:`meeting_points` when not given).
    """
    goal = np.array([1.0 if side == "left" else -1.0, 0.0]) * 1e3  # far along the attack: the direction only
    u = (goal - ball) / np.hypot(*(goal - ball))
    rest = ball + ball_v / rule.ball_decay_per_s
    if met is None:
        met = meeting_points(xy, ball, ball_v, rule)
    return (_closing(xy, v, ball, rule) | _closing(xy, v, ball - rule.approach_point_m * u, rule)
            | _closing(xy, v, rest, rule) | _closing(xy, v, met, rule))


def acting_heroes(
    truth: GroundTruth, side: str, rule: HeroRule = HeroRule(), recent_touch: frozenset[int] = frozenset()
) -> list[int]:
    """The unums of ``side``'s players that act as Hero in ``truth`` (module docstring), ascending.

    ``recent_touch``: the side's players that were within ``contact_m`` of
    the ball in the last ``kick_hold_s`` (:class:`GameEvaluator` keeps them);
    empty for a single snapshot.
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    unums, xy, v, fallen = _side_arrays(truth, side)
    if not len(unums):
        return []
    ball = np.array(truth.ball[:2], dtype=float)
    dist = np.hypot(ball[0] - xy[:, 0], ball[1] - xy[:, 1])
    speed = np.hypot(v[:, 0], v[:, 1])
    ball_v = np.array(truth.ball_velocity[:2], dtype=float)
    t_meet = meeting_times(xy, ball, ball_v, rule)
    met = ball_roll.rolled(ball, ball_v, t_meet, rule.ball_decay_per_s)
    closing = closing_on_ball(xy, v, ball, ball_v, side, rule, met)
    standing = ~fallen
    touched = np.isin(unums, list(recent_touch))
    kicking = standing & touched & (speed <= rule.min_speed_mps) & (dist > rule.contact_m)
    acting = standing & ((dist <= rule.contact_m) | (closing & (dist <= rule.approach_m)))
    if not rule.kicker_yields:
        acting |= kicking
    if np.any(standing):
        nearest = np.flatnonzero(standing)[int(np.argmin(np.where(standing, dist, np.inf)[standing]))]
        first = first_to_meet(xy, t_meet, met, standing)
        if dist[nearest] <= rule.doorstep_m or (closing[nearest] and dist[nearest] <= rule.chase_m):
            acting[nearest] = True
        elif rule.first_to_ball and closing[first] and dist[first] <= rule.chase_m:
            acting[first] = True
        elif rule.chase_slack_m > 0.0:
            reach = min(rule.chase_m, dist[nearest] + rule.chase_slack_m)
            chasers = np.flatnonzero(standing & closing & (dist <= reach))
            if len(chasers):
                acting[chasers[int(np.argmin(dist[chasers]))]] = True
    if rule.kicker_yields and not np.any(acting):
        acting = kicking
    return sorted(int(u) for u in unums[acting])


def hero_cycle_reason(
    truth: GroundTruth, side: str, rule: HeroRule = HeroRule(), recent_touch: frozenset[int] = frozenset()
) -> str:
    """Why a cycle has the number of acting Heroes it has (a diagnostic, not a figure).

    ``"single"``; with no Hero, by the side's standing player nearest the
    ball: ``"none:fallen"`` (a fallen player is nearer and within
    ``approach_m``), ``"none:far"`` (beyond ``chase_m``), ``"none:still"``
    (nearer, standing still), ``"none:not_facing"`` (nearer, walking
    elsewhere); with several: ``"multi:contact"`` (two or more within
    ``contact_m``), ``"multi:2"``, ``"multi:3+"``.
    """
    heroes = acting_heroes(truth, side, rule, recent_touch)
    unums, xy, v, fallen = _side_arrays(truth, side)
    dist = np.hypot(xy[:, 0] - truth.ball[0], xy[:, 1] - truth.ball[1])
    if len(heroes) == 1:
        return "single"
    if len(heroes) > 1:
        if np.count_nonzero(~fallen & (dist <= rule.contact_m)) >= 2:
            return "multi:contact"
        return "multi:2" if len(heroes) == 2 else "multi:3+"
    standing = np.flatnonzero(~fallen)
    if not len(standing) or (np.any(fallen) and dist[fallen].min() <= min(rule.approach_m, dist[standing].min())):
        return "none:fallen"
    i = standing[int(np.argmin(dist[standing]))]
    if dist[i] > rule.chase_m:
        return "none:far"
    return "none:still" if float(np.hypot(*v[i])) <= rule.min_speed_mps else "none:not_facing"


def players_near_ball(truth: GroundTruth, side: str, radius_m: float = HeroRule.near_ball_m) -> int:
    """How many of ``side``'s players stand within ``radius_m`` of the ball (ground plane)."""
    _, xy, _, _ = _side_arrays(truth, side)
    bx, by = truth.ball[0], truth.ball[1]
    return int(np.count_nonzero(np.hypot(xy[:, 0] - bx, xy[:, 1] - by) <= radius_m))


#: a rise of the ball's speed above this from one cycle to the next (m/s) is a kick
KICK_RISE_MPS = 1.0
#: a kick's nearest players of both sides this close in distance to the ball (m) are a tie (:func:`kicker_side`)
KICK_TIE_M = 0.1


def kicker_side(left_distance_m: float, right_distance_m: float, ball_vx_mps: float) -> str:
    """The side that kicked: the one whose standing player was nearer the ball the cycle before.

    Global frame (left attacks +x). Two players at the ball within
    ``KICK_TIE_M`` of each other are a tie, which the kick's direction
    breaks: a ball sent toward +x is the left side's (in a traced game a
    shot at the post was credited to the defender 2 cm farther away, and so
    counted as no shot).
    """
    if abs(left_distance_m - right_distance_m) < KICK_TIE_M:
        return "left" if ball_vx_mps > 0.0 else "right"
    return "left" if left_distance_m < right_distance_m else "right"


def free_roll_shot(ball: tuple[float, float], velocity: tuple[float, float], goal_x: float,
                   goal_half_width: float, decay_per_s: float = ball_roll.BALL_DECAY_PER_S) -> tuple[bool, bool]:
    """(a shot, on target): the ball rolling freely from ``ball`` at ``velocity`` gets to the line ``x = goal_x``.

    Metres and m/s, one frame for all. The free roll covers ``v (1 -
    exp(-k t)) / k``, at most ``v / k``: it reaches the line at ``t_line``
    (at the kick's own speed) only when ``t_line <= 1 / k``. On target: it
    crosses the line with ``|y| < goal_half_width``. Nobody in the way is
    assumed: a shot is the kick's intent, not its outcome.
    """
    vx, vy = velocity
    if vx == 0.0 or (goal_x - ball[0]) / vx < 0.0:
        return False, False
    t_line = (goal_x - ball[0]) / vx
    if t_line > 1.0 / decay_per_s:
        return False, False
    return True, abs(ball[1] + vy * t_line) < goal_half_width


class PlayTally:
    """Per side, over the PlayOn cycles: kicks, shots, shots on target, and where the ball was (module docstring)."""

    def __init__(self, field: FieldModel = SIMSPARK_FIELD) -> None:
        self.field = field
        self.cycles = 0
        self.kicks = {"left": 0, "right": 0}
        self.shots = {"left": 0, "right": 0}
        self.on_target = {"left": 0, "right": 0}
        self._third_cycles = {"left": 0, "right": 0}
        self._advance_sum = {"left": 0.0, "right": 0.0}
        self._previous: GroundTruth | None = None

    def on_cycle(self, truth: GroundTruth) -> None:
        """One PlayOn cycle's truth (global frame: left attacks +x), each cycle once."""
        bx, by = truth.ball[0], truth.ball[1]
        self.cycles += 1
        for side, sign in (("left", 1.0), ("right", -1.0)):
            advance = sign * bx
            self._advance_sum[side] += advance
            self._third_cycles[side] += int(advance > self.field.half_length / 3.0)
        before, self._previous = self._previous, truth
        if before is None or truth.cycle != before.cycle + 1:
            return  # a gap (another play mode between): no kick across it
        speed = math.hypot(truth.ball_velocity[0], truth.ball_velocity[1])
        if speed - math.hypot(before.ball_velocity[0], before.ball_velocity[1]) <= KICK_RISE_MPS:
            return
        nearest = {}
        for a in before.agents:
            if not a.fallen:
                d = math.hypot(a.x - before.ball[0], a.y - before.ball[1])
                nearest[a.side] = min(nearest.get(a.side, math.inf), d)
        if not nearest:
            return
        side = kicker_side(nearest.get("left", math.inf), nearest.get("right", math.inf), truth.ball_velocity[0])
        self.kicks[side] += 1
        goal_x = self.field.half_length if side == "left" else -self.field.half_length
        shot, on_target = free_roll_shot((bx, by), truth.ball_velocity[:2], goal_x, self.field.goal_half_width)
        self.shots[side] += int(shot)
        self.on_target[side] += int(on_target)

    def summary(self, side: str) -> dict:
        n = self.cycles
        return {
            "kicks": self.kicks[side],
            "shots": self.shots[side],
            "on_target": self.on_target[side],
            "attacking_third_fraction": round(self._third_cycles[side] / n, 5) if n else None,
            "mean_ball_advance_m": round(self._advance_sum[side] / n, 3) if n else None,
        }


class GameEvaluator:
    def __init__(self, hero_rule: HeroRule = HeroRule(), estimate_modes: frozenset[str] | None = frozenset({"PlayOn"}),
                 field: FieldModel = SIMSPARK_FIELD) -> None:
        self._truth: OrderedDict[int, GroundTruth] = OrderedDict()
        #: kicks, shots and territory per side (the game's field: its goal mouth and thirds)
        self.play = PlayTally(field)
        self.hero_rule = hero_rule
        #: the play modes whose cycles score the estimates (None: every cycle, e.g. on a server
        #: someone else referees, which may never leave BeforeKickOff)
        self.estimate_modes = estimate_modes
        #: per side: PlayOn cycles, cycles with exactly one acting Hero, summed players near the ball
        self.hero_cycles = {"left": 0, "right": 0}
        self.single_hero_cycles = {"left": 0, "right": 0}
        #: the same under the rule's variants (module docstring): "strict" (only the nearest chases) and
        #: "nearest_chase" (no first to the ball); a variant that is the rule itself is not scored again
        self._variant_rules = {
            "strict": dataclasses.replace(hero_rule, chase_slack_m=0.0, first_to_ball=False, kicker_yields=False),
            "nearest_chase": dataclasses.replace(hero_rule, first_to_ball=False, kicker_yields=False),
        }
        self.single_hero_cycles_variant = {name: {"left": 0, "right": 0} for name in self._variant_rules}
        self.no_hero_cycles = {"left": 0, "right": 0}
        self.near_ball_sum = {"left": 0, "right": 0}
        #: per side: unum -> the last PlayOn cycle it was within ``contact_m`` of the ball (standing)
        self._last_touch: dict[str, dict[int, int]] = {"left": {}, "right": {}}
        #: per side: the acting Heroes and the :func:`hero_cycle_reason` of the latest PlayOn cycle
        self.last_heroes: dict[str, tuple[list[int], str]] = {}
        #: per side: PlayOn cycles by :func:`hero_cycle_reason`
        self.hero_reasons: dict[str, Counter[str]] = {"left": Counter(), "right": Counter()}
        self.pose_err: list[float] = []
        #: per agent "<team>/<unum>": (position errors m, heading errors deg, seen-ball errors m)
        self._per_agent: dict[str, tuple[list[float], list[float], list[float]]] = {}
        #: poses the localizer vouched for (confidence >= 0.5 means within 0.05 m and 1 deg) that were not
        self.confident_wrong = 0
        self.heading_err_deg: list[float] = []
        self.ball_err_seen: list[float] = []
        self.ball_err_unseen: list[float] = []
        self.ball_vel_err: list[float] = []
        self.unmatched_rows = 0
        #: pose rows of a robot the truth says is lying (not scored)
        self.fallen_pose_rows = 0
        #: per side: unum -> (x, y, fallen) in the previous truth cycle; and the motion counts
        self._motion_last: dict[str, dict[int, tuple[float, float, bool]]] = {"left": {}, "right": {}}
        self._motion = {side: {"falls": 0, "fallen_samples": 0, "samples": 0, "walked_m": 0.0} for side in ("left", "right")}

    def _on_motion(self, truth: GroundTruth) -> None:
        """Falls (standing -> lying in the truth), lying samples and the distance walked, per side.
        A step longer than ``MAX_WALK_STEP_M`` in one cycle is a beam or a placement, not walked."""
        for a in truth.agents:
            if a.side not in self._motion:
                continue
            m = self._motion[a.side]
            last = self._motion_last[a.side].get(a.unum)
            m["samples"] += 1
            m["fallen_samples"] += int(a.fallen)
            if last is not None:
                if a.fallen and not last[2]:
                    m["falls"] += 1
                step = math.hypot(a.x - last[0], a.y - last[1])
                if step <= MAX_WALK_STEP_M and not a.fallen:
                    m["walked_m"] += step
            self._motion_last[a.side][a.unum] = (a.x, a.y, a.fallen)

    def motion_summary(self, side: str, cycle_s: float = 0.02) -> dict:
        """``falls``, ``fallen_fraction`` (of player samples), ``falls_per_player_minute``, ``walked_m``
        (all players), from the server's truth."""
        m = self._motion[side]
        minutes = m["samples"] * cycle_s / 60.0
        return {
            "falls": m["falls"],
            "fallen_fraction": round(m["fallen_samples"] / m["samples"], 4) if m["samples"] else None,
            "falls_per_player_minute": round(m["falls"] / minutes, 3) if minutes > 0 else None,
            "walked_m": round(m["walked_m"], 2),
        }

    def on_truth(self, truth: GroundTruth) -> None:
        if truth.cycle not in self._truth:
            self._on_motion(truth)
        if truth.play_mode == "PlayOn" and truth.cycle not in self._truth:
            for side in ("left", "right"):
                if not any(a.side == side for a in truth.agents):
                    continue
                self.hero_cycles[side] += 1
                recent = self._recent_touch(truth, side)
                heroes = acting_heroes(truth, side, self.hero_rule, recent)
                reason = hero_cycle_reason(truth, side, self.hero_rule, recent)
                self.last_heroes[side] = (heroes, reason)
                self.single_hero_cycles[side] += int(len(heroes) == 1)
                for name, variant in self._variant_rules.items():
                    same = heroes if variant == self.hero_rule else acting_heroes(truth, side, variant, recent)
                    self.single_hero_cycles_variant[name][side] += int(len(same) == 1)
                self.no_hero_cycles[side] += int(not heroes)
                self.near_ball_sum[side] += players_near_ball(truth, side, self.hero_rule.near_ball_m)
                self.hero_reasons[side][reason] += 1
            self.play.on_cycle(truth)
        self._truth[truth.cycle] = truth
        while len(self._truth) > TRUTH_WINDOW_CYCLES:
            self._truth.popitem(last=False)

    def _recent_touch(self, truth: GroundTruth, side: str) -> frozenset[int]:
        """``side``'s players within ``contact_m`` of the ball in the last ``kick_hold_s`` (this cycle included)."""
        rule = self.hero_rule
        last = self._last_touch[side]
        bx, by = truth.ball[0], truth.ball[1]
        for a in truth.agents:
            if a.side == side and not a.fallen and math.hypot(a.x - bx, a.y - by) <= rule.contact_m:
                last[a.unum] = truth.cycle
        hold_cycles = rule.kick_hold_s / CYCLE_S
        return frozenset(u for u, c in last.items() if 0 <= truth.cycle - c <= hold_cycles)

    def on_log(self, log: EstimateLog) -> None:
        agent = log.agent
        sign = 1.0 if agent.side == "left" else -1.0
        for cycle, row in zip(log.cycles, log.values):
            truth = self._truth.get(cycle)
            if truth is None:
                self.unmatched_rows += 1
                continue
            if self.estimate_modes is not None and truth.play_mode not in self.estimate_modes:
                continue
            if log.what == "pose":
                me = next((a for a in truth.agents if a.side == agent.side and a.unum == agent.unum), None)
                if me is None or len(row) < 3:
                    continue
                if me.fallen:
                    # a lying torso's heading is no heading, and the localizer waits for it to stand
                    self.fallen_pose_rows += 1
                    continue
                tx, ty = sign * me.x, sign * me.y
                ttheta = me.theta if sign > 0 else me.theta + math.pi
                err = math.hypot(row[0] - tx, row[1] - ty)
                self.pose_err.append(err)
                dtheta = (row[2] - ttheta + math.pi) % (2 * math.pi) - math.pi
                self.heading_err_deg.append(math.degrees(dtheta))
                mine = self._per_agent.setdefault(f"{agent.team}/{agent.unum}", ([], [], []))
                mine[0].append(err)
                mine[1].append(math.degrees(dtheta))
                if len(row) >= 4 and row[3] >= CONFIDENT and (err > 0.05 or abs(math.degrees(dtheta)) > 1.0):
                    self.confident_wrong += 1
            elif log.what == "ball" and len(row) >= 5:
                bx, by = sign * truth.ball[0], sign * truth.ball[1]
                bvx, bvy = sign * truth.ball_velocity[0], sign * truth.ball_velocity[1]
                err = math.hypot(row[0] - bx, row[1] - by)
                (self.ball_err_seen if row[4] > 0.5 else self.ball_err_unseen).append(err)
                if row[4] > 0.5:
                    self._per_agent.setdefault(f"{agent.team}/{agent.unum}", ([], [], []))[2].append(err)
                self.ball_vel_err.append(math.hypot(row[2] - bvx, row[3] - bvy))

    def hero_summary(self, side: str) -> dict:
        """``side``'s ground-truth Hero figures (None without a PlayOn cycle)."""
        n = self.hero_cycles[side]
        return {
            "single_hero_fraction": round(self.single_hero_cycles[side] / n, 5) if n else None,
            # rule 4 without 4a and 4b (only the nearest player chases): the figure of sessions 1-4
            "single_hero_fraction_strict": round(self.single_hero_cycles_variant["strict"][side] / n, 5)
            if n else None,
            # rule 4 without 4a (the first to the ball): the figure of sessions 5-7
            "single_hero_fraction_nearest_chase": round(self.single_hero_cycles_variant["nearest_chase"][side] / n, 5)
            if n else None,
            # the rest of the cycles: nobody on the ball, or several
            "no_hero_fraction": round(self.no_hero_cycles[side] / n, 5) if n else None,
            "multi_hero_fraction": round((n - self.single_hero_cycles[side] - self.no_hero_cycles[side]) / n, 5)
            if n else None,
            "mean_players_near_ball": round(self.near_ball_sum[side] / n, 4) if n else None,
            "playon_cycles": n,
            # the share of the PlayOn cycles for each hero_cycle_reason, most frequent first
            "breakdown": {k: round(c / n, 5) for k, c in self.hero_reasons[side].most_common()} if n else {},
        }

    def play_summary(self, side: str) -> dict:
        """``side``'s kicks, shots, shots on target and territory (module docstring; :class:`PlayTally`)."""
        return self.play.summary(side)

    def summary(self) -> dict:
        pose = self.pose_err
        return {
            "localization": {
                "rmse_m": _rms(pose),
                "median_m": _pct(pose, 50),
                "p95_m": _pct(pose, 95),
                "heading_rmse_deg": _rms(self.heading_err_deg),
                "heading_p95_deg": _pct(self.heading_err_deg, 95),
                "lost_fraction": round(float(np.mean(np.array(pose) > LOST_ERROR_M)), 5) if pose else None,
                "confident_wrong_fraction": round(self.confident_wrong / len(pose), 5) if pose else None,
                "samples": len(pose),
                # estimates of robots lying on the ground, left out of the figures above
                "fallen_samples": self.fallen_pose_rows,
                "play_modes": "all" if self.estimate_modes is None else sorted(self.estimate_modes),
                # each agent's own figures, "<team>/<unum>" -> {...}: a bad agent does not hide in the mean
                "per_agent": {
                    name: {
                        "rmse_m": _rms(errs),
                        "p95_m": _pct(errs, 95),
                        "max_m": round(max(errs), 4) if errs else None,
                        "heading_p95_deg": _pct(headings, 95),
                        "ball_seen_p95_m": _pct(balls, 95),
                        "samples": len(errs),
                    }
                    for name, (errs, headings, balls) in sorted(self._per_agent.items())
                },
            },
            "ball": {
                "rmse_m": _rms(self.ball_err_seen),
                "p95_m": _pct(self.ball_err_seen, 95),
                "rmse_unseen_m": _rms(self.ball_err_unseen),
                "p95_unseen_m": _pct(self.ball_err_unseen, 95),
                "velocity_rmse_mps": _rms(self.ball_vel_err),
                "velocity_median_mps": _pct(self.ball_vel_err, 50),
                "velocity_p95_mps": _pct(self.ball_vel_err, 95),
                "samples_seen": len(self.ball_err_seen),
                "samples_unseen": len(self.ball_err_unseen),
            },
        }


class TracingEvaluator(GameEvaluator):
    """The game's evaluator that also records every PlayOn cycle per side: the Hero trace.

    One record per PlayOn cycle and side (global frame, metres, m/s)::

        {"cycle", "side", "reason": hero_cycle_reason, "heroes": acting unums,
         "elected": the Hero most of the side's agents elect (the team observer's
                    view; None without one: no-comm, nearest, or not heard yet),
         "by_agent": {unum: the Hero that agent elects, 0 none},
         "ball": [x, y], "ball_v": [vx, vy],
         "players": [[unum, x, y, vx, vy, fallen], ...]}

    ``sink`` receives each record as it is made (the game writes them to a
    JSON-lines file, :func:`write_trace_line`); with ``keep`` they are also
    kept in :attr:`records` (``bench hero`` analyses them in memory). A trace
    is scored again with :func:`bench.hero.rescore`.

    The sink also receives every agent's estimates as they arrive (batched,
    a little after their cycles), so that a Hero that did something odd can
    be checked against what it believed::

        {"kind": "estimates", "team", "side", "unum", "what": "pose" | "ball",
         "cycles": [...], "values": [[x, y, theta, confidence] | [x, y, vx, vy, seen], ...]}

    in the AGENT's team frame (the right team's is the global one mirrored),
    metres, radians, m/s. :func:`read_trace` returns the cycle records,
    :func:`read_trace_estimates` these.
    """

    def __init__(self, hero_rule: HeroRule = HeroRule(), field: FieldModel = SIMSPARK_FIELD,
                 sink: Callable[[dict[str, Any]], None] | None = None, keep: bool = True) -> None:
        super().__init__(hero_rule, field=field)
        self.records: list[dict[str, Any]] = []
        self.sink = sink
        self.keep = keep
        #: side -> the latest observer snapshot's majority Hero (None: nobody elected)
        self.elected: dict[str, int | None] = {}
        #: side -> the latest observer snapshot's Hero per agent (unum -> Hero, 0: none)
        self.by_agent: dict[str, dict[int, int]] = {}
        #: team name -> side, for the observer's snapshots
        self.team_sides: dict[str, str] = {}

    def on_agreement(self, agreement: TeamAgreement) -> None:
        """Take the team observer's snapshot; a listener key that is not a unum is a :class:`SchemaError`."""
        side = self.team_sides.get(agreement.team)
        if side is None:
            return
        try:
            by_agent = dict(sorted((int(u), int(h)) for u, h in agreement.hero_by_agent.items()))
        except ValueError:
            raise SchemaError(f"listener keys must be unums, got {sorted(agreement.hero_by_agent)}",
                              "team_agreement.hero_by_agent") from None
        votes = [h for h in by_agent.values() if h]
        self.elected[side] = max(sorted(set(votes)), key=votes.count) if votes else None
        self.by_agent[side] = by_agent

    def on_log(self, log: EstimateLog) -> None:
        super().on_log(log)
        if self.sink is not None and log.what in ("pose", "ball"):
            self.sink({"kind": "estimates", "team": log.agent.team, "side": log.agent.side, "unum": log.agent.unum,
                       "what": log.what, "cycles": list(log.cycles),
                       "values": [[round(float(v), 4) for v in row] for row in log.values]})

    def on_truth(self, truth: GroundTruth) -> None:
        new_playon = truth.play_mode == "PlayOn" and truth.cycle not in self._truth
        super().on_truth(truth)
        if not new_playon:
            return
        for side, (heroes, reason) in self.last_heroes.items():
            mine = [a for a in truth.agents if a.side == side]
            record = {
                "cycle": truth.cycle,
                "side": side,
                "reason": reason,
                "heroes": heroes,
                "elected": self.elected.get(side),
                "by_agent": self.by_agent.get(side, {}),
                "ball": [round(v, 3) for v in truth.ball[:2]],
                "ball_v": [round(v, 3) for v in truth.ball_velocity[:2]],
                "players": [[a.unum, round(a.x, 3), round(a.y, 3), round(a.vx, 3), round(a.vy, 3), a.fallen]
                            for a in mine],
            }
            if self.keep:
                self.records.append(record)
            if self.sink is not None:
                self.sink(record)
        self.last_heroes.clear()


def write_trace_line(f, record: dict[str, Any]) -> None:
    """One Hero-trace record as a line of JSON on the open text file ``f``."""
    f.write(json.dumps(record, separators=(",", ":")) + "\n")


#: the keys of a trace's cycle records and of its estimate batches (TracingEvaluator)
_RECORD_KEYS = frozenset({"cycle", "side", "ball", "ball_v", "players"})
_ESTIMATE_KEYS = frozenset({"team", "side", "unum", "what", "cycles", "values"})


def _trace_lines(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every line of a Hero trace, checked (:func:`read_trace`)."""
    out = []
    with open(path) as f:
        lines = f.readlines()
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except ValueError as exc:
            if n == len(lines) and not line.endswith("\n"):
                break
            raise ValueError(f"{path}:{n}: not JSON ({exc})") from None
        if isinstance(r, dict) and r.get("kind") == "estimates":
            if not _ESTIMATE_KEYS <= r.keys():
                raise ValueError(f"{path}:{n}: an estimate batch needs {', '.join(sorted(_ESTIMATE_KEYS))}")
        elif not isinstance(r, dict) or not _RECORD_KEYS <= r.keys():
            raise ValueError(f"{path}:{n}: not a Hero-trace record (needs cycle, side, ball, ball_v, players)")
        out.append(r)
    return out


def read_trace(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The cycle records of a Hero trace (JSON lines, :class:`TracingEvaluator`), in file order.

    Raises ValueError naming the line for a line that is not a JSON object
    with the record's (or an estimate batch's) keys. A last line without its
    newline that does not parse is a write cut short (the game was killed)
    and is left out.
    """
    return [r for r in _trace_lines(path) if r.get("kind") != "estimates"]


def read_trace_estimates(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The agents' estimate batches of a Hero trace (:class:`TracingEvaluator`), checked as :func:`read_trace`."""
    return [r for r in _trace_lines(path) if r.get("kind") == "estimates"]
