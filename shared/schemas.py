"""Every message that travels over Zenoh, in one module.

Each message is a frozen dataclass with a ``KIND`` and a ``VERSION``. On the
wire it is a msgpack map ``{"kind": KIND, "v": VERSION, <field>: <value>...}``;
nested messages are maps, tuples are arrays. :func:`decode` checks the kind,
the version and the type of every field, and raises :class:`SchemaError` (one
typed error with a clear message) for anything else: a subscriber catches that
one error, counts it and carries on.

Units: metres, seconds, radians unless a name says otherwise (``_deg``,
``_dps``). Vision angles follow the server's camera convention: azimuth
positive to the left of the camera's forward axis, elevation positive up.
Field positions are in the agent's own team frame (own goal at negative x)
unless a message says it is global (``GroundTruth``: the left team's frame).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, Optional, Union

import msgpack

__all__ = [
    "SchemaError",
    "Message",
    "encode",
    "decode",
    "AgentId",
    "Polar",
    "LandmarkSeen",
    "PlayerSeen",
    "LineSeen",
    "Vision",
    "Heard",
    "Percept",
    "Pose",
    "BallEstimate",
    "PlayerEstimate",
    "WorldModel",
    "Action",
    "Say",
    "Hear",
    "SayRejected",
    "TeamReport",
    "EstimateLog",
    "AgentTruth",
    "GroundTruth",
    "GameClock",
    "ServiceStatus",
    "TeamAgreement",
]

SIDES = ("left", "right")


class SchemaError(ValueError):
    """A payload that is not a valid message of the expected kind.

    ``reason`` says what is wrong and ``path`` where (``percept.vision.ball[1]``).
    """

    def __init__(self, reason: str, path: str = "") -> None:
        self.reason = reason
        self.path = path
        super().__init__(f"{path}: {reason}" if path else reason)


# A polar observation (distance m, azimuth rad, elevation rad) in the camera frame.
Polar = tuple[float, float, float]


class Message:
    """Base of every wire message (a frozen dataclass with KIND and VERSION)."""

    KIND: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1

    def encode(self) -> bytes:
        return encode(self)


# --- identity -----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class AgentId(Message):
    """One agent: its team name, player number (1..11) and side of the field."""

    KIND: ClassVar[str] = "agent_id"
    team: str
    unum: int
    side: str = "left"

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise SchemaError(f"side must be one of {SIDES}, got {self.side!r}", "side")
        if not 1 <= self.unum <= 99:
            raise SchemaError(f"unum must be 1..99, got {self.unum}", "unum")


# --- perception ---------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LandmarkSeen(Message):
    """A named landmark (flag, goal post, marker) seen at ``polar``."""

    KIND: ClassVar[str] = "landmark_seen"
    name: str
    polar: Polar


@dataclass(frozen=True, slots=True)
class PlayerSeen(Message):
    """A robot seen: its team name, player number and the body parts in view."""

    KIND: ClassVar[str] = "player_seen"
    team: str
    unum: int
    parts: dict[str, Polar]


@dataclass(frozen=True, slots=True)
class LineSeen(Message):
    """A field line segment seen (clipped to the view cone), its two end points."""

    KIND: ClassVar[str] = "line_seen"
    a: Polar
    b: Polar


@dataclass(frozen=True, slots=True)
class Vision(Message):
    """One vision frame: everything in the camera's view cone, camera frame."""

    KIND: ClassVar[str] = "vision"
    landmarks: list[LandmarkSeen] = field(default_factory=list)
    ball: Optional[Polar] = None
    players: list[PlayerSeen] = field(default_factory=list)
    lines: list[LineSeen] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class Heard(Message):
    """A message the server delivered to this agent (``(hear ...)`` on SimSpark).

    ``direction_deg`` is the speaker's bearing in the listener's team frame,
    None when the listener is the speaker (``self``).
    """

    KIND: ClassVar[str] = "heard"
    team: str
    game_time_s: float
    is_self: bool
    direction_deg: Optional[float]
    message: str


