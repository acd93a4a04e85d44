"""The behaviour from the decision (each role) and the per-agent tactic core (each profile)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId, BallEstimate, Percept, PlayerEstimate, Pose, TeamReport, WorldModel
from shared.team_message import Role, TeamCodec, TeamMessage
from services.coordinator.hero_vote import VoteParams
from services.coordinator.tactics import (
    Decision, Profile, TacticsParams, Tactician, decide_action, keep_off_ball, limit_closing, own_report,
)
from services.tracker.prediction import BallPrediction

FIELD = SIMSPARK_FIELD
P = TacticsParams()
COV = tuple(np.diag([0.01, 0.01, 0.04, 0.04]).ravel())
UPRIGHT = (0.0, 0.0, 9.81)
ON_ITS_BACK = (9.81, 0.0, 0.0)


def agent(unum=5, side="left"):
    return AgentId("Apollo3D", unum, side)


def percept(me, cycle=100, mode="PlayOn", acc=UPRIGHT):
    return Percept(me, cycle, cycle * 0.02, cycle * 0.02, mode, acc_mps2=acc)


def pose(me, x, y, theta, cycle=100, confidence=0.9):
    return Pose(me, cycle, x, y, theta, confidence=confidence)


def world(me, ball, players=(), cycle=100, vx=0.0, vy=0.0, seen=True):
    b = None if ball is None else BallEstimate(ball[0], ball[1], vx, vy, cov=COV, age_s=0.0, seen=seen)
    return WorldModel(me, cycle, ball=b, players=list(players))


def field_velocity(p: Pose, walk):
    """The walk command's (vx, vy) turned into the field frame."""
    c, s = math.cos(p.theta), math.sin(p.theta)
    return np.array([c * walk[0] - s * walk[1], s * walk[0] + c * walk[1]])


def angle_between(a, b):
    return abs(math.remainder(math.atan2(a[1], a[0]) - math.atan2(b[1], b[0]), 2 * math.pi))


# --- decide_action: one test per role ---------------------------------------------------------------
def test_fallen_players_get_up_whatever_their_role():
    me = agent()
    for role in (Role.HERO, Role.GOALIE, Role.DEFENDER, Role.UNKNOWN):
        a = decide_action(me, FIELD, percept(me, acc=ON_ITS_BACK), pose(me, 0, 0, 0), world(me, (1, 0)),
                          role, (0.0, 0.0))
        assert a.get_up and a.walk == (0.0, 0.0, 0.0) and a.kick is None


def test_a_steps_jolt_on_the_accelerometer_is_no_fall_when_the_localizers_tilt_says_upright():
    """A walking robot's single accelerometer sample can point anywhere; the pose's filtered tilt decides."""
    me = agent()
    upright = dataclasses.replace(pose(me, 0, 0, 0), tilt=(0.02, 0.05))
    a = decide_action(me, FIELD, percept(me, acc=ON_ITS_BACK), upright, world(me, (1, 0)), Role.HERO, (0.0, 0.0))
    assert not a.get_up
    lying = dataclasses.replace(pose(me, 0, 0, 0), tilt=(0.0, -1.5))
    a = decide_action(me, FIELD, percept(me), lying, world(me, (1, 0)), Role.HERO, (0.0, 0.0))
    assert a.get_up


def test_hero_behind_and_aligned_near_goal_kicks_toward_goal():
    me = agent()
    ball = (11.5, 0.5)
    aim = math.atan2(-ball[1], FIELD.opponent_goal_x - ball[0])
    p = pose(me, ball[0] - 0.2 * math.cos(aim), ball[1] - 0.2 * math.sin(aim), aim)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.HERO, None)
    assert a.kick is not None
    speed, direction = a.kick
    assert speed > 0 and abs(direction) < 1e-6


def test_hero_kicks_when_the_lane_is_free_and_dribbles_round_a_blocker():
    me = agent()
    ball = (0.0, 0.0)
    p = pose(me, -0.2, 0.0, 0.0)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.HERO, None)
    assert a.kick is not None and abs(a.kick[1]) < 1e-6
    # An opponent 1.5 m ahead in the kick's lane: dribble (walk through the ball along the aim).
    blocker = PlayerEstimate("Other", 9, False, 1.5, 0.2)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [blocker]), Role.HERO, None)
    assert a.kick is None and a.walk[0] > 0.3 and abs(a.walk[1]) < 0.05
    # Beside the lane or behind the ball it does not count; near the goal the Hero always shoots,
    # at the corner away from an opponent on the line to the goal's centre.
    aside = PlayerEstimate("Other", 9, False, 1.5, 1.0)
    assert decide_action(me, FIELD, percept(me), p, world(me, ball, [aside]), Role.HERO, None).kick is not None
    ball_near = (11.5, 0.0)
    p_near = pose(me, 11.3, 0.0, 0.0)
    blocker_near = PlayerEstimate("Other", 9, False, 12.5, 0.05)
    a = decide_action(me, FIELD, percept(me), p_near, world(me, ball_near, [blocker_near]), Role.HERO, None)
    assert a.kick is not None and a.kick[1] < -0.1  # the right corner: the blocker stands a little left


def test_between_shooting_and_dribbling_range_the_hero_dribbles_on_toward_the_goal():
    from services.coordinator.hero_behaviour import HeroParams
    me = agent()
    h = HeroParams()
    x = FIELD.opponent_goal_x - (h.shoot_range_m + h.dribble_range_m) / 2  # no opponent anywhere
    p = pose(me, x - 0.2, 0.0, 0.0)
    a = decide_action(me, FIELD, percept(me), p, world(me, (x, 0.0)), Role.HERO, None)
    assert a.kick is None and a.walk[0] > 0.3 and abs(a.walk[1]) < 0.05
    far = FIELD.opponent_goal_x - h.dribble_range_m - 1.0
    a = decide_action(me, FIELD, percept(me), pose(me, far - 0.2, 0.0, 0.0), world(me, (far, 0.0)), Role.HERO, None)
    assert a.kick is not None


