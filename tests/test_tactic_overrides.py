"""Per-team tactic parameters (``apollo3d game --tactic``): parsed and checked up front, carried to that team only."""

from __future__ import annotations

import json
import subprocess

import pytest

from deploy.cli import tactic_overrides
from deploy.game import GamePlan, TeamPlan, _sets, process_specs
from deploy.registry import build
from shared.config import ConfigError, apply_overrides
from shared.schemas import AgentId, Percept

from conftest import REPO, cli


def test_tactic_overrides_become_the_team_s_coordinator_settings_and_typos_are_clear_errors():
    assert tactic_overrides([]) == {}
    got = tactic_overrides(["formation.forward_lead_m=3.5", "hero.pass_max_m=0", "vote.hero_bonus_s=0.25"])
    assert got == {"tactics": {"formation": {"forward_lead_m": 3.5}, "hero": {"pass_max_m": 0},
                               "vote": {"hero_bonus_s": 0.25}}}
    with pytest.raises(ConfigError, match="--tactic: unknown setting.*tactics.formation.forward_lead$"):
        tactic_overrides(["formation.forward_lead=3"])
    with pytest.raises(ConfigError, match="--opponent-tactic: tactics.hero: .*pass_max_m"):
        tactic_overrides(["hero.pass_max_m=-1"], "--opponent-tactic")
    with pytest.raises(ConfigError, match="expected a number"):
        tactic_overrides(["formation.forward_lead_m=far"])
    with pytest.raises(ConfigError, match="key=value"):
        tactic_overrides(["formation.forward_lead_m"])


def test_a_table_is_passed_as_one_set_per_leaf():
    assert _sets({"coordinator.tactics": {"hero": {"pass_max_m": 0.0}, "arrive_m": 0.2}, "seed": 3}) == [
        "--set", "coordinator.tactics.hero.pass_max_m=0.0", "--set", "coordinator.tactics.arrive_m=0.2",
        "--set", "seed=3"]


@pytest.mark.parametrize("layout", ["process-per-agent", "process-per-service"])
def test_only_the_team_with_the_override_gets_it_and_its_coordinators_use_it(layout):
    plan = GamePlan(seconds=1.0, fast=True, layout=layout, teams=[
        TeamPlan("A", "left", 2, "voting", tactic_overrides(["formation.forward_lead_m=3.5"])),
        TeamPlan("B", "right", 2, "no-comm"),
    ], service_settings={"coordinator": {"tactics": {"hero": {"pass_max_m": 4.0}}}})
    specs = process_specs(plan, "tcp/127.0.0.1:1", "simspark://127.0.0.1:1", (1, 2))
    wanted = {f"{t}-{u}" + ("" if layout == "process-per-agent" else "-coordinator") for t in "AB" for u in (1, 2)}
    agents = {s.name: s.argv for s in specs if s.name in wanted}
    assert len(agents) == 4
    for name, argv in agents.items():
        sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
        sets = [s.split(".", 1)[1] for s in sets if s.startswith("coordinator.")] if layout == "process-per-agent" \
            else sets
        # the services read them as `apollo3d service` does (deploy.cli.cmd_service)
        values = apply_overrides({"team": name[0], "unum": int(name.split("-")[1])},
                                 [s for s in sets if not s.startswith("zenoh.")])
        service = build("coordinator", values)
        tactics = service.settings.tactics
        assert tactics.hero.pass_max_m == 4.0  # the game's [services.coordinator] for both teams
        assert tactics.formation.forward_lead_m == (3.5 if name.startswith("A-") else 5.0)
        assert service.params is tactics.behaviour
        me = AgentId(name[0], 1, "left")
        tactician = service._tactician_for(Percept(me, 1, 0.02, 0.02, "PlayOn"))
        assert tactician.params is tactics


@pytest.mark.integration
def test_a_game_with_a_tactic_override_plays_and_its_summary_says_so(tmp_path):
    out = subprocess.run(
        cli("game", "--seconds", "2", "--fast", "--players", "1", "--json", "--run-dir", str(tmp_path / "g"),
            "--tactic", "formation.forward_lead_m=3.5", "--opponent-profile", "no-comm"),
        cwd=REPO, capture_output=True, text=True, timeout=240,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    left, right = summary["teams"]["left"], summary["teams"]["right"]
    assert left["tactics"] == {"formation": {"forward_lead_m": 3.5}} and right["tactics"] == {}
    assert left["services"]["alive"] == left["services"]["expected"]
    # a typo stops the game before anything starts
    bad = subprocess.run(cli("game", "--seconds", "2", "--fast", "--players", "1", "--tactic", "hero.pass_max=0"),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "tactics.hero.pass_max" in bad.stderr
