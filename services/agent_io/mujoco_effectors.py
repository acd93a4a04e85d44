"""rcssservermj effector messages: joint targets with gains, beam, say, and a guard.

What an agent sends each cycle (``../shared/spec/rcssservermj.md``), one
message per perception in sync mode, S-expressions separated by single
spaces (the server splits on spaces only: a tab makes a command vanish):

* a joint target per actuator, ``(<actuator> q_deg dq_deg_s kp kd tau)``:
  the server applies ``kp (q - q_now) + kd (dq - dq_now) + tau`` with
  angles converted to radians, so ``kp`` is N m/rad and ``kd`` N m s/rad.
  The server resets every gain whenever an agent joins or leaves, so the
  *full* posture goes out every cycle (:func:`standing_command`);
* ``(beam x y theta_deg)`` in BeforeKickOff or after a goal (:func:`beam`);
* ``(SPK say <volume_percent> <base64>)``, at most 10 payload bytes
  (:func:`say`).

An actuator name the robot model does not have raises inside the server
and stops the simulation for *everyone*, so :func:`check_message` vets a
whole outgoing message against the :class:`~shared.robots.RobotModel`
before it is sent (:func:`agent_message` builds and vets one).

There is no walk or kick effector on rcssservermj: walking and kicking
need a motion engine that produces joint targets (a later issue).

Angles given to this module are radians in our conventions (head pan
positive left, tilt positive up; headings counter-clockwise, team frame);
what goes on the wire is degrees in the server's joint signs.
"""

from __future__ import annotations

import base64
import binascii
import math
import re
from collections.abc import Iterable

from shared.field import wrap_angle
from shared.robots import T1, RobotModel
from shared.schemas import SIDES
from shared.sexpr import SExprError, effector, parse

from services.agent_io.mujoco_percept import MAX_SAY_BYTES

__all__ = [
    "EffectorError",
    "EncodeError",
    "MAX_SAY_BYTES",
    "init_message",
    "joint_command",
    "standing_command",
    "beam",
    "say",
    "check_message",
    "agent_message",
]

# What the server's parser reads as one message: printable ASCII, single spaces.
_UNSENDABLE = re.compile(r"[^\x20-\x7e]")


class EffectorError(ValueError):
    """A command that must not reach the server (it would stop it, or be dropped or changed)."""


class EncodeError(EffectorError):
    """A say payload the server would not deliver (empty, or longer than 10 bytes)."""


