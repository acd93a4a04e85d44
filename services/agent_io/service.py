"""agent_io: one agent's link to a soccer server.

Data path: server bytes -> :func:`parse_perception` -> ``Percept`` on the
agent's ``percept`` key; the agent's ``action`` key -> effector S-expressions
-> server. In sync mode it answers each perception with ``(syn)`` once the
coordinator's decision *for that perception's cycle* has arrived (or
``decision_timeout_s`` passed), so a fast game is the same game as a
real-time one. Actions carry the cycle they answer; one that arrives after its
cycle was answered is counted in ``late_actions`` and dropped.

Team channel: with ``server_channel`` on (a real server carries say/hear),
it subscribes to the agent's ``channel/say`` key, sends the message as
``(say ...)`` with the answer of that cycle, and publishes every ``(hear
...)`` the server delivers as a :class:`~shared.schemas.Hear` on the agent's
``channel/hear`` key, so the coordinator's interface is the same as with the
channel emulator. The say is checked against the server's rules first: a say
the server would drop or mangle is refused with a ``SayRejected`` on the
agent's ``channel/rejected`` key (a ``"`` would even swallow the ``(syn)``).

Bad input never stops it: an oversized length prefix or a stream ending
mid-frame closes the connection cleanly (counted in ``bad_frames``) and it
reconnects with backoff; an unparsable perception is counted in
``parse_errors`` and skipped.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from dataclasses import dataclass
from urllib.parse import urlparse

from shared import keys
from shared.framing import FrameError, read_frame, write_frame
from shared.robots import NAO
from shared.schemas import Action, AgentId, GameClock, Hear, Percept, Say, SayRejected
from shared.service import Service
from shared.sexpr import effector

from services.agent_io.simspark_percept import PerceptionError, parse_perception
from services.channel_emulator.rules import check_say


@dataclass
class AgentIOSettings:
    """Settings of one agent's server link."""

    team: str = "Apollo3D"
    unum: int = 1
    #: server URL: simspark://HOST:PORT (rcssserver3d and the embedded server)
    server: str = "simspark://127.0.0.1:3100"
    #: SimSpark heterogeneous robot type 0..4; -1 spreads a team over the types
    robot_type: int = -1
    #: answer every perception with (syn) (the server's sync mode, and the embedded server)
    sync: bool = True
    #: how long to wait for the coordinator's decision for a cycle (wall seconds)
    decision_timeout_s: float = 0.5
    reconnect_initial_s: float = 0.2
    reconnect_max_s: float = 5.0
    max_frame_bytes: int = 1 << 20
    #: the server carries say/hear (rcssserver3d); off for the embedded server (the emulator does)
    server_channel: bool = False
    #: publish the game clock from this agent's perceptions (a server that is not ours
    #: publishes none; the deploy asks one agent of the game to do it)
    publish_clock: bool = False

    def __post_init__(self) -> None:
        keys.check_team_name(self.team)
        if not 1 <= self.unum <= 11:
            raise ValueError(f"unum must be 1..11, not {self.unum}")
        if not -1 <= self.robot_type <= 4:
            raise ValueError(f"robot_type must be -1 (spread) or 0..4, not {self.robot_type}")
        parse_server_url(self.server)


def parse_server_url(url: str) -> tuple[str, str, int]:
    """``simspark://host:port`` -> ("simspark", host, port); ValueError for anything else."""
    parsed = urlparse(url)
    if parsed.scheme not in ("simspark", "mujoco"):
        raise ValueError(f"server URL {url!r} must start with simspark:// or mujoco://")
    if not parsed.hostname or not parsed.port:
        raise ValueError(f"server URL {url!r} must name a host and a port")
    return parsed.scheme, parsed.hostname, parsed.port


def default_robot_type(unum: int) -> int:
    """Spread a team over SimSpark's five robot types (at most 3 of one type for 11 players)."""
    return (unum - 1) % 5


def action_effectors(action: Action) -> list[str]:
    """The SimSpark effector expressions (embedded-server extension included) for an action."""
    out = []
    if action.beam is not None:
        x, y, theta = action.beam
        out.append(effector("beam", x, y, math.degrees(theta)))
    if action.get_up:
        out.append("(getup)")
    if action.walk is not None:
        vx, vy, omega = action.walk
        out.append(effector("walk", vx, vy, math.degrees(omega)))
    if action.kick is not None:
        speed, direction = action.kick
        out.append(effector("kick", speed, math.degrees(direction)))
    if action.head is not None:
        pan, tilt = action.head
        out.append(effector("head", math.degrees(pan), math.degrees(tilt)))
    return out


