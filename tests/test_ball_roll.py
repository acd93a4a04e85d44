"""The rolling ball's path and meeting points (shared.ball_roll): the one model the vote, the Hero and the evaluation use."""

from __future__ import annotations

import numpy as np
import pytest

from shared.ball_roll import meeting_points, rolled

K = 1.05


def test_rolled_follows_the_exponential_decay_and_stops_at_v_over_k():
    ball, v = np.array([1.0, -2.0]), np.array([3.0, 4.0])
    assert np.allclose(rolled(ball, v, 0.0, K), ball)
    assert np.allclose(rolled(ball, v, 1.0, K), ball + v * (1 - np.exp(-K)) / K)
    assert np.allclose(rolled(ball, v, 1e3, K), ball + v / K)
    many = rolled(ball, v, np.array([0.0, 1.0, 2.0]), K)
    assert many.shape == (3, 2) and np.allclose(many[1], rolled(ball, v, 1.0, K))
    with pytest.raises(ValueError, match="decay"):
        rolled(ball, v, 1.0, 0.0)


def test_meeting_points_are_fixed_points_of_the_walk_time():
    xy = np.array([[1.2, 0.0], [0.0, 1.5], [0.0, -3.0], [0.5, 1.0]])
    ball, v = np.array([0.0, 0.0]), np.array([0.0, 2.0])
    pts = meeting_points(xy, ball, v, 0.7, K, max_s=60.0, step_s=0.01)
    for p, m in zip(xy, pts):
        t = np.hypot(*(m - p)) / 0.7
        assert m == pytest.approx(rolled(ball, v, t, K), abs=1e-3)
    # The player the ball rolls toward meets it on the way; the one it leaves behind, at the rest point.
    assert 0.0 < pts[1][1] < 2.0 / K - 0.1
    assert pts[2][1] == pytest.approx(2.0 / K, abs=0.01)


def test_a_still_ball_is_met_where_it_lies_and_no_look_ahead_is_the_ball_now():
    xy = np.array([[3.0, 3.0], [-1.0, 0.0]])
    assert np.allclose(meeting_points(xy, np.array([1.0, 1.0]), np.zeros(2), 0.7, K), [[1.0, 1.0]] * 2)
    assert np.allclose(meeting_points(xy, np.array([1.0, 1.0]), np.array([5.0, 0.0]), 0.7, K, max_s=0.0),
                       [[1.0, 1.0]] * 2)
    with pytest.raises(ValueError, match="walk speed"):
        meeting_points(xy, np.zeros(2), np.zeros(2), 0.0, K)


def test_a_fast_ball_rolling_at_a_player_is_met_on_its_way_at_the_earliest_time():
    p, ball, v = np.array([[3.0, 0.2]]), np.array([0.0, 0.0]), np.array([5.0, 0.0])  # the ball outruns the walk
    (m,) = meeting_points(p, ball, v, 0.7, K, step_s=0.01)
    t_meet = np.hypot(*(m - p[0])) / 0.7
    assert 0.0 < m[0] < 3.0 and m == pytest.approx(rolled(ball, v, t_meet, K), abs=1e-3)
    earlier = np.linspace(0.0, t_meet - 0.02, 50)
    assert np.all(np.hypot(*(rolled(ball, v, earlier, K) - p[0]).T) > 0.7 * earlier)
    # The coarse default grid lands within a few centimetres of it.
    assert meeting_points(p, ball, v, 0.7, K)[0] == pytest.approx(m, abs=0.05)
