"""The embedded server's kinematic world: walk, odometry, slip, kicks, ball, collisions, falls."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from services.simulator.world import UnknownAgentError, World, WorldEvent, WorldParams
from shared.field import SIMSPARK_FIELD
from shared.geometry import torso_tilt_from_acc
from shared.robots import NAO

FIXTURES = Path(__file__).parent / "fixtures" / "simspark"
DT = 0.02
F = SIMSPARK_FIELD
R = F.ball_radius


def make_world(seed: int = 1, **overrides) -> World:
    return World(F, replace(WorldParams(), **overrides), np.random.default_rng(seed))


def run(world: World, seconds: float) -> list[WorldEvent]:
    events = []
    for _ in range(round(seconds / DT)):
        events.extend(world.step(DT))
    return events


def kinds(events, kind):
    return [e for e in events if e.kind == kind]


# --- walk ---------------------------------------------------------------------


def test_walk_command_is_clipped_to_the_limits():
    w = make_world()
    p = w.params
    w.add_agent("left", 1)
    w.command_walk("left", 1, 5.0, 0.0, 0.0)
    assert w.agents[("left", 1)].last_walk_command == pytest.approx((p.max_forward_mps, 0.0, 0.0))
    w.command_walk("left", 1, -5.0, 0.0, 9.0)
    assert w.agents[("left", 1)].last_walk_command == pytest.approx((-p.max_backward_mps, 0.0, p.max_turn_rps))
    w.command_walk("left", 1, 0.0, -3.0, -9.0)
    assert w.agents[("left", 1)].last_walk_command == pytest.approx((0.0, -p.max_sideways_mps, -p.max_turn_rps))
    # a diagonal command is scaled onto the ellipse, keeping its direction
    vx, vy, _ = w.clip_walk(1.0, 1.0, 0.0)
    assert (vx / p.max_forward_mps) ** 2 + (vy / p.max_sideways_mps) ** 2 == pytest.approx(1.0)
    assert vx == pytest.approx(vy)
    # inside the limits nothing changes
    assert w.clip_walk(0.3, -0.1, 0.5) == pytest.approx((0.3, -0.1, 0.5))


def test_walk_accelerates_at_the_limit_and_holds_the_top_speed():
    w = make_world(slip_sd_rel=0.0, slip_floor_mps=0.0, slip_floor_rps=0.0)
    a = w.add_agent("left", 1)
    w.move_agent("left", 1, 0.0, 0.0, 0.0)
    w.command_walk("left", 1, 2.0, 0.0, 0.0)
    speeds = []
    for _ in range(100):
        w.step(DT)
        speeds.append(a.walk_vx)
    changes = np.diff([0.0] + speeds)
    assert changes.max() <= w.params.linear_accel_mps2 * DT + 1e-12
    assert speeds[9] == pytest.approx(10 * w.params.linear_accel_mps2 * DT)
    assert max(speeds) == pytest.approx(w.params.max_forward_mps)
    # true speed over the ground equals the engine's without slip
    assert math.hypot(a.vx, a.vy) == pytest.approx(w.params.max_forward_mps)
    # turning ramps at its own limit
    w.command_walk("left", 1, 0.0, 0.0, 2.0)
    w.step(DT)
    assert a.walk_omega == pytest.approx(w.params.turn_accel_rps2 * DT)


def test_standing_agent_does_not_drift():
    w = make_world()
    a = w.add_agent("left", 1)
    w.move_agent("left", 1, -3.0, 2.0, 0.4)
    pose = (a.x, a.y, a.theta)
    run(w, 2.0)
    assert (a.x, a.y, a.theta) == pose
    assert a.odometry == (0.0, 0.0, 0.0)


def expected_straight_odometry(v: float, accel: float, steps: int) -> float:
    """Distance the engine integrates walking straight from rest with a ramp."""
    speed, x = 0.0, 0.0
    for _ in range(steps):
        speed = min(v, speed + accel * DT)
        x += speed * DT
    return x


def test_odometry_is_the_commanded_motion_and_the_truth_adds_slip():
    w = make_world(seed=3)
    a = w.add_agent("left", 1)
    w.move_agent("left", 1, -10.0, 0.0, 0.0)
    w.command_walk("left", 1, 0.5, 0.0, 0.0)
    run(w, 6.0)
    expected = expected_straight_odometry(0.5, w.params.linear_accel_mps2, 300)
    assert a.odometry[0] == pytest.approx(expected, abs=1e-9)
    assert a.odometry[1:] == (0.0, 0.0)
    travelled = math.hypot(a.x + 10.0, a.y)
    assert travelled != pytest.approx(expected, abs=1e-4)  # slip is there ...
    assert travelled == pytest.approx(expected, rel=0.15)  # ... and bounded
    assert a.theta != 0.0


def test_without_slip_the_truth_equals_the_odometry_on_a_curve():
    w = make_world(slip_sd_rel=0.0, slip_floor_mps=0.0, slip_floor_rps=0.0)
    a = w.add_agent("left", 1)
    w.move_agent("left", 1, 0.0, 0.0, 0.0)
    w.command_walk("left", 1, 0.4, 0.1, 0.8)
    run(w, 3.0)
    assert (a.x, a.y, a.theta) == pytest.approx(a.odometry, abs=1e-12)


def test_slip_statistics_match_the_parameters():
    """Relative distance error over a 4 s walk: zero mean, sd near the AR(1) prediction."""
    w = make_world(seed=11)
    agents = []
    for k in range(150):
        side, unum = ("left", k + 1) if k < 75 else ("right", k - 74)
        a = w.add_agent(side, unum)
        w.move_agent(side, unum, -14.0 + (k % 15) * 1.8, -9.0 + (k // 15) * 2.0, 0.0)
        w.command_walk(side, unum, 0.5, 0.0, 0.0)
        agents.append((a, a.x))
    w.step(DT)  # first step ramps; record the start after it
    starts = [(a, a.x, a.odometry[0]) for a, _ in agents]
    run(w, 4.0)
    rel = np.array([((a.x - x0) - (a.odometry[0] - o0)) / (a.odometry[0] - o0) for a, x0, o0 in starts])
    p = w.params
    tau, T = p.slip_correlation_s, 4.0
    # variance of the integral of a unit OU process over T, relative to T^2
    factor = 2.0 * tau * (T - tau * (1.0 - math.exp(-T / tau))) / T**2
    predicted = math.sqrt(factor * (p.slip_sd_rel**2 + (p.slip_floor_mps / 0.5) ** 2))
    assert abs(rel.mean()) < 4.0 * predicted / math.sqrt(len(rel))
    assert 0.7 * predicted < rel.std() < 1.3 * predicted


def test_head_turns_at_a_limited_speed_within_the_nao_limits():
    w = make_world()
    a = w.add_agent("left", 1)
    w.command_head("left", 1, 3.0, -2.0)
    assert a.head_pan_target == NAO.pan_limits[1]
    assert a.head_tilt_target == NAO.tilt_limits[0]
    run(w, 0.1)
    assert a.head_pan == pytest.approx(5 * w.params.head_speed_rps * DT)
    assert a.head_tilt == pytest.approx(-5 * w.params.head_speed_rps * DT)
    run(w, 1.0)
    assert (a.head_pan, a.head_tilt) == pytest.approx((NAO.pan_limits[1], NAO.tilt_limits[0]))


# --- ball ------------------------------------------------------------------------


def test_kicked_ball_slows_and_stops_after_the_predicted_distance():
    w = make_world(seed=5)
    w.add_agent("left", 1)
    w.move_agent("left", 1, -5.0, 0.0, 0.0)
    w.set_ball(-5.0 + 0.2, 0.0)
    assert w.command_kick("left", 1, 4.0, 0.0)
    events = run(w, 0.5)
    (kick,) = kinds(events, "kick")
    v0 = kick.speed_mps
    start = np.array([w.ball.x, w.ball.y])
    start_speed = w.ball.speed
    speeds = [start_speed]
    for _ in range(2000):
        w.step(DT)
        speeds.append(w.ball.speed)
        if w.ball.speed == 0.0:
            break
    assert w.ball.speed == 0.0, "the ball must stop"
    speeds = np.array(speeds)
    moving = speeds[:-1] > 0.5
    loss = 1.0 - speeds[1:][moving] / speeds[:-1][moving]
    assert np.all((loss > 0.01) & (loss < 0.025)), "a rolling ball loses 1-2.5 % of its speed per cycle"
    k, c = w.params.ball_drag_per_s, w.params.ball_rolling_friction_mps2
    t_stop = math.log(1.0 + k * start_speed / c) / k
    expected = (start_speed - c * t_stop) / k
    rolled = np.linalg.norm([w.ball.x, w.ball.y] - start)
    assert rolled == pytest.approx(expected, rel=0.01)
    assert v0 == pytest.approx(4.0, rel=0.4)


def test_rolling_ball_follows_the_real_server_recording():
    """The deceleration model reproduces the real server's rolling ball within a few cm."""
    records = [json.loads(line) for line in (FIXTURES / "rolling_ball.jsonl").read_text().splitlines()]
    for block in ("roll01", "roll02"):
        samples = sorted(
            {(r["sim_time"], tuple(r["truth"]["ball_xyz"][:2])) for r in records
             if r["block"] == block and r["truth"]["source"] == "server"}
        )
        # skip the first samples: the trainer sets a sliding ball that first starts to roll
        samples = samples[2:]
        t = np.array([s[0] for s in samples]) - samples[0][0]
        xy = np.array([s[1] for s in samples])
        direction = (xy[-1] - xy[0]) / np.linalg.norm(xy[-1] - xy[0])
        cycles = np.round(t / DT).astype(int)

        def track(v0: float) -> np.ndarray:
            w = make_world()
            w.set_ball(*xy[0], vx=v0 * direction[0], vy=v0 * direction[1])
            out = []
            for _ in range(cycles[-1] + 1):
                out.append((w.ball.x, w.ball.y))
                w.step(DT)
            return np.array(out)[cycles]

        fit = minimize_scalar(lambda v: np.sum((track(v) - xy) ** 2), bounds=(0.1, 5.0), method="bounded")
        residual = np.sqrt(np.mean(np.sum((track(fit.x) - xy) ** 2, axis=1)))
        assert residual < 0.015, f"{block}: rms {residual:.3f} m"


