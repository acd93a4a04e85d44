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
  while it does not (what the team channel buys), ``velocity_rmse_mps``.
"""

from __future__ import annotations

import math
from collections import OrderedDict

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


class GameEvaluator:
    def __init__(self) -> None:
        self._truth: OrderedDict[int, GroundTruth] = OrderedDict()
        self.pose_err: list[float] = []
        #: poses the localizer vouched for (confidence >= 0.5 means within 0.05 m and 1 deg) that were not
        self.confident_wrong = 0
        self.heading_err_deg: list[float] = []
        self.ball_err_seen: list[float] = []
        self.ball_err_unseen: list[float] = []
        self.ball_vel_err: list[float] = []
        self.unmatched_rows = 0

    def on_truth(self, truth: GroundTruth) -> None:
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