def test_a_pressed_hero_kicks_the_ball_past_the_opponent_instead_of_dribbling_into_it():
    from services.coordinator.hero_behaviour import HeroParams, escape_direction
    me = agent()
    ball = (0.0, 0.0)
    p = pose(me, -0.2, 0.0, 0.0)
    presser = PlayerEstimate("Other", 9, False, 0.5, 0.0)  # at the ball, straight in the lane
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [presser]), Role.HERO, None)
    assert a.kick is not None and 0.3 <= abs(a.kick[1]) < HeroParams().kick_max_angle_rad
    # the ball's line misses the presser's feet (0.10 m) plus the ball (0.04 m)
    assert 0.5 * math.sin(abs(a.kick[1])) > 0.14
    # Control: the same opponent 1.5 m out does not press: the Hero dribbles (walks through the ball).
    far = PlayerEstimate("Other", 9, False, 1.5, 0.0)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [far]), Role.HERO, None)
    assert a.kick is None and a.walk[0] > 0.3
    # A wall with no gap the body can kick through: dribble, no kick.
    wall = [PlayerEstimate("Other", 9 + i, False, 0.5, y) for i, y in enumerate((-0.3, 0.0, 0.3))]
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, wall), Role.HERO, None)
    assert a.kick is None
    # Beside the side line the escape goes toward the field's centre, never out: a roll of 5.7 m
    # at +-0.3 rad from y = 9 m would end 1.7 m off the line's side.
    near_line = (0.0, FIELD.half_width - 1.0)
    d = escape_direction(FIELD, near_line, 0.0, 0.0, [(0.5, near_line[1])])
    assert d is not None and d < -0.3
    end_y = near_line[1] + 6.0 / 1.05 * math.sin(d)
    assert abs(end_y) < FIELD.half_width
    # never backward, whatever blocks the forward lanes
    assert escape_direction(FIELD, ball, math.pi, math.pi, []) is None


def test_the_shot_goes_to_the_corner_away_from_the_goalie():
    from services.coordinator.hero_behaviour import shot_target
    gx, corner = FIELD.opponent_goal_x, FIELD.goal_half_width - 0.3
    ball = (gx - 3.0, 0.0)
    assert shot_target(FIELD, ball, []) == (gx, 0.0)
    assert shot_target(FIELD, ball, [(gx - 0.3, 0.4)]) == (gx, -corner)
    assert shot_target(FIELD, ball, [(gx - 0.3, -0.4)]) == (gx, corner)
    # an opponent behind the ball does not matter
    assert shot_target(FIELD, ball, [(gx - 5.0, 0.0)]) == (gx, 0.0)


def test_hero_in_front_of_the_ball_walks_round_it_not_through_it():
    me = agent()
    ball = (0.0, 0.0)
    p = pose(me, 2.0, 0.05, math.pi)  # between the ball and the opponent goal, facing the ball
    a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.HERO, None)
    v = field_velocity(p, a.walk)
    to_ball = np.array(ball) - np.array([p.x, p.y])
    assert a.kick is None
    # It heads for a point beside the ball (0.45 m off the aim line), well off the line to the ball.
    assert angle_between(v, to_ball) > 0.15 or np.hypot(*v) < 1e-9
    # From beside the ball it goes diagonally behind it, never to the far side.
    p2 = pose(me, 0.0, 0.45, -math.pi / 2)
    v2 = field_velocity(p2, decide_action(me, FIELD, percept(me), p2, world(me, ball), Role.HERO, None).walk)
    assert v2[0] < 0.0


def test_hero_waits_away_from_the_ball_in_an_opponent_set_piece():
    me = agent(side="left")
    p = pose(me, -0.3, 0.0, 0.0)
    a = decide_action(me, FIELD, percept(me, mode="KickIn_Right"), p, world(me, (0.0, 0.0)), Role.HERO, None)
    assert a.kick is None
    assert field_velocity(p, a.walk)[0] < 0.0  # backs off toward its own goal


def test_field_player_walks_to_its_slot_facing_the_ball_and_stops_there():
    me = agent()
    target = (-5.0, 3.0)
    p = pose(me, -8.0, 3.0, 0.0)
    a = decide_action(me, FIELD, percept(me), p, world(me, (5.0, -2.0)), Role.DEFENDER, target)
    v = field_velocity(p, a.walk)
    assert v[0] > 0.3 and abs(v[1]) < 0.05 and a.kick is None
    # At the slot: no more walking, only turning toward the ball.
    p_at = pose(me, -5.05, 3.0, math.pi / 2)
    a = decide_action(me, FIELD, percept(me), p_at, world(me, (5.0, -2.0)), Role.DEFENDER, target)
    assert a.walk[:2] == (0.0, 0.0) and a.walk[2] < 0.0  # the ball is to the right


def test_field_player_goes_round_the_ball_on_its_way():
    me = agent()
    p = pose(me, -3.0, 0.0, 0.0)
    a = decide_action(me, FIELD, percept(me), p, world(me, (0.0, 0.0)), Role.MIDFIELDER, (3.0, 0.0))
    v = field_velocity(p, a.walk)
    assert abs(v[1]) > 0.1  # not straight through the ball


def test_goalie_moves_to_the_predicted_crossing_clamped_to_the_goal_mouth():
    me = agent(1)
    p = pose(me, FIELD.own_goal_x + P.goalie_line_offset_m, 0.0, 0.0)
    ball = (-8.0, 2.0)
    slot = (FIELD.own_goal_x + 0.5, 0.2)

    def prediction(cross_y):
        return BallPrediction(-20.0, cross_y, 1.0, True, 0.8, cross_y, 0.1)

    post = FIELD.goal_half_width - P.goalie_post_margin_m
    for cross_y, expected_y in ((0.6, 0.6), (1.3, post), (-1.3, -post)):
        a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.GOALIE, slot, prediction(cross_y))
        v = field_velocity(p, a.walk)
        assert np.sign(v[1]) == np.sign(expected_y) and abs(v[0]) < 0.05  # steps sideways
        assert a.walk[2] > 0.0  # keeps turning to face the ball (up and to the left)
    # A crossing far wide of the goal does not pull it out: it holds its slot.
    a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.GOALIE, slot, prediction(6.0))
    v = field_velocity(p, a.walk)
    assert v[0] > 0.0 and v[1] > 0.0  # toward the slot (-14.5, 0.2)


