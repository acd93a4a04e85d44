"""Stopping point and goal-line crossing of a ball track, against stepping the model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.field import SIMSPARK_FIELD
from services.tracker.ball import BallModel, TrackerInputError
from services.tracker.prediction import predict_ball

FIELD = SIMSPARK_FIELD  # left team's frame: own goal line at x = -15
SMALL_COV = np.diag([1e-4, 1e-4, 1e-3, 1e-3])


def simulate(model: BallModel, state, goal_x: float = FIELD.own_goal_x):
    """Step until the ball stops; (stop x, stop y, stop time, cross time, cross y) with NaN if no crossing."""
    s = np.asarray(state, dtype=float)
    cross_t = cross_y = math.nan
    k = 0
    while math.hypot(s[2], s[3]) > model.stop_speed_mps:
        nxt = model.step(s)
        k += 1
        if math.isnan(cross_t) and s[0] > goal_x >= nxt[0]:
            f = (s[0] - goal_x) / (s[0] - nxt[0])  # within this cycle's straight step
            cross_t = (k - 1 + f) * model.cycle_s
            cross_y = s[1] + f * (nxt[1] - s[1])
        s = nxt
    return s[0], s[1], k * model.cycle_s, cross_t, cross_y


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_stop_point_matches_simulation(friction):
    model = BallModel(rolling_friction_mps2=friction)
    state = [2.0, -1.0, 2.5, 1.2]
    pred = predict_ball(state, SMALL_COV, model, FIELD)
    sx, sy, st, _, _ = simulate(model, state)
    step = model.stop_speed_mps * model.cycle_s  # the last step's length, at most
    assert pred.stop_x == pytest.approx(sx, abs=step + 1e-9)
    assert pred.stop_y == pytest.approx(sy, abs=step + 1e-9)
    assert st - model.cycle_s < pred.stop_time_s <= st
    assert not pred.crosses_goal_line and pred.cross_y is None and pred.cross_time_s is None


@pytest.mark.parametrize("friction", [0.0, 0.3])
def test_goal_line_crossing_matches_simulation(friction):
    model = BallModel(rolling_friction_mps2=friction)
    state = [-9.0, 1.0, -9.0, -1.0]  # a shot from 6 m
    pred = predict_ball(state, SMALL_COV, model, FIELD)
    _, _, _, ct, cy = simulate(model, state)
    assert pred.crosses_goal_line
    # The closed form extends the cycles to real numbers; the simulation interpolates one straight step.
    assert pred.cross_time_s == pytest.approx(ct, abs=1e-3)
    assert pred.cross_y == pytest.approx(cy, abs=1e-3)
    assert pred.on_target == (abs(cy) <= FIELD.goal_width / 2)


def test_slow_ball_stops_short():
    model = BallModel()
    pred = predict_ball([-12.0, 0.0, -2.0, 0.0], SMALL_COV, model, FIELD)
    assert pred.stop_x > FIELD.own_goal_x
    assert not pred.crosses_goal_line and pred.cross_y_sd is None and not pred.on_target


def test_ball_moving_away_does_not_cross():
    pred = predict_ball([-12.0, 0.0, 6.0, 0.0], SMALL_COV, BallModel(), FIELD)
    assert not pred.crosses_goal_line


def test_ball_at_rest_stops_where_it_is():
    cov = np.diag([0.01, 0.04, 1e-6, 1e-6])
    pred = predict_ball([3.0, 4.0, 0.0, 0.0], cov, BallModel(), FIELD)
    assert (pred.stop_x, pred.stop_y, pred.stop_time_s) == (3.0, 4.0, 0.0)
    assert pred.stop_cov == pytest.approx((0.01, 0.0, 0.0, 0.04))


def test_crossing_uncertainty_matches_monte_carlo():
    model = BallModel()
    state = np.array([-8.0, 0.5, -8.0, -0.4])
    cov = np.diag([0.01**2, 0.01**2, 0.1**2, 0.1**2])
    pred = predict_ball(state, cov, model, FIELD)
    rng = np.random.default_rng(7)
    samples = rng.multivariate_normal(state, cov, size=2000)
    ys = [predict_ball(s, cov, model, FIELD).cross_y for s in samples]
    assert all(y is not None for y in ys)
    assert pred.cross_y_sd == pytest.approx(float(np.std(ys)), rel=0.1)
    assert pred.cross_time_sd_s > 0.0


def test_uncertain_velocity_makes_an_uncertain_stop():
    model = BallModel()
    state = [0.0, 0.0, 2.0, 0.0]
    sure = predict_ball(state, np.diag([1e-4, 1e-4, 1e-4, 1e-4]), model, FIELD)
    unsure = predict_ball(state, np.diag([1e-4, 1e-4, 0.25, 0.25]), model, FIELD)
    assert unsure.stop_cov[0] > 100 * sure.stop_cov[0]
    # Along the roll the stop moves with the speed: dx_stop / dv = dt a / (1 - a) = 0.93 s.
    assert math.sqrt(unsure.stop_cov[0]) == pytest.approx(0.5 * 0.02 * 0.979 / 0.021, rel=0.02)


def test_right_team_frame_is_the_same_geometry():
    # The tracker works in the team frame: a right-team field model has its own goal at -15 as well.
    right = SIMSPARK_FIELD.in_team_frame("right")
    state = [-9.0, 1.0, -7.0, -0.8]
    assert predict_ball(state, SMALL_COV, BallModel(), right).cross_y == pytest.approx(
        predict_ball(state, SMALL_COV, BallModel(), FIELD).cross_y
    )


@pytest.mark.parametrize(
    "state, cov",
    [([0.0, 0.0, 1.0], SMALL_COV), ([0.0, 0.0, 1.0, math.nan], SMALL_COV), ([0.0, 0.0, 1.0, 0.0], np.eye(3))],
)
def test_bad_input_raises(state, cov):
    with pytest.raises(TrackerInputError):
        predict_ball(state, cov, BallModel(), FIELD)