@dataclass(frozen=True, slots=True)
class Percept(Message):
    """What one agent perceived in one server cycle.

    ``cycle`` is the server's cycle number (``round(server_time_s / 0.02)`` on
    SimSpark). ``joints_rad`` maps the server's joint names to angles (radians).
    ``gyro_dps`` is the torso's angular rate (deg/s), ``acc_mps2`` its
    accelerometer (m/s^2, gravity included: (0, 0, 9.81) upright at rest).
    ``odometry`` is the walk engine's own integrated pose (x m, y m, theta rad)
    in an arbitrary odometry frame, when the server provides one (the embedded
    server does); a localizer uses only differences of it.
    """

    KIND: ClassVar[str] = "percept"
    agent: AgentId
    cycle: int
    server_time_s: float
    game_time_s: float
    play_mode: str
    score_left: int = 0
    score_right: int = 0
    joints_rad: dict[str, float] = field(default_factory=dict)
    gyro_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_mps2: tuple[float, float, float] = (0.0, 0.0, 9.81)
    vision: Optional[Vision] = None
    heard: list[Heard] = field(default_factory=list)
    odometry: Optional[tuple[float, float, float]] = None


# --- estimates ----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Pose(Message):
    """A self-localization estimate: the body's ground pose in the team frame.

    ``cov`` is the row-major 3x3 covariance of (x m, y m, theta rad);
    ``confidence`` in [0, 1]. ``tilt``: the torso's (roll, pitch) in radians
    at this percept as the localizer estimated it (gyro, accelerometer and the
    frame's ground plane; roll positive = left side up, pitch positive = nose
    down), for the other consumers of the same percept's camera chain; None
    when not given.
    """

    KIND: ClassVar[str] = "pose"
    agent: AgentId
    cycle: int
    x: float
    y: float
    theta: float
    cov: tuple[float, ...] = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0)
    confidence: float = 0.0
    tilt: Optional[tuple[float, float]] = None


@dataclass(frozen=True, slots=True)
class BallEstimate(Message):
    """The ball in the team frame: position (m), velocity (m/s), 4x4 covariance row-major."""

    KIND: ClassVar[str] = "ball_estimate"
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    cov: tuple[float, ...] = ()
    age_s: float = 0.0
    seen: bool = False


@dataclass(frozen=True, slots=True)
class PlayerEstimate(Message):
    """Another player in the team frame; ``teammate`` is True for our own team."""

    KIND: ClassVar[str] = "player_estimate"
    team: str
    unum: int
    teammate: bool
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    cov: tuple[float, ...] = ()
    age_s: float = 0.0
    lost: bool = False


@dataclass(frozen=True, slots=True)
class WorldModel(Message):
    """One agent's view of the world in one cycle (ball and players)."""

    KIND: ClassVar[str] = "world"
    agent: AgentId
    cycle: int
    ball: Optional[BallEstimate] = None
    players: list[PlayerEstimate] = field(default_factory=list)


# --- decisions ----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Action(Message):
    """What one agent does in answer to the percept of ``cycle``.

    ``walk``: (vx m/s forward, vy m/s left, omega rad/s counter-clockwise), body frame.
    ``kick``: (speed m/s, direction rad relative to the body heading).
    ``head``: target (pan rad, positive left; tilt rad, positive up).
    ``beam``: (x m, y m, theta rad) in the team frame, before kick-off only.
    ``get_up``: start the get-up motion when fallen.
    ``kick_foot``: the leg that kicks, "left" or "right" (None: the motion's choice), where the robot
    kicks with a foot (the T1 on rcssservermj; the embedded server kicks from the body's centre).
    """

    KIND: ClassVar[str] = "action"
    agent: AgentId
    cycle: int
    walk: Optional[tuple[float, float, float]] = None
    kick: Optional[tuple[float, float]] = None
    head: Optional[tuple[float, float]] = None
    beam: Optional[tuple[float, float, float]] = None
    get_up: bool = False
    kick_foot: Optional[str] = None

    def __post_init__(self) -> None:
        if self.kick_foot not in (None, "left", "right"):
            raise SchemaError(f"kick_foot must be 'left', 'right' or null, got {self.kick_foot!r}", "kick_foot")


