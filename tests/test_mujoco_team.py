"""Integration: our whole agent stack on the real rcssservermj (PyPI rcsssmj 0.2.1).

``apollo3d game --server rcssservermj`` as a library call: the deploy starts
``rcssservermj --no-render --no-realtime`` in a scratch directory on free
ports, its monitor link (which reads the monitor stream continuously, kicks
off, drops the ball and rolls it every few seconds so there is something to
track), a Zenoh router with access control, and per agent the four services
(agent_io with the ``mujoco://`` backend, localizer, tracker, coordinator).
Three of our agents play one opponent for about 20 s of simulated time.

Checked against the server's own truth (torso pose from every perception,
ball from the monitor), per agent: localization error below 0.05 m and 1
deg and the seen ball below 0.1 m (95th percentiles over PlayOn); compact
10-byte messages said, heard and decoded by teammates; the server still
running at the end; the truth reaching the evaluation and never a percept.
"""

from __future__ import annotations

import asyncio

import pytest

from deploy.game import GamePlan, TeamPlan, run_game

pytest.importorskip(
    "rcsssmj", reason="rcssservermj is not installed (pip install -e '.[mujoco]' installs rcsssmj==0.2.1)"
)

pytestmark = pytest.mark.integration

OURS = "Apollo3D"


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("mujoco-game")
    plan = GamePlan(
        seconds=20.0,
        fast=True,
        seed=3,
        server="rcssservermj",
        teams=[TeamPlan(OURS, "left", players=3), TeamPlan("Opp", "right", players=1)],
        run_dir=str(run_dir),
        roll_ball_every_s=4.0,
        start_timeout_s=240.0,
    )
    return asyncio.run(run_game(plan))


def test_the_game_ran_its_time_with_every_service_up(summary):
    assert not summary["interrupted"]
    assert summary["sim_seconds"] >= 20.0
    for side, players in (("left", 3), ("right", 1)):
        team = summary["teams"][side]
        assert team["players_connected"] == players
        assert team["services"]["alive"] == team["services"]["expected"] == 4 * players
        assert team["percepts"]["parse_errors"] == 0
        assert team["decode_errors"] == 0


def test_the_server_still_runs_at_the_end(summary):
    server = summary["rcssservermj"]
    assert server["running_at_end"] is True
    assert server["exits"] == []
    assert server["frames"] > 0 and server["truth_published"] > 0
    assert server["kick_offs"] == 1 and server["ball_rolls"] >= 2


def test_every_agent_localizes_within_5_cm_and_1_degree(summary):
    per_agent = summary["localization"]["per_agent"]
    ours = {name: v for name, v in per_agent.items() if name.startswith(f"{OURS}/")}
    assert sorted(ours) == [f"{OURS}/1", f"{OURS}/2", f"{OURS}/3"]
    for name, figures in ours.items():
        assert figures["samples"] > 300, name
        assert figures["p95_m"] < 0.05, (name, figures)
        assert figures["heading_p95_deg"] < 1.0, (name, figures)


def test_every_agent_sees_the_ball_within_10_cm(summary):
    for name, figures in summary["localization"]["per_agent"].items():
        if name.startswith(f"{OURS}/"):
            assert figures["ball_seen_p95_m"] is not None, name
            assert figures["ball_seen_p95_m"] < 0.1, (name, figures)


def test_compact_messages_are_heard_and_decoded_by_teammates(summary):
    channel = summary["teams"]["left"]["channel"]
    assert channel["said"] > 20
    assert channel["heard"] > 20
    # decoded as our team's 10-byte compact messages (the opponent's fail our CRC)
    assert channel["reports_decoded"] > 10
    assert channel["rejected"] == {}


def test_the_robots_walk_and_what_they_cannot_do_yet_is_reported_not_dropped(summary):
    # The coordinator walks to its formation spot and to the ball: the motion core turns every walk
    # into joint targets; kick and get-up have no motion yet and are counted, never dropped.
    unavailable = summary["teams"]["left"]["unavailable_actions"]
    assert "walk" not in unavailable
    assert set(unavailable) <= {"kick", "get_up"}
    assert summary["teams"]["left"]["motion"]["walk_cycles"] > 100
