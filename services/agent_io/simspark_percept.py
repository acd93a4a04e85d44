"""One SimSpark (rcssserver3d 0.7) perception -> the project's :class:`Percept`.

The server sends each agent one message per cycle: a sequence of top-level
perceptor expressions (see ``shared/spec/simspark.md``)::

    (time (now 2.18))(GS (unum 1)(team left)(t 1.10)(pm PlayOn)(sl 0)(sr 0))
    (GYR (n torso)(rt x y z))(ACC (n torso)(a x y z))(HJ (n hj1)(ax -0.00)) ...
    (See (G1R (pol 15.03 4.10 0.99)) (B (pol d h v))
         (P (team Opp)(id 1)(head (pol d h v)) ...) (L (pol ...)(pol ...)))
    (hear Apollo3D 53.96 self A1s00)(hear Apollo3D 53.96 90.00 A2s00)

Units and conversions:

* ``(time (now t))`` -> ``server_time_s = t``, ``cycle = round(t / cycle_s)``.
* ``pol (d h v)``: distance m, horizontal and vertical angle in degrees in
  the camera frame (h positive to the left, v positive up) -> the polar
  ``(d, radians(h), radians(v))``.
* ``HJ ax`` degrees -> ``joints_rad`` radians. ``GYR rt`` stays deg/s,
  ``ACC a`` m/s^2 (gravity included). SimSpark reports both in the torso
  body's own frame, in which the Nao faces +y: (x right, y forward, z up).
  The Percept takes the project's torso frame (x forward, y left, z up), so
  ``(x, y, z)`` on the wire becomes ``(y, -x, z)`` (:func:`torso_axes`).
* ``(hear ...)`` keeps the direction in degrees (the schema's ``_deg``).
* ``(ODO (p x y theta_deg))`` (the embedded server's walk odometry) ->
  ``odometry = (x, y, radians(theta))``.

The server's ground-truth expressions (``mypos``, ``myorien``, ``ballpos``,
added with ``setSenseMyPos`` and friends, inside ``See`` or at top level)
go to :attr:`ParsedPerception.truth` and never into the :class:`Percept`:
nothing downstream of this parser can cheat with them.

Unknown top-level perceptors are skipped (a newer server may add some) and
their names listed in :attr:`ParsedPerception.unknown`; malformed content of
a known one raises :class:`PerceptionError`, except a non-finite number (the
real server sends ``(pol nan nan nan)`` at times): the one object holding it
is left out and named in :attr:`ParsedPerception.dropped`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from shared.robots import NAO, RobotModel
from shared.schemas import (
    SIDES,
    AgentId,
    Heard,
    LandmarkSeen,
    LineSeen,
    Percept,
    PlayerSeen,
    Polar,
    Vision,
)
from shared.sexpr import SExprError, dumps, parse

__all__ = ["PerceptionError", "ParsedPerception", "parse_perception", "torso_axes", "TRUTH_NAMES"]

_DEG = math.pi / 180.0  # the same factor math.radians uses, so results are identical

#: Ground-truth expressions of rcssserver3d (never part of a Percept).
TRUTH_NAMES = frozenset({"mypos", "myorien", "ballpos"})

# Perceptors this parser knows and deliberately does not map (yet).
_IGNORED = frozenset({"FRP"})


class PerceptionError(ValueError):
    """A perception that cannot be turned into a Percept.

    ``reason`` says what is wrong; ``offset`` is the byte offset when the
    S-expression layer located it (None for content errors, whose reason
    quotes the offending expression instead).
    """

    def __init__(self, reason: str, offset: Optional[int] = None) -> None:
        self.reason = reason
        self.offset = offset
        super().__init__(f"{reason} at offset {offset}" if offset is not None else reason)


@dataclass(slots=True)
class ParsedPerception:
    """A parsed perception and what the Percept must not or cannot hold.

    ``side`` (``"left"``/``"right"``) and ``unum`` come from ``GS`` when the
    server sends them (only in the first perceptions after ``init``).
    ``truth``, when the server's ground-truth flags are on, holds
    ``self_xyz`` (m), ``self_yaw_rad`` and ``ball_xyz`` (m) for the keys it
    sent, in the frame the server reports them. ``unknown`` lists the
    top-level perceptors that were skipped, in order. ``dropped`` names each
    object left out for a non-finite number (``"See L"``, ``"See P Opp 3
    head"``, ``"HJ hj1"``, ``"GYR"``...): the real server sometimes sends
    ``(pol nan nan nan)``, and one bad object must not cost the perception.
    """

    percept: Percept
    side: Optional[str] = None
    unum: Optional[int] = None
    truth: Optional[dict] = None
    unknown: list[str] = field(default_factory=list)
    dropped: list[str] = field(default_factory=list)


class _Malformed(Exception):
    """Internal: a content error, turned into PerceptionError with context."""

    def __init__(self, reason: str, expr: object) -> None:
        super().__init__(reason)
        self.reason = reason
        self.expr = expr


def _polar(expr: list) -> Polar:
    """``(pol d h v)`` -> ``(d m, h rad, v rad)``."""
    if expr.__class__ is not list or len(expr) != 4 or expr[0] != "pol":
        raise _Malformed("expected (pol <distance> <horizontal_deg> <vertical_deg>)", expr)
    d = float(expr[1])
    h = float(expr[2]) * _DEG
    v = float(expr[3]) * _DEG
    # The sum is finite iff every term is (a huge finite value that
    # overflows is just as wrong), one test instead of three.
    if not math.isfinite(d + h + v):
        raise _NonFinite(expr)
    return (d, h, v)


def _numbers(expr: list, count: int, tag: str) -> tuple[float, ...]:
    """``(tag x1 .. xcount)`` -> the floats, all finite."""
    if expr.__class__ is not list or len(expr) != count + 1 or expr[0] != tag:
        raise _Malformed(f"expected ({tag}{' <number>' * count})", expr)
    values = tuple(map(float, expr[1:]))
    if not math.isfinite(sum(values)):
        raise _NonFinite(expr)
    return values


def _show(expr: object, limit: int = 80) -> str:
    try:
        text = dumps(expr)
    except SExprError:  # pragma: no cover - parsed atoms are always writable
        text = repr(expr)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _named(expr: list) -> dict[str, list]:
    """The ``(key value...)`` children of a perceptor, keyed by their head."""
    out = {}
    for child in expr[1:]:
        if child.__class__ is not list or not child or child[0].__class__ is not str:
            raise _Malformed("expected named sub-expressions (<key> <value>...)", child)
        out[child[0]] = child
    return out


def _child(expr: list, key: str) -> list:
    """The one ``(key ...)`` child of a perceptor."""
    child = _named(expr).get(key)
    if child is None:
        raise _Malformed(f"missing ({key} ...)", expr)
    return child


def _hinge_joint(expr: list) -> tuple[str, float]:
    """``(HJ (n <joint>)(ax <deg>))`` -> (joint name, angle rad)."""
    if len(expr) != 3:
        raise _Malformed("expected (HJ (n <joint>) (ax <deg>))", expr)
    name_expr, angle_expr = expr[1], expr[2]
    if (
        name_expr.__class__ is not list
        or len(name_expr) != 2
        or name_expr[0] != "n"
        or name_expr[1].__class__ is not str
    ):
        raise _Malformed("expected (n <joint>)", name_expr)
    # inline rather than _numbers(): ~22 joints per perception
    if angle_expr.__class__ is not list or len(angle_expr) != 2 or angle_expr[0] != "ax":
        raise _Malformed("expected (ax <deg>)", angle_expr)
    angle = float(angle_expr[1])
    if not math.isfinite(angle):
        raise _NonFinite(angle_expr)
    return name_expr[1], angle * _DEG


def _game_state(expr: list) -> dict:
    """``(GS (unum n)(team left)(t g)(pm MODE)(sl a)(sr b))`` -> the fields present.

    Keys as on the wire: ``t`` float s, ``pm`` str verbatim, ``sl``/``sr``/
    ``unum`` int, ``team`` "left"/"right". Other fields (a newer server's)
    are skipped.
    """
    out: dict = {}
    for key, child in _named(expr).items():
        if len(child) != 2:
            raise _Malformed(f"expected ({key} <value>)", child)
        value = child[1]
        if key == "t":
            out["t"] = _numbers(child, 1, "t")[0]
        elif key == "pm":
            if value.__class__ is not str:
                raise _Malformed("play mode must be an atom", child)
            out["pm"] = value
        elif key in ("sl", "sr", "unum"):
            out[key] = int(value)
        elif key == "team":
            if value not in SIDES:
                raise _Malformed(f"team side must be one of {SIDES}", child)
            out["team"] = value
    return out


def _sensor_vector(expr: list, tag: str) -> Optional[tuple[float, float, float]]:
    """``(GYR (n torso)(rt x y z))``-style: the torso's vector, None for another body."""
    name = _named(expr).get("n")
    if name is not None and (len(name) != 2 or name[1] != "torso"):
        return None
    return _numbers(_child(expr, tag), 3, tag)  # type: ignore[return-value]


def torso_axes(vector: tuple[float, float, float]) -> tuple[float, float, float]:
    """A SimSpark torso vector (x right, y forward, z up) -> the project's torso frame (x forward, y left, z up).

    SimSpark's gyro and accelerometer read in the torso body's frame, in which
    the Nao faces +y (the real server's walking recording: a forward lean
    drives ``ACC`` y negative, a lean to the left drives x positive).
    """
    x, y, z = vector
    return (y, -x, z)


class _NonFinite(_Malformed):
    """A number that is NaN or infinite: the object holding it is dropped, not the perception."""

    def __init__(self, expr: object) -> None:
        super().__init__("non-finite number", expr)


def _see(expr: list, truth: dict, dropped: list[str]) -> Vision:
    landmarks: list[LandmarkSeen] = []
    players: list[PlayerSeen] = []
    lines: list[LineSeen] = []
    ball: Optional[Polar] = None
    for entry in expr[1:]:
        if entry.__class__ is not list or not entry or entry[0].__class__ is not str:
            raise _Malformed("See entry is not a named expression", entry)
        head = entry[0]
        try:
            if head == "L":
                if len(entry) != 3:
                    raise _Malformed("a line needs exactly two (pol ...) end points", entry)
                lines.append(LineSeen(_polar(entry[1]), _polar(entry[2])))
            elif head == "P":
                player = _player(entry, dropped)
                if player.parts:
                    players.append(player)
            elif head == "B":
                if len(entry) != 2:
                    raise _Malformed("expected (B (pol d h v))", entry)
                ball = _polar(entry[1])
            elif head in TRUTH_NAMES:
                _truth(entry, truth)
            else:  # any other name is a point landmark: flags, goal posts, markers
                if len(entry) != 2:
                    raise _Malformed(f"expected ({head} (pol d h v))", entry)
                landmarks.append(LandmarkSeen(head, _polar(entry[1])))
        except _NonFinite:
            dropped.append(f"See {head}")
    return Vision(landmarks=landmarks, ball=ball, players=players, lines=lines)


def _player(entry: list, dropped: list[str]) -> PlayerSeen:
    """``(P (team T)(id n)(head (pol ...))(rlowerarm (pol ...))...)``; a part with a non-finite number is left out."""
    team: Optional[str] = None
    unum: Optional[int] = None
    parts: dict[str, Polar] = {}
    bad: list[str] = []
    for child in entry[1:]:
        if child.__class__ is not list or len(child) != 2 or child[0].__class__ is not str:
            raise _Malformed("expected (team T), (id n) or (<part> (pol d h v))", child)
        key, value = child
        if key == "team":
            if value.__class__ is not str:
                raise _Malformed("team name must be an atom", child)
            team = value
        elif key == "id":
            unum = int(value)
        else:
            try:
                parts[key] = _polar(value)
            except _NonFinite:
                bad.append(key)
    if team is None or unum is None:
        raise _Malformed("a seen player needs (team T) and (id n)", entry)
    dropped.extend(f"See P {team} {unum} {part}" for part in bad)
    return PlayerSeen(team, unum, parts)


def _hear(expr: list) -> Heard:
    """``(hear TEAM TIME self|DIR_DEG MSG)`` or the older ``(hear TIME self|DIR_DEG MSG)``."""
    if len(expr) == 5:
        team, time_atom, source, message = expr[1:]
    elif len(expr) == 4:
        team = ""
        time_atom, source, message = expr[1:]
    else:
        raise _Malformed("expected (hear [team] <time> self|<direction_deg> <message>)", expr)
    if team.__class__ is not str or message.__class__ is not str:
        raise _Malformed("hear team and message must be atoms", expr)
    is_self = source == "self"
    direction = None if is_self else float(source)
    game_time = float(time_atom)
    if not math.isfinite(game_time + (direction or 0.0)):
        raise _NonFinite(expr)
    return Heard(team, game_time, is_self, direction, message)


def _truth(expr: list, truth: dict) -> None:
    head = expr[0]
    if head == "mypos":
        truth["self_xyz"] = _numbers(expr, 3, "mypos")
    elif head == "ballpos":
        truth["ball_xyz"] = _numbers(expr, 3, "ballpos")
    else:  # myorien, degrees
        truth["self_yaw_rad"] = _numbers(expr, 1, "myorien")[0] * _DEG


def parse_perception(
    data: bytes | bytearray | memoryview | str,
    agent: AgentId,
    robot: RobotModel = NAO,
    cycle_s: float = 0.02,
) -> ParsedPerception:
    """Parse one perception of ``agent`` (the message body, without the length prefix).

    ``robot`` is the body model, for robot-specific perceptors to come; every
    ``HJ`` is kept under the server's joint name, whether or not ``robot``
    lists it (a heterogeneous Nao of type 4 also reports toe joints).
    ``cycle_s`` is the server's cycle length (0.02 s on SimSpark). ``agent``
    is copied into the Percept as given; the caller compares it with the
    returned ``side``/``unum`` when GS reports them. GS fields that are
    absent read as game time 0, play mode ``""`` and score 0.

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
    heard: list[Heard] = []
    odometry: Optional[tuple[float, float, float]] = None
    truth: dict = {}
    unknown: list[str] = []
    dropped: list[str] = []

    for expr in exprs:
        head = expr[0] if expr and expr[0].__class__ is str else None
        try:
            if head == "HJ":  # the most frequent perceptor first
                name, angle = _hinge_joint(expr)
                joints[name] = angle
            elif head == "See":
                vision = _see(expr, truth, dropped)
            elif head == "time":
                server_time = _numbers(_child(expr, "now"), 1, "now")[0]
            elif head == "GS":
                game_state.update(_game_state(expr))
            elif head == "GYR":
                vector = _sensor_vector(expr, "rt")
                if vector is not None:
                    gyro = torso_axes(vector)
            elif head == "ACC":
                vector = _sensor_vector(expr, "a")
                if vector is not None:
                    acc = torso_axes(vector)
            elif head == "hear":
                heard.append(_hear(expr))
            elif head == "ODO":
                x, y, theta_deg = _numbers(_child(expr, "p"), 3, "p")
                odometry = (x, y, theta_deg * _DEG)
            elif head in TRUTH_NAMES:
                _truth(expr, truth)
            elif head in _IGNORED:
                pass
            elif head is not None:
                unknown.append(head)
            else:
                raise _Malformed("a perceptor must start with its name", expr)
        except _NonFinite as exc:
            if head in ("time", "GS", "ODO"):  # what the whole perception hangs on
                raise PerceptionError(f"malformed {head} perceptor: {exc.reason} in {_show(exc.expr)}") from None
            # one joint, the gyro or the accelerometer (its default stands), a hear: that item only
            name = expr[1][1] if head == "HJ" and expr[1].__class__ is list and len(expr[1]) == 2 else None
            dropped.append(f"{head} {name}" if name else str(head))
        except _Malformed as exc:
            raise PerceptionError(
                f"malformed {head or 'unnamed'} perceptor: {exc.reason} in {_show(exc.expr)}"
            ) from None
        except (ValueError, TypeError) as exc:
            # float()/int() on a non-number atom or on a sub-expression
            raise PerceptionError(
                f"malformed {head} perceptor {_show(expr)}: {exc}"
            ) from None

    if server_time is None:
        raise PerceptionError("perception without (time (now <seconds>))")
    percept = Percept(
        agent=agent,
        cycle=round(server_time / cycle_s),
        server_time_s=server_time,
        game_time_s=game_state.get("t", 0.0),
        play_mode=game_state.get("pm", ""),
        score_left=game_state.get("sl", 0),
        score_right=game_state.get("sr", 0),
        joints_rad=joints,
        gyro_dps=gyro,
        acc_mps2=acc,
        vision=vision,
        heard=heard,
        odometry=odometry,
    )
    return ParsedPerception(
        percept, game_state.get("team"), game_state.get("unum"), truth or None, unknown, dropped
    )