def test_ball_bounces_off_a_goal_post_without_passing_through():
    w = make_world()
    post = (F.half_length, F.goal_half_width)
    w.set_ball(post[0] - 1.0, post[1], vx=4.0)
    reach = w.params.post_radius_m + R
    closest = math.inf
    for _ in range(100):
        w.step(DT)
        closest = min(closest, math.hypot(w.ball.x - post[0], w.ball.y - post[1]))
    assert closest >= reach - 1e-9
    assert w.ball.x < post[0] - reach  # came back into the field
    assert w.ball.vx <= 0.0


def test_ball_stays_in_the_goal_and_bounces_off_the_back_net():
    w = make_world()
    w.set_ball(F.half_length - 0.5, 0.2, vx=6.0)
    xs = []
    for _ in range(50):
        w.step(DT)
        xs.append(w.ball.x)
        assert abs(w.ball.y) <= F.goal_half_width - R + 1e-9
    assert max(xs) <= F.half_length + F.goal_depth - R + 1e-9
    assert max(xs) > F.half_length + F.goal_depth - R - 0.05  # it did reach the back net
    assert w.ball.vx <= 0.0


def test_side_net_keeps_a_ball_out_of_the_goal():
    w = make_world()
    # rolling just outside the left post, along the goal line's outside
    w.set_ball(F.half_length + 0.3, F.goal_half_width + 0.5, vy=-3.0)
    for _ in range(50):
        w.step(DT)
        assert w.ball.y >= F.goal_half_width + R - 1e-9
    assert F.in_goal(w.ball.x, w.ball.y) == 0


