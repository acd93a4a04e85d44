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
  ``near_ball_m`` = 1 m of the ball, mean over PlayOn cycles).

Who acts as Hero (:class:`HeroRule`, ground truth, global frame, ball on
the ground plane): a player that is not fallen, within ``approach_m``
(2.5 m) of the ball, walking faster than ``min_speed_mps`` (0.15 m/s) with
its true velocity pointing at the ball (``cos`` of the angle between the
velocity and the direction to the ball > ``min_cos`` = 0.7, about 45
degrees), or any player within ``contact_m`` (0.35 m) of the ball (on it:
dribbling, kicking or blocking it). A formation player walking past the
ball at 2 m does not point at it; one heading to a slot behind the ball
would, which the 2.5 m radius keeps rare.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from shared.schemas import EstimateLog, GroundTruth

#: cycles of truth kept for late estimate batches
TRUTH_WINDOW_CYCLES = 1500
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
    """Who acts as Hero from the truth (module docstring): metres, m/s, cosine."""

    approach_m: float = 2.5
    min_speed_mps: float = 0.15
    min_cos: float = 0.7
    contact_m: float = 0.35
    near_ball_m: float = 1.0

    def __post_init__(self) -> None:
        for name in ("approach_m", "min_speed_mps", "contact_m", "near_ball_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if not -1.0 <= self.min_cos <= 1.0:
            raise ValueError(f"min_cos must be in [-1, 1], got {self.min_cos}")


def _side_arrays(truth: GroundTruth, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """unums, positions (n, 2), velocities (n, 2) and fallen flags of ``side``'s players."""
    mine = [a for a in truth.agents if a.side == side]
    unums = np.array([a.unum for a in mine], dtype=int)
    xy = np.array([(a.x, a.y) for a in mine], dtype=float).reshape(-1, 2)
    v = np.array([(a.vx, a.vy) for a in mine], dtype=float).reshape(-1, 2)
    fallen = np.array([a.fallen for a in mine], dtype=bool)
    return unums, xy, v, fallen


def acting_heroes(truth: GroundTruth, side: str, rule: HeroRule = HeroRule()) -> list[int]:
    """The unums of ``side``'s players that act as Hero in ``truth`` (module docstring), ascending."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    unums, xy, v, fallen = _side_arrays(truth, side)
    if not len(unums):
        return []
    to_ball = np.array(truth.ball[:2], dtype=float) - xy
    dist = np.hypot(to_ball[:, 0], to_ball[:, 1])
    speed = np.hypot(v[:, 0], v[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("ij,ij->i", v, to_ball) / (speed * dist)
    approaching = ~fallen & (dist <= rule.approach_m) & (speed > rule.min_speed_mps) & (np.nan_to_num(cos) > rule.min_cos)
    return sorted(int(u) for u in unums[approaching | (dist <= rule.contact_m)])


def players_near_ball(truth: GroundTruth, side: str, radius_m: float = HeroRule.near_ball_m) -> int:
    """How many of ``side``'s players stand within ``radius_m`` of the ball (ground plane)."""
    _, xy, _, _ = _side_arrays(truth, side)
    bx, by = truth.ball[0], truth.ball[1]
    return int(np.count_nonzero(np.hypot(xy[:, 0] - bx, xy[:, 1] - by) <= radius_m))


class GameEvaluator:
    def __init__(self, hero_rule: HeroRule = HeroRule()) -> None:
        self._truth: OrderedDict[int, GroundTruth] = OrderedDict()
        self.hero_rule = hero_rule
        #: per side: PlayOn cycles, cycles with exactly one acting Hero, summed players near the ball
        self.hero_cycles = {"left": 0, "right": 0}
        self.single_hero_cycles = {"left": 0, "right": 0}
        self.no_hero_cycles = {"left": 0, "right": 0}
        self.near_ball_sum = {"left": 0, "right": 0}
        self.pose_err: list[float] = []
        #: poses the localizer vouched for (confidence >= 0.5 means within 0.05 m and 1 deg) that were not
        self.confident_wrong = 0
        self.heading_err_deg: list[float] = []
        self.ball_err_seen: list[float] = []
        self.ball_err_unseen: list[float] = []
        self.ball_vel_err: list[float] = []
        self.unmatched_rows = 0

    def on_truth(self, truth: GroundTruth) -> None:
        if truth.play_mode == "PlayOn" and truth.cycle not in self._truth:
            for side in ("left", "right"):
                if not any(a.side == side for a in truth.agents):
                    continue
                self.hero_cycles[side] += 1
                heroes = len(acting_heroes(truth, side, self.hero_rule))
                self.single_hero_cycles[side] += int(heroes == 1)
                self.no_hero_cycles[side] += int(heroes == 0)
                self.near_ball_sum[side] += players_near_ball(truth, side, self.hero_rule.near_ball_m)
        self._truth[truth.cycle] = truth
        while len(self._truth) > TRUTH_WINDOW_CYCLES:
            self._truth.popitem(last=False)

    def on_log(self, log: EstimateLog) -> None:
        agent = log.agent
        sign = 1.0 if agent.side == "left" else -1.0
        for cycle, row in zip(log.cycles, log.values):
            truth = self._truth.get(cycle)
            if truth is None:
                self.unmatched_rows += 1
                continue
            if truth.play_mode != "PlayOn":
                continue
            if log.what == "pose":
                me = next((a for a in truth.agents if a.side == agent.side and a.unum == agent.unum), None)
                if me is None or len(row) < 3:
                    continue
                tx, ty = sign * me.x, sign * me.y
                ttheta = me.theta if sign > 0 else me.theta + math.pi
                err = math.hypot(row[0] - tx, row[1] - ty)
                self.pose_err.append(err)
                dtheta = (row[2] - ttheta + math.pi) % (2 * math.pi) - math.pi
                self.heading_err_deg.append(math.degrees(dtheta))
                if len(row) >= 4 and row[3] >= CONFIDENT and (err > 0.05 or abs(math.degrees(dtheta)) > 1.0):
                    self.confident_wrong += 1
            elif log.what == "ball" and len(row) >= 5:
                bx, by = sign * truth.ball[0], sign * truth.ball[1]
                bvx, bvy = sign * truth.ball_velocity[0], sign * truth.ball_velocity[1]
                err = math.hypot(row[0] - bx, row[1] - by)
                (self.ball_err_seen if row[4] > 0.5 else self.ball_err_unseen).append(err)
                self.ball_vel_err.append(math.hypot(row[2] - bvx, row[3] - bvy))

    def hero_summary(self, side: str) -> dict:
        """``side``'s ground-truth Hero figures (None without a PlayOn cycle)."""
        n = self.hero_cycles[side]
        return {
            "single_hero_fraction": round(self.single_hero_cycles[side] / n, 5) if n else None,
            # the rest of the cycles: nobody on the ball, or several
            "no_hero_fraction": round(self.no_hero_cycles[side] / n, 5) if n else None,
            "multi_hero_fraction": round((n - self.single_hero_cycles[side] - self.no_hero_cycles[side]) / n, 5)
            if n else None,
            "mean_players_near_ball": round(self.near_ball_sum[side] / n, 4) if n else None,
            "playon_cycles": n,
        }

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
