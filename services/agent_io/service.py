"""agent_io: one agent's link to a soccer server (SimSpark or rcssservermj).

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

Backends, by the server URL's scheme:

* ``simspark://`` — rcssserver3d and the embedded server: ``scene``/``init``,
  perceptions by :func:`~services.agent_io.simspark_percept.parse_perception`,
  effectors by :mod:`~services.agent_io.simspark_effectors` in the
  ``extended`` dialect (the embedded server: walk, kick, get-up, head
  angles) or the ``standard`` one (a real rcssserver3d: beam, and the neck
  driven by hinge velocities toward the commanded head angles); with
  ``effectors = "auto"`` the first perception tells which.
* ``mujoco://`` — rcssservermj: ``(init T1 team unum)``, perceptions by
  :func:`~services.agent_io.mujoco_percept.parse_mujoco_perception`, and
  every cycle the robot's full standing posture with the head at the
  commanded angles (the server resets gains when anyone joins), plus the
  beam and the say; every outgoing message is vetted against the robot
  model (one unknown actuator name stops that server for everyone).
  The say travels as ``(SPK say 100 <base64>)`` of the compact codec's
  bytes (the coordinator's ``Say.message`` is that base64 text).

Walk, kick and get-up have no effector on a real server yet: they are
counted (``unavailable_walk`` ...) and logged, never silently dropped.

Ground truth the server sends (rcssservermj's ``pos``/``quat``, SimSpark's
``mypos``/``myorien``/``ballpos`` when switched on) never reaches the
percept: it goes to the agent's game-level truth key
(:func:`shared.keys.agent_truth`) for the evaluation only.

Bad input never stops it: an oversized length prefix or a stream ending
mid-frame closes the connection cleanly (counted in ``bad_frames``) and it
reconnects with backoff; an unparsable perception is counted in
``parse_errors`` and skipped.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import contextlib
import json
import math
import logging
import time
from dataclasses import dataclass

from shared import keys
from shared.attitude import LYING_TILT_RAD
from shared.framing import FrameError, read_frame, write_frame
from shared.geometry import yaw_of_quaternion
from shared.platform import parse_server_url
from shared.robots import NAO, T1
from shared.schemas import Action, AgentId, AgentTruth, AgentTruthReport, GameClock, Hear, Percept, Say, SayRejected
from shared.service import Service

from services.agent_io import mujoco_effectors
from services.agent_io.mujoco_percept import parse_mujoco_perception
from services.agent_io.simspark_effectors import (
    DIALECTS,
    HeadController,
    dialect_of,
    extended_effectors,
    standard_effectors,
    unavailable_parts,
)
from services.agent_io.simspark_percept import ParsedPerception, PerceptionError, parse_perception
from services.channel_emulator.rules import check_say

log = logging.getLogger("agent_io")

#: play modes in which a server accepts a beam
BEAM_MODES = ("BeforeKickOff", "Goal_Left", "Goal_Right")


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
    #: SimSpark effector dialect: "extended" (the embedded server), "standard" (rcssserver3d),
    #: "auto" (the first perception tells: only the embedded server sends walk odometry)
    effectors: str = "auto"
    #: rcssservermj: the say's loudness (0-100 %); louder carries further over the others
    say_volume_percent: float = 100.0
    #: rcssservermj: walk with the motion core (services/motion); off: stand in the posture
    walk: bool = True
    #: append every raw perception to this JSONL file (``apollo3d replay localization FILE --server ...
    #: --score`` reads it): the agent, the server's text, the beam sent before it and the server's
    #: truth in the team frame, for evaluation only; ``{team}`` and ``{unum}`` are replaced (one file per
    #: agent: several processes must not append to one file); empty: no recording
    record_path: str = ""

    def __post_init__(self) -> None:
        keys.check_team_name(self.team)
        if not 1 <= self.unum <= 11:
            raise ValueError(f"unum must be 1..11, not {self.unum}")
        if not -1 <= self.robot_type <= 4:
            raise ValueError(f"robot_type must be -1 (spread) or 0..4, not {self.robot_type}")
        parse_server_url(self.server)
        if self.effectors not in DIALECTS:
            raise ValueError(f"effectors must be one of {', '.join(DIALECTS)}, not {self.effectors!r}")
        if not 0.0 < self.say_volume_percent <= 100.0:
            raise ValueError(f"say_volume_percent must be in (0, 100], not {self.say_volume_percent}")


def default_robot_type(unum: int) -> int:
    """Spread a team over SimSpark's five robot types (at most 3 of one type for 11 players)."""
    return (unum - 1) % 5


