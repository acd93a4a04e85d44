"""Where the ball stops, and when and where it crosses our goal line: for the goalie and the Hero.

Frame: the agent's team frame (own goal line at ``x = -field.half_length``,
posts at ``y = +-field.goal_width / 2``); metres, seconds.

The ball rolls in a straight line along its current velocity under the
:class:`~services.tracker.ball.BallModel` (closed forms there): with speed
``s`` and direction ``u``, after ``k`` cycles it is at ``p + u D(k)`` and it
stops at ``p + u D(K)``, ``K`` the cycles until the stop speed.

Goal line: when ``u_x < 0`` and the ball is in front of the line, it must roll
``L = (x_goal - x) / u_x`` metres to reach it; if ``L <= D(K)`` it crosses
after ``D^-1(L)`` cycles at ``y + u_y L``, else it stops short. The ball
*centre* is what crosses (the ball is over the line a radius later).

Uncertainty: the 4x4 state covariance ``P`` propagated through the Jacobian
``J`` of (stop x, stop y, stop time, crossing time, crossing y) with respect
to the state, taken by central differences: ``J P J^T``. Near the
stops-short boundary the crossing is not differentiable; there the
difference is one-sided.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.field import FieldModel
from services.tracker.ball import BallModel, TrackerInputError

__all__ = ["BallPrediction", "predict_ball"]

# Finite-difference steps: 0.1 mm and 0.1 mm/s, far below the filter's sds and far above rounding.
_STEP = 1e-4


@dataclass(frozen=True)
class BallPrediction:
    """The ball's predicted roll (team frame, metres, seconds from now).

    ``stop_*``: where and when it stops (speed below the model's stop speed);
    ``stop_cov``: 2x2 covariance of the stop point, row-major (m^2).
    ``crosses_goal_line``: its centre reaches our goal line before stopping;
    then ``cross_time_s``/``cross_y`` say when and where, with sds
    ``cross_time_sd_s``/``cross_y_sd``, and ``on_target`` whether ``cross_y``
    lies between the posts. Otherwise those are None and ``on_target`` False.
    """

    stop_x: float
    stop_y: float
    stop_time_s: float
    crosses_goal_line: bool
    cross_time_s: float | None
    cross_y: float | None
    cross_y_sd: float | None
    stop_cov: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    stop_time_sd_s: float = 0.0
    cross_time_sd_s: float | None = None
    on_target: bool = False


def _roll(state: np.ndarray, model: BallModel, goal_x: float) -> np.ndarray:
    """(stop x, stop y, stop time, cross time, cross y) of one state; NaN crossing when none."""
    x, y, vx, vy = state
    speed = math.hypot(vx, vy)
    nan = math.nan
    if speed <= model.stop_speed_mps:
        return np.array([x, y, 0.0, nan, nan])
    ux, uy = vx / speed, vy / speed
    k_stop = model.cycles_to_stop(speed)
    rolled = model.distance_after(speed, k_stop)
    out = np.array([x + ux * rolled, y + uy * rolled, k_stop * model.cycle_s, nan, nan])
    if ux < 0.0 and x > goal_x:
        to_line = (goal_x - x) / ux
        k_cross = model.cycles_to_travel(speed, to_line)
        if k_cross is not None:
            out[3] = k_cross * model.cycle_s
            out[4] = y + uy * to_line
    return out


def _jacobian(state: np.ndarray, base: np.ndarray, model: BallModel, goal_x: float) -> np.ndarray:
    """5x4 Jacobian of :func:`_roll` by central differences (one-sided where a side is NaN)."""
    jac = np.zeros((5, 4))
    for i in range(4):
        step = np.zeros(4)
        step[i] = _STEP
        plus = _roll(state + step, model, goal_x)
        minus = _roll(state - step, model, goal_x)
        central = (plus - minus) / (2 * _STEP)
        forward = (plus - base) / _STEP
        backward = (base - minus) / _STEP
        col = np.where(np.isfinite(central), central, np.where(np.isfinite(forward), forward, backward))
        jac[:, i] = np.nan_to_num(col, nan=0.0)
    return jac


def predict_ball(state: np.ndarray, cov: np.ndarray, model: BallModel, field: FieldModel) -> BallPrediction:
    """The stopping point and goal-line crossing of a ball track.

    ``state``: (x, y, vx, vy) in the team frame of ``field``; ``cov``: its 4x4
    covariance. Raises :class:`TrackerInputError` for non-finite input or a
    wrong shape.
    """
    state = np.asarray(state, dtype=float).reshape(-1)
    cov = np.asarray(cov, dtype=float)
    if state.shape != (4,) or cov.shape != (4, 4):
        raise TrackerInputError(f"expected a (4,) state and a 4x4 covariance, got {state.shape} and {cov.shape}")
    if not (np.all(np.isfinite(state)) and np.all(np.isfinite(cov))):
        raise TrackerInputError("ball state and covariance must be finite")
    goal_x = field.own_goal_x
    base = _roll(state, model, goal_x)
    out_cov = (j := _jacobian(state, base, model, goal_x)) @ cov @ j.T
    crosses = bool(np.isfinite(base[3]))
    cross_y = float(base[4]) if crosses else None
    return BallPrediction(
        stop_x=float(base[0]),
        stop_y=float(base[1]),
        stop_time_s=float(base[2]),
        crosses_goal_line=crosses,
        cross_time_s=float(base[3]) if crosses else None,
        cross_y=cross_y,
        cross_y_sd=math.sqrt(max(out_cov[4, 4], 0.0)) if crosses else None,
        stop_cov=(float(out_cov[0, 0]), float(out_cov[0, 1]), float(out_cov[1, 0]), float(out_cov[1, 1])),
        stop_time_sd_s=math.sqrt(max(out_cov[2, 2], 0.0)),
        cross_time_sd_s=math.sqrt(max(out_cov[3, 3], 0.0)) if crosses else None,
        on_target=crosses and abs(cross_y) <= field.goal_half_width,
    )
