"""What a robot's motion layer can do, as measured on the real server: the capability profile.

The motion core of a robot (``services/motion`` for the T1) is measured by
``apollo3d bench walk --server rcssservermj --write-profile`` on the live
server; the figures it writes (``shared/profiles/<robot>.json``) are what
the rest of the team plans with:

* the coordinator caps its walk commands at the measured top speed and turn
  rate (:func:`behaviour_limits`), so a plan never asks for a speed the robot
  does not reach;
* the embedded world, when it stands in for this robot
  (``[simulator] motion_profile = "T1"``), moves its robots at the same speeds,
  accelerations, kick figures and get-up time (:func:`world_overrides`), so
  that tactics tuned there carry over to the real server.

Units: m/s, rad/s, m/s², rad/s², s, m. ``kick`` and ``getup`` are None while
the robot has no such motion.
"""

from __future__ import annotations

import json
import math
from dataclasses import MISSING, dataclass
from pathlib import Path
from typing import Any

__all__ = ["MotionProfile", "load_profile", "profile_path", "behaviour_limits", "hero_kick", "world_overrides",
           "PROFILE_DIR"]

PROFILE_DIR = Path(__file__).with_name("profiles")


@dataclass(frozen=True)
class MotionProfile:
    robot: str
    #: sustained speeds (m/s, positive) and turn rate (rad/s) at the top commands
    forward_mps: float
    backward_mps: float
    sideways_mps: float
    turn_rps: float
    #: the walk's acceleration limits (m/s², rad/s²)
    accel_mps2: float
    turn_accel_rps2: float
    #: median get-up time (s) from the front and from the back, or None
    getup_front_s: float | None = None
    getup_back_s: float | None = None
    #: the kick's top ball speed (m/s), median roll (m), time from the command to walking again (s)
    kick_max_speed_mps: float | None = None
    kick_distance_m: float | None = None
    kick_duration_s: float | None = None
    #: where the ball must lie for a straight kick with the left foot (x forward, y left of the torso's floor
    #: point, m; the right foot's is mirrored), and the seconds from the kick's start to the foot meeting it
    kick_spot_m: tuple[float, float] | None = None
    kick_contact_s: float | None = None
    #: how the figures were measured (command, date, commit, seed)
    measured_by: dict | None = None

    def __post_init__(self) -> None:
        for name in ("forward_mps", "backward_mps", "sideways_mps", "turn_rps", "accel_mps2", "turn_accel_rps2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"motion profile of {self.robot!r}: {name} must be a positive number, got {v!r}")
        if self.kick_spot_m is not None:
            spot = tuple(self.kick_spot_m)
            if len(spot) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in spot) or spot[0] <= 0.0:
                raise ValueError(f"motion profile of {self.robot!r}: kick_spot_m must be [x > 0, y] in metres, got {self.kick_spot_m!r}")
            object.__setattr__(self, "kick_spot_m", (float(spot[0]), float(spot[1])))
        for name in ("getup_front_s", "getup_back_s", "kick_max_speed_mps", "kick_distance_m", "kick_duration_s",
                     "kick_contact_s"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"motion profile of {self.robot!r}: {name} must be a positive number or null, got {v!r}")

    @property
    def getup_s(self) -> float | None:
        """The mean of the two get-up times, or the one that exists."""
        times = [t for t in (self.getup_front_s, self.getup_back_s) if t is not None]
        return sum(times) / len(times) if times else None

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "MotionProfile":
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown motion profile keys {unknown}; known: {sorted(known)}")
        try:
            return cls(**data)
        except TypeError as exc:
            required = sorted(k for k, f in cls.__dataclass_fields__.items() if f.default is MISSING)
            raise ValueError(f"a motion profile needs {required} ({exc})") from None

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def profile_path(robot: str) -> Path:
    return PROFILE_DIR / f"{robot.lower()}.json"


def load_profile(robot: str) -> MotionProfile | None:
    """The measured profile of ``robot`` ("T1"), or None when none has been measured."""
    path = profile_path(robot)
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not JSON ({exc}); measure it again: apollo3d bench walk --write-profile") from None
    return MotionProfile.from_dict(data)


def behaviour_limits(profile: MotionProfile) -> dict[str, float]:
    """The coordinator's walk limits (:class:`services.coordinator.skeleton_behaviour.BehaviourParams`)."""
    return {"max_speed": profile.forward_mps, "max_turn": profile.turn_rps}


#: the kick window's half size about the kick spot (m): the walk stops within a few centimetres of where
#: it was sent, and a ball hit this far off the foot's centre still goes (the kick's offline trials
#: perturb it by 2 cm)
KICK_WINDOW_M = 0.04
#: how far (m) a walking T1 told to stop steps on (5-12 cm in bench walk's approaches)
KICK_STOP_DRIFT_M = 0.08
#: the most the body may face away from the aim for a straight kick (rad): the kick's direction target
KICK_FACING_RAD = math.radians(8.0)


def hero_kick(profile: MotionProfile, kick_speed_mps: float) -> dict[str, float]:
    """The Hero's kick parameters (:class:`services.coordinator.hero_behaviour.HeroParams`) for this robot's
    measured kick; empty without one."""
    if profile.kick_spot_m is None or profile.kick_max_speed_mps is None:
        return {}
    x, y = profile.kick_spot_m
    out = {
        "approach_behind_m": x,
        "kick_reach_min_m": x - KICK_WINDOW_M,
        # a ball this much farther is asked for too: the walk steps on 5-12 cm toward it while it stops
        "kick_reach_max_m": x + KICK_WINDOW_M + KICK_STOP_DRIFT_M,
        "kick_lateral_m": KICK_WINDOW_M,
        "kick_foot_offset_m": abs(y),
        "kick_max_angle_rad": KICK_FACING_RAD,
        "kick_speed_mps": min(kick_speed_mps, profile.kick_max_speed_mps),
    }
    if profile.kick_contact_s is not None:
        out["kick_windup_s"] = profile.kick_contact_s
    return out


def world_overrides(profile: MotionProfile) -> dict[str, float]:
    """The embedded world's parameters (:class:`services.simulator.world.WorldParams`) that stand in for this robot."""
    out = {
        "max_forward_mps": profile.forward_mps,
        "max_backward_mps": profile.backward_mps,
        "max_sideways_mps": profile.sideways_mps,
        "max_turn_rps": profile.turn_rps,
        "linear_accel_mps2": profile.accel_mps2,
        "turn_accel_rps2": profile.turn_accel_rps2,
    }
    if profile.getup_s is not None:
        out["get_up_s"] = profile.getup_s
    if profile.kick_max_speed_mps is not None:
        out["kick_max_speed_mps"] = profile.kick_max_speed_mps
    if profile.kick_duration_s is not None:
        out["kick_duration_s"] = profile.kick_duration_s
    return out
