"""rcssservermj perceptions (S-expressions) -> :class:`shared.schemas.Percept`.

The MuJoCo league server (PyPI ``rcsssmj`` 0.2.1) sends every 20 ms cycle
(``../shared/spec/rcssservermj.md``)::

    (time (now 0.9))(GS (t 0.0)(pm BeforeKickOff)(tl Apollo3D)(tr Opp)(sl 0)(sr 0))
    (quat (n torso_quat) (q 0.965 -0.002 0.01 0.258))(pos (n torso_pos) (p -5.0 1.999 0.656))
    (GYR (n torso_gyro) (rt 0.0 1.38 -0.03))(ACC (n torso_acc) (a -0.21 -0.0 9.81))
    (HJ (n q_hj1)(ax -0.0)(vx -0.0)) ...
    (See (l_ruf (pol 36.12 -3.82 -0.29)) ... (B (pol 5.39 -52.64 -9.47))
         (P (team Opp)(id 1)(head (pol ...))(lfoot (pol ...))(rfoot (pol ...))))
    (MIC hear (-37 QUJDRA==)(112 AAEC))

and the same Percept comes out as from SimSpark's
:mod:`services.agent_io.simspark_percept`, so that nothing downstream knows
the server. Units and conversions:

* ``(time (now t))`` -> ``server_time_s = t``. The server *truncates* its
  float clock to 0.01 s, and the clock sums 0.005 s physics steps, so a
  cycle k is printed as 0.02 k or 0.02 k - 0.01 (about half of them):
  ``cycle = ceil(t / cycle_s - 1e-6)``, not ``round``.
* ``GS``: ``t`` game time s, ``pm`` play mode verbatim, ``sl``/``sr`` the
  score, ``tl``/``tr`` the team names (present once a team has joined):
  :attr:`ParsedPerception.side` is the side whose name is ``agent.team``.
  GS carries no player number (``unum`` stays None).
* ``pol (d az el)``: metres and degrees in the camera frame (x forward,
  y left, z up; azimuth positive left, elevation positive up) -> radians.
  Every name in ``See`` other than ``B`` and ``P`` is a field marker
  (:func:`shared.field.field_by_name` ``"rcssservermj_7v7"``). No lines.
* ``HJ (n q_hj1)(ax deg)(vx deg/s)`` -> ``joints_rad["q_hj1"]`` under the
  server's joint names (the :class:`~shared.robots.RobotModel` names the pan
  and tilt joints and their signs); the joint velocity has no place in a
  Percept and is only checked.
* ``GYR`` deg/s and ``ACC`` m/s^2 (gravity included) of the robot's torso
  sensors (``torso_gyro``, ``torso_acc``), as they are.
* ``MIC hear (az msg)...`` -> one :class:`~shared.schemas.Heard` each:
  ``direction_deg`` = ``az``, an integer degree in the *listener's head*
  frame (the microphone site; SimSpark gives the bearing in the team
  frame), ``message`` = the base64 text as sent (at most 10 payload bytes;
  :func:`heard_payload` decodes it), ``team`` = ``""`` (the server does not
  say who spoke: opponents are heard too), ``is_self`` False (one never
  hears oneself), ``game_time_s`` the game time of this perception (the
  message was said in the cycle before).

The ground truth ``pos``/``quat`` (the torso's true pose, global frame, not
mirrored for the right team) goes to :attr:`ParsedPerception.truth` as
``torso_xyz`` (m) and ``torso_quat`` (w, x, y, z), never into the Percept:
nothing downstream of this parser can cheat with it.

Unknown top-level perceptors are skipped and listed in
:attr:`ParsedPerception.unknown`; malformed content of a known one raises
:class:`PerceptionError`, the same typed error as the SimSpark parser's.
"""

from __future__ import annotations

import base64
import binascii
import math
from typing import Optional

from shared.robots import T1, RobotModel
from shared.schemas import AgentId, Heard, Percept, Vision
from shared.sexpr import SExprError, parse

# The S-expression shapes shared with SimSpark (pol, named children, See's
# markers/B/P) are parsed by the SimSpark parser's helpers, so there is one
# reading of them.
from services.agent_io.simspark_percept import (
    ParsedPerception,
    PerceptionError,
    _child,
    _Malformed,
    _NonFinite,
    _named,
    _numbers,
    _see,
    _show,
)

__all__ = [
    "PerceptionError",
    "ParsedPerception",
    "parse_mujoco_perception",
    "heard_payload",
    "MAX_SAY_BYTES",
    "TRUTH_PERCEPTORS",
    "GYRO_SENSOR",
    "ACC_SENSOR",
    "TRUTH_POSITION_SENSOR",
    "TRUTH_ORIENTATION_SENSOR",
]