# --- team channel -------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Say(Message):
    """An agent asks to say ``message`` (at most 20 characters on SimSpark) in ``cycle``."""

    KIND: ClassVar[str] = "say"
    agent: AgentId
    cycle: int
    message: str


@dataclass(frozen=True, slots=True)
class Hear(Message):
    """A message delivered to ``listener`` in ``cycle`` (the cycle after it was said).

    ``speaker_unum`` is known to the channel emulator; a real server does not
    tell it (None). ``direction_deg`` as in :class:`Heard`.
    """

    KIND: ClassVar[str] = "hear"
    listener: AgentId
    cycle: int
    team: str
    game_time_s: float
    is_self: bool
    direction_deg: Optional[float]
    message: str
    speaker_unum: Optional[int] = None


@dataclass(frozen=True, slots=True)
class SayRejected(Message):
    """Why a :class:`Say` was refused (``too_long``, ``bad_character``, ``empty``, ...)."""

    KIND: ClassVar[str] = "say_rejected"
    agent: AgentId
    cycle: int
    message: str
    reason: str


@dataclass(frozen=True, slots=True)
class TeamReport(Message):
    """A teammate's 20-byte message as decoded by the listener (``listener``).

    ``cycle`` is the cycle it was heard in, ``age_s`` how old its content was
    then (the channel's delay). Positions are in the team frame; ``roles``
    are :class:`shared.team_message.Role` codes, one per player 1..11.
    """

    KIND: ClassVar[str] = "team_report"
    listener: AgentId
    cycle: int
    sender: int
    age_s: float
    fallen: bool = False
    sees_ball: bool = False
    position_confident: bool = False
    ball: Optional[tuple[float, float]] = None
    position: Optional[tuple[float, float]] = None
    roles: list[int] = field(default_factory=list)
    vote_hero: Optional[int] = None
    vote_weight: float = 0.0
    slot_counter: int = 0


@dataclass(frozen=True, slots=True)
class EstimateLog(Message):
    """A batch of one agent's recent estimates, for evaluation tools (not for decisions).

    ``what`` is ``"pose"`` (values: x m, y m, theta rad, confidence) or
    ``"ball"`` (values: x m, y m, vx m/s, vy m/s, seen 1/0), in the agent's
    team frame, one row per cycle of ``cycles``. Batching keeps evaluation
    from doubling the traffic of a game.
    """

    KIND: ClassVar[str] = "estimate_log"
    agent: AgentId
    what: str
    cycles: list[int] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)


# --- game level ---------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class AgentTruth(Message):
    """An agent's true state, global frame (left team's): body ground pose, head pan."""

    KIND: ClassVar[str] = "agent_truth"
    team: str
    side: str
    unum: int
    x: float
    y: float
    theta: float
    head_pan: float = 0.0
    head_tilt: float = 0.0
    fallen: bool = False
    vx: float = 0.0
    vy: float = 0.0


@dataclass(frozen=True, slots=True)
class AgentTruthReport(Message):
    """One agent's true pose in one cycle, as a server that tells its agents sends it (rcssservermj).

    agent_io strips the truth from the percept and publishes it here, on the
    agent's game-level truth key (:func:`shared.keys.agent_truth`), for the
    evaluation only; a game-level service merges these into ``GroundTruth``.
    """

    KIND: ClassVar[str] = "agent_truth_report"
    cycle: int
    sim_time_s: float
    truth: AgentTruth


@dataclass(frozen=True, slots=True)
class GroundTruth(Message):
    """The true world in one cycle, global frame: for evaluation tools only."""

    KIND: ClassVar[str] = "truth"
    cycle: int
    sim_time_s: float
    game_time_s: float
    play_mode: str
    ball: tuple[float, float, float]
    ball_velocity: tuple[float, float, float]
    agents: list[AgentTruth] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class TrainerCommand(Message):
    """A command for the server's monitor/trainer port, as the server spells it (e.g. ``(dropBall)``)."""

    KIND: ClassVar[str] = "trainer_command"
    command: str


@dataclass(frozen=True, slots=True)
class GameClock(Message):
    """The game clock and score, published by the server each cycle."""

    KIND: ClassVar[str] = "clock"
    cycle: int
    sim_time_s: float
    game_time_s: float
    play_mode: str
    score_left: int = 0
    score_right: int = 0
    team_left: str = ""
    team_right: str = ""
    late_cycles: int = 0
    connected_left: int = 0
    connected_right: int = 0