def test_beam_modes_use_the_skeleton_beam():
    me = agent(3)
    a = decide_action(me, FIELD, percept(me, mode="BeforeKickOff"), None, None, Role.DEFENDER, None)
    assert a.beam is not None


def test_no_ball_means_search():
    me = agent()
    a = decide_action(me, FIELD, percept(me), pose(me, 0, 0, 0), world(me, None), Role.FORWARD, (1.0, 1.0))
    assert a.walk[:2] == (0.0, 0.0) and a.walk[2] != 0.0


# --- the Tactician: profiles -------------------------------------------------------------------------
CODEC = TeamCodec(FIELD)


def heard(listener, sender, position, ball, vote=None, weight=0.0, cycle=99, sees_ball=True, roles=None):
    """A teammate's report as the channel delivers it (quantized by the codec)."""
    msg = CODEC.decode(CODEC.encode(TeamMessage(
        sender=sender, sees_ball=sees_ball, ball=ball, position=position, position_confident=True,
        roles=roles or (Role.UNKNOWN,) * 11, vote_hero=vote, vote_weight=weight,
    )))
    return TeamReport(listener, cycle, sender, 0.02, msg.fallen, msg.sees_ball, msg.position_confident, msg.ball,
                      msg.position, [int(r) for r in msg.roles], msg.vote_hero, msg.vote_weight, msg.slot_counter)


def test_voting_follows_the_team_tally_not_the_own_opinion():
    me = agent(5)
    ball = (0.0, 0.0)
    # I am nearest, but four teammates vote for 7 with high weight.
    reports = [heard(me, u, (-3.0 + u * 0.1, 2.0 * (u - 4)), ball, vote=7, weight=0.9) for u in (2, 3, 4, 7)]
    t = Tactician(me, FIELD, profile="voting")
    d = t.step(percept(me), pose(me, -0.4, 0.0, 0.0), world(me, ball), reports)
    assert isinstance(d, Decision)
    assert d.vote.hero == 5  # my own opinion
    assert d.hero == 7 and d.role != Role.HERO
    assert d.proposal[6] == Role.HERO and d.proposal.count(Role.HERO) == 1
    assert d.target is not None


def test_the_understudy_holds_still_facing_the_ball_until_elected_or_its_hold_runs_out():
    me = agent(5)
    ball = (0.0, 0.0)
    # My own vote names me (nearest), the team's tally elects 7: without the hold I walk to my slot.
    reports = [heard(me, u, (-3.0 + u * 0.1, 2.0 * (u - 4)), ball, vote=7, weight=0.9) for u in (2, 3, 4, 7)]
    my_pose = pose(me, -1.2, 0.8, -1.5)  # facing away from the ball, to its lower left

    def step(t, cycle, reps=reports):
        d = t.step(percept(me, cycle), dataclasses.replace(my_pose, cycle=cycle), world(me, ball, cycle=cycle),
                   [dataclasses.replace(r, cycle=cycle - 1) for r in reps])
        return d, np.hypot(*d.action.walk[:2])

    d, speed = step(Tactician(me, FIELD, profile="voting"), 100)
    assert d.vote.hero == 5 and d.hero == 7 and speed > 0.1  # the control: off by default
    t = Tactician(me, FIELD, profile="voting", params=dataclasses.replace(P, understudy_hold_s=0.5))
    d, speed = step(t, 100)
    assert d.vote.hero == 5 and d.hero == 7
    assert speed == 0.0 and d.action.walk[2] > 0.5  # standing, turning left toward the ball
    assert step(t, 125)[1] == 0.0  # 0.5 s on: still holding
    assert step(t, 126)[1] > 0.1  # the hold ran out: to its slot after all
    assert t.understudy_cycles == 2  # the cycles it held (two steps here)
    # Elected at last: the Hero goes for the ball; the hold starts afresh the next time.
    mine = [dataclasses.replace(r, vote_hero=5) for r in reports]
    d, speed = step(t, 127, mine)
    assert d.hero == 5 and d.role == Role.HERO and speed > 0.1
    assert step(t, 128)[1] == 0.0
    # Other profiles never hold (no tally to wait for).
    d, speed = step(Tactician(me, FIELD, profile="no-comm", params=dataclasses.replace(P, understudy_hold_s=0.5)), 100)
    assert speed > 0.1


def test_the_vote_uses_the_tracker_s_ball_velocity_to_hand_a_kicked_ball_on():
    # Player 8 has just kicked the ball toward +x at 5 m/s; its forward 11 stands 4.5 m down the path.
    me = agent(8)
    forward = PlayerEstimate("Apollo3D", 11, True, 4.5, 0.5)
    t = Tactician(me, FIELD, profile="no-comm")
    kicked = t.step(percept(me), pose(me, -0.3, 0.0, 0.0), world(me, (0.0, 0.0), [forward], vx=5.0), [])
    assert kicked.vote.hero == 11 and kicked.role != Role.HERO
    # The control: the same ball lying still is the kicker's.
    still = Tactician(me, FIELD, profile="no-comm").step(percept(me), pose(me, -0.3, 0.0, 0.0),
                                                         world(me, (0.0, 0.0), [forward]), [])
    assert still.vote.hero == 8 and still.role == Role.HERO


def test_nearest_profile_ignores_votes():
    me = agent(5)
    ball = (0.0, 0.0)
    reports = [heard(me, u, (-3.0, 2.0 * (u - 4)), ball, vote=7, weight=0.9) for u in (2, 3, 4, 7)]
    d = Tactician(me, FIELD, profile=Profile.NEAREST).step(percept(me), pose(me, -0.4, 0.0, 0.0),
                                                           world(me, ball), reports)
    assert d.hero == 5 and d.role == Role.HERO and d.vote is None