class AgentIOService(Service):
    name = "agent_io"

    def __init__(self, settings: AgentIOSettings) -> None:
        super().__init__(settings.team, settings.unum)
        self.settings = settings
        self.agent = AgentId(settings.team, settings.unum, "left")
        self._actions: dict[int, Action] = {}
        self._action_arrived = asyncio.Event()
        self._answered_cycle = -1
        self._says: dict[int, str] = {}

    async def main(self) -> None:
        s = self.settings
        self.percept_pub = self.publisher(keys.percept(s.team, s.unum))
        self.subscribe(keys.action(s.team, s.unum), Action, self._on_action)
        self.clock_pub = self.publisher(keys.CLOCK) if s.publish_clock else None
        if s.server_channel:
            self.hear_pub = self.publisher(keys.hear(s.team, s.unum))
            self.rejected_pub = self.publisher(keys.rejected(s.team, s.unum))
            self.subscribe(keys.say(s.team, s.unum), Say, self._on_say)
        backoff = s.reconnect_initial_s
        _, host, port = parse_server_url(s.server)
        while True:
            try:
                reader, writer = await asyncio.open_connection(host, port)
            except OSError as exc:
                self.count("connect_failures")
                self.errors.warning("connect", "cannot reach the server", server=s.server, error=str(exc))
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, s.reconnect_max_s)
                continue
            backoff = s.reconnect_initial_s
            self.count("connections")
            try:
                await self._session(reader, writer)
            except (ConnectionError, OSError) as exc:
                self.errors.warning("connection", "server connection lost", error=str(exc))
            finally:
                with contextlib.suppress(Exception):
                    writer.close()
            self.count("disconnects")
            self.gauges["connected"] = 0.0
            await asyncio.sleep(backoff)

    async def _session(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        s = self.settings
        robot_type = default_robot_type(s.unum) if s.robot_type < 0 else s.robot_type
        write_frame(writer, f"(scene rsg/agent/nao/nao_hetero.rsg {robot_type})".encode())
        if s.sync:
            write_frame(writer, b"(syn)")
        await writer.drain()
        # SimSpark answers the scene with a perception before it accepts init.
        first = await read_frame(reader, s.max_frame_bytes)
        if first is None:
            return
        write_frame(writer, f"(init (unum {s.unum})(teamname {s.team}))".encode())
        if s.sync:
            write_frame(writer, b"(syn)")
        await writer.drain()
        self.gauges["connected"] = 1.0
        while True:
            try:
                data = await read_frame(reader, s.max_frame_bytes)
            except FrameError as exc:
                self.count("bad_frames")
                self.errors.warning("bad_frame", "closing the server connection", error=str(exc))
                return
            if data is None:
                return
            percept = self._parse(data)
            if percept is None:
                if s.sync:
                    write_frame(writer, b"(syn)")
                    await writer.drain()
                continue
            self.percept_pub.put(percept)
            self.count("percepts_published")
            if s.server_channel and percept.heard:
                self._publish_heard(percept)
            if self.clock_pub is not None:
                self.clock_pub.put(
                    GameClock(
                        cycle=percept.cycle,
                        sim_time_s=percept.server_time_s,
                        game_time_s=percept.game_time_s,
                        play_mode=percept.play_mode,
                        score_left=percept.score_left,
                        score_right=percept.score_right,
                    )
                )
            await self._answer(writer, percept.cycle)

    def _parse(self, data: bytes) -> Percept | None:
        try:
            parsed = parse_perception(data, self.agent, NAO)
        except PerceptionError as exc:
            self.count("parse_errors")
            self.errors.warning("parse", "unparsable perception", error=str(exc), bytes=len(data))
            return None
        if parsed.side is not None and parsed.side != self.agent.side:
            self.agent = AgentId(self.settings.team, self.settings.unum, parsed.side)
            parsed = parse_perception(data, self.agent, NAO)
        if parsed.truth:
            # Ground truth never reaches the agent's own services.
            self.count("truth_stripped")
        return parsed.percept

    async def _answer(self, writer: asyncio.StreamWriter, cycle: int) -> None:
        s = self.settings
        action = self._actions.pop(cycle, None)
        if action is None:
            deadline = time.monotonic() + s.decision_timeout_s
            while action is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self.count("decision_timeouts")
                    break
                self._action_arrived.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._action_arrived.wait(), remaining)
                action = self._actions.pop(cycle, None)
        self._answered_cycle = cycle
        # Anything older than this cycle can no longer be answered.
        for old in [c for c in self._actions if c < cycle]:
            del self._actions[old]
            self.count("late_actions")
        parts = action_effectors(action) if action is not None else []
        say = self._says.pop(cycle, None)
        for old in [c for c in self._says if c < cycle]:
            del self._says[old]
            self.count("late_says")
        if say is not None:
            parts.append(f"(say {say})")
            self.count("says_sent")
        if s.sync:
            parts.append("(syn)")
        if parts:
            write_frame(writer, "".join(parts).encode("ascii"))
            await writer.drain()

    def _on_say(self, say: Say) -> None:
        verdict = check_say(say.message)
        if verdict.reason is not None:
            # The real server would drop or cut it: refuse it here, with the reason, as the emulator does.
            reason = str(verdict.reason)
            self.count(f"says_rejected_{reason}")
            self.rejected_pub.put(SayRejected(self.agent, say.cycle, say.message, reason))
            return
        if say.cycle <= self._answered_cycle:
            self.count("late_says")
            self.rejected_pub.put(SayRejected(self.agent, say.cycle, say.message, "late"))
            return
        self._says[say.cycle] = say.message

    def _publish_heard(self, percept: Percept) -> None:
        for h in percept.heard:
            self.hear_pub.put(
                Hear(
                    listener=percept.agent,
                    cycle=percept.cycle,
                    team=h.team,
                    game_time_s=h.game_time_s,
                    is_self=h.is_self,
                    direction_deg=h.direction_deg,
                    message=h.message,
                )
            )
            self.count("hears_published")

    def _on_action(self, action: Action) -> None:
        if action.agent.unum != self.settings.unum or action.agent.team != self.settings.team:
            self.count("foreign_actions")
            return
        if action.cycle <= self._answered_cycle:
            self.count("late_actions")
            return
        self._actions[action.cycle] = action
        self._action_arrived.set()
