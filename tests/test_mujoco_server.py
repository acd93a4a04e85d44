"""Integration: the real rcssservermj (PyPI rcsssmj 0.2.1) with raw TCP agents.

Starts ``python -m rcsssmj --no-render --no-realtime`` (sync mode) on free
ports in a scratch directory, connects three T1 agents (Apollo3D #1 and #2
on the left, Opp #1 on the right) that answer every perception with the
full standing command of :mod:`services.agent_io.mujoco_effectors`, beams
them, scans with the head, moves the ball from the monitor port (read
continuously by a task: a monitor that stops reading stalls the server),
lets them speak, kicks off; then checks what came back with
:mod:`services.agent_io.mujoco_percept` against the server's ground truth:

* the T1 camera chain (:data:`shared.robots.T1`) and the field markers
  (:func:`shared.field.field_by_name`) put every seen marker where the
  field model has it, from the truth torso pose and the reported neck
  joints; the ball lands on the monitor's ball;
* beams land where :func:`~services.agent_io.mujoco_effectors.beam` aimed,
  for both sides; the standing posture stands;
* a 10-byte say is heard by the others in the next cycle, an 11-byte one
  by nobody, and never by the speaker;
* the server still runs at the end and stops on SIGINT.

``APOLLO3D_RECORD_MUJOCO=1 python -m pytest tests/test_mujoco_server.py``
also writes the recorded blocks to ``tests/fixtures/mujoco/`` (see its
README). Server figures (peak memory, CPU time, cycles) are printed as one
JSON line (``-s`` shows it); nothing here asserts a timing.

Workaround for a server bug: rcsssmj 0.2.1 crashes its simulation thread
when an agent joins before the first physics step (its audio state starts
with the wrong array shape), so the agents connect only after the first
monitor frame has arrived.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from services.agent_io.mujoco_effectors import beam, check_message, init_message, say, standing_command
from services.agent_io.mujoco_percept import heard_payload, parse_mujoco_perception
from shared.field import field_by_name
from shared.framing import read_frame, write_frame
from shared.geometry import camera_in_body, polar_to_xyz
from shared.robots import T1
from shared.schemas import AgentId

from conftest import FIXTURES, free_port

pytest.importorskip(
    "rcsssmj", reason="rcssservermj is not installed (pip install -e '.[mujoco]' installs rcsssmj==0.2.1)"
)

pytestmark = pytest.mark.integration

RECORD_DIR = FIXTURES / "mujoco"
MAX_FRAME = 1 << 24

# --- the scenario -------------------------------------------------------------


@dataclass(frozen=True)
class Player:
    """One scripted agent: who it is and where it beams to (team frame, radians)."""

    team: str
    unum: int
    side: str
    beam_pose: tuple[float, float, float]

    @property
    def key(self) -> str:
        return f"{self.team}_{self.unum}"


PLAYERS = (
    Player("Apollo3D", 1, "left", (-5.0, 2.0, math.radians(30.0))),
    Player("Apollo3D", 2, "left", (-10.0, -4.0, math.radians(-45.0))),
    Player("Opp", 1, "right", (-8.0, 3.0, math.radians(150.0))),
)
SPEAKER = PLAYERS[0]

# Cycle offsets from the cycle at which everybody has joined (50 cycles = 1 s).
BEAM_AT = 0
#: (set, first, end, players recorded): the blocks the fixtures keep
BLOCKS = (
    ("static", 50, 64, ("Apollo3D_1", "Apollo3D_2", "Opp_1")),
    ("head_scan", 64, 124, ("Apollo3D_1", "Opp_1")),
    ("rolling_ball", 130, 170, ("Apollo3D_1",)),
    ("hear", 170, 182, ("Apollo3D_1", "Apollo3D_2", "Opp_1")),
    ("kick_off", 186, 192, ("Apollo3D_1", "Apollo3D_2", "Opp_1")),
)
SCAN = (64, 124)
BALL_REST = (-2.0, 1.0, 0.11)
BALL_ROLL_AT = 128
BALL_ROLL = ((-2.0, 1.0, 0.11), (1.5, -0.5, 0.0))
#: (offset, raw payload) the speaker says; 11 bytes is one more than the server delivers
SAYS = ((171, b"\x00\x01Apollo\xfe\xff"), (175, b"elevenbytes"), (177, b"A1"))
KICK_OFF_AT = 184
END = 194


def head_target(offset: int) -> tuple[float, float]:
    """(pan, tilt) commanded at a cycle offset: still, then a scan, then looking a little down."""
    if SCAN[0] <= offset < SCAN[1]:
        phase = 2.0 * math.pi * (offset - SCAN[0]) / (SCAN[1] - SCAN[0])
        return 1.2 * math.sin(phase), -0.35 + 0.3 * math.sin(2.0 * phase)
    if offset >= SCAN[1]:
        return 0.0, -0.3
    return 0.0, 0.0


def block_of(offset: int, key: str) -> str | None:
    for name, first, end, keys in BLOCKS:
        if first <= offset < end and key in keys:
            return name
    return None


# --- the server ---------------------------------------------------------------


@dataclass
class Server:
    proc: subprocess.Popen
    agent_port: int
    monitor_port: int

    def usage(self) -> dict:
        """Peak resident memory (MB) and CPU seconds of the server process so far (Linux /proc)."""
        status = Path(f"/proc/{self.proc.pid}/status").read_text()
        peak_kb = int(re.search(r"VmHWM:\s+(\d+)", status).group(1))
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        ticks = os.sysconf("SC_CLK_TCK")
        return {
            "peak_rss_mb": round(peak_kb / 1024, 1),
            "cpu_s": round((int(fields[11]) + int(fields[12])) / ticks, 2),
        }


def start_server(workdir: Path) -> Server:
    agent_port, monitor_port = free_port(), free_port()
    log = open(workdir / "server.out", "ab")
    proc = subprocess.Popen(
        [sys.executable, "-m", "rcsssmj", "--no-render", "--no-realtime",
         "--aport", str(agent_port), "--mport", str(monitor_port)],
        cwd=workdir, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    return Server(proc, agent_port, monitor_port)


def stop_server(server: Server, timeout_s: float = 10.0) -> int:
    """SIGINT (the server's clean stop); SIGKILL only when it does not stop in time."""
    if server.proc.poll() is None:
        server.proc.send_signal(signal.SIGINT)
        try:
            server.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            server.proc.kill()
            server.proc.wait()
    return server.proc.returncode


# --- the monitor ----------------------------------------------------------------


def ball_from_rsmp(message: bytes) -> tuple[float, float, float] | None:
    """The ball's position in an RSMP scene update, None when this update does not move it.

    The scene graph lists the world's bodies in a fixed order, the ball
    first: ``(nd <ball>(nd TRF(SLT m0 .. m15) ...))`` where the SLT is the
    column-major 4x4 transform in the world (the ball's parent), so the
    position is m12..m14. A diff update leaves out a transform that moved
    less than 0.005 (so the ball truth is good to 5 mm).
    """
    m = re.search(rb"\(\(sg 1 0\)(full|diff)\(nd(?: TRF\(SLT[^)]*\))?\(nd(?: DSC\(ball\))?\(nd TRF\(SLT ([^)]*)\)", message)
    if m is None:
        return None
    values = [float(v) for v in m.group(2).split()]
    return values[12], values[13], values[14]


class Monitor:
    """The monitor connection: a task reads every update (keeping the server going) and keeps the ball."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        self.frames = 0
        #: ball position by cycle (the update's global time / 0.02)
        self.ball: dict[int, tuple[float, float, float]] = {}
        self.first = asyncio.Event()
        self._last_ball: tuple[float, float, float] | None = None
        self.task = asyncio.create_task(self._read())

    async def _read(self) -> None:
        while True:
            data = await read_frame(self.reader, MAX_FRAME)
            if data is None:
                return
            self.frames += 1
            self.first.set()
            t = re.search(rb"\(\(gt 1 0\)([0-9.]+)\)", data)
            ball = ball_from_rsmp(data)
            if ball is not None:
                self._last_ball = ball
            if t is not None and self._last_ball is not None:
                self.ball[round(float(t.group(1)) / 0.02)] = self._last_ball

    async def send(self, command: str) -> None:
        write_frame(self.writer, command.encode("ascii"))
        await self.writer.drain()


async def connect_monitor(server: Server, timeout_s: float = 30.0) -> Monitor:
    deadline = time.monotonic() + timeout_s
    while True:
        if server.proc.poll() is not None:
            raise RuntimeError(f"rcssservermj exited with {server.proc.returncode} at start")
        try:
            reader, writer = await asyncio.open_connection("127.0.0.1", server.monitor_port)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError("rcssservermj's monitor port never opened") from None
            await asyncio.sleep(0.05)
    monitor = Monitor(reader, writer)
    await asyncio.wait_for(monitor.first.wait(), timeout_s)
    return monitor


# --- the agents ------------------------------------------------------------------


@dataclass
class Perceived:
    """One perception as it came, with what the agent answered."""

    player: Player
    raw: str
    offset: int | None  # cycle offset from everybody-joined, None before
    sent: str
    said: list[str] = field(default_factory=list)


class Session:
    """Three scripted agents in lockstep with the server's sync mode, and the monitor."""

    def __init__(self, server: Server, monitor: Monitor) -> None:
        self.server, self.monitor = server, monitor
        self.perceived: list[Perceived] = []
        self.start_cycle: int | None = None  # the cycle at which everybody has joined
        self.joined: dict[str, asyncio.Event] = {p.key: asyncio.Event() for p in PLAYERS}
        self.done = asyncio.Event()
        self._monitor_sent: set[str] = set()

    async def run(self, timeout_s: float = 45.0) -> None:
        """Connect the players one by one (sync mode; each join recompiles the model), play to END."""
        tasks: list[asyncio.Task] = []
        try:
            for player in PLAYERS:
                tasks.append(asyncio.create_task(self._agent(player), name=player.key))
                await self._until(self.joined[player.key], tasks, timeout_s)
            await self._until(self.done, tasks, timeout_s)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    @staticmethod
    async def _until(event: asyncio.Event, tasks: list[asyncio.Task], timeout_s: float) -> None:
        """Wait for ``event``; an agent that ends first fails the session with its error."""
        waiter = asyncio.create_task(event.wait())
        done, _ = await asyncio.wait([waiter, *tasks], timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
        if waiter not in done:
            waiter.cancel()
            for task in done:
                raise RuntimeError(f"agent {task.get_name()} ended early") from task.exception()
            raise TimeoutError(f"the session did not get there in {timeout_s} s")

    async def _agent(self, player: Player) -> None:
        reader, writer = await asyncio.open_connection("127.0.0.1", self.server.agent_port)
        agent = AgentId(player.team, player.unum, player.side)
        try:
            write_frame(writer, init_message(T1, player.team, player.unum).encode("ascii"))
            await writer.drain()
            while True:
                data = await read_frame(reader, MAX_FRAME)
                if data is None:
                    return
                raw = data.decode("ascii")
                cycle = parse_mujoco_perception(data, agent).percept.cycle
                self.joined[player.key].set()
                if self.start_cycle is None and all(e.is_set() for e in self.joined.values()):
                    self.start_cycle = cycle + 1
                offset = None if self.start_cycle is None else cycle - self.start_cycle
                if offset is not None and offset >= 0 and player is PLAYERS[0]:
                    await self._direct(offset)
                parts, said, unchecked = self._reply(player, offset)
                message = "".join(parts)
                check_message(message, T1)  # never send an actuator the T1 lacks
                message += unchecked
                self.perceived.append(Perceived(player, raw, offset, message, said))
                write_frame(writer, message.encode("ascii"))
                await writer.drain()
                if offset is not None and offset >= END:
                    self.done.set()
        finally:
            writer.close()

    def _reply(self, player: Player, offset: int | None) -> tuple[list[str], list[str], str]:
        """The commands for a perception, what is said, and a deliberately unchecked say."""
        pan, tilt = head_target(offset if offset is not None else -1)
        parts = [standing_command(T1, pan, tilt)]
        said: list[str] = []
        unchecked = ""
        if offset == BEAM_AT:
            parts.append(beam(*player.beam_pose, player.side))
        if player is SPEAKER and offset is not None:
            for at, payload in SAYS:
                if offset != at:
                    continue
                if len(payload) <= 10:
                    parts.append(say(payload))
                    said.append(parts[-1])
                else:
                    # say() and check_message() refuse it: sent raw to show the server dropping it
                    unchecked = f"(SPK say 100 {base64.b64encode(payload).decode('ascii')})"
                    said.append(unchecked)
        return parts, said, unchecked

    async def _direct(self, offset: int) -> None:
        """The trainer's commands, once each, on the speaker's loop."""
        commands = {
            0: "(ball (pos {} {} {})(vel 0 0 0))".format(*BALL_REST),
            BALL_ROLL_AT: "(ball (pos {} {} {})(vel {} {} {}))".format(*BALL_ROLL[0], *BALL_ROLL[1]),
            KICK_OFF_AT: "(kickOff Left)",
        }
        command = commands.get(offset)
        if command is not None and command not in self._monitor_sent:
            self._monitor_sent.add(command)
            await self.monitor.send(command)


# --- truth helpers ---------------------------------------------------------------


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalized first: the server truncates it to 0.001)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def camera_in_world(truth: dict, joints: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The camera's global position and rotation from the truth torso pose and the neck joints.

    The T1 chain of :mod:`shared.robots` through :func:`shared.geometry.camera_in_body`
    with the torso at the origin (height 0, upright), then the torso's true pose.
    """
    pan = joints[T1.pan_joint]
    tilt = T1.tilt_joint_sign * joints[T1.tilt_joint]
    position, rotation = camera_in_body(T1, pan, tilt, torso_height=0.0)
    r_torso = quat_to_matrix(truth["torso_quat"])
    return np.asarray(truth["torso_xyz"]) + r_torso @ position, r_torso @ rotation


def yaw_of(q: tuple[float, float, float, float]) -> float:
    r = quat_to_matrix(q)
    return math.atan2(r[1, 0], r[0, 0])


_TRUTH_TEXT = re.compile(r"\((?:pos|quat) \(n torso_(?:pos|quat)\) \([pq](?: [^()\s]+)+\)\)")


def strip_truth(raw: str) -> str:
    """The perception without its ground-truth ``pos``/``quat`` expressions."""
    return _TRUTH_TEXT.sub("", raw)


# --- the test --------------------------------------------------------------------


@pytest.fixture(scope="module")
def session_result(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("rcssservermj")
    started = time.monotonic()
    server = start_server(workdir)
    result: dict = {}

    async def main():
        monitor = await connect_monitor(server)
        session = Session(server, monitor)
        await session.run()
        result["session"] = session
        result["running_after"] = server.proc.poll() is None
        result["usage"] = server.usage()
        monitor.writer.close()
        monitor.task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await monitor.task

    try:
        asyncio.run(main())
        result["returncode"] = stop_server(server)
    finally:
        stop_server(server)
    result["wall_s"] = round(time.monotonic() - started, 2)
    result["workdir"] = workdir
    session = result["session"]
    figures = {
        "perceptions": len(session.perceived),
        "monitor_frames": session.monitor.frames,
        "sim_cycles": END + (session.start_cycle or 0),
        **result["usage"],
        "wall_s": result["wall_s"],
    }
    print(json.dumps({"rcssservermj_session": figures}))
    result["figures"] = figures
    if os.environ.get("APOLLO3D_RECORD_MUJOCO") == "1":
        write_fixtures(session)
    return result


def parsed_all(session: Session):
    for p in session.perceived:
        agent = AgentId(p.player.team, p.player.unum, p.player.side)
        yield p, parse_mujoco_perception(p.raw.encode("ascii"), agent)


def test_server_runs_the_whole_session_and_stops_on_sigint(session_result):
    assert session_result["running_after"], "rcssservermj died during the session"
    assert session_result["returncode"] == 0
    assert (session_result["workdir"] / "console.log").exists()  # it logs into its working directory
    assert session_result["session"].start_cycle is not None


def test_every_perception_parses_with_consecutive_cycles_and_the_right_side(session_result):
    session = session_result["session"]
    last: dict[str, int] = {}
    for p, parsed in parsed_all(session):
        percept = parsed.percept
        assert parsed.side == p.player.side
        assert parsed.unknown == []
        assert set(percept.joints_rad) == set(T1.joints)
        assert set(parsed.truth) == {"torso_xyz", "torso_quat"}
        if p.player.key in last:  # one perception per cycle, none skipped, none twice
            assert percept.cycle == last[p.player.key] + 1, (p.player.key, percept.server_time_s)
        last[p.player.key] = percept.cycle
        assert (percept.vision is not None) == (percept.cycle % 2 == 0)
        if percept.vision is not None:
            assert percept.vision.lines == []
    assert set(last) == {p.key for p in PLAYERS}


def test_beams_land_where_aimed_in_both_team_frames(session_result):
    session = session_result["session"]
    checked = set()
    for p, parsed in parsed_all(session):
        if p.offset != 50:
            continue
        x, y, theta = p.player.beam_pose
        if p.player.side == "right":
            x, y, theta = -x, -y, theta + math.pi
        tx, ty, tz = parsed.truth["torso_xyz"]
        assert math.hypot(tx - x, ty - y) < 0.05, (p.player.key, (tx, ty), (x, y))
        yaw = yaw_of(parsed.truth["torso_quat"])
        assert abs(math.remainder(yaw - theta, 2 * math.pi)) < math.radians(2.0), p.player.key
        checked.add(p.player.key)
    assert checked == {p.key for p in PLAYERS}


def test_the_standing_posture_stands(session_result):
    """After the beam has settled, every torso stays at its standing height and upright."""
    for p, parsed in parsed_all(session_result["session"]):
        if p.offset is None or p.offset < 40:
            continue
        z = parsed.truth["torso_xyz"][2]
        up = quat_to_matrix(parsed.truth["torso_quat"])[2, 2]  # cos of the torso's tilt
        assert abs(z - T1.torso_height) < 0.02, (p.player.key, p.offset, z)
        assert up > math.cos(math.radians(5.0)), (p.player.key, p.offset, up)


def test_the_t1_chain_puts_seen_markers_and_the_ball_on_the_field_model(session_result):
    """torso truth + T1 chain + polar -> the marker's position in the field model.

    Errors come from the server's truncation: 0.01 m and 0.01 deg on the
    polar, 0.001 m on the position, and 0.001 on each quaternion component,
    which turns the whole view by up to 0.2 deg: 3.5 mm per metre of
    distance (9.5 cm seen at 36 m). Hence 2 cm near (under 10 m) and a
    bound that grows with the distance. A wrong chain offset or sign gives
    decimetres at any distance.
    """
    session = session_result["session"]
    field = field_by_name("rcssservermj_7v7")
    errors, ball_errors = [], []
    for p, parsed in parsed_all(session):
        vision = parsed.percept.vision
        if vision is None or p.offset is None or p.offset < 40:
            continue
        position, rotation = camera_in_world(parsed.truth, parsed.percept.joints_rad)
        for lm in vision.landmarks:
            seen = position + rotation @ polar_to_xyz(lm.polar)
            ref = field.landmark(lm.name)
            error = float(np.linalg.norm(seen - (ref.x, ref.y, ref.z)))
            assert error < 0.02 + 0.0035 * lm.polar[0], (p.player.key, p.offset, lm, error)
            errors.append((lm.polar[0], error))
        # the kick-off teleports the ball to the centre, which the monitor
        # shows one cycle before the perceptions do: compare before it
        ball = session.monitor.ball.get(parsed.percept.cycle) if p.offset < KICK_OFF_AT else None
        if vision.ball is not None and ball is not None:
            seen = position + rotation @ polar_to_xyz(vision.ball)
            ball_errors.append(float(np.linalg.norm(seen - ball)))
    near = [e for d, e in errors if d < 10.0]
    assert len(errors) > 500 and len(near) > 50
    assert max(near) < 0.02
    assert len(ball_errors) > 20 and max(ball_errors) < 0.03
    session_result["figures"]["marker_error_m"] = {
        "markers": len(errors),
        "near_max": round(max(near), 4),
        "near_median": round(float(np.median(near)), 4),
        "all_max": round(max(e for _, e in errors), 4),
        "all_max_per_m": round(max(e / d for d, e in errors), 5),
        "ball_max": round(max(ball_errors), 4),
    }
    print(json.dumps({"rcssservermj_projection": session_result["figures"]["marker_error_m"]}))


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def test_the_t1_chain_is_right_to_a_centimetre_once_the_truncated_rotation_is_refitted(session_result):
    """The chain's offsets, not just its signs: a rotation cannot absorb an offset.

    The truth quaternion's truncation turns the view by up to ~0.2 deg, which
    dominates the errors of far markers. Per vision frame with >= 5 markers,
    the small rotation that best explains the errors is fitted (least
    squares, linearized); it must stay within that truncation, and what is
    left must be the polar truncation (distances centred by +0.005 m) and
    the position's 1 mm: under 1.5 cm at every distance. An offset error of
    a centimetre in the chain, or a wrong pan/tilt sign, fails this.
    """
    field = field_by_name("rcssservermj_7v7")
    residuals, rotations = [], []
    for p, parsed in parsed_all(session_result["session"]):
        vision = parsed.percept.vision
        if vision is None or p.offset is None or p.offset < 40 or len(vision.landmarks) < 5:
            continue
        position, rotation = camera_in_world(parsed.truth, parsed.percept.joints_rad)
        polar = np.array([lm.polar for lm in vision.landmarks]) + (0.005, 0.0, 0.0)
        rays = polar_to_xyz(polar) @ rotation.T
        refs = np.array([[field.landmark(lm.name).x, field.landmark(lm.name).y,
                          field.landmark(lm.name).z] for lm in vision.landmarks])
        errors = position + rays - refs
        # (R_small rays) ~ rays + dtheta x rays = rays - skew(rays) dtheta
        a = np.vstack([-_skew(r) for r in rays])
        dtheta, *_ = np.linalg.lstsq(a, -errors.ravel(), rcond=None)
        residuals.append(np.linalg.norm((a @ dtheta + errors.ravel()).reshape(-1, 3), axis=1).max())
        rotations.append(math.degrees(np.linalg.norm(dtheta)))
    assert len(residuals) > 100
    assert max(rotations) < 0.25
    assert max(residuals) < 0.015
    print(json.dumps({"rcssservermj_refit": {
        "frames": len(residuals), "residual_max_m": round(max(residuals), 4),
        "residual_median_m": round(float(np.median(residuals)), 4),
        "rotation_max_deg": round(max(rotations), 3)}}))


def test_seen_robots_parts_are_where_the_t1_model_has_them(session_result):
    """Another robot's feet, seen and brought to its torso frame with both truths, match T1.seen_parts."""
    session = session_result["session"]
    by_cycle = {}
    for p, parsed in parsed_all(session):
        by_cycle[(p.player.team, p.player.unum, parsed.percept.cycle)] = parsed
    offsets = dict(T1.seen_parts)
    checked = 0
    for p, parsed in parsed_all(session):
        vision = parsed.percept.vision
        if vision is None or p.offset is None or p.offset < 40:
            continue
        position, rotation = camera_in_world(parsed.truth, parsed.percept.joints_rad)
        for seen in vision.players:
            # The other robot's perception of the same cycle; under load the server's truncated clock
            # can put it one cycle off (it stands still, so a neighbour cycle's truth is as good).
            c = parsed.percept.cycle
            match = next((by_cycle[k] for k in ((seen.team, seen.unum, c), (seen.team, seen.unum, c - 1),
                                                (seen.team, seen.unum, c + 1)) if k in by_cycle), None)
            if match is None:
                continue
            other = match.truth
            r_other = quat_to_matrix(other["torso_quat"])
            for part, polar in seen.parts.items():
                if part not in offsets:
                    continue
                world = position + rotation @ polar_to_xyz(polar)
                local = r_other.T @ (world - np.asarray(other["torso_xyz"]))
                assert np.linalg.norm(local - offsets[part]) < 0.05, (p.player.key, seen, part, local)
                checked += 1
    assert checked > 50


def test_says_are_heard_by_the_others_in_the_next_cycle(session_result):
    session = session_result["session"]
    said_at = {p.offset: payload for p in session.perceived if p.player is SPEAKER
               for at, payload in SAYS if p.offset == at}
    assert set(said_at) == {at for at, _ in SAYS}
    heard: dict[tuple[str, int], list] = {}
    truth: dict[tuple[str, int], dict] = {}
    for p, parsed in parsed_all(session):
        if p.offset is not None:
            heard[(p.player.key, p.offset)] = parsed.percept.heard
            truth[(p.player.key, p.offset)] = (parsed.truth, parsed.percept.joints_rad)
    for at, payload in SAYS:
        for listener in PLAYERS:
            # a reply to perception k acts in the step after k+1: heard in perception k+2
            got = [heard_payload(h) for h in heard[(listener.key, at + 2)]]
            others = [heard_payload(h) for off in (at + 1, at + 3) for h in heard[(listener.key, off)]]
            expected = listener is not SPEAKER and len(payload) <= 10
            assert (payload in got) == expected, (listener.key, at, payload, got)
            assert payload not in others
    # the direction is the speaker's bearing in the listener's head (microphone) frame
    for listener in PLAYERS[1:]:
        at = SAYS[0][0] + 2
        (h,) = heard[(listener.key, at)]
        (lt, joints), (st, _) = truth[(listener.key, at)], truth[(SPEAKER.key, at)]
        dx, dy = np.subtract(st["torso_xyz"][:2], lt["torso_xyz"][:2])
        expected = math.degrees(math.atan2(dy, dx) - yaw_of(lt["torso_quat"]) - joints[T1.pan_joint])
        assert abs(math.remainder(h.direction_deg - expected, 360.0)) < 3.0, (listener.key, h, expected)
        assert h.team == "" and not h.is_self


def test_kick_off_starts_the_game_clock(session_result):
    modes = {}
    for p, parsed in parsed_all(session_result["session"]):
        if p.offset is not None and p.offset >= KICK_OFF_AT + 2:
            modes[parsed.percept.play_mode] = parsed.percept.game_time_s
    assert "KickOff_Left" in modes
    assert max(modes.values()) > 0.0


def test_ground_truth_never_reaches_the_percept(session_result):
    for p, parsed in parsed_all(session_result["session"]):
        encoded = parsed.percept.encode()
        assert b"torso_xyz" not in encoded and b"torso_quat" not in encoded
        assert parsed.percept == parse_mujoco_perception(
            strip_truth(p.raw).encode("ascii"), parsed.percept.agent
        ).percept


# --- the fixtures ------------------------------------------------------------------


def write_fixtures(session: Session) -> None:
    """Write the recorded blocks as JSON lines, one file per set (see tests/fixtures/mujoco/README.md)."""
    RECORD_DIR.mkdir(parents=True, exist_ok=True)
    by_set: dict[str, list[dict]] = {}
    index: dict[tuple[str, str], int] = {}
    for p, parsed in parsed_all(session):
        if p.offset is None:
            continue
        name = block_of(p.offset, p.player.key)
        if name is None:
            continue
        t = parsed.percept.server_time_s
        truth = {
            "torso_xyz": list(parsed.truth["torso_xyz"]),
            "torso_quat": list(parsed.truth["torso_quat"]),
            "source": "server",
        }
        ball = session.monitor.ball.get(parsed.percept.cycle)
        if ball is not None:
            truth["ball_xyz"] = [round(v, 4) for v in ball]
        i = index.setdefault((name, p.player.key), 0)
        index[(name, p.player.key)] = i + 1
        pan, tilt = head_target(p.offset)
        record = {
            "set": name,
            "block": p.player.key,
            "agent": {"team": p.player.team, "unum": p.player.unum, "side": p.player.side},
            "cycle_index": i,
            "cycle_offset": p.offset,
            "sim_time": t,
            "has_see": parsed.percept.vision is not None,
            "raw": strip_truth(p.raw),
            "truth": truth,
            "setup": {
                "beam_team_frame": [p.player.beam_pose[0], p.player.beam_pose[1],
                                    round(math.degrees(p.player.beam_pose[2]), 3)],
                "head_command_rad": [round(pan, 6), round(tilt, 6)],
            },
            "said": p.said,
        }
        by_set.setdefault(name, []).append(record)
    for name, records in by_set.items():
        with open(RECORD_DIR / f"{name}.jsonl", "w") as f:
            for record in records:
                f.write(json.dumps(record, separators=(",", ":")) + "\n")