def test_no_comm_ignores_messages():
    me = agent(5)
    ball = (0.0, 0.0)
    reports = [heard(me, u, (-0.3, 0.1), ball, vote=u, weight=0.9) for u in (2, 3, 4)]
    d = Tactician(me, FIELD, profile="no-comm").step(percept(me), pose(me, -0.4, 0.0, 0.0), world(me, ball),
                                                     reports)
    assert d.hero == 5 and d.role == Role.HERO  # the heard players right behind the ball do not exist for it


def test_goalie_profile_roles():
    me = agent(1)
    ball = (3.0, 1.0)
    d = Tactician(me, FIELD).step(percept(me), pose(me, -14.5, 0.0, 0.0), world(me, ball), [])
    assert d.role == Role.GOALIE and d.hero != 1 and d.vote is None  # alone, ball outside its area: no vote


def test_two_agents_hearing_the_same_messages_agree_on_hero_and_slots():
    """Agents 3 and 4 of an 11-player team, each with its own sent message and the other's as heard."""
    ball = (2.0, 1.0)
    a3, a4 = agent(3), agent(4)
    tacticians = {3: Tactician(a3, FIELD), 4: Tactician(a4, FIELD)}
    poses = {3: (1.0, 3.0), 4: (1.2, -2.0)}
    others = {u: (-6.0 + u, 4.0 * math.sin(u)) for u in (1, 2, 5, 6, 7, 8, 9, 10, 11)}
    sent, decisions = {}, {}
    # Cycle 100: each says its message (as the codec carries it); heard by everyone at 101.
    for u, t in tacticians.items():
        me = t.agent
        d = t.step(percept(me, 100), pose(me, *poses[u], 0.0, 100), world(me, ball, cycle=100), [])
        msg = CODEC.decode(CODEC.encode(TeamMessage(
            sender=u, sees_ball=True, ball=ball, position=poses[u], position_confident=True,
            roles=d.proposal, vote_hero=d.vote.hero, vote_weight=d.vote.weight)))
        t.remember_sent(msg, 100)
        sent[u] = msg
    for u, t in tacticians.items():
        me = t.agent
        other = 4 if u == 3 else 3
        reports = [heard(me, s, xy, ball, cycle=101) for s, xy in others.items()]
        reports.append(own_report(me, sent[other], 100))  # the other's message as heard
        # Each agent's own estimates differ (its own pose is fresher than its message, its ball noisier).
        d = t.step(percept(me, 102), pose(me, poses[u][0] + 0.03, poses[u][1], 0.1, 102),
                   world(me, (ball[0] + 0.02 * u, ball[1]), cycle=102), reports)
        decisions[u] = d
    d3, d4 = decisions[3], decisions[4]
    assert d3.hero == d4.hero is not None
    assert d3.plan.assignment.slots == d4.plan.assignment.slots
    assert d3.target != d4.target
    slots = [s for s in d3.plan.assignment.slots if s is not None]
    assert len(slots) == len(set(slots))


def test_remember_sent_joins_the_data_only_when_the_teammates_hear_it():
    me = agent(4)
    t = Tactician(me, FIELD, params=TacticsParams(vote=VoteParams()))
    msg = TeamMessage(sender=4, ball=(1.0, 1.0), position=(0.0, 0.0), vote_hero=9, vote_weight=0.9)
    t.remember_sent(msg, 100)
    assert t._own_sent(100) is None and t._own_sent(101).vote_hero == 9
    with pytest.raises(ValueError):
        t.remember_sent(TeamMessage(sender=3), 100)


# --- the Hero's kick and chase, the others' way out, the team size ------------------------------------
def test_hero_kicks_off_axis_within_the_kick_angle_without_squaring_up():
    me = agent()
    ball = (0.0, 0.0)
    # Behind the ball, the body turned 40 degrees off the aim: the kick's own direction makes up the rest.
    theta = math.radians(40.0)
    p = pose(me, -0.2 * math.cos(theta), -0.2 * math.sin(theta), theta)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.HERO, None)
    assert a.kick is not None and a.kick[0] == pytest.approx(P.hero.kick_speed_mps)
    assert a.kick[1] == pytest.approx(-theta, abs=0.05)
    # Turned 70 degrees away (beyond the kick angle): no kick, it turns toward the aim.
    theta = math.radians(70.0)
    p = pose(me, -0.2 * math.cos(theta), -0.2 * math.sin(theta), theta)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.HERO, None)
    assert a.kick is None and a.walk[2] < 0.0


def test_hero_runs_to_where_a_rolling_ball_will_stop_not_behind_it():
    me = agent()
    p = pose(me, -2.0, 0.0, math.pi / 2)
    # The ball at the origin rolls up the field (+y) at 3 m/s: it stops about 2.9 m up.
    a = decide_action(me, FIELD, percept(me), p, world(me, (0.0, 0.0), vx=0.0, vy=3.0), Role.HERO, None)
    v = field_velocity(p, a.walk)
    assert v[1] > 0.3 and a.kick is None  # heads up the field with the ball
    still = decide_action(me, FIELD, percept(me), p, world(me, (0.0, 0.0)), Role.HERO, None)
    assert field_velocity(p, still.walk)[1] < v[1] - 0.2


def test_a_field_player_next_to_the_ball_steps_straight_out_of_the_heros_way():
    me = agent()
    ball = (0.0, 0.0)
    p = pose(me, 0.5, 0.0, math.pi)  # 0.5 m in front of the ball; its slot is behind the ball
    a = decide_action(me, FIELD, percept(me), p, world(me, ball), Role.SUPPORTER, (-2.0, 1.5))
    v = field_velocity(p, a.walk)
    assert v[0] > 0.1 and abs(v[1]) < 0.3 * v[0]  # away from the ball first, not across it


