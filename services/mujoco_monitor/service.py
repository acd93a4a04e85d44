"""The rcssservermj monitor link: ground truth for the evaluation, trainer commands, kick-off.

One per game, next to an rcssservermj (``apollo3d service mujoco_monitor``).
It keeps a monitor connection and reads *every* update (a monitor that stops
reading stalls the whole server), and:

* publishes the game's :class:`~shared.schemas.GroundTruth` on
  ``apollo3d/game/truth`` once per cycle: the ball from the monitor stream
  (:mod:`services.mujoco_monitor.rsmp`), the players from the truth each
  agent's agent_io routes from its perceptions
  (:func:`shared.keys.agent_truth`). A cycle is published once a report of
  a cycle ``flush_delay_cycles`` later has arrived, so every agent's report
  of it is in (sync mode answers in lockstep);
* forwards :class:`~shared.schemas.TrainerCommand` s from
  ``apollo3d/game/trainer`` to the server (``(ball (pos x y z)(vel ...))``,
  ``(kickOff Left)``, ``(dropBall)``, ``(agent ...)``);
* optionally kicks off (``kick_off_after_s`` simulated seconds after both
  teams are in; then drops the ball, as robots without a walk engine cannot
  take a kick-off and the server would wait 15 s for it) and rolls the ball to a random spot every ``roll_ball_every_s``
  in PlayOn (seeded), so that a game of standing robots still has a moving
  ball to track.

Its liveliness token is declared only after the first monitor update: the
deploy waits for it before it lets agents connect, because rcsssmj 0.2.1
crashes when an agent joins before the first simulation step.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
from dataclasses import dataclass

from shared import keys
from shared.framing import FrameError, read_frame, write_frame
from shared.schemas import AgentTruth, AgentTruthReport, GroundTruth, TrainerCommand
from shared.service import Service

from services.mujoco_monitor.rsmp import RSMPError, parse_update

__all__ = ["MujocoMonitorSettings", "MujocoMonitorService"]

CYCLE_S = 0.02
BALL_RADIUS_M = 0.11
_NAN3 = (math.nan, math.nan, math.nan)


@dataclass
class MujocoMonitorSettings:
    """Where the server's monitor port is, and what to do on it."""

    #: the monitor port, HOST:PORT
    monitor: str = "127.0.0.1:60001"
    #: publish a cycle's truth once a report this many cycles newer has arrived
    flush_delay_cycles: int = 3
    #: kick off (left) this long after both teams are in (simulated s); 0: leave it to the server
    kick_off_after_s: float = 0.0
    #: after our kick-off, drop the ball (PlayOn) this long later (s; 0: wait for the server's timeout)
    drop_ball_after_kick_off_s: float = 0.5
    #: in PlayOn, put the ball at a random spot with a random velocity this often (s); 0: never
    roll_ball_every_s: float = 0.0
    #: the half extents of the area the ball is rolled in (m), around the centre
    roll_area_m: tuple[float, float] = (6.0, 4.0)
    roll_speed_mps: float = 1.5
    seed: int = 0
    max_frame_bytes: int = 1 << 25
    reconnect_s: float = 0.5

    def __post_init__(self) -> None:
        host, _, port = self.monitor.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"monitor must be HOST:PORT, not {self.monitor!r}")
        if self.flush_delay_cycles < 1:
            raise ValueError(f"flush_delay_cycles must be >= 1, not {self.flush_delay_cycles}")
        for name in ("kick_off_after_s", "roll_ball_every_s", "roll_speed_mps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, not {getattr(self, name)}")


