"""The referee: clock, kick-off, goals, ball out (kick-in, corner, goal kick), set pieces, halves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.simulator.referee import PLAY_MODES, Referee, RefereeParams
from services.simulator.world import World, WorldEvent, WorldParams
from shared.field import SIMSPARK_FIELD

F = SIMSPARK_FIELD
R = F.ball_radius
DT = 0.02


def setup(**params) -> tuple[World, Referee]:
    world = World(F, WorldParams(), np.random.default_rng(0))
    for side in ("left", "right"):
        for unum in (1, 2):
            world.add_agent(side, unum)
    world.beam("left", 1, -14.0, 0.0, 0.0)
    world.beam("left", 2, -2.0, 3.0, 0.0)
    world.beam("right", 1, -14.0, 0.0, 0.0)
    world.beam("right", 2, -3.0, -2.0, 0.0)
    return world, Referee(F, world, RefereeParams(**params))


def touch(world: World, side: str, unum: int) -> list[WorldEvent]:
    """A touch of the ball, as World.step reports it."""
    world.last_touch = (side, unum)
    return [WorldEvent("touch", side, unum, world.time_s)]


def tick(world: World, ref: Referee, seconds: float, events=()) -> None:
    for i in range(round(seconds / DT)):
        ref.step(DT, list(events) if i == 0 else [])


def in_play(**params) -> tuple[World, Referee]:
    world, ref = setup(**params)
    ref.kick_off("left")
    ref.step(DT, touch(world, "left", 2))
    assert ref.play_mode == "PlayOn"
    return world, ref


# --- clock and kick-off --------------------------------------------------------------


def test_the_clock_runs_only_after_kick_off():
    world, ref = setup()
    assert ref.play_mode == "BeforeKickOff" and ref.beam_allowed()
    tick(world, ref, 1.0)
    assert ref.game_time_s == 0.0
    ref.kick_off()
    assert ref.play_mode == "KickOff_Left" and not ref.beam_allowed()
    tick(world, ref, 1.0)
    assert ref.game_time_s == pytest.approx(1.0)


def test_before_kick_off_holds_the_ball_and_keeps_teams_in_their_halves():
    world, ref = setup()
    world.set_ball(3.0, 2.0)
    world.move_agent("left", 2, 4.0, 1.0, 0.0)  # in the right team's half
    world.move_agent("right", 2, -4.0, 1.0, math.pi)  # in the left team's half
    ref.step(DT, [])
    assert (world.ball.x, world.ball.y) == (0.0, 0.0)
    assert world.agents[("left", 2)].x == -4.0
    assert world.agents[("right", 2)].x == 4.0


def test_first_touch_after_kick_off_starts_play_and_an_untouched_kick_off_is_dropped():
    world, ref = setup()
    ref.kick_off("right")
    assert ref.play_mode == "KickOff_Right"
    # the defending (left) team is kept out of the centre circle
    world.move_agent("left", 2, -0.5, 0.0, 0.0)
    ref.step(DT, [])
    assert math.hypot(world.agents[("left", 2)].x, world.agents[("left", 2)].y) == pytest.approx(
        F.centre_circle_radius)
    ref.step(DT, touch(world, "right", 2))
    assert ref.play_mode == "PlayOn"
    world, ref = setup(drop_ball_time_s=2.0)
    ref.kick_off("left")
    tick(world, ref, 2.1)
    assert ref.play_mode == "PlayOn"


def test_auto_kick_off_and_alternation():
    world, ref = setup(auto_kick_off_s=0.5, first_kick_off="right")
    tick(world, ref, 0.4)
    assert ref.play_mode == "BeforeKickOff"
    tick(world, ref, 0.2)
    assert ref.play_mode == "KickOff_Right"
    assert ref.next_kick_off == "left"


# --- goals ---------------------------------------------------------------------------------


def test_goal_scores_pauses_and_the_conceding_team_kicks_off_from_reset_positions():
    world, ref = in_play(goal_pause_s=3.0)
    world.move_agent("left", 2, 10.0, 2.0, 0.3)  # somewhere in attack
    world.move_agent("right", 2, 12.0, 0.0, 0.0)
    world.set_ball(F.half_length + R + 0.01, 0.3)
    ref.step(DT, [])
    assert ref.play_mode == "Goal_Left"
    assert ref.score == {"left": 1, "right": 0}
    assert ref.beam_allowed()
    clock = ref.game_time_s
    # the right team's #1 re-beams during the pause; it keeps its new pose
    world.beam("right", 1, -13.0, 1.0, 0.0)
    beamed = (world.agents[("right", 1)].x, world.agents[("right", 1)].y)
    tick(world, ref, 2.9)
    assert ref.play_mode == "Goal_Left" and ref.game_time_s == clock  # clock stopped
    tick(world, ref, 0.2)
    assert ref.play_mode == "KickOff_Right"
    assert (world.ball.x, world.ball.y) == (0.0, 0.0)
    left2 = world.agents[("left", 2)]
    assert (left2.x, left2.y, left2.theta) == pytest.approx((-2.0, 3.0, 0.0))  # its beam pose, exactly
    right2 = world.agents[("right", 2)]
    assert (right2.x, right2.y) == pytest.approx((3.0, 2.0))  # team frame (-3, -2) mirrored
    assert (world.agents[("right", 1)].x, world.agents[("right", 1)].y) == beamed


def test_goal_needs_the_whole_ball_over_the_line_between_the_posts_under_the_bar():
    world, ref = in_play()
    world.set_ball(-(F.half_length + R - 0.005), 0.0)  # not entirely over
    ref.step(DT, [])
    assert ref.play_mode == "PlayOn"
    world.set_ball(-(F.half_length + R + 0.005), 0.0)
    ref.step(DT, [])
    assert ref.play_mode == "Goal_Right" and ref.score == {"left": 0, "right": 1}
    world, ref = in_play()
    world.set_ball(F.half_length + 0.2, 0.0, z=F.goal_height + 0.1)  # over the bar
    ref.step(DT, [])
    assert ref.play_mode != "Goal_Left"


# --- ball out -------------------------------------------------------------------------------------


def test_over_the_touch_line_gives_a_kick_in_to_the_other_team_on_the_line():
    world, ref = in_play()
    world.set_ball(4.0, F.half_width - 0.5)
    ref.step(DT, touch(world, "left", 2))
    world.set_ball(4.3, F.half_width + R + 0.01)
    ref.step(DT, [])
    assert ref.play_mode == "KickIn_Right"
    assert (world.ball.x, world.ball.y) == pytest.approx((4.0, F.half_width - R))
    # opponents of the kicking team are kept away from the ball
    world.move_agent("left", 2, 4.5, F.half_width - 0.5, 0.0)
    ref.step(DT, [])
    left2 = world.agents[("left", 2)]
    assert math.hypot(left2.x - 4.0, left2.y - (F.half_width - R)) >= ref.params.free_kick_distance_m - 1e-9
    # a touch in the first second does not count and the ball stays on its spot
    world.set_ball(4.5, 9.0)
    ref.step(DT, touch(world, "right", 2))
    assert ref.play_mode == "KickIn_Right" and world.ball.y == pytest.approx(F.half_width - R)
    tick(world, ref, 1.0)
    ref.step(DT, touch(world, "right", 2))
    assert ref.play_mode == "PlayOn"


def test_untaken_kick_in_becomes_a_drop_ball():
    world, ref = in_play(drop_ball_time_s=3.0)
    world.set_ball(-6.0, -9.0)
    ref.step(DT, touch(world, "right", 1))
    world.set_ball(-6.0, -(F.half_width + 0.1))
    ref.step(DT, [])
    assert ref.play_mode == "KickIn_Left"
    tick(world, ref, 3.1)
    assert ref.play_mode == "PlayOn"
    assert world.ball.y == pytest.approx(-(F.half_width - R))


def test_over_the_goal_line_off_a_defender_gives_a_corner_kick():
    world, ref = in_play()
    world.set_ball(F.half_length - 0.3, -4.0)
    ref.step(DT, touch(world, "right", 1))  # the right team defends +x
    world.set_ball(F.half_length + R + 0.05, -4.2)
    ref.step(DT, [])
    assert ref.play_mode == "corner_kick_left"
    corner_y = (F.width + F.goal_width) / 4.0 - R
    assert (world.ball.x, world.ball.y) == pytest.approx((F.half_length - R, -corner_y))
    tick(world, ref, 1.0)
    ref.step(DT, touch(world, "left", 2))
    assert ref.play_mode == "PlayOn"


def test_over_the_goal_line_off_an_attacker_gives_a_goal_kick_that_must_leave_the_area():
    world, ref = in_play()
    world.set_ball(F.half_length - 0.3, 5.0)
    ref.step(DT, touch(world, "left", 2))
    world.set_ball(F.half_length + R + 0.05, 5.0)
    ref.step(DT, [])
    assert ref.play_mode == "goal_kick_right"
    spot = (F.half_length - ref.params.goal_kick_distance_m, 0.0)
    assert (world.ball.x, world.ball.y) == pytest.approx(spot)
    # attackers are sent out of the penalty area
    world.move_agent("left", 2, 14.0, 1.0, 0.0)
    ref.step(DT, [])
    assert world.agents[("left", 2)].x < F.half_length - F.penalty_depth
    tick(world, ref, 1.0)
    ref.step(DT, touch(world, "right", 1))
    assert ref.play_mode == "goal_kick_right"  # taken, but still in the area
    world.set_ball(F.half_length - F.penalty_depth - 0.5, 0.5)
    ref.step(DT, [])
    assert ref.play_mode == "PlayOn"


def test_own_goal_line_out_off_the_left_team_is_a_corner_for_the_right_team():
    world, ref = in_play()
    world.set_ball(-(F.half_length - 0.2), 3.0)
    ref.step(DT, touch(world, "left", 1))
    world.set_ball(-(F.half_length + R + 0.05), 3.0)
    ref.step(DT, [])
    assert ref.play_mode == "corner_kick_right"
    assert world.ball.x == pytest.approx(-(F.half_length - R)) and world.ball.y > 0.0


# --- halves and trainer commands ------------------------------------------------------------


def test_half_time_switches_the_kick_off_and_full_time_ends_the_game():
    world, ref = setup(half_time_s=1.0, first_kick_off="left")
    ref.kick_off()
    assert ref.play_mode == "KickOff_Left"
    ref.step(DT, touch(world, "left", 2))
    tick(world, ref, 0.98)
    assert ref.play_mode == "BeforeKickOff" and ref.half == 2
    assert ref.beam_allowed()
    clock = ref.game_time_s
    assert clock == pytest.approx(1.0)
    tick(world, ref, 0.5)
    assert ref.game_time_s == clock
    ref.kick_off()
    assert ref.play_mode == "KickOff_Right"
    tick(world, ref, 1.0)
    assert ref.play_mode == "GameOver" and ref.game_time_s == pytest.approx(2.0)
    tick(world, ref, 1.0)
    assert ref.game_time_s == pytest.approx(2.0)


def test_single_half_game():
    world, ref = setup(half_time_s=0.5, single_half=True)
    ref.kick_off()
    tick(world, ref, 0.5)
    assert ref.play_mode == "GameOver"


def test_trainer_play_modes_and_drop_ball():
    world, ref = setup()
    for mode in PLAY_MODES:
        ref.set_play_mode(mode)
        assert ref.play_mode == mode
    with pytest.raises(ValueError, match="unknown play mode"):
        ref.set_play_mode("playon")
    with pytest.raises(ValueError):
        ref.kick_off("middle")
    # a drop ball never happens inside a penalty area nor outside the field
    world.set_ball(14.0, 1.0)
    ref.drop_ball()
    assert ref.play_mode == "PlayOn"
    assert (world.ball.x, world.ball.y) == pytest.approx((F.half_length - F.penalty_depth, F.penalty_width / 2))
    world.set_ball(0.0, 12.0)
    ref.drop_ball()
    assert world.ball.y == pytest.approx(F.half_width - R)
    # a set piece set by the trainer is taken where the ball is
    world.set_ball(1.0, 2.0)
    ref.set_play_mode("KickIn_Left")
    ref.step(DT, [])
    assert (world.ball.x, world.ball.y) == (1.0, 2.0)


def test_bad_parameters_raise():
    with pytest.raises(ValueError):
        RefereeParams(half_time_s=0.0)
    with pytest.raises(ValueError):
        RefereeParams(first_kick_off="up")
    world, ref = setup()
    with pytest.raises(ValueError):
        ref.step(0.0, [])


def striker_action(world: World, side: str, unum: int) -> None:
    """Go behind the ball on the line to the +x goal's centre, then kick at the goal."""
    a = world.agents[(side, unum)]
    bx, by = world.ball.x, world.ball.y
    gx, gy = F.half_length + 0.3, 0.0
    ux, uy = gx - bx, gy - by
    norm = math.hypot(ux, uy)
    ux, uy = ux / norm, uy / norm
    aim = math.atan2(uy, ux)
    to_goal = math.remainder(aim - a.theta, 2 * math.pi)
    if world.ball_in_reach(a) and abs(to_goal) < 0.3 and world.command_kick(side, unum, 6.0, to_goal):
        return
    tx, ty = bx - 0.2 * ux, by - 0.2 * uy  # a spot behind the ball
    c, s = math.cos(a.theta), math.sin(a.theta)
    fx, fy = c * (tx - a.x) + s * (ty - a.y), -s * (tx - a.x) + c * (ty - a.y)
    world.command_walk(side, unum, 2.0 * fx, 2.0 * fy, 2.0 * to_goal)