class AgentIOService(Service):
    name = "agent_io"
    # Alive means linked to the server: the token is declared once scene/init went out, so a
    # deploy can connect sync-mode agents to rcssserver3d one at a time (concurrent joins hang it).
    alive_at_start = False

    def __init__(self, settings: AgentIOSettings) -> None:
        super().__init__(settings.team, settings.unum)
        self.settings = settings
        self.scheme, self.host, self.port = parse_server_url(settings.server)
        self.robot = T1 if self.scheme == "mujoco" else NAO
        self.agent = AgentId(settings.team, settings.unum, "left")
        self._actions: dict[int, Action] = {}
        self._action_arrived = asyncio.Event()
        self._answered_cycle = -1
        self._says: dict[int, str] = {}
        self._dialect = settings.effectors
        self._head_controller = HeadController(NAO)
        #: the last commanded head angles (pan, tilt rad): held until the next command
        self._head_target = (0.0, 0.0)
        #: rcssservermj's walk (None: standing posture only), made when the session starts
        self._motion = None
        self._walk_enabled = settings.walk
        self._recorder = None
        if settings.record_path:
            path = settings.record_path.format(team=settings.team, unum=settings.unum)
            try:
                self._recorder = PerceptionRecorder(path)
            except OSError as exc:
                raise ValueError(f"agent_io record_path {path!r} cannot be opened ({exc}); give a writable file") from None
        #: the beam (x, y, theta rad, team frame) sent with the last answer, for the recording
        self._beam_sent: tuple[float, float, float] | None = None

    async def main(self) -> None:
        s = self.settings
        self.percept_pub = self.publisher(keys.percept(s.team, s.unum))
        self.truth_pub = self.publisher(keys.agent_truth(s.team, s.unum))
        self.subscribe(keys.action(s.team, s.unum), Action, self._on_action)
        self.clock_pub = self.publisher(keys.CLOCK) if s.publish_clock else None
        if s.server_channel:
            self.hear_pub = self.publisher(keys.hear(s.team, s.unum))
            self.rejected_pub = self.publisher(keys.rejected(s.team, s.unum))
            self.subscribe(keys.say(s.team, s.unum), Say, self._on_say)
        session = self._mujoco_session if self.scheme == "mujoco" else self._simspark_session
        try:
            await self._serve(session)
        finally:
            if self._recorder is not None:
                self._recorder.close()

    async def _serve(self, session) -> None:
        """Connect, run ``session``, reconnect with a growing back-off; until cancelled."""
        s = self.settings
        backoff = s.reconnect_initial_s
        while True:
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
            except OSError as exc:
                self.count("connect_failures")
                self.errors.warning("connect", "cannot reach the server", server=s.server, error=str(exc))
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, s.reconnect_max_s)
                continue
            backoff = s.reconnect_initial_s
            self.count("connections")
            try:
                await session(reader, writer)
            except (ConnectionError, OSError) as exc:
                self.errors.warning("connection", "server connection lost", error=str(exc))
            finally:
                with contextlib.suppress(Exception):
                    writer.close()
            self.count("disconnects")
            self.gauges["connected"] = 0.0
            await asyncio.sleep(backoff)

    # --- the two backends ------------------------------------------------------------------
    async def _simspark_session(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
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
        self.declare_alive()
        while True:
            percept = await self._next_percept(reader, parse_perception)
            if percept is False:
                return
            if percept is None:
                if s.sync:
                    write_frame(writer, b"(syn)")
                    await writer.drain()
                continue
            if self._dialect == "auto":
                self._dialect = dialect_of(percept)
                log.info("SimSpark effector dialect chosen", extra={"fields": {"dialect": self._dialect}})
            action = await self._action_for(percept.cycle)
            if self._dialect == "extended":
                parts = extended_effectors(action) if action is not None else []
            else:
                if action is not None and action.head is not None:
                    self._head_target = action.head
                parts, unavailable = standard_effectors(action, percept, self._head_controller, self._head_target)
                self._report_unavailable(unavailable)
            say = self._say_for(percept.cycle)
            if say is not None:
                parts.append(f"(say {say})")
                self.count("says_sent")
            if s.sync:
                parts.append("(syn)")
            if parts:
                write_frame(writer, "".join(parts).encode("ascii"))
                await writer.drain()

    def _mujoco_motion(self):
        """The walk for this session, or None (standing posture) when it is off or cannot load."""
        if not self._walk_enabled:
            return None
        if self._motion is None:
            try:
                from services.motion.core import MotionCore

                self._motion = MotionCore(T1)
            except (ImportError, RuntimeError, ValueError, OSError) as exc:
                self.count("motion_unavailable")
                self.errors.warning(
                    "motion", "no walk: standing in the posture (pip install -e '.[mujoco]')", error=str(exc)
                )
                self._walk_enabled = False
                return None
            self.gauges.update({f"walk_{k}": float(v) for k, v in self._motion.profile().items() if isinstance(v, (int, float))})
        self._motion.restart()
        return self._motion

    async def _mujoco_session(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        s = self.settings
        motion = self._mujoco_motion()
        write_frame(writer, mujoco_effectors.init_message(T1, s.team, s.unum).encode("ascii"))
        await writer.drain()
        self.gauges["connected"] = 1.0
        self.declare_alive()
        posture = mujoco_effectors.standing_command(T1, *self._head_target)
        while True:
            percept = await self._next_percept(reader, parse_mujoco_perception)
            if percept is False:
                return
            action = await self._action_for(percept.cycle) if percept is not None else None
            if action is not None and action.head is not None:
                self._head_target = action.head
            # The server resets every gain when anyone joins: the whole posture, every cycle,
            # and in sync mode exactly one message per perception, even an unparsable one
            # (which repeats the last posture).
            if motion is not None and percept is not None:
                posture = motion.step(
                    percept, action.walk if action is not None else None, self._head_target,
                    kick=action.kick if action is not None else None,
                    kick_foot=action.kick_foot if action is not None else None,
                )
                self.gauges["motion_ms"] = 1e3 * motion.last_cpu_s
                self.gauges["motion_falls"] = float(motion.falls)
                self.gauges["motion_getups"] = float(motion.getups)
                self.gauges["motion_getups_done"] = float(motion.getups_done)
                self.gauges["motion_fallen"] = 1.0 if motion.state in ("fallen", "getup") else 0.0
                self.gauges["motion_kicks"] = float(motion.kicks)
                self.gauges["motion_drops"] = float(motion.drops)
            elif motion is None:
                posture = mujoco_effectors.standing_command(T1, *self._head_target)
            parts = [posture]
            if action is not None:
                unavailable = unavailable_parts(action)
                if motion is not None:
                    # the motion core gets a fallen robot up by itself: get_up is always served
                    served = ("walk", "get_up") if motion.kick is None else ("walk", "get_up", "kick")
                    unavailable = [part for part in unavailable if part not in served]
                    if action.walk is not None and any(abs(v) > 1e-9 for v in action.walk):
                        self.count("walks")
                self._report_unavailable(unavailable)
                if action.beam is not None and percept is not None:
                    if percept.play_mode in BEAM_MODES:
                        try:
                            parts.append(mujoco_effectors.beam(*action.beam, side=percept.agent.side))
                            self._beam_sent = action.beam
                            if motion is not None:
                                motion.restart(beamed=True)
                            self.count("beams_sent")
                        except mujoco_effectors.EffectorError as exc:
                            self.count("beams_refused")
                            self.errors.warning("beam", "beam refused", error=str(exc))
                    else:
                        self.count("beams_outside_beam_modes")
            say = self._say_for(percept.cycle) if percept is not None else None
            if say is not None:
                try:
                    parts.append(
                        mujoco_effectors.say(base64.b64decode(say, validate=True), s.say_volume_percent, T1)
                    )
                    self.count("says_sent")
                except (binascii.Error, ValueError) as exc:
                    # checked when it arrived; a second line of defence, as a bad say would cost the cycle
                    self.count("says_unsendable")
                    self.errors.warning("say", "say not sendable", error=str(exc))
            try:
                message = mujoco_effectors.agent_message(parts, T1)
            except mujoco_effectors.EffectorError as exc:
                self.count("unsendable_messages")
                self.errors.warning("effector", "message refused before sending; posture only", error=str(exc))
                message = mujoco_effectors.agent_message(parts[:1], T1)
            write_frame(writer, message)
            await writer.drain()

    # --- common to both backends --------------------------------------------------------------
    async def _next_percept(self, reader: asyncio.StreamReader, parser) -> Percept | None | bool:
        """The next perception, published: a Percept; None when it did not parse; False at the end."""
        s = self.settings
        try:
            data = await read_frame(reader, s.max_frame_bytes)
        except FrameError as exc:
            self.count("bad_frames")
            self.errors.warning("bad_frame", "closing the server connection", error=str(exc))
            return False
        if data is None:
            return False
        parsed = self._parse(data, parser)
        if parsed is None:
            return None
        percept = parsed.percept
        if self._recorder is not None:
            self._recorder.write(percept, data, parsed.truth, self._beam_sent)
            self._beam_sent = None
            if self._recorder.failed:
                self.count("record_failures")
                self.errors.warning("record", "the perception recording stopped", path=s.record_path, error=self._recorder.failed)
                self._recorder = None
        self.percept_pub.put(percept)
        self.count("percepts_published")
        if parsed.truth:
            self._publish_truth(percept, parsed.truth)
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
        return percept

    def _parse(self, data: bytes, parser) -> ParsedPerception | None:
        try:
            parsed = parser(data, self.agent, self.robot)
            if parsed.side is not None and parsed.side != self.agent.side:
                self.agent = AgentId(self.settings.team, self.settings.unum, parsed.side)
                parsed = parser(data, self.agent, self.robot)
        except PerceptionError as exc:
            self.count("parse_errors")
            self.errors.warning("parse", "unparsable perception", error=str(exc), bytes=len(data))
            return None
        dropped = parsed.dropped
        if dropped:
            self.count("nonfinite_dropped", len(dropped))
            self.errors.warning(
                "nonfinite", "objects with non-finite numbers left out of a perception", objects=dropped[:5]
            )
        return parsed

    def _publish_truth(self, percept: Percept, truth: dict) -> None:
        """Route the server's ground truth to the game-level truth key; the percept never carries it."""
        self.count("truth_stripped")
        fallen = False
        if "torso_xyz" in truth and "torso_quat" in truth:  # rcssservermj: global frame, torso
            x, y, _z = truth["torso_xyz"]
            theta = yaw_of_quaternion(truth["torso_quat"])
            _w, qx, qy, _qz = truth["torso_quat"]
            # the torso's z axis tilted past LYING_TILT_RAD (its vertical component is 1 - 2 (qx^2 + qy^2))
            fallen = 1.0 - 2.0 * (qx * qx + qy * qy) < math.cos(LYING_TILT_RAD)
        elif "self_xyz" in truth and "self_yaw_rad" in truth:  # rcssserver3d: the head, team frame
            x, y, _z = truth["self_xyz"]
            # the head's heading: the body's is that minus the neck's pan
            theta = truth["self_yaw_rad"] - percept.joints_rad.get(self.robot.pan_joint, 0.0)
            if percept.agent.side == "right":  # to the global (left team's) frame
                x, y, theta = -x, -y, theta + math.pi
        else:
            return
        r = self.robot
        report = AgentTruthReport(
            cycle=percept.cycle,
            sim_time_s=percept.server_time_s,
            truth=AgentTruth(
                team=percept.agent.team,
                side=percept.agent.side,
                unum=percept.agent.unum,
                x=float(x),
                y=float(y),
                theta=math.remainder(float(theta), math.tau),
                head_pan=percept.joints_rad.get(r.pan_joint, 0.0),
                head_tilt=percept.joints_rad.get(r.tilt_joint, 0.0) * r.tilt_joint_sign,
                fallen=fallen,
            ),
        )
        self.truth_pub.put(report)

    async def _action_for(self, cycle: int) -> Action | None:
        """The coordinator's action for ``cycle``, waiting up to ``decision_timeout_s`` for it."""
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
        return action

    def _say_for(self, cycle: int) -> str | None:
        say = self._says.pop(cycle, None)
        for old in [c for c in self._says if c < cycle]:
            del self._says[old]
            self.count("late_says")
        return say

    def _report_unavailable(self, parts: list[str]) -> None:
        for part in parts:
            self.count(f"unavailable_{part}")
            self.errors.warning(
                f"unavailable_{part}", f"{part} has no effector on this server (no motion engine yet)"
            )

    def _on_say(self, say: Say) -> None:
        reason = self._say_problem(say.message)
        if reason is None and say.cycle <= self._answered_cycle:
            reason = "late"
            self.count("late_says")
        elif reason is not None:
            self.count(f"says_rejected_{reason}")
        if reason is not None:
            # The real server would drop or cut it: refuse it here, with the reason, as the emulator does.
            self.rejected_pub.put(SayRejected(self.agent, say.cycle, say.message, reason))
            return
        self._says[say.cycle] = say.message

    def _say_problem(self, message: str) -> str | None:
        """Why the server would not carry ``message`` as sent, or None."""
        if self.scheme != "mujoco":
            verdict = check_say(message)
            return None if verdict.reason is None else str(verdict.reason)
        try:
            payload = base64.b64decode(message, validate=True)
        except (binascii.Error, ValueError):
            return "not_base64"
        if not 1 <= len(payload) <= mujoco_effectors.MAX_SAY_BYTES:
            return "too_long" if payload else "empty"
        return None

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


class PerceptionRecorder:
    """Raw perceptions as JSONL records that the replays read (:func:`services.localizer.replay.read_records`).

    One line per perception: ``agent`` (team, unum, side), ``cycle_index``, ``sim_time`` (s), ``raw`` (the
    server's text), ``beam`` (``{x, y, theta_deg}``, team frame, the beam sent with the answer before
    it), ``truth`` (the server's torso pose in the agent's team frame: ``torso_xyz`` m, ``torso_yaw_deg``,
    ``torso_tilt_deg``; evaluation only, never read by the cores). A write that fails (a full disk) is
    counted by the caller's service and stops the recording, never the agent."""

    def __init__(self, path: str) -> None:
        self.path = path
        self._file = open(path, "a", buffering=1 << 16)  # noqa: SIM115 - held for the session's life
        self._n = 0
        self.failed = ""

    def write(self, percept: Percept, raw: bytes, truth: dict | None, beam) -> None:
        if self._file is None:
            return
        record = {
            "agent": {"team": percept.agent.team, "unum": percept.agent.unum, "side": percept.agent.side},
            "cycle_index": self._n,
            "sim_time": percept.server_time_s,
            "raw": raw.decode("ascii", "replace"),
        }
        if beam is not None:
            record["beam"] = {"x": beam[0], "y": beam[1], "theta_deg": math.degrees(beam[2])}
        if truth and "torso_xyz" in truth and "torso_quat" in truth:
            x, y, z = truth["torso_xyz"]
            yaw = yaw_of_quaternion(truth["torso_quat"])
            _w, qx, qy, _qz = truth["torso_quat"]
            if percept.agent.side == "right":  # the server's truth is global; the estimates are in the team frame
                x, y, yaw = -x, -y, yaw + math.pi
            up = max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))
            record["truth"] = {"torso_xyz": [x, y, z], "torso_yaw_deg": math.degrees(math.remainder(yaw, math.tau)),
                               "torso_tilt_deg": math.degrees(math.acos(up))}
        self._n += 1
        try:
            self._file.write(json.dumps(record) + "\n")
        except OSError as exc:
            self.failed = str(exc)
            self.close()

    def close(self) -> None:
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
            self._file = None