def test_a_three_player_team_uses_three_player_formations_and_an_eleven_entry_codec():
    me = agent(2)
    ball = (5.0, 2.0)
    roles = (Role.GOALIE, Role.DEFENDER, Role.HERO) + (Role.UNKNOWN,) * 8
    reports = [heard(me, 3, (4.5, 2.0), ball, vote=3, weight=0.9, roles=roles),
               heard(me, 1, (-14.0, 0.0), ball, vote=3, weight=0.9, roles=roles)]
    t = Tactician(me, FIELD, players=3)
    d = t.step(percept(me), pose(me, -3.0, 0.0, 0.0), world(me, ball), reports)
    assert d.hero == 3 and len(d.proposal) == 3
    assert d.plan.team_roles == (Role.GOALIE, Role.DEFENDER, Role.HERO)  # the heard 11-entry vectors count
    # Before kick-off it beams to a 3-player kick-off spot, not an 11-player defender's 10 m back.
    beam = decide_action(me, FIELD, percept(me, mode="BeforeKickOff"), None, None, Role.UNKNOWN, None, players=3)
    assert beam.beam is not None and beam.beam[0] > -0.5 * FIELD.half_length


def test_intercept_point_is_the_ball_at_rest_and_the_rest_point_for_a_slow_walker():
    from services.coordinator.hero_behaviour import HeroParams, intercept_point

    assert intercept_point((-3.0, 0.0), (1.0, 2.0), (0.0, 0.0), 0.7) == pytest.approx((1.0, 2.0))
    k = HeroParams().ball_decay_per_s
    far = intercept_point((-20.0, 0.0), (0.0, 0.0), (2.0, 0.0), 0.7, HeroParams(intercept_max_s=60.0))
    assert far == pytest.approx((2.0 / k, 0.0), abs=1e-3)  # the walk takes so long the ball has stopped
    near = intercept_point((0.5, 0.0), (0.0, 0.0), (2.0, 0.0), 0.7)
    assert 0.0 < near[0] < 2.0 / k
    with pytest.raises(ValueError):
        intercept_point((0.0, 0.0), (0.0, 0.0), (1.0, 0.0), 0.0)


# --- contact avoidance --------------------------------------------------------------------------------
def test_walking_at_a_robot_close_by_slows_to_a_safe_closing_speed_and_keeps_the_way_round():
    me = agent()
    p = pose(me, 0.0, 0.0, 0.5)
    robot = (0.5, 0.0)  # centres 0.5 m apart: near contact
    walk = (0.7 * math.cos(-0.5), 0.7 * math.sin(-0.5), 0.3)  # straight at it along field +x, and turning
    limited = limit_closing(p, walk, [robot], P)
    v = field_velocity(p, limited)
    allowed = P.contact_floor_mps + P.contact_gain_per_s * (0.5 - P.contact_body_m)
    assert v[0] == pytest.approx(allowed) and v[1] == pytest.approx(0.0, abs=1e-12)
    assert limited[2] == 0.3  # the turn is kept
    # two players of this code closing on each other stay below the server's 0.4 m/s fall threshold
    assert 2 * P.contact_floor_mps < 0.4
    # walking past it (across the line to it) is not slowed; far away nothing changes
    across = (0.7 * math.cos(-0.5 + math.pi / 2), 0.7 * math.sin(-0.5 + math.pi / 2), 0.0)
    assert np.allclose(limit_closing(p, across, [robot], P), across)
    assert np.allclose(limit_closing(p, walk, [(3.0, 0.0)], P), walk)
    away = (-walk[0], -walk[1], 0.0)
    assert np.allclose(limit_closing(p, away, [robot], P), away)


def test_keeping_the_direction_near_a_robot_slows_the_whole_walk_instead_of_turning_it_aside():
    me = agent()
    p = pose(me, 0.0, 0.0, 0.0)
    robot = (0.4, 0.4)  # 45 degrees left of the walk, 0.57 m away
    walk = (0.7, 0.0, 0.2)
    allowed = P.contact_floor_mps + P.contact_gain_per_s * (math.hypot(0.4, 0.4) - P.contact_body_m)
    cut = field_velocity(p, limit_closing(p, walk, [robot], P))
    slowed = limit_closing(p, walk, [robot], P, keep_direction=True)
    v = field_velocity(p, slowed)
    n = np.array([1.0, 1.0]) / math.sqrt(2.0)
    assert float(cut @ n) == pytest.approx(allowed) and float(v @ n) == pytest.approx(allowed)
    assert cut[1] < -0.1  # cut: it slides off to the right, away from where it was going
    assert v[1] == pytest.approx(0.0, abs=1e-12) and v[0] == pytest.approx(allowed * math.sqrt(2.0))
    assert slowed[2] == 0.2
    with pytest.raises(ValueError, match="hero_contact_slows"):
        TacticsParams(hero_contact_slows=1)


def test_keep_right_steps_aside_for_a_robot_standing_or_coming_but_not_for_one_going_the_same_way():
    from services.coordinator.hero_behaviour import keep_right
    start, waypoint, robot = (0.0, 0.0), (2.0, 0.0), [(0.4, 0.05)]
    assert keep_right(start, waypoint, robot, 0.5, 0.4) == pytest.approx((2.0, -0.4))  # no velocities: always
    for v, steps in (((0.0, 0.0), True), ((-0.5, 0.0), True), ((0.5, 0.1), False), ((0.05, 0.6), True)):
        moved = keep_right(start, waypoint, robot, 0.5, 0.4, [v], max_along_mps=0.2)
        assert (moved != waypoint) == steps, v
    # a velocity list that does not match the robots is not used
    assert keep_right(start, waypoint, robot, 0.5, 0.4, [], max_along_mps=0.2) == pytest.approx((2.0, -0.4))


def test_the_hero_and_a_formation_player_slow_down_next_to_an_opponent():
    me = agent(5)
    opponent = PlayerEstimate("Opp", 3, False, 0.55, 0.0)
    w = world(me, (6.0, 0.5), players=[opponent])
    for role, slot in ((Role.HERO, None), (Role.MIDFIELDER, (4.0, 0.0))):
        a = decide_action(me, FIELD, percept(me), pose(me, 0.0, 0.0, 0.0), w, role, slot)
        free = decide_action(me, FIELD, percept(me), pose(me, 0.0, 0.0, 0.0), world(me, (6.0, 0.5)), role, slot)
        assert a.kick is None and free.walk[0] > 0.3
        allowed = P.contact_floor_mps + P.contact_gain_per_s * (0.55 - P.contact_body_m)
        assert a.walk[0] <= allowed + 1e-9 < free.walk[0]