def test_a_lifted_ball_falls_and_settles_on_the_ground():
    w = make_world()
    w.set_ball(0.0, 0.0, z=1.0)
    events = run(w, 3.0)
    assert w.ball.z == pytest.approx(R)
    assert w.ball.vz == 0.0
    assert not events


def test_walking_into_the_ball_pushes_it_ahead():
    w = make_world(slip_sd_rel=0.0, slip_floor_mps=0.0, slip_floor_rps=0.0)
    a = w.add_agent("right", 4)
    w.move_agent("right", 4, 0.0, 0.0, 0.0)
    w.set_ball(0.6, 0.0)
    w.command_walk("right", 4, 0.6, 0.0, 0.0)
    events = run(w, 2.0)
    touches = kinds(events, "touch")
    assert touches and all((e.side, e.unum) == ("right", 4) for e in touches)
    assert w.last_touch == ("right", 4)
    assert w.ball.x > a.x + w.params.ball_contact_radius_m + R - 1e-9
    assert w.ball.x > 1.2


# --- kick ------------------------------------------------------------------------------


def kicker_world(seed: int = 2, **overrides) -> World:
    w = make_world(seed, **overrides)
    w.add_agent("left", 9)
    w.move_agent("left", 9, 0.0, 0.0, 0.0)
    w.set_ball(0.2, 0.0)
    return w