@dataclass(frozen=True, slots=True)
class ServiceStatus(Message):
    """A service's health: counters (percepts published, decode errors, ...) and uptime."""

    KIND: ClassVar[str] = "status"
    service: str
    instance: str
    pid: int
    uptime_s: float
    counters: dict[str, int] = field(default_factory=dict)
    gauges: dict[str, float] = field(default_factory=dict)
    last_error: str = ""


@dataclass(frozen=True, slots=True)
class TeamAgreement(Message):
    """What a team has agreed on in one cycle, as its observer reconstructs it from the channel.

    ``hero_by_agent``: per listener unum (as a string key), the Hero that
    agent elects from the votes it has heard (0: no Hero). ``heroes_claimed``:
    how many players' own latest messages name themselves HERO in the roles
    field. ``role_conflicts``: how many claimed roles do not fit one formation
    (a second Hero or goalie, more players on a line than any formation has
    slots). ``agreed``: every listener elects the same Hero (not none).
    ``agreement_s``: the time the last completed agreement episode took (from
    a change of any agent's Hero to the first cycle all agree), None before
    the first.
    """

    KIND: ClassVar[str] = "team_agreement"
    team: str
    cycle: int
    hero_by_agent: dict[str, int] = field(default_factory=dict)
    heroes_claimed: int = 0
    role_conflicts: int = 0
    agreed: bool = False
    agreement_s: Optional[float] = None


# --- encoding -----------------------------------------------------------------

_REGISTRY: dict[str, type] = {}
_HINTS: dict[type, dict[str, Any]] = {}


def _register() -> None:
    for obj in list(globals().values()):
        if isinstance(obj, type) and issubclass(obj, Message) and obj is not Message:
            _REGISTRY[obj.KIND] = obj
            _HINTS[obj] = typing.get_type_hints(obj)
    for cls in _HINTS:
        _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    for cls, hints in _HINTS.items():
        _FIELD_SPECS[cls] = tuple(
            (
                f.name,
                _compile(hints[f.name]),
                f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING,
            )
            for f in dataclasses.fields(cls)
        )


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _to_wire(value: Any) -> Any:
    t = type(value)
    if t in _FIELD_NAMES:
        return {name: _to_wire(getattr(value, name)) for name in _FIELD_NAMES[t]}
    if t is tuple:
        # Tuples of numbers are the common case (polars, covariances): no recursion needed.
        for v in value:
            if type(v) not in (float, int):
                return [_to_wire(v) for v in value]
        return value
    if t is list:
        return [_to_wire(v) for v in value]
    if t is dict:
        return {k: _to_wire(v) for k, v in value.items()}
    return value


def encode(message: Message) -> bytes:
    """The msgpack bytes of ``message``, with its kind and version."""
    body = _to_wire(message)
    body["kind"] = message.KIND
    body["v"] = message.VERSION
    return msgpack.packb(body, use_bin_type=True)


_NONE = type(None)
_NUMBER_TYPES = frozenset((float, int))
_CONVERTERS: dict[Any, Any] = {}


def _type_name(value: Any) -> str:
    return type(value).__name__


def _at(exc: SchemaError, prefix: str) -> SchemaError:
    """The same error with ``prefix`` put in front of its path (paths are built only on errors)."""
    path = exc.path
    if not path:
        return SchemaError(exc.reason, prefix)
    return SchemaError(exc.reason, prefix + path if path.startswith("[") else f"{prefix}.{path}")


def _compile(tp: Any):
    """A function value -> checked value for type annotation ``tp``, built once per type.

    Converters raise :class:`SchemaError` with a path relative to the value.
    """
    if tp not in _CONVERTERS:
        _CONVERTERS[tp] = _build(tp)
    return _CONVERTERS[tp]


