"""bench shootout: seeded attacks on a goal in process (the world, the Hero, a goalie, defenders)."""

from __future__ import annotations

import json

import pytest

from bench.shootout import run, run_shootout, run_trial
from services.coordinator.hero_behaviour import HeroParams
from services.coordinator.tactics import TacticsParams
from shared.config import ConfigError


def test_an_unopposed_attack_scores_and_a_kick_too_weak_to_reach_the_goal_does_not():
    # No defender: the attacker walks behind the ball and shoots past the goalie (or dribbles in).
    free = run_shootout(4, seed=0, defenders=0, seconds=12.0)
    assert free["goals"] >= 2 and free["shots"] >= free["on_target"] >= 1
    # The control: a 1 m/s kick rolls 0.95 m; from 4 m the ball never gets there (and dribbling stops at 4 m).
    weak = TacticsParams(hero=HeroParams(kick_speed_mps=1.0))
    control = run_shootout(4, seed=0, defenders=0, seconds=12.0, attack=weak)
    assert control["shots"] < free["shots"] and control["goals"] < free["goals"]


def test_with_possession_the_attacker_starts_on_the_ball_and_gets_its_kick_in_first():
    from bench.shootout import ATTACKER
    import bench.shootout as so
    firsts = []
    original = so.World.step

    def spy(world, dt=0.02):
        events = original(world, dt)
        firsts.extend((e.side, e.unum) for e in events if e.kind == "kick")
        return events

    so.World.step = spy
    try:
        t = run_trial(1, 1, 3.0, TacticsParams(), TacticsParams(), possession=True)
    finally:
        so.World.step = original
    assert firsts and firsts[0] == ATTACKER and t.kicks >= 1


def test_a_trial_replays_exactly_for_its_seed():
    a = run_trial(3, 1, 8.0, TacticsParams(), TacticsParams())
    assert run_trial(3, 1, 8.0, TacticsParams(), TacticsParams()) == a
    assert a.outcome in {"goal", "cleared", "out", "own_goal", "timeout"}


def test_the_command_line_prints_json_and_refuses_bad_parameters(capsys):
    out = run(["--trials", "1", "--seconds", "2", "--defenders", "0", "--tactic", "hero.shoot_range_m=3.5"])
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed == out and printed["tactic"] == ["hero.shoot_range_m=3.5"] and printed["trials"] == 1
    with pytest.raises(ConfigError, match="tactics.hero.shoot_range"):
        run(["--trials", "1", "--tactic", "hero.shoot_range=3"])
    with pytest.raises(ValueError):
        run_shootout(0)
