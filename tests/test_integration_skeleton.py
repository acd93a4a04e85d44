"""Integration: real router, real embedded server, real service processes.

These start processes and talk to them over TCP and Zenoh; they assert
behaviour (what arrives where, what is counted, what is left running), never
timings.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from shared import keys
from shared.framing import frame
from shared.geometry import camera_in_body, camera_to_body, body_to_field
from shared.robots import NAO
from shared.schemas import GroundTruth, Percept, ServiceStatus

from conftest import REPO, Collector, cli, free_port, processes_with_env, spawn, stop, wait_port, wait_until

pytestmark = pytest.mark.integration


def _start_server(tmp_path, router, agents: int, mode: str = "fast", seed: int = 7, **extra):
    agent_port, monitor_port = free_port(), free_port()
    sets = [
        "--set", f"agent_port={agent_port}", "--set", f"monitor_port={monitor_port}",
        "--set", f'mode="{mode}"', "--set", f"seed={seed}", "--set", f"start_agents={agents}",
    ]
    for k, v in extra.items():
        sets += ["--set", f"{k}={json.dumps(v)}"]
    proc = spawn(cli("service", "simulator", "--router", router, *sets), tmp_path / "simulator.log")
    wait_port(agent_port)
    return proc, agent_port, monitor_port


def _start_agent(tmp_path, router, team: str, unum: int, agent_port: int):
    return spawn(
        cli("service", "agent", "--router", router, "--team", team, "--unum", str(unum),
            "--set", f'agent_io.server="simspark://127.0.0.1:{agent_port}"'),
        tmp_path / f"{team}-{unum}.log",
    )


async def test_two_agents_percepts_arrive_and_agree_with_the_truth(tmp_path, router, zenoh_session):
    """Two agents (one per team) play on the embedded server; their percepts are where the keys say.

    The ball each agent sees, projected with its *true* pose and head angles,
    lands on the true ball within the server's noise model.
    """
    percepts = Collector(zenoh_session, "apollo3d/*/agent/*/percept", Percept)
    truth = Collector(zenoh_session, keys.TRUTH, GroundTruth)
    server, agent_port, _ = _start_server(tmp_path, router, agents=2, team_left="Apollo3D", team_right="Opponent")
    agents = [
        _start_agent(tmp_path, router, "Apollo3D", 1, agent_port),
        _start_agent(tmp_path, router, "Opponent", 1, agent_port),
    ]
    try:
        await wait_until(lambda: len(truth.items) > 200, 90, "200 cycles of truth")
        by_key: dict[str, list[Percept]] = {}
        for key, p in percepts.items:
            by_key.setdefault(key, []).append(p)
        assert set(by_key) == {keys.percept("Apollo3D", 1), keys.percept("Opponent", 1)}
        assert {p.agent.side for p in by_key[keys.percept("Opponent", 1)]} == {"right"}
        assert percepts.bad == 0 and truth.bad == 0
        truth_by_cycle = {t.cycle: t for _, t in truth.items}
        checked = 0
        for key, plist in by_key.items():
            for p in plist:
                t = truth_by_cycle.get(p.cycle)
                if p.vision is None or p.vision.ball is None or t is None:
                    continue
                me = next(a for a in t.agents if a.side == p.agent.side and a.unum == 1)
                sign = 1.0 if me.side == "left" else -1.0
                x, y = sign * me.x, sign * me.y
                theta = me.theta if sign > 0 else me.theta + math.pi
                pos, rot = camera_in_body(NAO, me.head_pan, me.head_tilt)
                ball_body = camera_to_body(np.array(p.vision.ball), pos, rot)
                ball_field = body_to_field(ball_body, x, y, theta)
                true_ball = np.array([sign * t.ball[0], sign * t.ball[1]])
                d = p.vision.ball[0]
                # 0.1 % of d noise, 5 mm calibration, 2-decimal rounding, 3-sigma: generous but not vague.
                tol = 0.02 + 0.01 * d
                assert np.hypot(*(ball_field[:2] - true_ball)) < tol, (key, p.cycle, ball_field, true_ball)
                checked += 1
        assert checked >= 10
    finally:
        for a in agents:
            stop(a)
        stop(server)
        percepts.close()
        truth.close()


async def test_deploy_restarts_a_killed_service(tmp_path, router, zenoh_session):
    """A supervised service killed with SIGKILL is restarted and its liveliness token returns."""
    from deploy.supervisor import ProcessSpec, Supervisor

    alive = Collector(zenoh_session, keys.agent_alive("Apollo3D", 4, "localizer"), liveliness=True)
    sup = Supervisor(tmp_path / "run", initial_backoff_s=0.1)
    try:
        await sup.start(
            ProcessSpec("loc", cli("service", "localizer", "--router", router, "--team", "Apollo3D", "--unum", "4"))
        )
        await wait_until(lambda: any("PUT" in k for _, k in alive.items), 60, "token up")
        first_pid = sup.pids()["loc"]
        sup.kill("loc")
        await wait_until(lambda: any("DELETE" in k for _, k in alive.items), 30, "token gone")
        await wait_until(lambda: sum("PUT" in k for _, k in alive.items) >= 2, 60, "token back")
        assert sup.children["loc"].restarts == 1
        assert sup.pids()["loc"] != first_pid
    finally:
        await sup.stop()
        alive.close()
    assert processes_with_env("APOLLO3D_RUN_DIR", str((tmp_path / "run").resolve())) == []


async def _fake_server(frames_per_connection: list[list[bytes]], connections: list[int]):
    """A SimSpark-like TCP server that sends scripted frames on each successive connection."""

    async def handle(reader, writer):
        index = len(connections)
        connections.append(index)
        script = frames_per_connection[min(index, len(frames_per_connection) - 1)]
        try:
            for raw in script:
                writer.write(raw)
                await writer.drain()
                await asyncio.sleep(0.05)
            await asyncio.sleep(30)
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            writer.close()

    return await asyncio.start_server(handle, "127.0.0.1", 0)


async def test_agent_io_survives_malformed_and_oversized_frames(tmp_path, router, zenoh_session):
    """Garbage perceptions are counted as parse errors, a 2 GB length prefix as a bad frame; it reconnects."""
    good = b"(time (now 1.00))(GS (unum 2) (team left) (t 0.00) (pm BeforeKickOff))(HJ (n hj1) (ax 0.00))"
    script_bad = [
        frame(b"(time (now 0.98))"),          # the answer to scene
        frame(good),
        frame(b"(time (now 1.02)(GS (t 0.0"),   # truncated: unbalanced
        frame("(time (now 1.04))(é)".encode("latin-1")),  # non-ASCII
        frame(b"(time (now abc))"),            # not a number
        b"\x7f\xff\xff\xff" + b"xxxx",          # a 2 GB length prefix
    ]
    script_good = [frame(b"(time (now 0.98))"), frame(good)]
    connections: list[int] = []
    server = await _fake_server([script_bad, script_good], connections)
    port = server.sockets[0].getsockname()[1]
    status = Collector(zenoh_session, keys.agent_status("Apollo3D", 2, "agent_io"), ServiceStatus)
    percepts = Collector(zenoh_session, keys.percept("Apollo3D", 2), Percept)
    proc = spawn(
        cli("service", "agent_io", "--router", router, "--team", "Apollo3D", "--unum", "2",
            "--set", f'server="simspark://127.0.0.1:{port}"', "--set", "decision_timeout_s=0.05"),
        tmp_path / "agent_io.log",
    )
    try:
        def counters():
            return status.items[-1][1].counters if status.items else {}

        await wait_until(
            lambda: counters().get("bad_frames", 0) >= 1 and counters().get("connections", 0) >= 2
            and counters().get("parse_errors", 0) >= 3,
            60, "bad frame counted and reconnect",
        )
        c = counters()
        assert c["parse_errors"] == 3
        assert c["percepts_published"] >= 2
        assert len(connections) >= 2
        assert proc.poll() is None, "agent_io must survive bad input"
        assert len(percepts.items) >= 2
    finally:
        stop(proc)
        server.close()
        status.close()
        percepts.close()


def test_ctrl_c_stops_a_game_and_leaves_no_process(tmp_path):
    """SIGINT to `apollo3d game` stops the router, server and every service: nothing is left."""
    run_dir = tmp_path / "game"
    proc = subprocess.Popen(
        cli("game", "--seconds", "600", "--fast", "--players", "2", "--layout", "process-per-service",
            "--run-dir", str(run_dir)),
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        marker = str(run_dir.resolve())
        # 1 router + 1 server + 2 channel emulators + 2 observers + 2 teams x 2 players x 4 services
        while len(processes_with_env("APOLLO3D_RUN_DIR", marker)) < 22:
            assert proc.poll() is None, proc.stdout.read().decode()
            assert time.monotonic() < deadline, "the game's processes did not start"
            time.sleep(0.2)
        time.sleep(3.0)
        os.kill(proc.pid, signal.SIGINT)
        proc.wait(30)
        assert proc.returncode == 130
        assert processes_with_env("APOLLO3D_RUN_DIR", marker) == []
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["interrupted"] is True
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)


def test_services_stop_when_their_deploy_is_killed(tmp_path):
    """SIGKILL to the deploy itself (no cleanup possible): its children notice and stop (no orphans)."""
    run_dir = tmp_path / "game"
    proc = subprocess.Popen(
        cli("game", "--seconds", "600", "--fast", "--players", "1", "--run-dir", str(run_dir)),
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    marker = str(run_dir.resolve())
    try:
        deadline = time.monotonic() + 120
        # 1 router + 1 server + 2 channel emulators + 2 observers + 2 agents
        while len(processes_with_env("APOLLO3D_RUN_DIR", marker)) < 8:
            assert proc.poll() is None and time.monotonic() < deadline, "the game did not start"
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 30
        while processes_with_env("APOLLO3D_RUN_DIR", marker):
            assert time.monotonic() < deadline, "orphans left behind"
            time.sleep(0.2)
    finally:
        for pid in processes_with_env("APOLLO3D_RUN_DIR", marker):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


async def test_agent_io_carries_the_team_channel_on_a_real_server(tmp_path, router, zenoh_session):
    """With server_channel on, a Say goes to the server as (say ...) with that cycle's answer,
    a (hear ...) from the server comes back as Hear on the agent's hear key, and a say the
    server would mangle is refused with its reason."""
    from shared.framing import read_frame
    from shared.schemas import Action, AgentId, Hear, Say, SayRejected

    answers: list[bytes] = []
    perception_sent = asyncio.Event()
    release = asyncio.Event()

    async def handle(reader, writer):
        try:
            await read_frame(reader)  # scene
            writer.write(frame(b"(time (now 0.98))"))
            await writer.drain()
            await read_frame(reader)  # syn after scene
            await read_frame(reader)  # init
            await release.wait()
            writer.write(frame(b"(time (now 1.00))(GS (unum 3) (team left) (t 0.00) (pm PlayOn))"))
            await writer.drain()
            perception_sent.set()
            while True:
                data = await read_frame(reader)
                if data is None:
                    return
                answers.append(data)
                if b"(say " in data:
                    writer.write(frame(
                        b"(time (now 1.02))(GS (t 0.02) (pm PlayOn))"
                        b"(hear Apollo3D 0.02 self A3hello)(hear Apollo3D 0.02 -30.50 A3other)"
                    ))
                    await writer.drain()
        except (ConnectionError, asyncio.IncompleteReadError):
            pass

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    hears = Collector(zenoh_session, keys.hear("Apollo3D", 3), Hear)
    rejected = Collector(zenoh_session, keys.rejected("Apollo3D", 3), SayRejected)
    alive = Collector(zenoh_session, keys.agent_alive("Apollo3D", 3, "agent_io"), liveliness=True)
    proc = spawn(
        cli("service", "agent_io", "--router", router, "--team", "Apollo3D", "--unum", "3",
            "--set", f'server="simspark://127.0.0.1:{port}"', "--set", "server_channel=true",
            "--set", "decision_timeout_s=2.0"),
        tmp_path / "agent_io.log",
    )
    try:
        await wait_until(lambda: alive.items, 30, "agent_io up")
        await asyncio.sleep(0.3)  # let its subscriptions reach the router
        me = AgentId("Apollo3D", 3, "left")
        say_pub = zenoh_session.declare_publisher(keys.say("Apollo3D", 3))
        act_pub = zenoh_session.declare_publisher(keys.action("Apollo3D", 3))
        say_pub.put(Say(me, 50, 'bad"quote').encode())
        say_pub.put(Say(me, 50, "A3hello").encode())
        await asyncio.sleep(0.3)
        release.set()
        await wait_until(perception_sent.is_set, 10, "first perception")
        act_pub.put(Action(me, 50, walk=(0.1, 0.0, 0.0)).encode())
        await wait_until(lambda: len(hears.items) >= 2, 20, "two hears")
        said = [a for a in answers if b"(say " in a]
        assert said and b"(say A3hello)" in said[0] and said[0].endswith(b"(syn)")
        got = sorted((h.is_self, h.direction_deg, h.message) for _, h in hears.items)
        assert got == [(False, -30.5, "A3other"), (True, None, "A3hello")]
        assert [r.reason for _, r in rejected.items] == ["double_quote"]
        say_pub.undeclare()
        act_pub.undeclare()
    finally:
        stop(proc)
        server.close()
        for c in (hears, rejected, alive):
            c.close()


def test_team_command_plays_against_a_server_someone_else_started(tmp_path):
    """`apollo3d team --server simspark://...` joins a server it did not start and reports on it."""
    port, monitor = free_port(), free_port()
    server = spawn(cli("server", "--port", str(port), "--monitor-port", str(monitor)), tmp_path / "server.log")
    try:
        wait_port(port)
        out = subprocess.run(
            cli("team", "--server", f"simspark://127.0.0.1:{port}", "--players", "2", "--seconds", "4",
                "--json", "--run-dir", str(tmp_path / "team")),
            cwd=REPO, capture_output=True, text=True, timeout=180,
        )
        assert out.returncode == 0, out.stderr[-2000:]
        summary = json.loads(out.stdout.strip().splitlines()[-1])
        team = summary["teams"]["left"]
        assert team["players_connected"] == 2
        assert team["services"]["alive"] == team["services"]["expected"] == 10  # 2 agents x 4 + channel emulator + observer
        assert team["percepts"]["published"] > 0 and team["percepts"]["parse_errors"] == 0
        assert summary["sim_seconds"] >= 4.0
    finally:
        stop(server)
