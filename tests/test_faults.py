"""Faults (issue 8): the liveliness watch, warm restarts, the router gap, ``apollo3d chaos`` and ``soak``.

The first tests drive the pure parts with fakes (no process). The
integration tests start real games: a localizer killed with SIGKILL in the
process-per-service layout comes back and publishes again while the
coordinator keeps acting on the last pose marked stale; a router kill is a
router restart and no service restart; the chaos and soak commands print
their fixed keys. They assert behaviour, never timings.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import random
import subprocess
import sys

import numpy as np
import pytest

from shared import keys
from shared.field import field_by_name
from shared.schemas import AgentId, Pose

from deploy.chaos import ROUTER, kill_schedule
from deploy.faults import LivenessWatch, agent_service
from deploy.soak import RssError, SoakRecord, cpu_seconds, lag_report, rss_mib, soak_report
from services.coordinator.service import CoordinatorService, CoordinatorSettings
from services.localizer.particle_filter import Localizer, LocalizerError

from conftest import REPO


# --- fakes for the watch ---------------------------------------------------------------------


class _Spec:
    def __init__(self, alive_keys):
        self.alive_keys = alive_keys


class _Child:
    def __init__(self, alive_keys):
        self.spec = _Spec(alive_keys)
        self.exits: list[int] = []
        self.exit_times: list[float] = []
        self.started_at = 0.0
        self.restarts = 0


class FakeSupervisor:
    """Processes that run until killed; ``kill`` only records (the real one restarts)."""

    def __init__(self, children: dict[str, list[str]]):
        self.children = {n: _Child(k) for n, k in children.items()}
        self.down: set[str] = set()
        self.killed: list[str] = []
        self.standby_restarts = 0

    def running(self, name):
        return name not in self.down

    def kill(self, name, sig):
        self.killed.append(name)


class FakeMonitor:
    def __init__(self, alive):
        self.alive = set(alive)
        self.clock = None


def _game():
    a1 = [keys.agent_alive("A", 1, s) for s in ("agent_io", "localizer", "tracker", "coordinator")]
    a2 = [keys.agent_alive("A", 2, s) for s in ("agent_io", "localizer", "tracker", "coordinator")]
    sup = FakeSupervisor({"router": [], "A-1": a1, "A-2": a2, "simulator": [keys.game_alive("simulator")]})
    mon = FakeMonitor(a1 + a2 + [keys.game_alive("simulator")])
    return sup, mon, a1, a2


def test_a_frozen_process_is_killed_once_its_tokens_are_gone_for_the_grace():
    sup, mon, a1, _ = _game()
    watch = LivenessWatch(sup, mon, grace_s=2.0)
    watch.step(10.0)
    mon.alive -= set(a1)  # A-1 still runs, but its tokens are gone (frozen, lease expired)
    watch.step(11.0)
    watch.step(12.5)
    assert sup.killed == []
    watch.step(13.1)
    assert sup.killed == ["A-1"]
    assert watch.frozen_restarts == 1
    assert watch.outages[0].cause == "frozen"


def test_a_slow_start_is_not_frozen_but_a_start_that_never_ends_is_restarted():
    sup, mon, a1, _ = _game()
    watch = LivenessWatch(sup, mon, grace_s=2.0, start_timeout_s=30.0)
    sup.children["A-1"].started_at = 5.0  # restarted; its tokens are not declared yet
    mon.alive -= set(a1)
    for t in (6.0, 10.0, 20.0, 34.9):
        watch.step(t)
    assert sup.killed == []
    watch.step(35.1)
    assert sup.killed == ["A-1"] and watch.outages[0].cause == "stuck"


def test_every_token_gone_at_once_is_a_router_gap_not_a_restart():
    sup, mon, a1, a2 = _game()
    watch = LivenessWatch(sup, mon, grace_s=1.0)
    watch.step(0.0)
    everything = set(mon.alive)
    mon.alive.clear()
    for t in (1.0, 5.0, 30.0):
        watch.step(t)
    assert sup.killed == []
    assert watch.in_gap
    mon.alive |= everything
    watch.step(31.0)
    assert not watch.in_gap
    gaps = watch.summary()["router_gaps"]
    assert gaps == [{"gap_s": 30.0, "gap_game_s": None}]
    # The grace starts again after the gap: a process missing just after it is not killed at once.
    mon.alive -= set(a2)
    watch.step(31.5)
    assert sup.killed == []


def test_a_process_that_does_not_come_back_after_a_router_gap_is_restarted_after_the_grace():
    sup, mon, _, a2 = _game()
    watch = LivenessWatch(sup, mon, grace_s=2.0)
    watch.step(0.0)
    everything = set(mon.alive)
    mon.alive.clear()
    watch.step(1.0)
    mon.alive |= everything - set(a2)  # A-2 froze during the gap
    watch.step(2.5)
    assert watch.in_gap
    watch.step(3.1)
    assert not watch.in_gap and sup.killed == []
    watch.step(5.0)
    assert sup.killed == []
    watch.step(5.2)
    assert sup.killed == ["A-2"]


def test_a_router_kill_is_one_gap_until_the_router_runs_again():
    sup, mon, _, _ = _game()
    watch = LivenessWatch(sup, mon, grace_s=5.0)
    watch.step(0.0)
    watch.kill(ROUTER)  # at time.monotonic(), far later than these steps
    router = sup.children[ROUTER]
    watch.step(1.0)  # not reaped yet: every token still reads as alive
    assert watch.in_gap and sup.killed == [ROUTER]
    sup.down.add(ROUTER)
    router.exits.append(-9)
    router.exit_times.append(watch.router_gaps[0].down_at)
    watch.step(2.0)
    assert watch.in_gap
    sup.down.discard(ROUTER)
    router.started_at = watch.router_gaps[0].down_at + 0.3
    watch.step(3.0)
    assert not watch.in_gap and len(watch.router_gaps) == 1


def test_while_the_router_process_is_down_nothing_is_restarted():
    sup, mon, a1, _ = _game()
    watch = LivenessWatch(sup, mon, grace_s=1.0)
    sup.down.add("router")
    mon.alive -= set(a1)  # some tokens read deleted first
    for t in (0.0, 2.0, 4.0):
        watch.step(t)
    assert sup.killed == [] and watch.in_gap


def test_an_outage_closes_only_when_a_new_process_declared_every_token():
    sup, mon, a1, _ = _game()
    watch = LivenessWatch(sup, mon, grace_s=5.0)
    watch.step(0.0)
    child = sup.children["A-1"]
    child.exits.append(-9)
    child.exit_times.append(1.0)
    sup.down.add("A-1")
    mon.alive -= set(a1)
    watch.step(1.1)
    assert watch.is_down("A-1")
    sup.down.discard("A-1")
    child.started_at = 1.5
    mon.alive |= set(a1[:2])
    watch.step(2.0)
    assert watch.is_down("A-1")
    mon.alive |= set(a1)
    watch.step(2.5)
    assert not watch.is_down("A-1")
    assert watch.summary()["outages"][0]["recovery_wall_s"] == 1.5
    assert watch.summary()["unrecovered"] == 0


def test_agent_service_parses_only_agent_tokens():
    assert agent_service(keys.agent_alive("Apollo3D", 7, "localizer")) == ("Apollo3D", 7, "localizer")
    assert agent_service(keys.team_alive("Apollo3D", "observer")) is None
    assert agent_service(keys.game_alive("simulator")) is None


# --- the chaos schedule -------------------------------------------------------------------------


def test_kill_schedule_is_seeded_kills_the_router_once_and_leaves_time_to_recover():
    victims = ["A-1", "A-2", "B-1", "B-2"]
    one = kill_schedule(30.0, victims, random.Random(4))
    assert one == kill_schedule(30.0, victims, random.Random(4))
    assert one != kill_schedule(30.0, victims, random.Random(5))
    assert [k.name for k in one].count(ROUTER) == 1
    assert all(k.name in victims for k in one if k.name != ROUTER)
    assert all(3.0 <= k.at_s <= 26.0 for k in one)
    assert [k.at_s for k in one] == sorted(k.at_s for k in one)
    assert ROUTER not in [k.name for k in kill_schedule(30.0, victims, random.Random(4), kills=3, router=False)]
    with pytest.raises(ValueError, match="no time for kills"):
        kill_schedule(6.0, victims, random.Random(0))
    with pytest.raises(ValueError, match="no process"):
        kill_schedule(30.0, [], random.Random(0))


# --- warm restart and stale estimates -------------------------------------------------------------


def test_start_near_puts_every_particle_in_the_box_and_refuses_bad_input():
    loc = Localizer(field_by_name("simspark"), "left", seed=3)
    loc.start_near(-3.0, 1.0, 0.5, 0.4, 0.3)
    p = loc.particles
    assert np.all(np.abs(p[:, 0] + 3.0) <= 0.4) and np.all(np.abs(p[:, 1] - 1.0) <= 0.4)
    assert np.all(np.abs((p[:, 2] - 0.5 + math.pi) % (2 * math.pi) - math.pi) <= 0.3 + 1e-9)
    with pytest.raises(LocalizerError):
        loc.start_near(float("nan"), 0.0, 0.0, 0.4, 0.3)
    with pytest.raises(LocalizerError):
        loc.start_near(0.0, 0.0, 0.0, 0.0, 0.3)


def _pose(cycle: int, confidence: float = 0.8) -> Pose:
    return Pose(AgentId("Apollo3D", 2, "left"), cycle, -2.0, 1.0, 0.1, confidence=confidence)


def test_the_coordinator_marks_an_old_pose_stale_and_stops_waiting_for_a_silent_localizer():
    coord = CoordinatorService(CoordinatorSettings(unum=2, stale_after_cycles=5, stale_confidence_horizon_s=2.0))
    fresh = _pose(100)
    assert coord._marked_stale(fresh, 100) is fresh
    half = coord._marked_stale(_pose(50), 100)  # 1 s old: half the horizon
    assert half.confidence == pytest.approx(0.4) and (half.x, half.y) == (-2.0, 1.0)
    assert coord._marked_stale(_pose(0), 200).confidence == 0.0
    assert coord.counters["stale_estimate_cycles"] == 2
    coord._poses.put(_pose(100))
    assert coord._wait_s(coord._poses, 101) == coord.settings.estimate_timeout_s
    assert coord._wait_s(coord._poses, 105) == 0.0


def test_the_coordinator_drops_a_non_finite_ball_estimate_counts_it_and_keeps_the_rest():
    import asyncio
    import math as _math

    from shared.schemas import AgentId, BallEstimate, PlayerEstimate, WorldModel

    coord = CoordinatorService(CoordinatorSettings(unum=2))
    me = AgentId("Apollo3D", 2, "left")
    mate = PlayerEstimate("Apollo3D", 3, True, 1.0, 1.0)
    coord._on_world(WorldModel(me, 100, ball=BallEstimate(0.0, 0.0, _math.nan, 0.0), players=[mate]))
    coord._on_world(WorldModel(me, 101, ball=BallEstimate(0.5, 0.0, 1.0, 0.0), players=[mate]))
    garbled, _ = asyncio.run(coord._worlds.wait_for(100, 0.0))
    good, _ = asyncio.run(coord._worlds.wait_for(101, 0.0))
    assert garbled.ball is None and garbled.players == [mate]
    assert good.ball is not None and good.ball.vx == 1.0
    assert coord.counters["bad_estimates"] == 1


# --- the soak's figures ---------------------------------------------------------------------------


def test_rss_and_cpu_time_of_this_process_and_a_clear_error_for_a_missing_one():
    assert rss_mib(os.getpid()) > 1.0
    assert cpu_seconds(os.getpid()) > 0.0
    with pytest.raises(RssError, match="cannot read"):
        rss_mib(2**22 + 12345)
    with pytest.raises(RssError, match="cannot read"):
        cpu_seconds(2**22 + 12345)


def test_lag_report_sees_a_growing_wall_time_per_cycle():
    # 1000 cycles; the second half twice as slow
    samples = [(c, c * 0.01 if c <= 500 else 5.0 + (c - 500) * 0.02) for c in range(0, 1001, 10)]
    lag = lag_report(samples, warmup_fraction=0.1)
    assert len(lag["segments"]) == 10
    assert lag["start"] == pytest.approx(1.0) and lag["end"] == pytest.approx(2.0)
    assert lag["growth_pct"] == pytest.approx(100.0)


def test_soak_report_leaves_a_restarted_process_out_of_the_growth():
    record = SoakRecord(
        clock=[(0, 0.0), (100, 1.0)],
        rss_start={"a": (10, 100.0), "b": (11, 50.0)},
        rss_end={"a": (10, 103.0), "b": (99, 80.0)},
        status_counters={"x": {"inbox_dropped": 2, "rejected_length": 1, "poses_published": 9}},
    )
    report = soak_report({"bad_payloads": 0}, record)
    assert report["rss_growth_pct"] == pytest.approx(3.0)
    assert report["rss_mib"]["processes"]["b"]["restarted"] is True
    assert report["dropped"] == {"bad_payloads": 0, "inbox_dropped": 2, "rejected_length": 1}


# --- real processes ------------------------------------------------------------------------------------


async def _until(predicate, what: str, timeout_s: float = 90.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


@pytest.mark.integration
async def test_a_killed_localizer_comes_back_warm_and_a_router_kill_restarts_no_service(tmp_path):
    from deploy.game import GamePlan, TeamPlan, run_game

    victim = "Apollo3D-1-localizer"
    seen: dict = {}

    async def hook(ctx) -> None:
        seen["ctx"] = ctx
        mon = ctx.monitor
        await _until(lambda: mon.clock is not None, "the clock")
        start = mon.clock.cycle
        await _until(lambda: mon.clock.cycle - start >= 100, "two game seconds")
        seen["old_pid"] = ctx.supervisor.pids()[victim]
        ctx.watch.kill(victim)
        await _until(lambda: not ctx.watch.is_down(victim), "the localizer back")
        seen["new_pid"] = ctx.supervisor.pids()[victim]
        restarts_before = {n: c.restarts for n, c in ctx.supervisor.children.items()}
        ctx.watch.kill(ROUTER)
        await _until(lambda: ctx.supervisor.children[ROUTER].restarts == 1 and not ctx.watch.in_gap, "the router gap")
        # one status period, so the counters include the time after the restarts
        await asyncio.sleep(1.5)
        seen["restarts_after_router"] = {
            n: c.restarts - restarts_before[n] for n, c in ctx.supervisor.children.items() if n != ROUTER
        }
        ctx.finish.set()

    plan = GamePlan(
        seconds=60.0, fast=True, seed=3, layout="process-per-service", run_dir=str(tmp_path / "game"),
        teams=[TeamPlan("Apollo3D", "left", 1), TeamPlan("Opponent", "right", 1)],
    )
    summary = await run_game(plan, during=hook)
    assert "new_pid" in seen, "the hook did not get through the localizer's restart"
    assert seen["new_pid"] != seen["old_pid"]
    faults = summary["faults"]
    (outage,) = [o for o in faults["outages"] if o["name"] == victim]
    assert outage["cause"] == "chaos" and outage["recovery_s"] is not None
    status = seen["ctx"].monitor.status
    loc = status[keys.agent_status("Apollo3D", 1, "localizer")]
    assert loc.pid == seen["new_pid"] and loc.counters.get("poses_published", 0) > 0
    # the coordinator kept the last pose and handed it to the new localizer
    assert loc.counters.get("warm_starts", 0) == 1
    coord = status[keys.agent_status("Apollo3D", 1, "coordinator")]
    # it acted without waiting for the missing estimates: in a fast game the outage may cost only a
    # cycle or two, whose late estimate is then the pose (stale_estimate_cycles) or the world
    assert coord.counters.get("stale_estimates", 0) > 0
    assert coord.counters.get("actions_published", 0) > 0
    # the router came back on the same endpoint and no service was restarted for it
    assert faults["router_restarts"] == 1 and len(faults["router_gaps"]) == 1
    assert faults["router_gaps"][0]["gap_s"] is not None
    assert seen["restarts_after_router"] == {n: 0 for n in seen["restarts_after_router"]}
    assert summary["teams"]["left"]["services"]["alive"] == summary["teams"]["left"]["services"]["expected"]


@pytest.mark.integration
async def test_a_restart_is_served_by_the_standby_interpreter(tmp_path):
    from deploy.game import free_port, wait_for_router
    from deploy.supervisor import ProcessSpec, Supervisor

    from conftest import cli, processes_with_env

    sup = Supervisor(tmp_path, standbys=1, standby_delay_s=0.0)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # A router stands in for a service (the standby serves processes that declare tokens).
    spec = ProcessSpec("svc", cli("router", "--listen", endpoint), alive_keys=["apollo3d/game/alive/x"])
    try:
        await sup.start(spec)
        await wait_for_router(endpoint)
        await _until(lambda: bool(sup._ready), "the standby's imports")
        old_pid = sup.pids()["svc"]
        sup.kill("svc")
        await _until(lambda: sup.children["svc"].restarts == 1 and sup.running("svc"), "the restart")
        await wait_for_router(endpoint)
        assert sup.standby_restarts == 1 and sup.pids()["svc"] != old_pid
        # the standby took the job: the restarted router logs into the service's own log
        await _until(lambda: (tmp_path / "logs" / "svc.log").read_text().count("router up") == 2, "its log")
    finally:
        await sup.stop()
    # nothing left: neither the service nor the standby started after the restart
    assert processes_with_env("APOLLO3D_RUN_DIR", str(tmp_path.resolve())) == []


def _run_cli(*args: str, timeout_s: float = 240.0) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "deploy.cli", *args], cwd=REPO, capture_output=True, text=True, timeout=timeout_s
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.integration
def test_chaos_command_prints_the_fixed_keys(tmp_path):
    report = _run_cli("chaos", "--seconds", "10", "--players", "2", "--json", "--run-dir", str(tmp_path))
    for key in ("kills", "restarts", "recovery_s", "router_restarts", "with_chaos", "without_chaos"):
        assert key in report
    assert set(report["recovery_s"]) == {"median", "max"}
    for game in ("with_chaos", "without_chaos"):
        assert set(report[game]) == {"localization", "hero"}
    assert report["kills"] == 2 and report["router_restarts"] == 1
    assert report["restarts"] == 1 and report["unrecovered"] == 0


@pytest.mark.integration
def test_soak_smoke(tmp_path):
    report = _run_cli("soak", "--minutes", "0.2", "--players", "1", "--json", "--run-dir", str(tmp_path))
    processes = report["rss_mib"]["processes"]
    assert {"router", "simulator", "Apollo3D-1", "Opponent-1"} <= set(processes)
    assert all(p["start"] > 0 and p["end"] > 0 for p in processes.values())
    assert isinstance(report["rss_growth_pct"], float)
    assert len(report["lag"]["wall_per_100_cycles_s"]["segments"]) == 10
    assert report["lag"]["cpu_per_100_cycles_s"]["start"] > 0
    assert "inbox_dropped" in report["dropped"] or "bad_payloads" in report["dropped"]
