"""bench scenarios: seeded rolling-ball situations, two whole teams in process, scored as games are."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bench.scenarios import PASS_OFFSET_M, PASS_OVERRUN_M, _roll, paired, run, run_scenarios, run_trial
from deploy.evaluation import GameEvaluator
from services.coordinator.tactics import Profile, TacticsParams
from services.simulator.world import World, WorldParams
from shared.config import ConfigError
from shared.field import SIMSPARK_FIELD

SHORT = dict(seconds=1.0, settle_s=0.4)


def test_a_trial_replays_exactly_for_its_seed_and_another_seed_is_another_trial():
    a = run_scenarios(2, seed=5, **SHORT)
    assert run_scenarios(2, seed=5, jobs=2, **SHORT) == a  # two processes, the same figures
    assert run_scenarios(2, seed=7, **SHORT)["per_trial"] != a["per_trial"]
    hero = a["hero"]
    assert 0 < hero["playon_cycles"] <= 2 * 50  # 1 s each, fewer when the ball leaves the field
    assert math.isclose(sum(hero["breakdown"].values()), 1.0, abs_tol=1e-4)
    assert sum(k["trials"] for k in a["by_kind"].values()) == 2


def test_the_voting_team_hears_its_teammates_and_the_no_comm_team_hears_nobody():
    tactics = TacticsParams()
    voting = run_trial(3, "loose", 0.6, 0.4, Profile.VOTING, Profile.VOTING, tactics, tactics, GameEvaluator())
    silent = run_trial(3, "loose", 0.6, 0.4, Profile.NO_COMM, Profile.VOTING, tactics, tactics, GameEvaluator())
    # One teammate message per two cycles, heard by the other 10 (50 cycles: 25 messages x 10 listeners).
    assert 200 <= voting.heard <= 250
    assert silent.heard == 0
    assert voting.cycles > 0 and voting.kind == "loose"


def test_a_pass_rolls_at_a_teammate_and_stops_near_it():
    world = World(SIMSPARK_FIELD, WorldParams(), np.random.default_rng(0))
    world.set_ball(0.0, 0.0)
    world.add_agent("left", 7)
    world.move_agent("left", 7, 3.0, 1.0, 0.0)
    world.add_agent("right", 7)  # an opponent is never the receiver
    world.move_agent("right", 7, -3.0, 0.0, 0.0)
    k = TacticsParams().hero.ball_decay_per_s
    for seed in range(20):
        vx, vy, kind = _roll(world, "pass", np.random.default_rng(seed), k)
        assert kind == "pass"
        speed = math.hypot(vx, vy)
        rest = np.array([vx, vy]) / k
        d = math.hypot(3.0, 1.0)
        along = (rest @ np.array([3.0, 1.0])) / d
        across = abs(rest[0] * 1.0 - rest[1] * 3.0) / d  # the roll's line passes the receiver this far off
        assert speed <= 6.0 + 1e-9
        assert d + PASS_OVERRUN_M[0] - 0.2 <= along <= d + PASS_OVERRUN_M[1] + 0.2
        assert across <= PASS_OFFSET_M * (along / d) + 1e-6
    world.move_agent("left", 7, 9.0, 1.0, 0.0)  # too far for a pass: rolled loose, and labelled so
    assert _roll(world, "pass", np.random.default_rng(0), k)[2] == "loose"


def test_first_touch_says_which_team_reached_the_ball_first_and_how_soon():
    from bench.scenarios import TrialResult, _first_touch
    trials = [TrialResult("pass", 1.0, 10, 0, {"left": 0.5, "right": 1.0}),
              TrialResult("pass", 1.0, 10, 0, {"left": 1.5, "right": 0.4}),
              TrialResult("loose", 1.0, 10, 0, {"left": 0.8, "right": 0.8}),
              TrialResult("loose", 1.0, 10, 0, {"left": None, "right": None})]
    assert _first_touch(trials) == {"ours_first_fraction": 0.375, "median_s": 0.8, "untouched": 1}
    # in a trial: the rolled ball reached within the rule's contact radius, in seconds after the roll
    t = run_trial(0, "pass", 3.0, 0.4, Profile.VOTING, Profile.VOTING, TacticsParams(), TacticsParams(),
                  GameEvaluator())
    assert set(t.first_touch_s) == {"left", "right"}
    assert any(v is not None and 0.0 < v <= 3.0 for v in t.first_touch_s.values())


def test_paired_differences_count_wins_and_losses():
    out = paired([0.9, 0.8, None, 1.0], [1.0, 0.7, 0.5, 1.0])
    assert out["trials"] == 3 and out["won"] == 1 and out["lost"] == 1 and out["tied"] == 1
    assert out["mean_difference"] == pytest.approx(0.0, abs=1e-9)


def test_the_command_line_compares_a_variant_on_the_same_seeds_and_refuses_bad_parameters(capsys):
    out = run(["--trials", "1", "--seconds", "0.6", "--settle-s", "0.3", "--variant", "keep_off_ball_m=3.5"])
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed == out and printed["paired"]["trials"] == 1
    assert printed["variant"]["tactic"] == ["keep_off_ball_m=3.5"]
    with pytest.raises(ConfigError, match="keep_off_ball"):
        run(["--trials", "1", "--variant", "keep_off_ball=3"])
    with pytest.raises(ValueError, match="kind"):
        run_scenarios(1, kind="corner")
    with pytest.raises(ValueError):
        run_scenarios(0)


def test_the_trace_holds_every_scored_cycle_of_both_sides_with_each_agents_hero(tmp_path):
    from deploy.evaluation import read_trace
    path = tmp_path / "scenarios.jsonl"
    out = run_scenarios(1, seed=2, trace=str(path), **SHORT)
    records = read_trace(path)
    left = [r for r in records if r["side"] == "left"]
    assert len(left) == out["hero"]["playon_cycles"] == len(records) // 2
    assert all(r["trial"] == 2 for r in records)
    assert sum(r["reason"] == "single" for r in left) == round(out["hero"]["single_hero_fraction"] * len(left))
    # every agent of the voting team believes in a Hero once the team has settled
    assert all(len(r["by_agent"]) == 11 and r["elected"] for r in left)