class MujocoMonitorService(Service):
    name = "mujoco_monitor"
    alive_at_start = False

    def __init__(self, settings: MujocoMonitorSettings) -> None:
        super().__init__()
        self.settings = settings
        host, _, port = settings.monitor.rpartition(":")
        self._host, self._port = host, int(port)
        self._rng = random.Random(settings.seed)
        #: ball position by cycle of its monitor update; the latest is held between updates
        self._ball = _NAN3
        self._ball_time: float | None = None
        self._ball_velocity: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._ball_by_cycle: dict[int, tuple[tuple[float, ...], tuple[float, ...]]] = {}
        self._agents: dict[int, dict[tuple[str, int], AgentTruth]] = {}
        self._sim_time: dict[int, float] = {}
        self._newest_cycle = -1
        self._play_modes: tuple[str, ...] = ()
        self._play_mode = ""
        self._game_time = 0.0
        self._teams_in_at: float | None = None
        self._kicked_off = False
        self._kicked_off_at: float | None = None
        self._next_roll: float | None = None
        self._writer: asyncio.StreamWriter | None = None

    async def main(self) -> None:
        self.truth_pub = self.publisher(keys.TRUTH)
        self.subscribe(keys.AGENT_TRUTH_ALL, AgentTruthReport, self._on_agent_truth)
        commands = self.subscribe(keys.TRAINER, TrainerCommand)
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._forward(commands))
            await self._monitor_loop()

    # --- the monitor connection -----------------------------------------------------------
    async def _monitor_loop(self) -> None:
        s = self.settings
        while True:
            try:
                reader, writer = await asyncio.open_connection(self._host, self._port)
            except OSError as exc:
                self.count("connect_failures")
                self.errors.warning("connect", "cannot reach the monitor port", monitor=s.monitor, error=str(exc))
                await asyncio.sleep(s.reconnect_s)
                continue
            self._writer = writer
            self.count("connections")
            try:
                await self._read(reader)
            except (ConnectionError, OSError) as exc:
                self.errors.warning("connection", "monitor connection lost", error=str(exc))
            finally:
                self._writer = None
                with contextlib.suppress(Exception):
                    writer.close()
            self.gauges["connected"] = 0.0
            await asyncio.sleep(s.reconnect_s)

    async def _read(self, reader: asyncio.StreamReader) -> None:
        s = self.settings
        while True:
            try:
                data = await read_frame(reader, s.max_frame_bytes)
            except FrameError as exc:
                self.count("bad_frames")
                self.errors.warning("bad_frame", "closing the monitor connection", error=str(exc))
                return
            if data is None:
                return
            self.count("frames")
            self.declare_alive()  # only now may agents join (module docstring)
            try:
                update = parse_update(data)
            except RSMPError as exc:
                self.count("parse_errors")
                self.errors.warning("parse", "unreadable monitor update", error=str(exc))
                continue
            self.gauges["connected"] = 1.0
            if update.play_modes:
                self._play_modes = update.play_modes
            if update.play_mode_index is not None and update.play_mode_index < len(self._play_modes):
                self._play_mode = self._play_modes[update.play_mode_index]
            if update.game_time_s is not None:
                self._game_time = update.game_time_s
            if update.ball is not None and update.time_s is not None:
                if self._ball_time is not None and update.time_s > self._ball_time:
                    dt = update.time_s - self._ball_time
                    self._ball_velocity = tuple((b - a) / dt for a, b in zip(self._ball, update.ball))
                self._ball, self._ball_time = update.ball, update.time_s
            elif update.time_s is not None and self._ball_time is not None:
                # a diff without the ball: it moved less than 5 mm since its last transform
                self._ball_velocity = (0.0, 0.0, 0.0) if update.time_s - self._ball_time > 0.1 else self._ball_velocity
            if update.time_s is not None:
                cycle = round(update.time_s / CYCLE_S)
                self._ball_by_cycle[cycle] = (self._ball, self._ball_velocity)
                await self._referee(update.time_s, update.teams)

    async def _referee(self, time_s: float, teams: tuple[str, str] | None) -> None:
        s = self.settings
        if teams is not None and self._teams_in_at is None and not any(t.startswith("<") for t in teams):
            self._teams_in_at = time_s
        if (
            s.kick_off_after_s > 0
            and not self._kicked_off
            and self._teams_in_at is not None
            and self._play_mode == "BeforeKickOff"
            and time_s >= self._teams_in_at + s.kick_off_after_s
        ):
            self._kicked_off = True
            self._kicked_off_at = time_s
            await self._send("(kickOff Left)")
            self.count("kick_offs")
        if (
            self._kicked_off_at is not None
            and s.drop_ball_after_kick_off_s > 0
            and self._play_mode.startswith("KickOff")
            and time_s >= self._kicked_off_at + s.drop_ball_after_kick_off_s
        ):
            # Robots that cannot walk cannot take a kick-off: start play as a referee would.
            self._kicked_off_at = None
            await self._send("(dropBall)")
            self.count("drop_balls")
        if s.roll_ball_every_s > 0 and self._play_mode == "PlayOn":
            if self._next_roll is None:
                self._next_roll = time_s + s.roll_ball_every_s
            elif time_s >= self._next_roll:
                self._next_roll = time_s + s.roll_ball_every_s
                await self._send(self._roll_command())
                self.count("ball_rolls")

    def _roll_command(self) -> str:
        s, r = self.settings, self._rng
        x = r.uniform(-s.roll_area_m[0], s.roll_area_m[0])
        y = r.uniform(-s.roll_area_m[1], s.roll_area_m[1])
        heading = r.uniform(-math.pi, math.pi)
        speed = r.uniform(0.0, s.roll_speed_mps)
        vx, vy = speed * math.cos(heading), speed * math.sin(heading)
        return f"(ball (pos {x:.3f} {y:.3f} {BALL_RADIUS_M})(vel {vx:.3f} {vy:.3f} 0))"

    async def _send(self, command: str) -> None:
        writer = self._writer
        if writer is None:
            self.count("commands_without_connection")
            return
        write_frame(writer, command.encode("ascii"))
        await writer.drain()
        self.count("commands_sent")

    async def _forward(self, commands) -> None:
        while True:
            command: TrainerCommand = await commands.get()
            text = command.command
            if not text.isascii() or not text.startswith("(") or not text.endswith(")") or len(text) > 4096:
                self.count("bad_commands")
                self.errors.warning("bad_command", "trainer command refused", command=text[:80])
                continue
            await self._send(text)

    # --- the truth ---------------------------------------------------------------------------
    def _on_agent_truth(self, report: AgentTruthReport) -> None:
        cycle = report.cycle
        if cycle <= self._newest_cycle - 50:
            self.count("stale_agent_truth")
            return
        t = report.truth
        self._agents.setdefault(cycle, {})[(t.team, t.unum)] = t
        self._sim_time[cycle] = report.sim_time_s
        if cycle > self._newest_cycle:
            self._newest_cycle = cycle
            self._flush(cycle - self.settings.flush_delay_cycles)

    def _flush(self, up_to: int) -> None:
        for cycle in sorted(c for c in self._agents if c <= up_to):
            agents = self._agents.pop(cycle)
            sim_time = self._sim_time.pop(cycle, cycle * CYCLE_S)
            ball, velocity = self._ball_at(cycle)
            self.truth_pub.put(
                GroundTruth(
                    cycle=cycle,
                    sim_time_s=sim_time,
                    game_time_s=self._game_time,
                    play_mode=self._play_mode,
                    ball=ball,
                    ball_velocity=velocity,
                    agents=sorted(agents.values(), key=lambda a: (a.side, a.unum)),
                )
            )
            self.count("truth_published")
        for old in [c for c in self._ball_by_cycle if c < up_to - 100]:
            del self._ball_by_cycle[old]

    def _ball_at(self, cycle: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Ball position and velocity of the newest monitor update at or before ``cycle`` (one every 2 cycles)."""
        for c in (cycle, cycle - 1, cycle - 2):
            if c in self._ball_by_cycle:
                return self._ball_by_cycle[c]
        return self._ball, self._ball_velocity
