"""The tracking benchmark (bench/tracking.py): its JSON contract, its determinism, and what it measures.

The --quick run (one short run per scenario, about 3 s) is made twice with the
same seed; everything else here is small pieces of the harness.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

from bench import tracking
from bench.tracking import FIGURES, SCENARIOS, VelocityChange, roll_out, run, still_runs
from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId
from services.agent_io.simspark_percept import parse_perception
from services.simulator.perception import GameStateInfo, perception_text
from services.simulator.vision import VisionParams, VisionSensor
from services.simulator.world import UnknownAgentError, World, WorldParams

SEED = 7


def _quick(seed: int) -> tuple[dict, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        result = run(["--quick", "--json", "--seed", str(seed)])
    return result, out.getvalue()


@pytest.fixture(scope="module")
def quick_runs() -> tuple[tuple[dict, str], tuple[dict, str]]:
    return _quick(SEED), _quick(SEED)


def _without_timings(value):
    """The result without its timing keys (update_ms*, elapsed_s): what the seed decides."""
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if "update_ms" not in k and k != "elapsed_s"}
    return value


def _check_figures(scenarios: dict) -> None:
    assert set(scenarios) == set(SCENARIOS)
    for name, figures in scenarios.items():
        assert set(FIGURES) <= set(figures), name
        for key in FIGURES:
            value = figures[key]
            assert value is None or (isinstance(value, float) and math.isfinite(value) and value >= 0.0), (name, key)
        # what applies where: every scenario has a position and a velocity error ...
        assert figures["rmse_m"] is not None and figures["velocity_rmse_mps"] is not None, name
        # ... the goal-line crossing only the shots, the stopping point every other ball scenario
        crossing = name == "shot"
        assert (figures["goal_crossing_error_m"] is not None) == crossing, name
        assert (figures["goal_crossing_lead_s"] is not None) == crossing, name
        assert (figures["stop_point_error_m"] is not None) == (name not in ("shot", "opponents")), name


def test_quick_run_prints_one_json_object_of_the_contract_shape(quick_runs):
    (result, printed), _ = quick_runs
    assert json.loads(printed) == result  # exactly one JSON object, the one returned
    assert printed.count("\n") == 1
    _check_figures(result["scenarios"])
    _check_figures(result["baselines"]["finite_difference"]["scenarios"])
    assert isinstance(result["update_ms"], float) and 0.0 < result["update_ms"] < 1000.0
    assert result["scenarios"]["unseen"]["rmse_unseen_m"] is not None
    assert result["scenarios"]["rolling"]["by_speed_mps"]
    assert result["scenarios"]["shot"]["by_distance_m"]


def test_same_seed_same_json_apart_from_timings(quick_runs):
    (first, _), (second, _) = quick_runs
    assert _without_timings(first) == _without_timings(second)
    assert _without_timings(first) != first  # the timings were there to drop


def test_the_seed_decides_the_scenario():
    a = still_runs(np.random.SeedSequence(1), quick=True)[0]
    b = still_runs(np.random.SeedSequence(2), quick=True)[0]
    assert a.frames[0].ball_truth[:2].tolist() != b.frames[0].ball_truth[:2].tolist()


def test_kalman_beats_the_finite_difference_velocity_on_rolling(quick_runs):
    (result, _), _ = quick_runs
    kalman = result["scenarios"]["rolling"]["velocity_rmse_mps"]
    baseline = result["baselines"]["finite_difference"]["scenarios"]["rolling"]["velocity_rmse_mps"]
    assert kalman < baseline  # quick run, seed 7: 0.03 against 0.12 m/s


def test_a_ball_heard_from_a_teammate_stays_where_it_is_while_the_agent_looks_away(quick_runs):
    (result, _), _ = quick_runs
    heard = result["scenarios"]["heard"]
    assert heard["frames_unseen"] > 0
    # The fused reports keep the ball within centimetres, the unseen kick included (quick run, seed 7: 16 mm,
    # 0.02 m/s; the finite-difference baseline 1.7 m; with the reports fused as a flat z against filterpy's H x,
    # before the kick was added, 0.90 m and 1.3 m/s).
    assert heard["rmse_unseen_m"] < 0.05 and heard["velocity_rmse_unseen_mps"] < 0.2
    assert heard["rmse_unseen_m"] < result["baselines"]["finite_difference"]["scenarios"]["heard"]["rmse_unseen_m"]


def test_a_shot_is_predicted_to_cross_where_it_crosses(quick_runs):
    (result, _), _ = quick_runs
    shot = result["scenarios"]["shot"]
    assert shot["goal_crossing_error_m"] <= tracking.CROSSING_TOLERANCE_M
    assert shot["goal_crossing_lead_s"] >= tracking.CROSSING_LEAD_S


def _world() -> World:
    return World(SIMSPARK_FIELD, WorldParams(), np.random.default_rng(0))


def test_roll_out_is_the_world_s_own_future_of_the_ball():
    world = _world()
    world.set_ball(-10.0, 0.0, None, -6.0, 0.75)
    path = roll_out(world)
    assert path[0].tolist() == [-10.0, 0.0]
    for row in path[1:20]:
        world.step(0.02)
        assert row.tolist() == [world.ball.x, world.ball.y]
    # 6 m/s reaches the goal line 5 m away (at ~0.7 m/s, after ~2 s), on its straight line
    change = VelocityChange(cycle=0, kind="shot", path_cycle=0, path=path)
    t, y = change.goal_crossing(SIMSPARK_FIELD.own_goal_x)
    assert y == pytest.approx(0.75 * 5.0 / 6.0, abs=0.01)
    assert t == pytest.approx(math.log(6.0 / 0.7) / WorldParams().ball_drag_per_s, abs=0.15)


def test_a_slow_ball_stops_short_of_the_goal_line_where_the_world_says():
    world = _world()
    world.set_ball(-10.0, 0.0, None, -1.0, 0.0)
    change = VelocityChange(cycle=3, kind="roll", path_cycle=3, path=roll_out(world))
    assert change.goal_crossing(SIMSPARK_FIELD.own_goal_x) is None
    # the world's closed form: t* = ln(1 + k v0 / c) / k, distance (v0 - c t*) / k
    k, c = WorldParams().ball_drag_per_s, WorldParams().ball_rolling_friction_mps2
    t_stop = math.log(1.0 + k * 1.0 / c) / k
    assert change.stop[0] == pytest.approx(-10.0 - (1.0 - c * t_stop) / k, abs=0.005)
    assert change.stop[1] == 0.0


def test_perception_text_is_what_the_agent_parses():
    world = _world()
    world.add_agent("left", 1)
    world.move_agent("left", 1, -5.0, 1.0, 0.3)
    world.set_ball(-2.0, 1.0)
    vision = VisionSensor(SIMSPARK_FIELD, VisionParams(), np.random.default_rng(1))
    agent = AgentId("Apollo3D", 1, "left")
    names = {"left": "Apollo3D", "right": "Opp"}
    for cycle in range(4):
        game = GameStateInfo("PlayOn", 1.5, score_left=1)
        text = perception_text(world, vision, "left", 1, cycle, game, names, announce_identity=cycle == 0)
        parsed = parse_perception(text, agent)
        assert parsed.percept.cycle == cycle
        assert (parsed.percept.play_mode, parsed.percept.game_time_s, parsed.percept.score_left) == ("PlayOn", 1.5, 1)
        assert (parsed.unum, parsed.side) == ((1, "left") if cycle == 0 else (None, None))
        assert (parsed.percept.vision is not None) == (cycle % 3 == 0)
        assert parsed.percept.odometry == (0.0, 0.0, 0.0)
        assert not parsed.unknown
    with pytest.raises(UnknownAgentError):
        perception_text(world, vision, "right", 4, 0, game, names, announce_identity=False)