def test_kick_needs_the_ball_in_reach_and_a_standing_agent():
    w = kicker_world()
    w.set_ball(0.5, 0.0)
    assert not w.command_kick("left", 9, 3.0, 0.0)  # too far
    w.set_ball(0.2, 0.25)
    assert not w.command_kick("left", 9, 3.0, 0.0)  # too far to the side
    w.set_ball(-0.2, 0.0)
    assert not w.command_kick("left", 9, 3.0, 0.0)  # behind
    w.set_ball(0.2, 0.0)
    assert not w.command_kick("left", 9, 3.0, math.radians(80.0))  # beyond the angle limit
    w.knock_down("left", 9)
    assert not w.command_kick("left", 9, 3.0, 0.0)  # lying
    with pytest.raises(ValueError):
        w.command_kick("left", 9, -1.0, 0.0)


def test_kick_takes_time_locks_the_walk_and_launches_the_ball():
    w = kicker_world()
    a = w.agents[("left", 9)]
    w.command_walk("left", 9, 0.5, 0.0, 0.0)
    assert w.command_kick("left", 9, 10.0, math.radians(30.0))
    assert a.kicking
    assert not w.command_kick("left", 9, 3.0, 0.0)  # already kicking
    windup = round(w.params.kick_windup_s / DT)
    early = run(w, (windup - 1) * DT)
    assert not kinds(early, "kick") and w.ball.speed == 0.0
    events = w.step(DT)
    (kick,) = kinds(events, "kick")
    assert kinds(events, "touch")
    assert kick.speed_mps <= w.params.kick_max_speed_mps * 1.5
    heading = math.atan2(w.ball.vy, w.ball.vx)
    assert abs(heading - math.radians(30.0)) < math.radians(20.0)
    # the agent stands still until the kick is over, then walks again
    run(w, w.params.kick_duration_s - (windup + 1) * DT - 1e-9)
    assert (a.x, a.y) == (0.0, 0.0) and a.kicking
    run(w, 0.5)
    assert not a.kicking and a.x > 0.0


def test_kick_misses_when_the_ball_leaves_the_reach():
    w = kicker_world()
    assert w.command_kick("left", 9, 3.0, 0.0)
    w.set_ball(1.0, 0.0)
    events = run(w, 0.3)
    assert kinds(events, "kick_missed") and not kinds(events, "kick")
    assert w.ball.speed == 0.0


def test_kick_noise_in_speed_and_direction():
    w = kicker_world(seed=7)
    p = w.params
    speeds, directions = [], []
    windup = round(p.kick_windup_s / DT)
    for _ in range(400):
        w.move_agent("left", 9, 0.0, 0.0, 0.0)
        w.set_ball(0.2, 0.0)
        assert w.command_kick("left", 9, 3.0, 0.0)
        for _ in range(windup):
            w.step(DT)
        speeds.append(math.hypot(w.ball.vx, w.ball.vy))
        directions.append(math.atan2(w.ball.vy, w.ball.vx))
    speeds = np.array(speeds)
    directions = np.array(directions)
    # the kick's own step also rolls the ball one cycle: compare with that decay
    rolled = 3.0 * (1.0 - p.ball_drag_per_s * DT) - p.ball_rolling_friction_mps2 * DT
    n = len(speeds)
    assert abs(speeds.mean() - rolled) < 4.0 * 0.08 * rolled / math.sqrt(n)
    assert speeds.std() / rolled == pytest.approx(p.kick_speed_sd_rel, rel=0.15)
    assert abs(directions.mean()) < 4.0 * p.kick_direction_sd_rad / math.sqrt(n)
    assert directions.std() == pytest.approx(p.kick_direction_sd_rad, rel=0.15)