def _build(tp: Any):
    if tp is float:
        def conv_float(value):
            t = type(value)
            if t is float:
                return value
            if t is int:
                return float(value)
            raise SchemaError(f"expected a number, got {_type_name(value)}")
        return conv_float
    if tp in (int, str, bool):
        label = {int: "an integer", str: "a string", bool: "a boolean"}[tp]

        def conv_exact(value, tp=tp, label=label):
            if type(value) is tp:
                return value
            raise SchemaError(f"expected {label}, got {_type_name(value)}")
        return conv_exact
    if isinstance(tp, type) and issubclass(tp, Message):
        return lambda value: _from_wire(tp, value)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (Union, types.UnionType):
        inner = [a for a in args if a is not _NONE]
        if len(inner) != 1 or _NONE not in args:  # pragma: no cover - schema bug
            raise TypeError(f"unsupported union {tp!r}")
        inner_conv = _compile(inner[0])

        def conv_optional(value):
            return None if value is None else inner_conv(value)
        return conv_optional
    if origin is tuple and (len(args) == 2 and args[1] is Ellipsis or all(a is float for a in args)):
        n = None if args[-1] is Ellipsis else len(args)
        if args[0] is not float:  # pragma: no cover - schema bug
            raise TypeError(f"unsupported tuple {tp!r}")
        what = "numbers" if n is None else f"{n} numbers"

        def conv_float_tuple(value):
            if (
                type(value) not in (list, tuple)
                or (n is not None and len(value) != n)
                or not _NUMBER_TYPES.issuperset(map(type, value))
            ):
                raise SchemaError(f"expected an array of {what}, got {value!r:.60}")
            return tuple(map(float, value))
        return conv_float_tuple
    if origin is list:
        item = _compile(args[0])

        def conv_list(value):
            if type(value) not in (list, tuple):
                raise SchemaError(f"expected an array, got {_type_name(value)}")
            out = []
            for i, v in enumerate(value):
                try:
                    out.append(item(v))
                except SchemaError as exc:
                    raise _at(exc, f"[{i}]") from None
            return out
        return conv_list
    if origin is dict:
        item = _compile(args[1])

        def conv_dict(value):
            if type(value) is not dict:
                raise SchemaError(f"expected a map, got {_type_name(value)}")
            out = {}
            for k, v in value.items():
                if type(k) is not str:
                    raise SchemaError("map keys must be strings")
                try:
                    out[k] = item(v)
                except SchemaError as exc:
                    raise _at(exc, str(k)) from None
            return out
        return conv_dict
    raise TypeError(f"unsupported schema type {tp!r}")  # pragma: no cover - schema bug


# Per message class: a tuple of (field name, converter, required) built at import.
_FIELD_SPECS: dict[type, tuple] = {}


def _from_wire(cls: type, obj: Any) -> Any:
    if type(obj) is not dict:
        raise SchemaError(f"expected a map, got {_type_name(obj)}")
    kwargs = {}
    for name, conv, required in _FIELD_SPECS[cls]:
        if name in obj:
            try:
                kwargs[name] = conv(obj[name])
            except SchemaError as exc:
                raise _at(exc, name) from None
        elif required:
            raise SchemaError("missing field", name)
    try:
        return cls(**kwargs)
    except SchemaError:
        raise
    except (TypeError, ValueError) as exc:
        raise SchemaError(str(exc)) from None


def decode(payload: bytes | bytearray | memoryview, expected: type | None = None) -> Any:
    """Decode a wire payload into its message; ``expected`` restricts the kind.

    Raises :class:`SchemaError` for bytes that are not msgpack, an unknown or
    unexpected kind, a version from the future, or a field of the wrong type.
    """
    try:
        obj = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise SchemaError(f"not a msgpack payload ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise SchemaError(f"expected a message map, got {type(obj).__name__}")
    kind = obj.pop("kind", None)
    version = obj.pop("v", None)
    cls = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise SchemaError(f"unknown message kind {kind!r}")
    if expected is not None and cls is not expected:
        raise SchemaError(f"expected a {expected.KIND!r} message, got {kind!r}")
    if not isinstance(version, int) or version < 1 or version > cls.VERSION:
        raise SchemaError(f"unsupported {kind} version {version!r} (this build reads up to {cls.VERSION})")
    try:
        return _from_wire(cls, obj)
    except SchemaError as exc:
        raise _at(exc, kind) from None


_register()