def test_a_formation_player_near_the_ball_never_walks_toward_it_nor_where_it_will_stop():
    me = agent(7)
    p = pose(me, 0.0, 0.0, 0.0)
    at_ball = (0.7, 0.0, 0.0)  # field +x, straight at a ball 2 m ahead
    ball = (2.0, 0.0)
    v = field_velocity(p, keep_off_ball(p, at_ball, ball, (0.0, 0.0), P))
    assert np.allclose(v, 0.0)
    diagonal = (0.5, 0.5, 0.2)
    limited = keep_off_ball(p, diagonal, ball, (0.0, 0.0), P)
    assert np.allclose(field_velocity(p, limited), [0.0, 0.5]) and limited[2] == 0.2
    # a ball rolling at the player: backing away along its path (toward its rest point) is cut too
    rolling = (3.0, 0.0)
    back = (-0.7, 0.0, 0.0)
    assert np.allclose(field_velocity(p, keep_off_ball(p, back, rolling, (-4.0, 0.0), P)), 0.0)
    assert np.allclose(keep_off_ball(p, back, rolling, (0.0, 0.0), P), back)  # lying still: away is fine
    # far from both, nothing changes
    assert keep_off_ball(p, at_ball, (6.0, 0.0), (0.0, 0.0), P) == at_ball
    # in decide_action: a midfielder whose slot lies beyond a ball 2 m ahead goes round, not at it
    w = world(me, ball)
    a = decide_action(me, FIELD, percept(me), p, w, Role.MIDFIELDER, (6.0, 0.0))
    assert field_velocity(p, a.walk) @ np.array([1.0, 0.0]) <= 1e-9


def test_the_new_behaviour_settings_refuse_bad_values():
    from services.coordinator.hero_behaviour import HeroParams
    for name in ("contact_avoid_m", "contact_body_m", "contact_floor_mps", "contact_gain_per_s", "keep_off_ball_m",
                 "understudy_hold_s"):
        for bad in (-0.1, math.nan, math.inf):
            with pytest.raises(ValueError, match=name):
                TacticsParams(**{name: bad})
    for name in ("dribble_range_m", "shot_post_margin_m", "shoot_range_m", "press_radius_m", "escape_lane_base_m"):
        with pytest.raises(ValueError, match=name):
            HeroParams(**{name: math.nan})
    with pytest.raises(ValueError, match="escape_step_rad"):
        HeroParams(escape_step_rad=0.0)
    with pytest.raises(ValueError, match="escape_max_heading_rad"):
        HeroParams(escape_max_heading_rad=math.pi / 2)
    from services.coordinator.hero_vote import VoteError, VoteParams
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(VoteError, match="moved_ball_sd_m"):
            VoteParams(moved_ball_sd_m=bad)


# --- the pass ---------------------------------------------------------------------------------------
def mate(unum, x, y):
    return PlayerEstimate("Apollo3D", unum, True, x, y)


def test_a_pressed_hero_passes_to_an_open_teammate_ahead_instead_of_kicking_past_the_opponent():
    from services.coordinator.hero_behaviour import HeroParams
    me = agent()
    h = HeroParams()
    ball, p = (0.0, 0.0), pose(me, -0.2, 0.0, 0.0)
    presser = PlayerEstimate("Other", 9, False, 0.5, 0.0)
    forward = mate(9, 2.5, 2.5)  # up and left, clear of the presser's lane
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [presser, forward]), Role.HERO, None)
    assert a.kick is not None
    speed, direction = a.kick
    # to the receive point 0.8 m in front of the forward, on its line to the goal, at k (d + 0.5)
    to_goal = math.hypot(FIELD.opponent_goal_x - 2.5, 2.5)
    rx, ry = 2.5 + h.pass_lead_m * (FIELD.opponent_goal_x - 2.5) / to_goal, 2.5 - h.pass_lead_m * 2.5 / to_goal
    assert direction == pytest.approx(math.atan2(ry, rx), abs=1e-6)
    assert speed == pytest.approx(h.ball_decay_per_s * (math.hypot(rx, ry) + h.pass_overrun_m), abs=1e-6)
    assert speed < h.kick_speed_mps
    # Controls: passing off, the escape kick again; the forward marked, or the lane to it cut, no pass.
    off = dataclasses.replace(P, hero=dataclasses.replace(h, pass_max_m=0.0))
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [presser, forward]), Role.HERO, None, params=off)
    assert a.kick is not None and a.kick[0] == h.kick_speed_mps
    marker = PlayerEstimate("Other", 8, False, 3.6, 2.7)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [presser, forward, marker]), Role.HERO, None)
    assert a.kick is None or a.kick[0] == h.kick_speed_mps
    cutter = PlayerEstimate("Other", 8, False, 1.6, 1.15)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [presser, forward, cutter]), Role.HERO, None)
    assert a.kick is None or a.kick[0] == h.kick_speed_mps
    # The own goalie is nobody to pass to.
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [presser, mate(1, 2.5, 2.5)]), Role.HERO, None)
    assert a.kick is None or a.kick[0] == h.kick_speed_mps


def test_between_shooting_and_dribbling_range_the_hero_passes_to_a_forward_in_shooting_range():
    from services.coordinator.hero_behaviour import HeroParams
    me = agent()
    h = HeroParams()
    x = FIELD.opponent_goal_x - 7.0
    p = pose(me, x - 0.2, 0.0, 0.0)
    forward = mate(10, FIELD.opponent_goal_x - 4.0, -1.0)  # its receive point is 3.3 m from the goal
    a = decide_action(me, FIELD, percept(me), p, world(me, (x, 0.0), [forward]), Role.HERO, None)
    assert a.kick is not None and a.kick[0] < h.kick_speed_mps and a.kick[1] < 0.0
    # Unpressed, a teammate level with the ball gains too little: dribble on.
    square = mate(10, x, -2.5)
    a = decide_action(me, FIELD, percept(me), p, world(me, (x, 0.0), [square]), Role.HERO, None)
    assert a.kick is None and a.walk[0] > 0.3