# --- collisions, falls, getting up ---------------------------------------------------------


def head_on(seed: int = 1, **overrides) -> World:
    w = make_world(seed, **overrides)
    w.add_agent("left", 7)
    w.add_agent("right", 7)
    w.move_agent("left", 7, -0.6, 0.0, 0.0)
    w.move_agent("right", 7, 0.6, 0.0, math.pi)
    w.command_walk("left", 7, 0.7, 0.0, 0.0)
    w.command_walk("right", 7, 0.7, 0.0, 0.0)
    return w


def test_players_are_separated_and_a_gentle_contact_knocks_nobody_down():
    w = head_on(collision_fall_prob=1.0, fall_speed_threshold_mps=10.0)
    events = run(w, 4.0)
    a, b = w.agents[("left", 7)], w.agents[("right", 7)]
    assert kinds(events, "collision")
    assert not kinds(events, "fall")
    assert math.hypot(a.x - b.x, a.y - b.y) >= 2.0 * w.params.player_radius_m - 1e-6


def test_a_hard_collision_makes_both_fall_and_they_get_up_on_request():
    w = head_on(collision_fall_prob=1.0, both_fall_prob=1.0)
    events = run(w, 2.0)
    falls = kinds(events, "fall")
    assert {(e.side, e.unum) for e in falls} == {("left", 7), ("right", 7)}
    a = w.agents[("left", 7)]
    assert a.fallen
    # pushed backwards: lies on its back, and the accelerometer shows it
    assert a.torso_pitch == pytest.approx(-math.pi / 2)
    roll, pitch = torso_tilt_from_acc(a.acc_body())
    assert pitch == pytest.approx(-math.pi / 2, abs=1e-6)
    # a fallen agent does not walk, whatever it is told
    x0 = a.x
    run(w, 1.0)
    assert a.x == x0
    w.command_get_up("left", 7)
    events = run(w, w.params.get_up_s - DT)
    assert a.fallen and not kinds(events, "got_up")
    assert -math.pi / 2 < a.torso_pitch < 0.0  # rising
    events = run(w, DT)
    assert kinds(events, "got_up") and not a.fallen
    assert a.acc_body() == pytest.approx((0.0, 0.0, 9.81))
    assert a.torso_height == a.standing_torso_height
    run(w, 0.5)
    assert a.x != x0  # walks again (still commanded)


def test_falls_are_seeded_random_with_the_configured_probability():
    outcomes = []
    for seed in range(120):
        w = head_on(seed, collision_fall_prob=0.5, both_fall_prob=0.0)
        outcomes.append(len(kinds(run(w, 1.5), "fall")))
    outcomes = np.array(outcomes)
    assert set(outcomes.tolist()) <= {0, 1}  # never both with both_fall_prob = 0
    assert 0.35 < outcomes.mean() < 0.65
    again = [len(kinds(run(head_on(seed, collision_fall_prob=0.5, both_fall_prob=0.0), 1.5), "fall"))
             for seed in range(20)]
    assert again == outcomes[:20].tolist()


def test_upright_accelerometer_and_a_forward_fall():
    w = make_world()
    a = w.add_agent("left", 2)
    assert a.acc_body() == (0.0, 0.0, 9.81)
    w.knock_down("left", 2)
    assert a.torso_pitch == pytest.approx(math.pi / 2)
    ax, ay, az = a.acc_body()
    assert ax == pytest.approx(-9.81) and az == pytest.approx(0.0, abs=1e-12)
    w.knock_down("left", 2)  # already down: nothing changes
    assert a.torso_pitch == pytest.approx(math.pi / 2)


def test_a_sideways_push_rolls_the_torso():
    w = make_world()
    a = w.add_agent("left", 2)
    w.move_agent("left", 2, 0.0, 0.0, 0.0)
    w.knock_down("left", 2, push_direction=-math.pi / 2)  # pushed to its right
    assert a.torso_roll == pytest.approx(math.pi / 2) and a.torso_pitch == 0.0