def test_a_game_with_the_world_a_striker_scores():
    """The referee driven by real World events: kick-off, play on, a goal after kicks."""
    world = World(F, WorldParams(), np.random.default_rng(3))
    ref = Referee(F, world, RefereeParams())
    world.add_agent("left", 9)
    world.add_agent("right", 1)
    world.beam("left", 9, -0.3, 0.0, 0.0)
    world.beam("right", 1, -13.0, 5.0, 0.0)
    ref.kick_off("left")
    modes, kicks = [ref.play_mode], 0
    for _ in range(3000):
        striker_action(world, "left", 9)
        events = world.step(DT)
        kicks += sum(e.kind == "kick" for e in events)
        ref.step(DT, events)
        if modes[-1] != ref.play_mode:
            modes.append(ref.play_mode)
        if ref.play_mode == "Goal_Left":
            break
    assert modes == ["KickOff_Left", "PlayOn", "Goal_Left"]
    assert ref.score == {"left": 1, "right": 0} and kicks >= 2


def test_with_auto_kick_off_the_second_half_starts_by_itself():
    """The embedded server referees itself: a second half must not wait for a kick-off nobody sends
    (a 30-minute soak stalled in BeforeKickOff from the half-time on)."""
    world, ref = setup(half_time_s=1.0, first_kick_off="left", auto_kick_off_s=0.5)
    tick(world, ref, 0.6)
    assert ref.play_mode == "KickOff_Left"
    ref.step(DT, touch(world, "left", 2))
    tick(world, ref, 1.0)
    assert ref.play_mode == "BeforeKickOff" and ref.half == 2
    tick(world, ref, 0.6)
    assert ref.play_mode == "KickOff_Right"


def test_the_embedded_server_referees_every_kick_off_itself():
    from services.simulator.server import SimulatorService, SimulatorSettings

    assert SimulatorService(SimulatorSettings(auto_kickoff_s=0.5)).referee.params.auto_kick_off_s == 0.5
    assert SimulatorService(SimulatorSettings(auto_kickoff_s=-1.0)).referee.params.auto_kick_off_s is None