def test_a_free_long_kick_gives_way_to_a_pass_only_when_the_other_side_would_collect_it():
    from services.coordinator.hero_behaviour import HeroParams
    me = agent()
    h = HeroParams()
    ball, p = (-3.0, 0.0), pose(me, -3.2, 0.0, 0.0)
    forward = mate(9, -0.5, 2.5)
    waiting = PlayerEstimate("Other", 4, False, 3.0, 0.0)  # where the 5.7 m kick stops: a defender
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [forward, waiting]), Role.HERO, None)
    assert a.kick is not None and a.kick[0] < h.kick_speed_mps and a.kick[1] > 0.3  # the pass, up and left
    # A teammate nearer than the defender to where the kick stops: the long kick at the goal.
    runner = mate(10, 2.7, 0.1)
    a = decide_action(me, FIELD, percept(me), p, world(me, ball, [forward, waiting, runner]), Role.HERO, None)
    assert a.kick == (h.kick_speed_mps, pytest.approx(0.0, abs=1e-6))


def test_pass_settings_refuse_bad_values():
    from services.coordinator.hero_behaviour import HeroParams
    with pytest.raises(ValueError, match="pass_min_m"):
        HeroParams(pass_min_m=3.0, pass_max_m=2.0)
    with pytest.raises(ValueError, match="pass_lead_m"):
        HeroParams(pass_lead_m=-1.0)
    assert HeroParams(pass_min_gain_pressed_m=-2.0, pass_max_m=0.0).pass_max_m == 0.0


def test_two_heroes_going_round_the_ball_toward_each_other_keep_right_and_pass():
    # The deadlock of a traced game: the ball at (-0.87, -1.06); our 7 in front of it (for our attack, +x),
    # their 11 in front of it for theirs (-x), both below it, 0.3 m apart, each going round toward the
    # other's place. Each walks in its own team frame; the right team's frame is the global one turned by pi.
    from services.coordinator.hero_behaviour import HeroParams, hero_action
    ball = (-0.87, -1.06)
    ours, theirs = (ball[0] + 0.16, ball[1] - 0.41), (ball[0] - 0.14, ball[1] - 0.48)
    flip = lambda xy: (-xy[0], -xy[1])  # noqa: E731 - global <-> the right team's frame

    def walk_global(me_xy, theta, ball_xy, other_xy, side, h):
        me = agent(7 if side == "left" else 11, side)
        pz = pose(me, me_xy[0], me_xy[1], theta)
        a = hero_action(me, 100, FIELD, pz, ball_xy, (0.0, 0.0), [other_xy], False, h)
        v = field_velocity(pz, a.walk)
        return v if side == "left" else -v

    for h, passes in ((HeroParams(), True), (HeroParams(pass_by_offset_m=0.0), False)):
        v_ours = walk_global(ours, math.pi, ball, theirs, "left", h)
        v_theirs = walk_global(flip(theirs), math.pi, flip(ball), flip(ours), "right", h)
        gap = np.subtract(theirs, ours)
        # the across-the-gap parts (perpendicular to the line between them): opposite signs when passing
        n = np.array([-gap[1], gap[0]]) / np.hypot(*gap)
        if passes:
            assert float(v_ours @ n) * float(v_theirs @ n) < 0.0
            assert abs(float(v_ours @ n)) > 0.1 and abs(float(v_theirs @ n)) > 0.1
        else:  # the control: both head for the same side of the ball, straight at each other
            assert float(v_ours @ gap) > 0.0 and float(v_theirs @ -gap) > 0.0
            assert abs(float(v_ours @ n)) < 0.1 or float(v_ours @ n) * float(v_theirs @ n) > 0.0


def test_the_role_plan_is_reused_while_the_shared_data_stay_the_same_and_equals_a_fresh_one():
    """With voting the plan's inputs are the heard messages: between two messages nothing is computed again."""
    ball = (2.0, 1.0)
    me = agent(5)
    # Everyone has spoken, this agent too (its own message is what the others use for it).
    others = {u: (-6.0 + u, 4.0 * math.sin(u)) for u in (1, 2, 3, 4, 6, 7, 8, 9, 10, 11)}
    reports = [heard(me, s, xy, ball, cycle=101) for s, xy in others.items()]
    own = CODEC.decode(CODEC.encode(TeamMessage(sender=5, sees_ball=True, ball=ball, position=(1.0, 3.0),
                                                position_confident=True, roles=(Role.UNKNOWN,) * 11)))
    t = Tactician(me, FIELD)
    t.remember_sent(own, 100)
    first = t.step(percept(me, 102), pose(me, 1.0, 3.0, 0.0, 102), world(me, ball, cycle=102), reports)
    # Next cycle: the own pose and ball moved a little, the messages did not.
    again = t.step(percept(me, 103), pose(me, 1.01, 3.0, 0.0, 103), world(me, (2.01, 1.0), cycle=103), reports)
    assert (t.plans_computed, t.plans_reused) == (1, 1)
    assert again.plan is first.plan
    # The same as a tactician that computes it afresh.
    fresh = Tactician(me, FIELD)
    fresh.remember_sent(own, 100)
    fresh.step(percept(me, 102), pose(me, 1.0, 3.0, 0.0, 102), world(me, ball, cycle=102), reports)
    fresh._plan_key = None
    redo = fresh.step(percept(me, 103), pose(me, 1.01, 3.0, 0.0, 103), world(me, (2.01, 1.0), cycle=103), reports)
    assert fresh.plans_computed == 2
    assert redo.plan.assignment.slots == again.plan.assignment.slots and redo.action == again.action
    # A new message (player 7 moved) is a new plan.
    moved = [r if r.sender != 7 else heard(me, 7, (3.0, -2.0), ball, cycle=103) for r in reports]
    t.step(percept(me, 104), pose(me, 1.02, 3.0, 0.0, 104), world(me, (2.02, 1.0), cycle=104), moved)
    assert (t.plans_computed, t.plans_reused) == (2, 1)


RECEIVE = dataclasses.replace(P, hero=dataclasses.replace(P.hero, receive_lane_m=0.5))


