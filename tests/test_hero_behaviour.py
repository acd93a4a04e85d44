"""The Hero's kick choice and chase, the follower, and the vote's view of a rolling ball (pure functions)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.field import SIMSPARK_FIELD
from services.coordinator.hero_behaviour import (
    HeroParams,
    choose_kick,
    follow_point,
    intercept_point,
    lane_clearance,
    pass_speed,
    rate_kicks,
    rest_point,
)
from services.coordinator.hero_vote import BallView, PlayerView, VoteError, hero_costs, intercepts

FIELD = SIMSPARK_FIELD.in_team_frame("left")
P = HeroParams()
K = P.ball_decay_per_s


# --- where the ball goes ------------------------------------------------------------------------------
def test_rest_point_is_where_the_drag_stops_the_ball():
    rx, ry = rest_point((1.0, 2.0), (3.0, -1.5), P)
    f = -math.expm1(-K * P.intercept_max_s) / K  # ~0.94 / k: the ball has all but stopped
    assert (rx, ry) == pytest.approx((1.0 + 3.0 * f, 2.0 - 1.5 * f))
    assert rest_point((1.0, 2.0), (0.0, 0.0), P) == (1.0, 2.0)


def test_a_player_on_the_balls_path_meets_it_before_one_behind_it():
    ball, v = (0.0, 0.0), (4.0, 0.0)
    ahead = intercept_point((3.0, 0.5), ball, v, 0.7, P)
    behind = intercept_point((-1.0, 0.0), ball, v, 0.7, P)
    assert ahead[0] < behind[0]
    assert behind[0] == pytest.approx(rest_point(ball, v, P)[0], abs=0.3)
    with pytest.raises(ValueError):
        intercept_point((0.0, 0.0), ball, v, 0.0, P)


def test_lane_clearance_counts_only_opponents_ahead_within_the_length():
    ball = (0.0, 0.0)
    assert lane_clearance(ball, 0.0, [], 5.0) == math.inf
    assert lane_clearance(ball, 0.0, [(2.0, 0.3), (4.0, -0.1)], 5.0) == pytest.approx(0.1)
    assert lane_clearance(ball, 0.0, [(2.0, 0.3), (4.0, -0.1)], 3.0) == pytest.approx(0.3)
    assert lane_clearance(ball, 0.0, [(-1.0, 0.0)], 5.0) == math.inf  # behind the ball
    assert lane_clearance(ball, math.pi / 2, [(0.2, 2.0)], 5.0) == pytest.approx(0.2)


def test_pass_speed_stops_the_ball_short_of_the_receiver_and_is_capped():
    v = pass_speed(3.0, P)
    assert v == pytest.approx(K * (3.0 - P.pass_short_m) + P.pass_speed_floor_mps)
    assert v / K < 3.0  # the drag alone stops it before the receiver
    assert pass_speed(50.0, P) == P.kick_speed_mps
    with pytest.raises(ValueError):
        pass_speed(-1.0, P)


# --- rating and choosing a kick -----------------------------------------------------------------------
def test_rate_kicks_refuses_blocked_lanes_backward_kicks_and_balls_that_are_theirs():
    ball = (0.0, 0.0)
    kicks = np.array([[0.0, 6.0], [math.pi, 6.0], [0.6, 6.0], [-0.6, 6.0]])
    mate = (4.5, -3.0)  # near where the -0.6 rad kick stops ((4.7, -3.2))
    opponents = [(3.0, 0.0), (4.0, 3.0)]  # one in the forward lane, one at the +0.6 rad kick's rest point
    s = rate_kicks(ball, kicks, opponents, [mate], P)
    assert s[0] == -math.inf  # blocked
    assert s[1] == -math.inf  # toward our own goal
    assert s[2] == -math.inf  # the rest point is theirs
    assert math.isfinite(s[3])
    rest_x = 6.0 / K * math.cos(-0.6)
    assert s[3] == pytest.approx(rest_x + P.own_margin_cap_m, abs=1e-9) or s[3] < rest_x + P.own_margin_cap_m


def test_near_the_goal_the_hero_shoots_past_the_goalie():
    ball = (11.0, 0.0)
    goalie = (14.6, -0.4)  # covering the right half of the mouth (seen from the kicker)
    k = choose_kick(ball, FIELD, [goalie], [], None, P)
    assert k is not None and k.kind == "shot" and k.speed_mps == P.kick_speed_mps
    aim_y = ball[1] + math.tan(k.direction) * (FIELD.opponent_goal_x - ball[0])
    assert aim_y > 0.4  # the far side from the goalie, inside the post
    assert aim_y < FIELD.goal_half_width - P.shot_post_margin_m + 1e-6


def test_a_free_lane_kicks_to_the_goal_and_a_blocked_one_passes_to_a_free_teammate():
    ball = (0.0, 0.0)
    k = choose_kick(ball, FIELD, [], [], 0.0, P)
    assert k is not None and k.kind == "forward" and k.direction == pytest.approx(0.0, abs=1e-9)
    # An opponent 2 m ahead; a free teammate ahead on the left.
    blocker, mate = (2.0, 0.1), (3.5, 3.0)
    k = choose_kick(ball, FIELD, [blocker], [mate], 0.0, P)
    assert k is not None and k.kind == "open"
    rest = (ball[0] + k.speed_mps / K * math.cos(k.direction), ball[1] + k.speed_mps / K * math.sin(k.direction))
    assert math.hypot(rest[0] - mate[0], rest[1] - mate[1]) < math.hypot(rest[0] - blocker[0], rest[1] - blocker[1])
    # The same, but nobody to pass to: no kick (the Hero dribbles).
    assert choose_kick(ball, FIELD, [blocker], [], 0.0, P) is None


def test_in_a_duel_the_hero_kicks_past_the_opponent_toward_its_team():
    ball = (0.0, 0.0)
    opponent = (0.35, 0.0)  # face to face at the ball
    mates = [(3.0, -4.0)]
    k = choose_kick(ball, FIELD, [opponent], mates, 0.0, P)
    assert k is not None and k.kind in ("open", "escape")
    assert lane_clearance(ball, k.direction, [opponent], k.speed_mps / K) >= P.escape_clearance_m
    assert k.direction < 0.0  # toward the teammate's side


def test_kicks_beyond_the_kick_angle_are_not_taken_the_hero_turns_first():
    ball = (0.0, 0.0)
    # Facing 70 degrees off the goal with a free lane: no kick now (it turns), but the plan is the forward kick.
    assert choose_kick(ball, FIELD, [], [], math.radians(70.0), P) is None
    plan = choose_kick(ball, FIELD, [], [], None, P)
    assert plan is not None and plan.kind == "forward"


def test_kicks_keep_the_ball_in_the_field():
    ball = (0.0, FIELD.half_width - 0.5)
    mates = [(4.0, FIELD.half_width - 0.2)]  # by the touch line
    blocker = (2.0, FIELD.half_width - 0.9)
    k = choose_kick(ball, FIELD, [blocker], mates, None, P)
    if k is not None:
        ry = ball[1] + k.speed_mps / K * math.sin(k.direction)
        assert abs(ry) <= FIELD.half_width - P.field_margin_m + 1e-9


def test_choose_kick_refuses_a_non_finite_ball():
    with pytest.raises(ValueError):
        choose_kick((math.nan, 0.0), FIELD, [], [], None, P)


# --- the follower --------------------------------------------------------------------------------------
def test_the_nearest_player_follows_a_ball_rolling_away_and_stops_short_of_it():
    ball, v = (0.5, 0.0), (5.0, 0.0)
    f = follow_point((0.0, 0.0), ball, v, [(6.0, 2.0)], P)
    assert f is not None
    rest = rest_point(ball, v, P)
    assert f == pytest.approx((rest[0] - P.follow_gap_m, 0.0))
    # Not when a teammate is nearer the ball, the ball is slow, or it rolls toward the player.
    assert follow_point((0.0, 0.0), ball, v, [(0.6, 0.2)], P) is None
    assert follow_point((0.0, 0.0), ball, (0.5, 0.0), [], P) is None
    assert follow_point((0.0, 0.0), ball, (-5.0, 0.0), [], P) is None


def test_hero_params_refuse_nonsense():
    with pytest.raises(ValueError):
        HeroParams(kick_reach_min_m=0.3, kick_reach_max_m=0.2)
    with pytest.raises(ValueError):
        HeroParams(shot_points=0)
    with pytest.raises(ValueError):
        HeroParams(open_directions=2.5)
    with pytest.raises(ValueError):
        HeroParams(pass_min_m=7.0, pass_max_m=6.0)


# --- the vote's view of a rolling ball ----------------------------------------------------------------------
def test_the_vote_scores_a_rolling_ball_where_each_player_meets_it():
    # The kicker right behind a ball just kicked up the field; a forward near where it will stop.
    ball = BallView(0.5, 0.0, vx=5.5, vy=0.0)
    kicker = PlayerView(7, 0.2, 0.0, 0.0)
    forward = PlayerView(9, 5.5, 1.0, None)
    costs = hero_costs([kicker, forward], ball, FIELD, last_hero=7)
    assert costs[9] < costs[7]
    # The ball lying still: the kicker next to it is the cheaper by far.
    still = hero_costs([kicker, forward], BallView(0.5, 0.0), FIELD, last_hero=7)
    assert still[7] < still[9]


def test_intercepts_of_a_ball_lying_still_are_the_ball():
    xy = np.array([[1.0, 1.0], [-3.0, 2.0]])
    np.testing.assert_allclose(intercepts(xy, BallView(2.0, -1.0)), [[2.0, -1.0], [2.0, -1.0]])
    with pytest.raises(VoteError):
        BallView(0.0, 0.0, vx=math.inf)
