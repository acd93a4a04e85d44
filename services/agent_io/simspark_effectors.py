"""SimSpark effector messages for an :class:`~shared.schemas.Action`: the embedded server's, and a real rcssserver3d's.

Two dialects of the same protocol:

* ``extended`` — the embedded server (:mod:`services.simulator`) adds
  kinematic effectors for what has no walk engine yet: ``(walk vx vy
  omega_deg)``, ``(kick speed direction_deg)``, ``(getup)`` and ``(head
  pan_deg tilt_deg)`` (absolute head angles).
* ``standard`` — a real rcssserver3d 0.7 has only joint effectors. The head
  is driven by the hinge *velocity* effectors ``he1`` (pan) and ``he2``
  (tilt), in rad/s, by :class:`HeadController`; walking, kicking and
  getting up need a motion engine (a later issue), so those parts of an
  action are returned as *unavailable* for the caller to report, never
  silently dropped.

``(beam x y theta_deg)`` is common to both (x, y metres in the team frame,
theta degrees counter-clockwise; SimSpark mirrors the right team itself).

Which dialect a server speaks is visible in its perceptions: only the
embedded server sends walk odometry (``ODO``); see :func:`dialect_of`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.robots import NAO, RobotModel
from shared.schemas import Action, Percept
from shared.sexpr import effector

__all__ = [
    "DIALECTS",
    "HeadController",
    "dialect_of",
    "extended_effectors",
    "standard_effectors",
    "hinge_effector",
    "unavailable_parts",
]

DIALECTS = ("auto", "extended", "standard")


def dialect_of(percept: Percept) -> str:
    """``"extended"`` when the perception shows the embedded server's walk odometry, else ``"standard"``."""
    return "extended" if percept.odometry is not None else "standard"


def hinge_effector(joint: str) -> str:
    """SimSpark's effector of a hinge joint: the perceptor name with its ``j`` made ``e`` (``hj1`` -> ``he1``)."""
    head, sep, tail = joint.partition("j")
    if not sep:
        raise ValueError(f"{joint!r} is not a SimSpark joint perceptor name")
    return f"{head}e{tail}"


def extended_effectors(action: Action) -> list[str]:
    """The effector expressions of ``action`` for the embedded server (extension included)."""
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


@dataclass
class HeadController:
    """A proportional controller of the neck from angle targets to hinge velocities.

    ``v = clip(gain_per_s * (target - q), -max_speed, max_speed)`` rad/s per
    joint, where ``q`` is the angle the latest perception reports. The
    command acts one cycle later, so ``gain_per_s * cycle_s`` must stay well
    below 1: at 8 /s and 20 ms each cycle closes 16 % of the error, without
    overshoot. Targets are clamped to the robot's joint limits (pan positive
    left, tilt positive up, radians); the tilt is sent in the server's sign.
    """

    robot: RobotModel = NAO
    gain_per_s: float = 8.0
    max_speed_rad_s: float = 5.0

    def velocities(self, percept: Percept, pan: float, tilt: float) -> tuple[float, float]:
        """(pan, tilt) hinge velocities in the server's joint signs (rad/s) toward the targets."""
        r = self.robot
        pan = min(max(pan, r.pan_limits[0]), r.pan_limits[1])
        tilt = min(max(tilt, r.tilt_limits[0]), r.tilt_limits[1])
        q_pan = percept.joints_rad.get(r.pan_joint, 0.0)
        q_tilt = percept.joints_rad.get(r.tilt_joint, 0.0) * r.tilt_joint_sign
        v_pan = self._clip(self.gain_per_s * (pan - q_pan))
        v_tilt = self._clip(self.gain_per_s * (tilt - q_tilt)) * r.tilt_joint_sign
        return v_pan, v_tilt

    def _clip(self, v: float) -> float:
        return max(-self.max_speed_rad_s, min(self.max_speed_rad_s, v))


def unavailable_parts(action: Action) -> list[str]:
    """The parts of ``action`` a real server has no effector for yet: ``"walk"`` (a non-zero one), ``"kick"``, ``"get_up"``."""
    out = []
    if action.walk is not None and any(abs(v) > 1e-9 for v in action.walk):
        out.append("walk")
    if action.kick is not None:
        out.append("kick")
    if action.get_up:
        out.append("get_up")
    return out


def standard_effectors(
    action: Action | None, percept: Percept, head: HeadController, head_target: tuple[float, float]
) -> tuple[list[str], list[str]]:
    """Effector expressions of ``action`` for a real rcssserver3d, and the parts it cannot do.

    ``head_target`` (pan, tilt radians) is where the head should go this
    cycle (the action's, or the last one when the action sets none); the
    neck is driven there every cycle. Returns ``(expressions, unavailable)``
    where ``unavailable`` names the requested parts without an effector
    (``"walk"``, ``"kick"``, ``"get_up"``).
    """
    out: list[str] = []
    unavailable: list[str] = []
    if action is not None:
        if action.beam is not None:
            x, y, theta = action.beam
            out.append(effector("beam", x, y, math.degrees(theta)))
        unavailable = unavailable_parts(action)
    v_pan, v_tilt = head.velocities(percept, *head_target)
    r = head.robot
    out.append(effector(hinge_effector(r.pan_joint), v_pan))
    out.append(effector(hinge_effector(r.tilt_joint), v_tilt))
    return out, unavailable