# --- beam, placement, errors, determinism -------------------------------------------------------


def test_beam_converts_the_team_frame_and_adds_bounded_noise():
    w = make_world(seed=4)
    w.add_agent("left", 1)
    w.add_agent("right", 1)
    p = w.params
    errors = []
    for _ in range(300):
        w.beam("right", 1, -5.0, 1.0, 0.0)
        a = w.agents[("right", 1)]
        errors.append((a.x - 5.0, a.y + 1.0, math.remainder(a.theta - math.pi, 2 * math.pi)))
        assert a.team_pose()[0] == pytest.approx(-5.0, abs=p.beam_noise_xy_m)
    errors = np.array(errors)
    assert np.abs(errors[:, :2]).max() <= p.beam_noise_xy_m
    assert np.abs(errors[:, 2]).max() <= p.beam_noise_theta_rad + 1e-12
    assert errors[:, 0].std() == pytest.approx(p.beam_noise_xy_m / math.sqrt(3), rel=0.15)
    assert errors[:, 2].std() == pytest.approx(p.beam_noise_theta_rad / math.sqrt(3), rel=0.15)
    w.beam("left", 1, -5.0, 1.0, 0.5)
    a = w.agents[("left", 1)]
    assert (a.x, a.y, a.theta) == pytest.approx((-5.0, 1.0, 0.5), abs=p.beam_noise_theta_rad)
    assert a.beam_pose == (-5.0, 1.0, 0.5) and a.beam_count == 1


def test_beam_and_move_stand_a_fallen_agent_up_and_leave_the_odometry_alone():
    w = make_world()
    a = w.add_agent("left", 3)
    w.knock_down("left", 3)
    w.move_agent("left", 3, 1.0, 2.0, 3.0)
    assert not a.fallen and (a.x, a.y, a.theta) == (1.0, 2.0, 3.0)
    assert a.odometry == (0.0, 0.0, 0.0)


def test_new_agents_wait_outside_their_own_half():
    w = make_world()
    left = w.add_agent("left", 2)
    right = w.add_agent("right", 2)
    assert left.x < 0 and left.y < -F.half_width
    assert right.x > 0 and right.y > F.half_width
    assert right.team_pose() == pytest.approx((left.x, left.y, left.theta))


def test_bad_input_raises_typed_errors():
    w = make_world()
    w.add_agent("left", 1)
    with pytest.raises(UnknownAgentError, match="right #1"):
        w.command_walk("right", 1, 0.1, 0.0, 0.0)
    with pytest.raises(KeyError):
        w.remove_agent("left", 2)
    with pytest.raises(ValueError, match="already"):
        w.add_agent("left", 1)
    with pytest.raises(ValueError, match="side"):
        w.add_agent("middle", 1)
    with pytest.raises(ValueError):
        w.add_agent("left", 0)
    with pytest.raises(ValueError):
        w.add_agent("left", 5, robot_type=7)
    with pytest.raises(ValueError, match="finite"):
        w.command_walk("left", 1, math.nan, 0.0, 0.0)
    with pytest.raises(ValueError):
        w.step(0.0)
    with pytest.raises(ValueError):
        WorldParams(max_forward_mps=-1.0)
    with pytest.raises(ValueError):
        WorldParams(collision_fall_prob=1.5)
    with pytest.raises(ValueError):
        World(F.mirrored(), WorldParams(), np.random.default_rng(0))
    w.remove_agent("left", 1)
    assert not w.agents


def scripted_history(seed: int) -> list:
    w = head_on(seed)
    w.add_agent("left", 9)
    w.move_agent("left", 9, 3.0, 0.0, 0.0)
    w.set_ball(3.2, 0.0)
    w.command_kick("left", 9, 5.0, 0.1)
    w.add_agent("right", 3)
    w.beam("right", 3, -4.0, 0.0, 0.0)
    history = []
    for _ in range(150):
        events = w.step(DT)
        history.append(
            (tuple((a.x, a.y, a.theta, a.fallen) for a in w.agents.values()),
             (w.ball.x, w.ball.y), tuple(events))
        )
    return history


def test_same_seed_same_history():
    assert scripted_history(21) == scripted_history(21)
    assert scripted_history(21) != scripted_history(22)