def test_a_ball_rolling_at_the_hero_from_the_front_is_met_not_waited_for():
    me = agent()
    p = pose(me, 0.0, 0.0, 0.0)  # facing the opponent goal; an opponent's kick rolls at it from 1.5 m
    a = decide_action(me, FIELD, percept(me), p, world(me, (1.5, 0.1), vx=-3.0), Role.HERO, None, params=RECEIVE)
    v = field_velocity(p, a.walk)
    assert a.kick is None and v[0] > 0.3  # it walks at the ball
    assert angle_between(v, (1.5, 0.1)) < 0.3
    assert abs(math.remainder(p.theta + a.walk[2], 2 * math.pi)) < 0.5  # still facing its aim, not turning away


def test_a_ball_rolling_past_the_hero_from_behind_is_followed_beside_its_path():
    me = agent()
    p = pose(me, 0.0, 0.0, math.pi)  # facing back at a pass rolling up the field at it from 1.2 m behind
    b = world(me, (-1.2, -0.05), vx=2.5)  # it stops about 1.2 m beyond the Hero
    a = decide_action(me, FIELD, percept(me), p, b, Role.HERO, None, params=RECEIVE)
    v = field_velocity(p, a.walk)
    assert a.kick is None
    assert v[0] > 0.2  # toward where the ball stops, not sideways or at the ball
    assert v[1] > 0.1  # and out of its path, on its own side (the path runs just below it)
    # off (the default): it steps aside to a point beside where it meets the ball, as before
    old = field_velocity(p, decide_action(me, FIELD, percept(me), p, b, Role.HERO, None).walk)
    assert old[0] < 0.0


MEET = P  # meeting the ball is the default (hero.meet_radius_m = 0.8)
NO_MEET = dataclasses.replace(P, hero=dataclasses.replace(P.hero, meet_radius_m=0.0))


def test_a_ball_arriving_where_the_hero_stands_is_met_from_either_side():
    me = agent()
    # In front of a ball rolling up from its own side (a pass from behind): it stops about where the Hero
    # stands, so the Hero meets it on its way instead of stepping aside to go round where it will be.
    p = pose(me, 0.0, 0.0, math.pi)
    b = world(me, (-1.4, 0.3), vx=1.6, vy=-0.3)
    v = field_velocity(p, decide_action(me, FIELD, percept(me), p, b, Role.HERO, None, params=MEET).walk)
    assert angle_between(v, (-1.4, 0.3)) < 0.35 and np.hypot(*v) > 0.2
    old = field_velocity(p, decide_action(me, FIELD, percept(me), p, b, Role.HERO, None, params=NO_MEET).walk)
    assert angle_between(old, (-1.4, 0.3)) > 0.6  # off: aside, toward a point beside it (before session 15)
    # Behind a ball coming from the opponent side: the same.
    p = pose(me, 0.0, 0.0, 0.0)
    b = world(me, (1.6, -0.2), vx=-1.8, vy=0.2)
    v = field_velocity(p, decide_action(me, FIELD, percept(me), p, b, Role.HERO, None, params=MEET).walk)
    assert angle_between(v, (1.6, -0.2)) < 0.35
    # A ball rolling away, or one whose meeting point is farther than the radius, is approached as before.
    for ball, vx in (((0.8, 0.0), 1.5), ((3.0, 0.0), -0.8)):
        b = world(me, ball, vx=vx)
        a_meet = decide_action(me, FIELD, percept(me), p, b, Role.HERO, None, params=MEET)
        assert a_meet == decide_action(me, FIELD, percept(me), p, b, Role.HERO, None, params=NO_MEET)


def test_ball_coming_needs_a_rolling_ball_whose_path_passes_near_the_player_ahead_of_it():
    from services.coordinator.hero_behaviour import ball_coming
    h = RECEIVE.hero
    assert ball_coming((0.0, 0.0), (2.0, 0.2), (-3.0, 0.0), h)
    assert not ball_coming((0.0, 0.0), (2.0, 0.2), (-3.0, 0.0))  # off by default
    assert not ball_coming((0.0, 0.0), (2.0, 0.2), (-0.3, 0.0), h)  # too slow
    assert not ball_coming((0.0, 0.0), (2.0, 0.8), (-3.0, 0.0), h)  # passes 0.8 m beside
    assert not ball_coming((0.0, 0.0), (2.0, 0.2), (3.0, 0.0), h)  # rolling away


def test_a_formation_player_near_a_rolling_ball_neither_follows_it_nor_cuts_across_to_meet_it():
    me = agent(7)
    p = pose(me, 0.0, 0.0, 0.0)
    path = dataclasses.replace(P, keep_off_ball_path=True)
    ball, rolling = (1.5, 0.0), (3.0, 0.0)  # it stops about 4.4 m ahead: beyond keep_off_ball_m
    follow = (0.7, 0.0, 0.0)
    assert np.allclose(field_velocity(p, keep_off_ball(p, follow, ball, rolling, path)), 0.0)
    assert keep_off_ball(p, follow, ball, rolling, P) != follow  # by default only its component toward the ball
    assert field_velocity(p, keep_off_ball(p, (0.5, 0.5, 0.0), ball, rolling, P))[1] > 0.4
    # a ball rolling past 1 m to the side: walking over to where it would meet it is cut
    passing, across = (1.5, 1.0), (-3.0, 0.0)
    to_path = (0.0, 0.7, 0.0)
    from shared import ball_roll
    (met,) = ball_roll.meeting_points(np.zeros((1, 2)), np.array(passing), np.array(across), P.behaviour.max_speed,
                                      P.hero.ball_decay_per_s)
    v = field_velocity(p, keep_off_ball(p, to_path, passing, across, path))
    assert v @ (met / np.hypot(*met)) < 1e-3 and v @ (np.array(passing) / np.hypot(*passing)) < 1e-3
    away = (0.0, -0.7, 0.0)  # stepping back from the path is left alone
    assert np.allclose(keep_off_ball(p, away, passing, across, path), away)
    # away from the ball it walks on: the caps hold only near it
    assert keep_off_ball(p, follow, (-3.0, 0.0), (-3.0, 0.0), path) == follow
