"""The Hero vote: the paper's criteria as a time cost, the vote weight, and a deterministic tally."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId, BallEstimate, PlayerEstimate, Pose, TeamReport
from shared.team_message import TeamCodec, TeamMessage
from services.coordinator.hero_vote import (
    BallView,
    HeroElection,
    PlayerView,
    Vote,
    VoteError,
    VoteParams,
    choose_vote,
    hero_costs,
    nearest_hero,
    quantize_weight,
    reference_ball,
    tally,
    tally_totals,
    time_to_ball,
    votes_from_reports,
)

FIELD = SIMSPARK_FIELD
P = VoteParams()
GOAL = (FIELD.opponent_goal_x, 0.0)
BALL = BallView(0.0, 0.0, age_s=0.0, sd_m=0.05)


def view(unum, x, y, theta=None, **kw):
    return PlayerView(unum, x, y, theta, **kw)


# --- time to the ball ------------------------------------------------------------------------
def test_time_behind_the_ball_is_the_straight_walk():
    # Straight behind, facing the goal: walk D - r, no turn.
    t = time_to_ball(view(2, -3.0, 0.0, 0.0), (0.0, 0.0), GOAL)
    assert t == pytest.approx((3.0 - P.approach_m) / P.walk_speed_mps)


def test_in_front_of_the_ball_costs_more_than_behind_at_the_same_distance():
    for d in (0.5, 1.0, 3.0):
        behind = time_to_ball(view(2, -d, 0.0), (0.0, 0.0), GOAL)  # heading unknown: faces the ball
        front = time_to_ball(view(3, d, 0.0), (0.0, 0.0), GOAL)
        side = time_to_ball(view(4, 0.0, d), (0.0, 0.0), GOAL)
        assert behind < side < front
        # In front: around the ball (tangent + arc) and a quarter turn at the end at least.
        r = P.approach_m
        path = math.sqrt(d * d - r * r) + r * (math.pi - math.acos(r / d))
        assert front >= path / P.walk_speed_mps + (math.pi / 2) / P.turn_speed_rps - 1e-9


def test_path_is_continuous_where_the_straight_walk_starts_to_touch_the_ball():
    # At phi = acos(r / d) the tangent path and the straight path coincide.
    d, r = 2.0, P.approach_m
    phi = math.acos(r / d)
    times = []
    for eps in (-1e-7, 1e-7):
        a = phi + eps
        x, y = -d * math.cos(a), d * math.sin(a)  # angle a from "behind"
        times.append(time_to_ball(view(2, x, y, 0.0), (0.0, 0.0), GOAL))
    assert times[0] == pytest.approx(times[1], abs=1e-3)


def test_vectorized_times_match_and_heading_matters():
    facing_away = time_to_ball(view(2, -2.0, 0.0, math.pi), (0.0, 0.0), GOAL)
    facing = time_to_ball(view(2, -2.0, 0.0, 0.0), (0.0, 0.0), GOAL)
    assert facing_away == pytest.approx(facing + math.pi / P.turn_speed_rps)


# --- the criteria ------------------------------------------------------------------------------
def test_a_fallen_player_is_not_chosen():
    me = view(2, -0.4, 0.0, 0.0, fallen=True, sees_ball=True)
    mate = view(3, -2.0, 0.5, sees_ball=True)
    vote = choose_vote(me, [mate], BALL, FIELD)
    assert vote.hero == 3
    # Standing, the same player would be chosen.
    assert choose_vote(view(2, -0.4, 0.0, 0.0, sees_ball=True), [mate], BALL, FIELD).hero == 2


def test_not_seeing_the_ball_costs_and_unknown_does_not():
    a = view(2, -1.0, 0.3, sees_ball=False)
    b = view(3, -1.0, -0.3, sees_ball=True)
    c = view(4, -1.0, -0.3, sees_ball=None)
    costs = hero_costs([a, b], BALL, FIELD)
    assert costs[2] == pytest.approx(costs[3] + P.unseen_ball_penalty_s)
    assert hero_costs([c], BALL, FIELD)[4] == pytest.approx(costs[3])


def test_a_player_behind_the_ball_beats_one_in_front_at_the_same_distance():
    front, behind = view(5, 1.5, 0.0), view(6, -1.5, 0.0)
    assert choose_vote(front, [behind], BALL, FIELD).hero == 6
    assert choose_vote(behind, [front], BALL, FIELD).hero == 6


def test_after_a_kick_the_vote_goes_to_the_player_the_ball_rolls_to():
    # The kicker stands just behind the ball it sent off at 5 m/s toward +x (4.8 m roll); a forward
    # waits 4.5 m ahead, a midfielder 2 m to the side the ball passes.
    kicker, forward, mid = view(8, -0.3, 0.0), view(11, 4.5, 0.5), view(10, 2.0, 2.0)
    kicked = BallView(0.0, 0.0, sd_m=0.05, vx=5.0, vy=0.0)
    assert choose_vote(kicker, [forward, mid], kicked, FIELD, last_hero=8).hero == 11
    # The control: the ball as it is now (the cost of sessions 1-6) keeps the kicker, who is nearest.
    now = VoteParams(intercept_max_s=0.0)
    assert choose_vote(kicker, [forward, mid], kicked, FIELD, last_hero=8, params=now).hero == 8
    # A ball lying still is met where it lies: the meeting point changes nothing.
    still = BallView(0.0, 0.0, sd_m=0.05)
    assert hero_costs([kicker, forward, mid], still, FIELD) == hero_costs([kicker, forward, mid], still, FIELD,
                                                                          params=now)


def test_a_ball_rolling_past_a_player_goes_to_the_one_behind_its_path():
    # The opponent's kick passes our striker (1 m beside its path) toward our defender 4 m down it:
    # the striker would have to turn and chase it, the defender only steps in front of it.
    striker, defender = view(10, 0.3, 1.0), view(4, -4.0, 0.2)
    pass_by = BallView(0.0, 0.0, sd_m=0.05, vx=-5.0, vy=0.0)
    assert choose_vote(striker, [defender], pass_by, FIELD).hero == 4
    assert choose_vote(striker, [defender], pass_by, FIELD, params=VoteParams(intercept_max_s=0.0)).hero == 10


def test_goalie_stays_out_of_the_vote_outside_its_area():
    goalie = view(1, -9.6, 0.0, 0.0, sees_ball=True)
    far = view(7, 0.0, 0.0, 0.0, sees_ball=True)
    ball_outside = BallView(-9.0, 0.0)  # the goalie is nearest by far
    assert choose_vote(goalie, [far], ball_outside, FIELD).hero == 7
    assert hero_costs([goalie], ball_outside, FIELD)[1] == math.inf
    # Alone with the ball outside its area: no vote at all.
    assert choose_vote(goalie, [], ball_outside, FIELD) is None
    # Ball inside the penalty area (x <= -13.2, |y| <= 3): the goalie may play it.
    goalie_in = view(1, -14.5, 0.0, 0.0, sees_ball=True)
    ball_inside = BallView(-13.8, 1.0)
    assert choose_vote(goalie_in, [view(7, -10.0, 0.0)], ball_inside, FIELD).hero == 1


def test_hysteresis_keeps_the_last_hero_on_a_near_tie():
    a = view(2, -1.00, 0.0, 0.0)
    b = view(3, -1.05, 0.0, 0.0)  # 0.07 s slower than a
    assert choose_vote(a, [b], BALL, FIELD).hero == 2
    assert choose_vote(a, [b], BALL, FIELD, last_hero=3).hero == 3
    # A clear difference still wins over the bonus.
    c = view(3, -3.0, 0.0, 0.0)
    assert choose_vote(a, [c], BALL, FIELD, last_hero=3).hero == 2


def test_exact_ties_go_to_the_lowest_unum():
    a, b = view(4, -1.0, 0.5), view(9, -1.0, -0.5)
    assert choose_vote(b, [a], BALL, FIELD).hero == 4
    assert choose_vote(a, [b], BALL, FIELD).hero == 4


def test_no_ball_no_vote_and_duplicates_raise():
    assert choose_vote(view(2, 0.0, 0.0), [], None, FIELD) is None
    with pytest.raises(VoteError):
        choose_vote(view(2, 0.0, 0.0), [view(2, 1.0, 0.0)], BALL, FIELD)


# --- the weight ------------------------------------------------------------------------------
def test_weight_is_in_the_open_unit_interval_and_expresses_confidence():
    me = view(2, -1.0, 0.0, 0.0, sees_ball=True, confidence=0.9)
    clear = choose_vote(me, [view(3, -6.0, 0.0, age_s=0.1)], BALL, FIELD)
    close = choose_vote(me, [view(3, -1.1, 0.0, age_s=0.1)], BALL, FIELD)
    old_ball = choose_vote(me, [view(3, -6.0, 0.0, age_s=0.1)], BallView(0.0, 0.0, age_s=2.0, sd_m=0.05), FIELD)
    fuzzy_ball = choose_vote(me, [view(3, -6.0, 0.0, age_s=0.1)], BallView(0.0, 0.0, sd_m=1.0), FIELD)
    lost_me = choose_vote(view(2, -1.0, 0.0, 0.0, confidence=0.1), [view(3, -6.0, 0.0)], BALL, FIELD)
    stale_mate = choose_vote(me, [view(3, -6.0, 0.0, age_s=1.0)], BALL, FIELD)
    for v in (clear, close, old_ball, fuzzy_ball, lost_me, stale_mate):
        assert 0.0 < v.weight < 1.0 and v.hero == 2
    assert clear.weight > close.weight
    assert clear.weight > old_ball.weight
    assert clear.weight > fuzzy_ball.weight
    assert clear.weight > lost_me.weight
    assert clear.weight > stale_mate.weight
    assert choose_vote(me, [view(3, -1.0, 0.0, 0.0)], BALL, FIELD).weight == P.min_weight  # an exact tie


# --- the tally ---------------------------------------------------------------------------------
VOTES = [
    Vote(2, 5, 0.6, 0.1),
    Vote(3, 5, 0.3, 0.3),
    Vote(4, 7, 0.9, 0.0),
    Vote(5, 5, 0.2, 0.4),
    Vote(7, 7, 0.1, 0.2),
]


def test_tally_is_the_decayed_weighted_sum():
    totals = tally_totals(VOTES, half_life_s=0.5)
    assert totals[5] == pytest.approx(0.6 * 2**-0.2 + 0.3 * 2**-0.6 + 0.2 * 2**-0.8)
    assert totals[7] == pytest.approx(0.9 + 0.1 * 2**-0.4)
    assert tally(VOTES) == 7


def test_tally_is_the_same_under_every_permutation():
    expected_hero = tally(VOTES)
    expected_totals = tally_totals(VOTES)
    for perm in itertools.permutations(VOTES):
        assert tally(perm) == expected_hero
        assert tally_totals(perm) == expected_totals  # bit for bit: sums in voter order


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(1, 11), st.floats(0.0, 1.0), st.floats(0.0, 1.5)),
        min_size=1, max_size=11,
    ),
    st.randoms(use_true_random=False),
)
def test_tally_order_independence_property(raw, rnd):
    votes = [Vote(voter, hero, w, age) for voter, (hero, w, age) in enumerate(raw, start=1)]
    shuffled = list(votes)
    rnd.shuffle(shuffled)
    assert tally(shuffled) == tally(votes)
    assert tally_totals(shuffled) == tally_totals(votes)


def test_older_votes_decay_and_expire():
    old_heavy, fresh_light = Vote(2, 5, 0.9, 1.0), Vote(3, 6, 0.3, 0.0)
    # 0.9 * 2^-2 = 0.225 < 0.3
    assert tally([old_heavy, fresh_light], half_life_s=0.5) == 6
    # With a long half-life the heavy vote still wins.
    assert tally([old_heavy, fresh_light], half_life_s=5.0) == 5
    # Beyond max_age a vote does not count at all.
    assert tally([Vote(2, 5, 0.9, 1.3)], max_age_s=1.2) is None
    assert tally([]) is None


def test_ties_go_to_the_lowest_unum_and_duplicates_raise():
    assert tally([Vote(2, 8, 0.5, 0.0), Vote(3, 4, 0.5, 0.0)]) == 4
    with pytest.raises(VoteError):
        tally([Vote(2, 8, 0.5, 0.0), Vote(2, 4, 0.5, 0.0)])
    with pytest.raises(VoteError):
        Vote(2, 4, 1.5)
    with pytest.raises(VoteError):
        Vote(2, 0, 0.5)


def test_quantize_weight_matches_the_codec():
    codec = TeamCodec(FIELD)
    for w in np.linspace(0.0, 1.0, 101):
        msg = TeamMessage(sender=3, vote_hero=5, vote_weight=float(w))
        assert quantize_weight(float(w)) == codec.decode(codec.encode(msg)).vote_weight


def test_votes_from_reports_takes_the_latest_per_sender_and_ages_it():
    me = AgentId("A", 4)

    def report(sender, cycle, age, hero, weight=0.5):
        return TeamReport(me, cycle, sender, age, vote_hero=hero, vote_weight=weight if hero else 0.0)

    votes = votes_from_reports(
        [report(2, 100, 0.02, 5), report(2, 122, 0.02, 6), report(3, 110, 0.02, 7), report(6, 120, 0.02, None)],
        now_cycle=130,
    )
    assert [(v.voter, v.hero) for v in votes] == [(2, 6), (3, 7)]
    assert votes[0].age_s == pytest.approx(0.02 + 8 * 0.02)
    assert votes[1].age_s == pytest.approx(0.02 + 20 * 0.02)
    # A newer message without a vote withdraws the older vote.
    assert votes_from_reports([report(2, 100, 0.02, 5), report(2, 110, 0.02, None)], 120) == []


def test_votes_cast_on_a_ball_since_kicked_elsewhere_count_less():
    me = AgentId("A", 4)

    def report(sender, cycle, hero, ball, seen=True):
        return TeamReport(me, cycle, sender, 0.02, sees_ball=seen, ball=ball, vote_hero=hero, vote_weight=0.75)

    # Before the kick, players 2, 3 and 5 voted for 9 with the ball at the centre; since then 6 and 7 saw it
    # 1.2 m away (kicked) and voted for 10.
    reports = [report(2, 100, 9, (0.0, 0.0)), report(3, 102, 9, (0.0, 0.0)), report(5, 104, 9, (0.05, 0.0)),
               report(6, 106, 10, (1.0, 0.0)), report(7, 108, 10, (1.2, 0.0))]
    assert reference_ball(reports, 110) == (1.2, 0.0)  # the youngest seen ball
    plain = votes_from_reports(reports, 110)
    assert tally(plain, P.half_life_s, P.max_age_s) == 9  # three older votes outweigh two new ones
    moved = votes_from_reports(reports, 110, moved_ball_sd_m=P.moved_ball_sd_m)
    w = {v.voter: v.weight for v in moved}
    assert w[7] == pytest.approx(0.75)
    assert w[6] == pytest.approx(0.75 * math.exp(-0.5 * 0.2**2 / P.moved_ball_sd_m**2))
    assert w[2] == pytest.approx(0.75 * math.exp(-0.5 * 1.2**2 / P.moved_ball_sd_m**2))
    assert tally(moved, P.half_life_s, P.max_age_s) == 10
    # An unseen ball is the reference only when nobody sees it; a report without a ball is not discounted.
    assert reference_ball([report(2, 100, 9, (0.0, 0.0)), report(3, 108, 9, (3.0, 0.0), seen=False)], 110) == (0.0, 0.0)
    no_ball = [report(2, 100, 9, None), report(3, 108, 10, (3.0, 0.0))]
    assert {v.voter: v.weight for v in votes_from_reports(no_ball, 110, moved_ball_sd_m=0.5)} == {2: 0.75, 3: 0.75}
    with pytest.raises(VoteError, match="moved_ball_sd_m"):
        votes_from_reports(reports, 110, moved_ball_sd_m=float("nan"))


def test_views_from_the_schemas():
    agent = AgentId("A", 3)
    me = PlayerView.from_pose(Pose(agent, 5, 1.0, 2.0, 0.5, confidence=0.7), fallen=False, sees_ball=True)
    assert (me.unum, me.x, me.theta, me.confidence, me.sees_ball) == (3, 1.0, 0.5, 0.7, True)
    rep = PlayerView.from_report(TeamReport(agent, 5, 6, 0.1, fallen=True, position=(3.0, 4.0)))
    assert rep.unum == 6 and rep.fallen and rep.theta is None and rep.confidence == 0.5
    assert PlayerView.from_report(TeamReport(agent, 5, 6, 0.1)) is None
    assert PlayerView.from_estimate(PlayerEstimate("A", 7, True, 1.0, 1.0, lost=True)) is None
    est = PlayerView.from_estimate(PlayerEstimate("A", 7, True, 1.0, 1.0, age_s=0.3))
    assert est.sees_ball is None and est.age_s == 0.3
    cov = (0.04, 0, 0, 0, 0, 0.09, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1)
    ball = BallView.from_estimate(BallEstimate(1.0, 2.0, cov=cov, age_s=0.5))
    assert ball.sd_m == pytest.approx(math.sqrt(0.065)) and ball.age_s == 0.5
    assert BallView.from_estimate(BallEstimate(1.0, 2.0)).sd_m is None
    assert BallView.from_estimate(BallEstimate(1.0, 2.0, vx=0.5, vy=-1.5)).velocity == (0.5, -1.5)
    with pytest.raises(VoteError, match="velocity"):
        BallView(0.0, 0.0, vx=math.nan)
    with pytest.raises(VoteError, match="intercept_step_s"):
        VoteParams(intercept_step_s=0.0)
    with pytest.raises(VoteError, match="ball_decay_per_s"):
        VoteParams(ball_decay_per_s=0.0)


# --- the nearest profile and the stateful election --------------------------------------------------
def test_nearest_hero_ignores_every_criterion_but_distance():
    me = view(2, 1.0, 0.0, fallen=True, sees_ball=False)  # in front, fallen, blind: still nearest
    mates = [view(3, -1.5, 0.0), view(1, -1.2, 0.0)]
    assert nearest_hero(me, mates, (0.0, 0.0)) == 2
    assert nearest_hero(view(5, 1.0, 0.0), [view(4, -1.0, 0.0)], (0.0, 0.0)) == 4  # tie: lowest unum


def test_election_remembers_the_last_hero_for_the_hysteresis():
    election = HeroElection(FIELD)
    a, b = view(2, -1.00, 0.0, 0.0), view(3, -1.05, 0.0, 0.0)
    assert election.elect([Vote(4, 3, 0.9, 0.0)]) == 3
    assert election.last_hero == 3
    assert election.vote(a, [b], BALL).hero == 3  # the near-tie goes to the last Hero
    assert election.elect([]) is None and election.last_hero is None
    assert election.vote(a, [b], BALL).hero == 2
