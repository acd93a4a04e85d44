"""The embedded soccer server: SimSpark's agent and monitor protocols over TCP.

An agent cannot tell it from rcssserver3d on the wire: 4-byte length-prefixed
S-expressions on the agent port (3100) and the monitor/trainer port (3200);
``(scene ...)``, ``(init (unum n)(teamname T))``, ``(beam x y rot)``,
``(syn)``; perceptions with ``time``, ``GS``, ``GYR``, ``ACC``, ``HJ`` every
cycle and ``See`` every third (the text is built by
:mod:`services.simulator.perception`, which the in-process benchmarks share).
The world behind it is kinematic
(:mod:`services.simulator.world`), so this server adds a small, documented
effector extension for it:

================================  ==============================================
``(walk <vx> <vy> <omega>)``      walk command, body frame: m/s forward, m/s to
                                  the left, deg/s counter-clockwise; held until
                                  the next one.
``(kick <speed> <dir>)``          kick the ball (m/s, deg from the body heading)
                                  when it is in reach in front.
``(head <pan> <tilt>)``           neck targets, degrees (pan + left, tilt + up).
``(getup)``                       start the get-up motion when fallen.
``(he1 <deg/s>)``, ``(he2 ...)``  SimSpark's neck hinge velocities, honoured.
other joint effectors             accepted and ignored, so a SimSpark agent
                                  does not break.
================================  ==============================================

Its perceptions add ``(ODO (p <x> <y> <theta_deg>))``: the walk engine's
integrated commanded motion (without the world's slip), which is what a real
walk engine knows of its own motion.

Time: ``mode = "realtime"`` paces cycles at 50 Hz; ``"fast"`` advances as soon
as every agent has answered. Both wait for every agent's ``(syn)`` (as
SimSpark's sync mode does), so a fast game is the same game as a real-time
one, only sooner; a cycle whose answers came after its 20 ms budget in
real-time mode is counted in ``late_cycles``. Cycles run only once
``start_agents`` agents have joined (or ``start_timeout_s`` passed), so that a
seeded game does not depend on how fast processes start.

The server does not carry say/hear: the channel emulator does that over Zenoh.
A ``say`` is accepted and counted.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from shared import keys
from shared.field import FieldModel, field_by_name
from shared.framing import FrameError, read_frame, write_frame
from shared.robots import NAO
from shared.schemas import GameClock
from shared.service import Service
from shared.sexpr import SExprError, parse

from services.simulator.perception import GameStateInfo, perception_text
from services.simulator.perception import two_decimals as _f
from services.simulator.referee import Referee, RefereeParams
from services.simulator.vision import VisionParams, VisionSensor
from services.simulator.world import World, WorldParams

CYCLE_S = 0.02
SIDES = ("left", "right")
#: SimSpark allows at most this many robots of one heterogeneous type per team.
MAX_PER_TYPE = 7


@dataclass
class SimulatorSettings:
    """Settings of the embedded server (``[simulator]`` in the deploy TOML)."""

    host: str = "127.0.0.1"
    agent_port: int = 3100
    monitor_port: int = 3200
    #: "realtime" (50 Hz) or "fast" (as fast as every agent answers)
    mode: str = "realtime"
    seed: int = 0
    field: str = "simspark"
    #: cycles start once this many agents joined (0: at once)
    start_agents: int = 0
    start_timeout_s: float = 60.0
    #: kick off by itself this long (sim seconds) into every BeforeKickOff, first and second half (<0: never)
    auto_kickoff_s: float = 1.0
    #: longest wait for an agent's (syn) before the cycle goes on without it (wall s)
    syn_timeout_s: float = 2.0
    half_time_s: float = 300.0
    #: stop the server after this much simulated time (0: run until stopped)
    stop_after_s: float = 0.0
    max_frame_bytes: int = 65536
    #: the robots' torsos sway, lean and jolt as a real walk's do, and no odometry is sent, as on
    #: the real servers (services.simulator.world.WorldParams.real_walk); off: an upright torso and ODO
    real_walk: bool = False
    #: stand in for this robot's measured motion (shared.motion_profile, e.g. "T1"): its top speeds,
    #: accelerations, turn rate, get-up time and kick; empty: the world's own defaults
    motion_profile: str = ""
    #: SimSpark's setSenseMyPos/Orien/BallPos: ground truth inside perceptions
    sense_truth: bool = False
    publish_truth: bool = True
    vision_noise: bool = True
    #: reserve a side for a team name (the first team to join takes the free side otherwise)
    team_left: str = ""
    team_right: str = ""

    def __post_init__(self) -> None:
        if self.mode not in ("realtime", "fast"):
            raise ValueError(f"simulator.mode must be 'realtime' or 'fast', not {self.mode!r}")
        for name in ("agent_port", "monitor_port"):
            port = getattr(self, name)
            if not 0 <= port <= 65535:
                raise ValueError(f"simulator.{name} must be a TCP port, not {port}")


@dataclass(eq=False)
class AgentConnection:
    """One connected agent: its socket, identity and the effectors of the current cycle."""

    reader: asyncio.StreamReader
    writer: asyncio.StreamWriter
    peer: str
    side: str | None = None
    unum: int = 0
    team: str = ""
    robot_type: int = 0
    scene: bool = False
    #: the cycle whose perception the agent must still answer with (syn)
    awaiting_syn: bool = False
    syn_event: asyncio.Event = field(default_factory=asyncio.Event)
    pending: list[list] = field(default_factory=list)
    first_gs_sent: bool = False
    head_velocity: tuple[float, float] = (0.0, 0.0)

    @property
    def joined(self) -> bool:
        return self.side is not None


class SimulatorService(Service):
    """The embedded server as a game-level service (publishes clock and truth on Zenoh)."""

    name = "simulator"

    def __init__(self, settings: SimulatorSettings) -> None:
        super().__init__()
        self.settings = settings
        self.field: FieldModel = field_by_name(settings.field)
        seeds = np.random.SeedSequence(settings.seed).spawn(2)
        overrides = {}
        if settings.motion_profile:
            from shared.motion_profile import load_profile, world_overrides

            profile = load_profile(settings.motion_profile)
            if profile is None:
                raise ValueError(
                    f"simulator.motion_profile {settings.motion_profile!r} has no measured profile "
                    "(shared/profiles/); measure one with apollo3d bench walk --write-profile, or leave it empty"
                )
            overrides = world_overrides(profile)
        world_params = WorldParams.real_walk(**overrides) if settings.real_walk else WorldParams(**overrides)
        self.world = World(self.field, world_params, np.random.default_rng(seeds[0]))
        self.vision = VisionSensor(
            self.field, VisionParams(noise=settings.vision_noise), np.random.default_rng(seeds[1])
        )
        # Every BeforeKickOff (the first half's, the second half's) ends after auto_kickoff_s:
        # nobody else referees the embedded server.
        auto = settings.auto_kickoff_s if settings.auto_kickoff_s >= 0 else None
        self.referee = Referee(
            self.field, self.world, RefereeParams(half_time_s=settings.half_time_s, auto_kick_off_s=auto)
        )
        self.team_names: dict[str, str] = {}
        self.agents: dict[tuple[str, int], AgentConnection] = {}
        self.connections: set[AgentConnection] = set()
        self.cycle = 0
        self.late_cycles = 0
        self.started = asyncio.Event()
        self.bound_ports: dict[str, int] = {}
        self._stop = asyncio.Event()
        self._monitors: set[asyncio.StreamWriter] = set()

    # --- life cycle ---------------------------------------------------------------
    async def main(self) -> None:
        s = self.settings
        agent_server = await asyncio.start_server(self._serve_agent, s.host, s.agent_port)
        monitor_server = await asyncio.start_server(self._serve_monitor, s.host, s.monitor_port)
        self.bound_ports = {
            "agent": agent_server.sockets[0].getsockname()[1],
            "monitor": monitor_server.sockets[0].getsockname()[1],
        }
        self.log.info("listening", extra={"fields": {"ports": self.bound_ports, "mode": s.mode}})
        self.clock_pub = self.publisher(keys.CLOCK)
        self.truth_pub = self.publisher(keys.TRUTH) if s.publish_truth else None
        try:
            async with agent_server, monitor_server:
                await self._run_cycles()
        finally:
            for conn in list(self.connections):
                conn.writer.close()
            for w in list(self._monitors):
                w.close()

    async def _run_cycles(self) -> None:
        s = self.settings
        # Wait for the expected agents so a seeded game does not depend on start-up timing.
        if s.start_agents > 0:
            deadline = time.monotonic() + s.start_timeout_s
            while self._joined_count() < s.start_agents and time.monotonic() < deadline:
                if self._stop.is_set():
                    return
                await asyncio.sleep(0.01)
        self.started.set()
        period = CYCLE_S
        next_tick = time.monotonic()
        stop_cycle = round(s.stop_after_s / CYCLE_S) if s.stop_after_s > 0 else None
        while not self._stop.is_set():
            self._send_perceptions()
            late = await self._wait_for_answers(next_tick + period if s.mode == "realtime" else None)
            if late:
                self.late_cycles += 1
                self.count("late_cycles")
            self._apply_effectors()
            events = self.world.step(CYCLE_S)
            self.referee.step(CYCLE_S, events)
            self.cycle += 1
            self._publish_game_state()
            if stop_cycle is not None and self.cycle >= stop_cycle:
                break
            if s.mode == "realtime":
                next_tick += period
                delay = next_tick - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                elif delay < -period:
                    # Far behind (a stall): re-anchor instead of running a burst of cycles.
                    next_tick = time.monotonic()
            else:
                await asyncio.sleep(0)

    async def _wait_for_answers(self, deadline: float | None) -> bool:
        """Wait until every joined agent sent (syn); True when that took past ``deadline``."""
        waiting = [c for c in self.connections if c.joined and c.awaiting_syn]
        if not waiting:
            return False
        late = False
        timeout_at = time.monotonic() + self.settings.syn_timeout_s
        for conn in waiting:
            remaining = timeout_at - time.monotonic()
            if not conn.syn_event.is_set():
                if deadline is not None and time.monotonic() > deadline:
                    late = True
                try:
                    await asyncio.wait_for(conn.syn_event.wait(), max(remaining, 0.0))
                except TimeoutError:
                    self.count("syn_timeouts")
                    self.errors.warning("syn_timeout", "agent did not answer in time", agent=f"{conn.team}/{conn.unum}")
        if deadline is not None and time.monotonic() > deadline:
            late = True
        return late

    def _joined_count(self) -> int:
        return sum(1 for c in self.connections if c.joined)

    # --- agents -----------------------------------------------------------------------
    async def _serve_agent(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = str(writer.get_extra_info("peername"))
        conn = AgentConnection(reader, writer, peer)
        self.connections.add(conn)
        self.count("agent_connections")
        try:
            while True:
                try:
                    data = await read_frame(reader, self.settings.max_frame_bytes)
                except FrameError as exc:
                    self.count("bad_frames")
                    self.errors.warning("bad_frame", "closing agent connection", peer=peer, error=str(exc))
                    break
                if data is None:
                    break
                self._on_agent_message(conn, data)
        except (ConnectionError, OSError):
            pass
        finally:
            self._drop_agent(conn)
            with contextlib.suppress(Exception):
                writer.close()

    def _drop_agent(self, conn: AgentConnection) -> None:
        self.connections.discard(conn)
        conn.syn_event.set()
        if conn.joined and self.agents.get((conn.side, conn.unum)) is conn:
            del self.agents[(conn.side, conn.unum)]
            self.world.remove_agent(conn.side, conn.unum)
            self.log.info("agent left", extra={"fields": {"team": conn.team, "unum": conn.unum}})

    def _on_agent_message(self, conn: AgentConnection, data: bytes) -> None:
        try:
            exprs = parse(data)
        except SExprError as exc:
            self.count("bad_messages")
            self.errors.warning("bad_message", "unparsable agent message", peer=conn.peer, error=str(exc))
            return
        for expr in exprs:
            if not expr or not isinstance(expr[0], str):
                self.count("bad_messages")
                continue
            head = expr[0]
            try:
                if head == "syn":
                    conn.awaiting_syn = False
                    conn.syn_event.set()
                elif head == "scene":
                    self._on_scene(conn, expr)
                elif head == "init":
                    self._on_init(conn, expr)
                else:
                    conn.pending.append(expr)
            except (ValueError, IndexError, TypeError) as exc:
                self.count("bad_effectors")
                self.errors.warning("bad_effector", "bad effector", peer=conn.peer, effector=head, error=str(exc))

    def _on_scene(self, conn: AgentConnection, expr: list) -> None:
        robot_type = int(expr[2]) if len(expr) > 2 else 0
        if not 0 <= robot_type <= 4:
            raise ValueError(f"robot type {robot_type} is not 0..4")
        conn.robot_type = robot_type
        conn.scene = True
        # SimSpark answers a scene with a perception right away.
        self._send(conn, f"(time (now {_f(self.cycle * CYCLE_S)}))(GS (t {_f(self.referee.game_time_s)}) (pm {self.referee.play_mode}))")

    def _on_init(self, conn: AgentConnection, expr: list) -> None:
        fields = {item[0]: item[1] for item in expr[1:] if isinstance(item, list) and len(item) >= 2}
        team = fields.get("teamname", "")
        unum = int(fields.get("unum", 0))
        if not conn.scene:
            raise ValueError("init before scene")
        if not team:
            raise ValueError("init without teamname")
        side = next((s for s, name in self.team_names.items() if name == team), None)
        reserved = {"left": self.settings.team_left, "right": self.settings.team_right}
        if side is None and team in reserved.values():
            side = "left" if reserved["left"] == team else "right"
            self.team_names[side] = team
        if side is None:
            free = [s for s in SIDES if s not in self.team_names and not reserved[s]]
            if not free:
                self.count("refused_agents")
                self.errors.warning("refused", "a third team tried to join", team=team)
                conn.writer.close()
                return
            side = free[0]
            self.team_names[side] = team
        taken = {u for (s, u) in self.agents if s == side}
        if unum == 0:
            unum = next(u for u in range(1, 100) if u not in taken)
        if unum in taken or not 1 <= unum <= self.field.players_per_team:
            self.count("refused_agents")
            self.errors.warning("refused", "player number taken or out of range", team=team, unum=unum)
            conn.writer.close()
            return
        same_type = sum(1 for (s, _), c in self.agents.items() if s == side and c.robot_type == conn.robot_type)
        if same_type >= MAX_PER_TYPE:
            self.count("refused_agents")
            self.errors.warning("refused", "more than 7 robots of one type", team=team, type=conn.robot_type)
            conn.writer.close()
            return
        conn.side, conn.unum, conn.team = side, unum, team
        self.agents[(side, unum)] = conn
        self.world.add_agent(side, unum, conn.robot_type)
        self.log.info("agent joined", extra={"fields": {"team": team, "side": side, "unum": unum, "type": conn.robot_type}})

    def _apply_effectors(self) -> None:
        # A fixed order (side, unum), so the game does not depend on who answered first.
        for key in sorted(self.agents):
            conn = self.agents[key]
            pending, conn.pending = conn.pending, []
            for expr in pending:
                try:
                    self._apply_effector(conn, expr)
                except (ValueError, IndexError, TypeError) as exc:
                    self.count("bad_effectors")
                    self.errors.warning(
                        "bad_effector", "bad effector", agent=f"{conn.team}/{conn.unum}", effector=str(expr)[:80], error=str(exc)
                    )
            if conn.head_velocity != (0.0, 0.0):
                agent = self.world.agents[key]
                self.world.command_head(
                    conn.side,
                    conn.unum,
                    agent.head_pan + conn.head_velocity[0] * CYCLE_S,
                    agent.head_tilt + conn.head_velocity[1] * CYCLE_S,
                )

    def _apply_effector(self, conn: AgentConnection, expr: list) -> None:
        head = expr[0]
        side, unum = conn.side, conn.unum
        if head == "walk":
            vx, vy, omega = (float(v) for v in expr[1:4])
            _check_finite(vx, vy, omega)
            self.world.command_walk(side, unum, vx, vy, math.radians(omega))
        elif head == "kick":
            speed, direction = float(expr[1]), float(expr[2])
            _check_finite(speed, direction)
            if self.world.command_kick(side, unum, speed, math.radians(direction)):
                self.count("kicks")
        elif head == "head":
            pan, tilt = float(expr[1]), float(expr[2])
            _check_finite(pan, tilt)
            conn.head_velocity = (0.0, 0.0)
            self.world.command_head(side, unum, math.radians(pan), math.radians(tilt))
        elif head == "getup":
            self.world.command_get_up(side, unum)
        elif head == "beam":
            x, y, rot = float(expr[1]), float(expr[2]), float(expr[3])
            _check_finite(x, y, rot)
            if self.referee.beam_allowed():
                self.world.beam(side, unum, x, y, math.radians(rot))
            else:
                self.count("beams_refused")
        elif head in ("he1", "he2"):
            rate = math.radians(float(expr[1]))
            _check_finite(rate)
            pan_rate, tilt_rate = conn.head_velocity
            conn.head_velocity = (rate, tilt_rate) if head == "he1" else (pan_rate, rate)
        elif head == "say":
            self.count("says_ignored")
        else:
            # Other joint effectors of a SimSpark agent: accepted, the kinematic world has no joints.
            self.count("effectors_ignored")

    # --- perceptions ---------------------------------------------------------------------
    def _send(self, conn: AgentConnection, text: str) -> None:
        try:
            write_frame(conn.writer, text.encode("ascii"))
        except (ConnectionError, RuntimeError):
            pass

    def _send_perceptions(self) -> None:
        ref = self.referee
        game = GameStateInfo(ref.play_mode, ref.game_time_s, ref.score["left"], ref.score["right"])
        for key in sorted(self.agents):
            conn = self.agents[key]
            text = perception_text(
                self.world, self.vision, key[0], key[1], self.cycle, game, self.team_names,
                announce_identity=not conn.first_gs_sent, cycle_s=CYCLE_S,
            )
            conn.first_gs_sent = True
            if self.settings.sense_truth:
                text += self._truth_expressions(key)
            conn.awaiting_syn = True
            conn.syn_event.clear()
            self._send(conn, text)

    def _truth_expressions(self, key: tuple[str, int]) -> str:
        """SimSpark's setSenseMyPos/Orien/BallPos output: head position and heading, team frame."""
        agent = self.world.agents[key]
        sign = 1.0 if key[0] == "left" else -1.0
        heading = math.degrees(agent.theta + agent.head_pan) + (0.0 if sign > 0 else 180.0)
        heading = (heading + 180.0) % 360.0 - 180.0
        b = self.world.ball
        return (
            f"(mypos {_f(sign * agent.x)} {_f(sign * agent.y)} {_f(NAO.camera_height)})"
            f"(myorien {_f(heading)})(ballpos {_f(sign * b.x)} {_f(sign * b.y)} {_f(b.z)})"
        )

    def _publish_game_state(self) -> None:
        ref = self.referee
        sim_t = self.cycle * CYCLE_S
        connected = {s: sum(1 for (side, _) in self.agents if side == s) for s in SIDES}
        self.clock_pub.put(
            GameClock(
                cycle=self.cycle,
                sim_time_s=sim_t,
                game_time_s=ref.game_time_s,
                play_mode=ref.play_mode,
                score_left=ref.score["left"],
                score_right=ref.score["right"],
                team_left=self.team_names.get("left", ""),
                team_right=self.team_names.get("right", ""),
                late_cycles=self.late_cycles,
                connected_left=connected["left"],
                connected_right=connected["right"],
            )
        )
        self.gauges["cycle"] = float(self.cycle)
        if self.truth_pub is None:
            return
        self.truth_pub.put(self.world.ground_truth(self.cycle, sim_t, ref.game_time_s, ref.play_mode,
                                                   self.team_names))

    # --- monitor / trainer -----------------------------------------------------------------
    async def _serve_monitor(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._monitors.add(writer)
        peer = str(writer.get_extra_info("peername"))
        try:
            while True:
                try:
                    data = await read_frame(reader, self.settings.max_frame_bytes)
                except FrameError as exc:
                    self.count("bad_frames")
                    self.errors.warning("bad_frame", "closing monitor connection", peer=peer, error=str(exc))
                    break
                if data is None:
                    break
                try:
                    exprs = parse(data)
                except SExprError as exc:
                    self.count("bad_trainer_commands")
                    self.errors.warning("bad_trainer", "unparsable trainer command", error=str(exc))
                    continue
                for expr in exprs:
                    try:
                        self._on_trainer_command(expr)
                        self.count("trainer_commands")
                    except (ValueError, IndexError, TypeError, KeyError) as exc:
                        self.count("bad_trainer_commands")
                        self.errors.warning("bad_trainer", "bad trainer command", command=str(expr)[:80], error=str(exc))
        except (ConnectionError, OSError):
            pass
        finally:
            self._monitors.discard(writer)
            with contextlib.suppress(Exception):
                writer.close()

    def _on_trainer_command(self, expr: list) -> None:
        head = expr[0]
        if head == "ball":
            sub = {item[0]: [float(v) for v in item[1:]] for item in expr[1:]}
            pos = sub.get("pos", [self.world.ball.x, self.world.ball.y, self.world.ball.z])
            vel = sub.get("vel", [0.0, 0.0, 0.0])
            _check_finite(*pos, *vel)
            self.world.set_ball(pos[0], pos[1], pos[2], vel[0], vel[1], vel[2])
        elif head == "agent":
            sub = {item[0]: item[1:] for item in expr[1:]}
            unum = int(sub["unum"][0])
            team = sub["team"][0]
            side = _side_of(team, self.team_names)
            if (side, unum) not in self.world.agents:
                raise ValueError(f"no agent {team} {unum}")
            agent = self.world.agents[(side, unum)]
            if "move" in sub:
                x, y = float(sub["move"][0]), float(sub["move"][1])
                # SimSpark's move angle is the global heading minus 90 degrees.
                theta = math.radians(float(sub["move"][3]) + 90.0) if len(sub["move"]) > 3 else agent.theta
                _check_finite(x, y, theta)
                self.world.move_agent(side, unum, x, y, theta)
            elif "pos" in sub:
                x, y = float(sub["pos"][0]), float(sub["pos"][1])
                _check_finite(x, y)
                self.world.move_agent(side, unum, x, y, agent.theta)
        elif head == "playMode":
            self.referee.set_play_mode(expr[1])
        elif head == "kickOff":
            self.referee.kick_off(_side_of(expr[1], self.team_names) if len(expr) > 1 else None)
        elif head == "dropBall":
            self.referee.drop_ball()
        elif head == "killsim":
            self.log.info("killsim received")
            self._stop.set()
        elif head == "reqfullstate":
            pass
        else:
            raise ValueError(f"unknown trainer command {head!r}")

    def stop(self) -> None:
        self._stop.set()


def _side_of(team: str, team_names: dict[str, str]) -> str:
    low = team.lower()
    if low in SIDES:
        return low
    for side, name in team_names.items():
        if name == team:
            return side
    raise ValueError(f"unknown team {team!r}")


def _check_finite(*values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"non-finite value {v}")