def _finite(value: float, what: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise EffectorError(f"{what} must be finite, got {value!r}")
    return value


def init_message(robot: RobotModel, team: str, unum: int) -> str:
    """``(init <model> <team> <unum>)``, the first message of a connection.

    The server takes ``unum`` modulo 100; the first team to connect plays
    left, the second right, a third is refused.
    """
    if not robot.server_model:
        raise EffectorError(f"robot {robot.name!r} has no rcssservermj model name")
    if not 1 <= unum <= 99:
        raise EffectorError(f"unum must be 1..99, got {unum}")
    try:
        return effector("init", robot.server_model, team, int(unum))
    except SExprError as exc:
        raise EffectorError(f"cannot write init for team {team!r}: {exc.reason}") from None


def joint_command(
    actuator: str, q_rad: float, kp: float, kd: float, dq_rad_s: float = 0.0, tau: float = 0.0
) -> str:
    """``(<actuator> q_deg dq_deg_s kp kd tau)``: one PD target (radians in, degrees out).

    Does not check the actuator name: :func:`check_message` does, against
    the robot model, for the whole message.
    """
    if kp < 0 or kd < 0:
        raise EffectorError(f"{actuator}: gains must be >= 0, got kp={kp} kd={kd}")
    q_deg = math.degrees(_finite(q_rad, f"{actuator} target"))
    dq_deg = math.degrees(_finite(dq_rad_s, f"{actuator} target velocity"))
    return effector(
        actuator, q_deg, dq_deg, _finite(kp, "kp"), _finite(kd, "kd"), _finite(tau, "tau")
    )


def standing_command(robot: RobotModel = T1, head_pan: float = 0.0, head_tilt: float = 0.0) -> str:
    """Every actuator of ``robot`` at its standing target, the head at (pan, tilt).

    ``head_pan`` (positive left) and ``head_tilt`` (positive up) are
    radians, clamped to the robot's joint limits (the joint stops there
    anyway); the tilt is sent in the server's joint sign. Gains are the
    posture's (T1: legs and waist kp 150 / kd 3, arms and head kp 30 /
    kd 1). Sent in full every cycle, as the server may have reset them.
    """
    if not robot.standing_posture:
        raise EffectorError(f"robot {robot.name!r} has no joint-target standing posture")
    pan = min(max(_finite(head_pan, "head pan"), robot.pan_limits[0]), robot.pan_limits[1])
    tilt = min(max(_finite(head_tilt, "head tilt"), robot.tilt_limits[0]), robot.tilt_limits[1])
    head = {robot.pan_actuator: pan, robot.tilt_actuator: tilt / robot.tilt_joint_sign}
    return "".join(
        joint_command(t.actuator, head.get(t.actuator, t.q_rad), t.kp, t.kd)
        for t in robot.standing_posture
    )


def beam(x: float, y: float, theta: float, side: str) -> str:
    """``(beam ...)`` that puts the robot at (x, y, theta) of its team frame.

    Team frame: own goal at negative x (metres), theta counter-clockwise
    from +x (radians). The server forces the left team's x negative and
    the right team's x positive, takes y in the global frame (unmirrored)
    and adds 180 deg to the right team's theta; so a right-team robot
    sends (-x, -y, theta). A beam into the opponent half (x > 0) would be
    moved by the server into the own half: it raises instead.
    """
    if side not in SIDES:
        raise EffectorError(f"side must be one of {SIDES}, got {side!r}")
    x, y = _finite(x, "beam x"), _finite(y, "beam y")
    theta_deg = math.degrees(wrap_angle(_finite(theta, "beam theta")))
    if x > 0.0:
        raise EffectorError(f"beam x must be <= 0 in the team frame (own half), got {x}")
    if side == "right":
        x, y = -x, -y
    return effector("beam", x, y, theta_deg)


def say(payload: bytes, volume_percent: float = 100.0, robot: RobotModel = T1) -> str:
    """``(SPK say <volume_percent> <base64>)`` for 1..10 payload bytes.

    Raises :class:`EncodeError` for an empty or longer payload (the server
    would send nothing, or drop it silently) and :class:`EffectorError`
    for a volume outside (0, 100] (0 sends nothing; above 100 is cut to 100).
    """
    if not robot.speaker:
        raise EffectorError(f"robot {robot.name!r} has no speaker")
    payload = bytes(payload)
    if not 1 <= len(payload) <= MAX_SAY_BYTES:
        raise EncodeError(f"a say carries 1..{MAX_SAY_BYTES} bytes, got {len(payload)}")
    volume = _finite(volume_percent, "volume")
    if not 0.0 < volume <= 100.0:
        raise EffectorError(f"volume must be in (0, 100] percent, got {volume}")
    return effector("SPK", robot.speaker, volume, base64.b64encode(payload).decode("ascii"))


def _numbers(expr: list, what: str) -> None:
    for atom in expr[1:]:
        if atom.__class__ is not str:
            raise EffectorError(f"{what}: expected numbers, got a sub-expression")
        try:
            _finite(float(atom), what)
        except ValueError:
            raise EffectorError(f"{what}: {atom!r} is not a finite number") from None


def check_message(message: str | bytes, robot: RobotModel = T1) -> None:
    """Raise :class:`EffectorError` unless every command of ``message`` is one ``robot`` accepts.

    Accepted: ``(syn)``, ``(beam x y theta)``, ``(SPK <speaker> <volume>
    <base64 of 1..10 bytes>)`` and ``(<actuator> q dq kp kd tau)`` for an
    actuator of ``robot``, numbers finite, printable ASCII with single
    spaces. Anything else is refused: an unknown six-element command stops
    the server for everyone, and the rest would be dropped unseen.
    """
    text = message.decode("latin-1") if isinstance(message, (bytes, bytearray)) else message
    bad = _UNSENDABLE.search(text)
    if bad is not None:
        raise EffectorError(
            f"character 0x{ord(bad.group()):02x} at offset {bad.start()}: the server reads"
            " printable ASCII separated by single spaces only"
        )
    try:
        exprs = parse(text)
    except SExprError as exc:
        raise EffectorError(f"not an S-expression message: {exc}") from None
    actuators = frozenset(robot.actuators)
    for expr in exprs:
        head = expr[0] if expr and expr[0].__class__ is str else None
        if head == "syn" and len(expr) == 1:
            continue
        if head == "beam" and len(expr) == 4:
            _numbers(expr, "beam")
        elif head == "SPK":
            _check_say(expr, robot)
        elif head in actuators and len(expr) == 6:
            _numbers(expr, head)
        elif head is not None and len(expr) == 6:
            raise EffectorError(
                f"actuator {head!r} is not in the {robot.name} model: the server would stop"
                f" for everyone (known: {' '.join(robot.actuators) or 'none'})"
            )
        else:
            raise EffectorError(f"not a command rcssservermj accepts: {_text_of(expr)}")


def _check_say(expr: list, robot: RobotModel) -> None:
    if len(expr) != 4 or any(atom.__class__ is not str for atom in expr):
        raise EffectorError(f"expected (SPK {robot.speaker} <volume> <base64>), got {_text_of(expr)}")
    if expr[1] != robot.speaker:
        raise EffectorError(f"speaker {expr[1]!r} is not the {robot.name}'s ({robot.speaker!r})")
    _numbers(["SPK", expr[2]], "say volume")
    if not 0.0 < float(expr[2]) <= 100.0:
        raise EffectorError(f"say volume must be in (0, 100] percent, got {expr[2]}")
    try:
        size = len(base64.b64decode(expr[3], validate=True))
    except (binascii.Error, ValueError):
        raise EffectorError(f"say message {expr[3]!r} is not base64") from None
    if not 1 <= size <= MAX_SAY_BYTES:
        raise EncodeError(f"a say carries 1..{MAX_SAY_BYTES} bytes, got {size}")


def _text_of(expr: list, limit: int = 80) -> str:
    """A short text of a parsed expression for error messages."""
    def write(e: object) -> str:
        return "(" + " ".join(write(c) for c in e) + ")" if isinstance(e, list) else str(e)

    text = write(expr)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def agent_message(parts: Iterable[str], robot: RobotModel = T1) -> bytes:
    """The commands ``parts`` as one message body (without length prefix), vetted by :func:`check_message`."""
    text = "".join(parts)
    check_message(text, robot)
    return text.encode("ascii")