_DEG = math.pi / 180.0

#: The longest message (payload bytes) the server delivers; longer ones are dropped.
MAX_SAY_BYTES = 10

#: Ground-truth perceptors of rcssservermj (never part of a Percept).
TRUTH_PERCEPTORS = frozenset({"pos", "quat"})

#: The IMU sensor names of the league's robot models (T1 and K1 alike).
GYRO_SENSOR = "torso_gyro"
ACC_SENSOR = "torso_acc"
#: The ground-truth sensors (the torso site's frame position and orientation).
TRUTH_POSITION_SENSOR = "torso_pos"
TRUTH_ORIENTATION_SENSOR = "torso_quat"

# Tolerance of the cycle number for the clock's float error (cycles).
_CYCLE_EPS = 1e-6


def heard_payload(heard: Heard) -> bytes:
    """The bytes a heard rcssservermj message carries (its ``message`` is base64 text)."""
    try:
        return base64.b64decode(heard.message, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise PerceptionError(f"heard message {heard.message!r} is not base64: {exc}") from None


def _game_state(expr: list) -> dict:
    """``(GS (t g)(pm MODE)(tl NAME)(tr NAME)(sl a)(sr b))`` -> the fields present, keyed as on the wire."""
    out: dict = {}
    for key, child in _named(expr).items():
        if len(child) != 2:
            raise _Malformed(f"expected ({key} <value>)", child)
        value = child[1]
        if key == "t":
            out["t"] = _numbers(child, 1, "t")[0]
        elif key in ("pm", "tl", "tr"):
            if value.__class__ is not str:
                raise _Malformed(f"{key} must be an atom", child)
            out[key] = value
        elif key in ("sl", "sr"):
            out[key] = int(value)
    return out


def _sensor_name(expr: list) -> str:
    """The ``(n <sensor>)`` of a sensor perceptor."""
    name = _child(expr, "n")
    if len(name) != 2 or name[1].__class__ is not str:
        raise _Malformed("expected (n <sensor>)", name)
    return name[1]


def _torso_vector(expr: list, sensor: str, tag: str) -> Optional[tuple[float, float, float]]:
    """``(GYR (n torso_gyro)(rt x y z))``-style: the vector of ``sensor``, None for another sensor."""
    if _sensor_name(expr) != sensor:
        return None
    return _numbers(_child(expr, tag), 3, tag)  # type: ignore[return-value]


def _joint(expr: list) -> tuple[str, float]:
    """``(HJ (n q_hj1)(ax <deg>)(vx <deg/s>))`` -> (joint name, angle rad); vx is checked, not kept."""
    if len(expr) not in (3, 4):
        raise _Malformed("expected (HJ (n <joint>)(ax <deg>)(vx <deg/s>))", expr)
    name = expr[1]
    if name.__class__ is not list or len(name) != 2 or name[0] != "n" or name[1].__class__ is not str:
        raise _Malformed("expected (n <joint>)", name)
    angle = _numbers(expr[2], 1, "ax")[0]
    if len(expr) == 4:
        _numbers(expr[3], 1, "vx")
    return name[1], angle * _DEG


def _hear(expr: list, game_time: float) -> list[Heard]:
    """``(MIC <microphone> (<az_deg> <base64>)...)`` -> one Heard per message."""
    if len(expr) < 2 or expr[1].__class__ is not str:
        raise _Malformed("expected (MIC <microphone> (<azimuth_deg> <base64>)...)", expr)
    heard = []
    for entry in expr[2:]:
        if entry.__class__ is not list or len(entry) != 2 or entry[1].__class__ is not str:
            raise _Malformed("expected (<azimuth_deg> <base64>)", entry)
        azimuth = float(entry[0])
        if not math.isfinite(azimuth):
            raise _Malformed("non-finite number", entry)
        try:
            payload = base64.b64decode(entry[1], validate=True)
        except (binascii.Error, ValueError):
            raise _Malformed("message is not base64", entry) from None
        if not payload or len(payload) > MAX_SAY_BYTES:
            raise _Malformed(f"message of {len(payload)} bytes (1..{MAX_SAY_BYTES})", entry)
        heard.append(Heard("", game_time, False, azimuth, entry[1]))
    return heard


def _side(game_state: dict, team: str) -> Optional[str]:
    if game_state.get("tl") == team:
        return "left"
    if game_state.get("tr") == team:
        return "right"
    return None


def parse_mujoco_perception(
    data: bytes | bytearray | memoryview | str,
    agent: AgentId,
    robot: RobotModel = T1,
    cycle_s: float = 0.02,
) -> ParsedPerception:
    """Parse one rcssservermj perception of ``agent`` (the message body, without the length prefix).

    ``robot`` is the body model, for robot-specific perceptors to come (as
    in the SimSpark parser); every ``HJ`` is kept under the server's joint
    name, whether or not ``robot`` lists it. ``cycle_s`` is the
    server's cycle (0.02 s). ``agent`` is copied into the Percept as given;
    the caller compares it with the returned ``side`` (from ``tl``/``tr``).
    GS fields that are absent read as game time 0, play mode ``""`` and
    score 0. ``truth`` holds ``torso_xyz`` and ``torso_quat`` when sent.

    Raises :class:`PerceptionError` for a message that is not valid
    S-expressions, lacks ``(time (now t))``, or has malformed content.
    """
    try:
        exprs = parse(data)
    except SExprError as exc:
        raise PerceptionError(f"bad S-expression: {exc.reason}", exc.offset) from None

    server_time: Optional[float] = None
    game_state: dict = {}
    joints: dict[str, float] = {}
    gyro = (0.0, 0.0, 0.0)
    acc = (0.0, 0.0, 9.81)
    vision: Optional[Vision] = None
    mic: list[list] = []
    truth: dict = {}
    unknown: list[str] = []
    dropped: list[str] = []

    for expr in exprs:
        head = expr[0] if expr and expr[0].__class__ is str else None
        try:
            if head == "HJ":  # the most frequent perceptor first
                name, angle = _joint(expr)
                joints[name] = angle
            elif head == "See":
                vision = _see(expr, {}, dropped)
                if vision.lines:
                    raise _Malformed("rcssservermj reports no lines", expr)
            elif head == "time":
                server_time = _numbers(_child(expr, "now"), 1, "now")[0]
            elif head == "GS":
                game_state.update(_game_state(expr))
            elif head == "GYR":
                vector = _torso_vector(expr, GYRO_SENSOR, "rt")
                if vector is not None:
                    gyro = vector
            elif head == "ACC":
                vector = _torso_vector(expr, ACC_SENSOR, "a")
                if vector is not None:
                    acc = vector
            elif head == "pos":
                if _sensor_name(expr) == TRUTH_POSITION_SENSOR:
                    truth["torso_xyz"] = _numbers(_child(expr, "p"), 3, "p")
            elif head == "quat":
                if _sensor_name(expr) == TRUTH_ORIENTATION_SENSOR:
                    truth["torso_quat"] = _numbers(_child(expr, "q"), 4, "q")
            elif head == "MIC":
                mic.append(expr)  # needs the game time, which may come later
            elif head is not None:
                unknown.append(head)
            else:
                raise _Malformed("a perceptor must start with its name", expr)
        except _NonFinite as exc:
            if head in ("time", "GS", "pos", "quat"):  # what the whole perception hangs on, and the truth
                raise PerceptionError(f"malformed {head} perceptor: {exc.reason} in {_show(exc.expr)}") from None
            # one joint, the gyro or the accelerometer (its default stands): that item only
            name = expr[1][1] if head == "HJ" and expr[1].__class__ is list and len(expr[1]) == 2 else None
            dropped.append(f"{head} {name}" if name else str(head))
        except _Malformed as exc:
            raise PerceptionError(
                f"malformed {head or 'unnamed'} perceptor: {exc.reason} in {_show(exc.expr)}"
            ) from None
        except (ValueError, TypeError) as exc:
            # float()/int() on a non-number atom or on a sub-expression
            raise PerceptionError(f"malformed {head} perceptor {_show(expr)}: {exc}") from None

    if server_time is None:
        raise PerceptionError("perception without (time (now <seconds>))")
    game_time = game_state.get("t", 0.0)
    heard: list[Heard] = []
    for expr in mic:
        try:
            heard += _hear(expr, game_time)
        except _Malformed as exc:
            raise PerceptionError(f"malformed MIC perceptor: {exc.reason} in {_show(exc.expr)}") from None
        except ValueError as exc:
            raise PerceptionError(f"malformed MIC perceptor {_show(expr)}: {exc}") from None
    percept = Percept(
        agent=agent,
        cycle=math.ceil(server_time / cycle_s - _CYCLE_EPS),
        server_time_s=server_time,
        game_time_s=game_time,
        play_mode=game_state.get("pm", ""),
        score_left=game_state.get("sl", 0),
        score_right=game_state.get("sr", 0),
        joints_rad=joints,
        gyro_dps=gyro,
        acc_mps2=acc,
        vision=vision,
        heard=heard,
    )
    return ParsedPerception(percept, _side(game_state, agent.team), None, truth or None, unknown, dropped)
