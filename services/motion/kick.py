"""The T1's kick: a keyframe motion of one leg from the walk's stance, its ball spot and its speed.

A kick is a short sequence of poses played with stiff PD targets, as the get-up is
(:mod:`.getup`): between two keyframes the joint targets follow a raised-cosine blend over the
keyframe's duration, the velocity targets that blend's derivative (so the damping term does not
brake a fast swing). It starts from the joints measured when it starts (the walk has stopped, so
the robot stands in :meth:`Walk.stance_deg`) and its last keyframe is that stance; the walk takes
over from there (:meth:`Walk.reset` with the measured joints).

Keyframes are Cartesian, in the stance's frame, so that they survive a change of the walk's
stance: each one names offsets (m, rad) of the torso and of the kicking foot from where they are in
the stance, and the leg IK (:mod:`.ik`) turns them into joint angles once, at construction:

* ``shift`` (0..1.3): the weight shift; the whole body's centre of mass (from the MJCF's masses,
  :func:`.t1_model.com_in_torso`) goes this fraction of the way from where it stands in the stance
  to over the support sole's centre, the torso moving until it is there (four passes of IK and
  CoM); ``torso_x``, ``torso_y`` (positive toward the support leg) move that CoM goal, ``torso_z``
  the torso's height; ``torso_roll`` (positive leans toward the support leg) and ``torso_pitch``
  (positive nose down) turn the torso on top of the walk's ``torso_pitch``;
* ``foot_x`` (forward), ``foot_y`` (positive outward), ``foot_z`` (up) of the kicking foot's sole
  centre, ``foot_pitch`` (positive toes down), ``foot_yaw`` (positive toes outward);
* the support foot stays where it stands; the torso's rate (gyro) feeds back into the support
  leg's hip and ankle as the walk's does (``gyro_*`` gains, rad per rad/s; the walk's by default).

The gains of the legs (``kp_leg``, ``kd_leg``) are the kick's own: the walk's are too soft to hold
the robot on one bent leg (the support knee sags and the body rolls over the support foot).

The file describes a kick with the left leg; a kick with the right leg mirrors it (lateral offsets,
rolls and yaws flip). ``swing`` names the keyframe that swings the foot through the ball: its
duration sets the kick's speed, from ``speed_table`` (pairs of swing seconds and the median
launch speed that swing gave in the offline model, written by ``scripts/tune_kick.py``). The ball
spot (:func:`kick_spot`) is in front of the kicking foot's toe: ``ball_gap_m`` from the toe to the
ball's surface, ``ball_y_m`` lateral from the sole's centre line (positive inward). Every robot
dimension (soles, legs, the stance) comes from the MJCF (:mod:`.t1_model`) and the ball's radius
from rcsssmj's own world file.

Robot frame of :func:`kick_spot`: the torso origin's projection on the floor, x along the torso's
heading, y to its left, metres. Direction offsets: the ball spot moves sideways against the foot's
centre line (an off-centre hit turns the ball), by ``direction_gain_m_per_rad`` measured offline;
only offsets up to ``max_direction_rad`` are supported: for larger ones the robot turns first.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from services.motion.ik import LegIK, leg_fk
from services.motion.t1_model import com_in_torso
from shared.geometry import rot_x, rot_y, rot_z

__all__ = ["LEFT", "RIGHT", "Kick", "KickParams", "load_kick", "kick_spot", "ball_radius", "duration_s",
           "max_speed_mps", "min_speed_mps", "roll_distance_m", "trial", "measure", "FRAME_KEYS"]

LEFT, RIGHT = "left", "right"
DT = 0.02
DEFAULT_FILE = Path(__file__).with_name("params") / "t1_kick.json"

#: keyframe offsets and their allowed ranges (m or rad)
FRAME_KEYS = {
    "shift": (0.0, 1.3), "torso_x": (-0.15, 0.15), "torso_y": (-0.1, 0.1), "torso_z": (-0.15, 0.05),
    "torso_roll": (-0.4, 0.4), "torso_pitch": (-0.4, 0.4),
    "foot_x": (-0.3, 0.4), "foot_y": (-0.1, 0.15), "foot_z": (0.0, 0.3),
    "foot_pitch": (-0.8, 0.8), "foot_yaw": (-0.6, 0.6),
}
#: the keys of the whole kick and their ranges
PARAM_RANGES = {
    "kp_leg": (10.0, 2000.0), "kd_leg": (0.0, 50.0), "kp_arm": (0.0, 500.0), "kd_arm": (0.0, 20.0),
    "ball_gap_m": (-0.05, 0.2), "ball_y_m": (-0.12, 0.12),
    "direction_gain_m_per_rad": (-1.0, 1.0), "max_direction_rad": (0.0, 0.5),
    "arm_swing": (-2.0, 2.0),
    "gyro_ankle_roll": (-0.5, 0.5), "gyro_ankle_pitch": (-0.5, 0.5),
    "gyro_hip_roll": (-0.5, 0.5), "gyro_hip_pitch": (-0.5, 0.5),
}
DEFAULTS = {"kp_leg": None, "kd_leg": None, "kp_arm": None, "kd_arm": None, "ball_gap_m": 0.02, "ball_y_m": 0.0,
            "direction_gain_m_per_rad": 0.0, "max_direction_rad": 0.0, "arm_swing": 0.0,
            "gyro_ankle_roll": None, "gyro_ankle_pitch": None, "gyro_hip_roll": None, "gyro_hip_pitch": None}


class KickParams:
    """A kick's keyframes and constants (see the module docstring); every error names the bad key."""

    def __init__(self, data: dict) -> None:
        if not isinstance(data, dict):
            raise ValueError(f"a kick parameter file holds an object, not {type(data).__name__}")
        known = set(PARAM_RANGES) | {"frames", "swing", "speed_table", "roll_fit"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown kick parameter {unknown[0]!r}; known: {sorted(known)}")
        for key in ("frames", "swing", "speed_table"):
            if key not in data:
                raise ValueError(f"kick parameter {key!r} is missing")
        self.values: dict[str, float | None] = {}
        for key, default in DEFAULTS.items():
            v = data.get(key, default)
            if v is None:
                self.values[key] = None
                continue
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"kick parameter {key!r} must be a number, got {data[key]!r}") from None
            lo, hi = PARAM_RANGES[key]
            if not lo <= v <= hi:
                raise ValueError(f"kick parameter {key!r} must be {lo}..{hi}, got {v}")
            self.values[key] = v
        frames = data["frames"]
        if not isinstance(frames, list) or len(frames) < 2:
            raise ValueError("kick parameter 'frames' must be a list of at least 2 keyframes")
        self.frames: list[dict] = []
        for i, f in enumerate(frames):
            if not isinstance(f, dict):
                raise ValueError(f"kick parameter 'frames[{i}]' must be an object")
            if "s" not in f:
                raise ValueError(f"kick parameter 'frames[{i}].s' (duration, s) is missing")
            out = {}
            for key, v in f.items():
                if key == "s":
                    lim = (DT, 3.0)
                elif key in FRAME_KEYS:
                    lim = FRAME_KEYS[key]
                else:
                    raise ValueError(f"unknown kick keyframe key 'frames[{i}].{key}'; known: s, {', '.join(FRAME_KEYS)}")
                try:
                    v = float(v)
                except (TypeError, ValueError):
                    raise ValueError(f"kick parameter 'frames[{i}].{key}' must be a number, got {v!r}") from None
                if not lim[0] <= v <= lim[1]:
                    raise ValueError(f"kick parameter 'frames[{i}].{key}' must be {lim[0]}..{lim[1]}, got {v}")
                out[key] = v
            self.frames.append(out)
        last = self.frames[-1]
        if any(abs(v) > 1e-9 for k, v in last.items() if k != "s"):
            raise ValueError("kick parameter 'frames[-1]' must be the stance (no offsets): the walk takes over from it")
        try:
            self.swing = int(data["swing"])
        except (TypeError, ValueError):
            raise ValueError(f"kick parameter 'swing' must be a keyframe index, got {data['swing']!r}") from None
        if not 0 <= self.swing < len(self.frames) - 1:
            raise ValueError(f"kick parameter 'swing' must index a keyframe before the last, got {self.swing}")
        table = data["speed_table"]
        try:
            rows = sorted((float(s), float(v)) for s, v in table)
        except (TypeError, ValueError):
            raise ValueError("kick parameter 'speed_table' must be a list of [swing_s, launch_mps] pairs") from None
        if not rows:
            raise ValueError("kick parameter 'speed_table' must have at least one [swing_s, launch_mps] pair")
        for s, v in rows:
            if not DT <= s <= 3.0 or not 0.0 < v < 30.0:
                raise ValueError(f"kick parameter 'speed_table' has a bad pair [{s}, {v}]: swing 0.02..3 s, speed 0..30 m/s")
        speeds = [v for _, v in rows]
        # a longer swing must give a slower ball, or the asked speed would not pick one swing
        if any(b >= a for a, b in zip(speeds, speeds[1:])):
            raise ValueError(f"kick parameter 'speed_table' must fall in speed as the swing lengthens, got {rows}")
        self.speed_table = rows
        fit = data.get("roll_fit", [0.0, 0.0])
        try:
            self.roll_fit = (float(fit[0]), float(fit[1]))
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"kick parameter 'roll_fit' must be [a, b] of distance_m = a v + b v^2, got {fit!r}") from None

    def __getattr__(self, name: str):
        values = self.__dict__.get("values", {})
        if name in values:
            return values[name]
        raise AttributeError(name)

    def swing_s(self, speed_mps: float) -> float:
        """The swing's duration (s) for a launch speed (m/s), interpolated in the table (clamped to it)."""
        rows = self.speed_table
        if len(rows) == 1:
            return rows[0][0]
        s = [r[0] for r in rows]
        v = [r[1] for r in rows]
        # np.interp wants increasing x: speeds fall with s, so interpolate on the reversed table
        return float(np.interp(speed_mps, v[::-1], s[::-1]))

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.values.items() if v is not None}
        d["frames"] = [dict(f) for f in self.frames]
        d["swing"] = self.swing
        d["speed_table"] = [[s, v] for s, v in self.speed_table]
        d["roll_fit"] = list(self.roll_fit)
        return d


def load_kick(path: Path | str | None = None) -> KickParams:
    """The kick parameters of ``path`` (default ``params/t1_kick.json``; its ``params`` object)."""
    path = Path(path) if path is not None else DEFAULT_FILE
    try:
        data = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"kick parameter file {path} is not JSON: {exc}") from None
    if isinstance(data, dict) and "params" in data:
        data = data["params"]
    return KickParams(data)


# -- geometry from the models ------------------------------------------------------------------------


@lru_cache(maxsize=1)
def ball_radius() -> float:
    """The ball's radius (m) from rcsssmj's soccer world file."""
    from services.motion.t1_model import _require_mujoco

    _, ModelSpecProvider = _require_mujoco()
    spec = ModelSpecProvider().load_environment_spec("soccer", "world")
    if spec is None:
        raise FileNotFoundError("rcsssmj has no soccer world to read the ball from")
    return float(spec.geom("ball").size[0])


_DEFAULT_WALK = []


def _walk(walk=None):
    if walk is not None:
        return walk
    if not _DEFAULT_WALK:
        from services.motion.walk import Walk

        _DEFAULT_WALK.append(Walk())
    return _DEFAULT_WALK[0]


def _stance_sole(walk, side: str) -> np.ndarray:
    """The kicking sole's centre in the robot frame (heading frame at the torso origin's floor
    point), m, from the stance's joints through the MJCF's leg chain."""
    t1 = walk.t1
    chain = t1.leg(side)
    q = np.radians(walk.stance_deg())
    ql = q[[t1.index(a) for a in chain.actuator_names]]
    p, R = leg_fk(chain, ql)
    Rt = rot_y(walk.p.torso_pitch)
    sole = Rt @ (p + R @ chain.sole_offset)
    return sole


def kick_spot(direction_rad: float = 0.0, side: str = LEFT, params: KickParams | None = None, walk=None) -> tuple[float, float]:
    """Where the ball's centre must be (x forward, y left, m, in the robot frame: the torso origin's
    floor point and heading) for a kick with the ``side`` leg toward ``direction_rad`` (rad from the
    heading, counter-clockwise). Only ``|direction_rad| <= max_direction_rad`` is supported (the
    robot turns to face larger ones first); a ValueError says so."""
    if side not in (LEFT, RIGHT):
        raise ValueError(f"kick side must be 'left' or 'right', not {side!r}")
    p = params or load_kick()
    lim = p.max_direction_rad
    if abs(direction_rad) > lim + 1e-9:
        raise ValueError(f"the kick turns the ball at most {lim:.3f} rad off the heading; turn to face "
                         f"{direction_rad:.3f} rad first")
    w = _walk(walk)
    sole = _stance_sole(w, side)
    sign = 1.0 if side == LEFT else -1.0
    half = float(w.t1.leg(side).sole_half_size[0])
    x = float(sole[0]) + half + ball_radius() + p.ball_gap_m
    y = float(sole[1]) - sign * p.ball_y_m + p.direction_gain_m_per_rad * direction_rad
    return x, y


def duration_s(params: KickParams | None = None, speed_mps: float | None = None) -> float:
    """Seconds from :meth:`Kick.start` to the walk taking over (at ``speed_mps``; default the fastest)."""
    p = params or load_kick()
    v = max_speed_mps(p) if speed_mps is None else speed_mps
    return sum(_cycles(p.swing_s(v) if i == p.swing else f["s"]) for i, f in enumerate(p.frames)) * DT


def max_speed_mps(params: KickParams | None = None) -> float:
    """The fastest launch speed the kick states (m/s): the table's fastest swing."""
    p = params or load_kick()
    return max(v for _, v in p.speed_table)


def min_speed_mps(params: KickParams | None = None) -> float:
    """The slowest launch speed the kick states (m/s); slower asks get this."""
    p = params or load_kick()
    return min(v for _, v in p.speed_table)


def roll_distance_m(launch_mps: float, params: KickParams | None = None) -> float:
    """The ball's roll (m) until it stops for a launch speed (m/s): the offline fit a v + b v²."""
    p = params or load_kick()
    a, b = p.roll_fit
    return a * launch_mps + b * launch_mps * launch_mps


def _cycles(seconds: float) -> int:
    return max(1, int(round(seconds / DT)))


# -- the motion ----------------------------------------------------------------------------------------


class Kick:
    """Plays one kick; :meth:`start` then :meth:`step` once per cycle until it returns None."""

    def __init__(self, walk=None, params: KickParams | None = None) -> None:
        """``walk`` (:class:`services.motion.walk.Walk`) gives the stance, the leg IK's chains and the
        gains not in the file; it is only read."""
        self.p = params or load_kick()
        self.walk = w = _walk(walk)
        t1 = w.t1
        self.actuators = t1.actuators
        self.stance = w.stance_deg()
        n = len(self.actuators)
        legs = {a for a in t1.actuators if a[1:3] == "le" or a == "te1"}
        kp_leg = self.p.kp_leg if self.p.kp_leg is not None else w.p.kp_leg
        kd_leg = self.p.kd_leg if self.p.kd_leg is not None else w.p.kd_leg
        kp_arm = self.p.kp_arm if self.p.kp_arm is not None else w.p.kp_arm
        kd_arm = self.p.kd_arm if self.p.kd_arm is not None else w.p.kd_arm
        self.out = np.zeros((n, 5))
        self.out[:, 2] = [kp_leg if a in legs else kp_arm for a in t1.actuators]
        self.out[:, 3] = [kd_leg if a in legs else kd_arm for a in t1.actuators]
        self._targets = {side: self._build(side) for side in (LEFT, RIGHT)}
        # the support leg's gyro feedback (rad per rad/s, added to its joints as the walk adds it)
        self.gyro_gain = np.array([self.p.values[k] if self.p.values[k] is not None else getattr(w.p, k)
                                   for k in ("gyro_hip_pitch", "gyro_hip_roll", "gyro_ankle_pitch", "gyro_ankle_roll")])
        self._i_sup = {LEFT: np.array([t1.index(a) for a in t1.right.actuator_names]),
                       RIGHT: np.array([t1.index(a) for a in t1.left.actuator_names])}
        self.side: str | None = None
        self._frames: list[tuple[int, np.ndarray]] = []
        self._seg = 0
        self._k = 0
        self._from = self.stance.copy()

    def _build(self, side: str) -> list[np.ndarray]:
        """Joint targets (deg, actuator order) of every keyframe for a kick with the ``side`` leg."""
        w, p = self.walk, self.p
        t1 = w.t1
        kick_leg, sup_leg = (t1.left, t1.right) if side == LEFT else (t1.right, t1.left)
        s = 1.0 if side == LEFT else -1.0   # +y is the kicking side's outward for the left leg
        q_st = np.radians(self.stance)
        iks = {}
        soles = {}
        Rt0 = rot_y(w.p.torso_pitch)
        for chain in (kick_leg, sup_leg):
            ik = LegIK(chain)
            ql = q_st[[t1.index(a) for a in chain.actuator_names]]
            pf, Rf = leg_fk(chain, ql)
            # the foot link's pose in the stance frame (torso origin, heading axes)
            iks[chain.side] = ik
            soles[chain.side] = (Rt0 @ pf, Rt0 @ Rf, ql.copy())
        i_sp = (t1.index("lae1"), t1.index("rae1"))
        # where the stance's CoM stands on the floor, and where the support sole's centre is (stance frame)
        com_st = Rt0 @ com_in_torso({a: math.radians(v) for a, v in zip(self.actuators, self.stance)})
        pf, Rf, _ = soles[sup_leg.side]
        sup_sole = pf + Rf @ sup_leg.sole_offset
        out = []
        for i, f in enumerate(p.frames):
            g = {k: f.get(k, 0.0) for k in FRAME_KEYS}
            Rt = rot_x(s * g["torso_roll"]) @ rot_y(g["torso_pitch"]) @ Rt0
            # the CoM's floor point goes a fraction ``shift`` of the way to over the support sole's centre,
            # plus the torso offsets; the torso moves until the whole body's CoM is there
            goal = (1.0 - g["shift"]) * com_st[:2] + g["shift"] * sup_sole[:2] + np.array([g["torso_x"], -s * g["torso_y"]])
            shift = np.array([goal[0] - com_st[0], goal[1] - com_st[1], g["torso_z"]])
            for _ in range(4):
                q = self._pose(i, g, shift, Rt, kick_leg, sup_leg, soles, iks, s)
                com = shift + Rt @ com_in_torso({a: math.radians(v) for a, v in zip(self.actuators, q)})
                shift[:2] += goal - com[:2]
            q = self._pose(i, g, shift, Rt, kick_leg, sup_leg, soles, iks, s)
            # arms swing against the kicking leg's thigh (balance of the yaw torque)
            if p.arm_swing:
                dhp = q[t1.index(kick_leg.actuator_names[0])] - self.stance[t1.index(kick_leg.actuator_names[0])]
                opp = i_sp[1] if side == LEFT else i_sp[0]
                q[opp] = self.stance[opp] - p.arm_swing * dhp
            out.append(q)
        out[-1] = self.stance.copy()
        return out

    def _pose(self, i, g, shift, Rt, kick_leg, sup_leg, soles, iks, s) -> np.ndarray:
        """The joints (deg) that put the torso at ``shift`` turned by ``Rt`` (stance frame) with the
        support foot where it stands and the kicking foot at the keyframe's offsets."""
        t1 = self.walk.t1
        q = self.stance.copy()
        for chain in (kick_leg, sup_leg):
            pf, Rf, ql = soles[chain.side]
            if chain is kick_leg:
                sole_st = pf + Rf @ chain.sole_offset
                Rk = rot_z(s * g["foot_yaw"]) @ rot_y(g["foot_pitch"]) @ Rf
                sole = sole_st + np.array([g["foot_x"], s * g["foot_y"], g["foot_z"]])
                pos, rot = sole - Rk @ chain.sole_offset, Rk
            else:
                pos, rot = pf, Rf
            ik = iks[chain.side]
            ik.q[:] = ql
            # the foot's pose in the moved, turned torso's frame
            rel_p = Rt.T @ (pos - shift)
            rel_R = Rt.T @ rot
            sol = ik.solve(rel_p, rel_R, passes=8)
            fk_p, _ = leg_fk(chain, sol)
            if not ik.reachable or np.linalg.norm(fk_p - rel_p) > 0.005:
                raise ValueError(f"kick keyframe 'frames[{i}]' puts the {chain.side} foot out of the leg's reach "
                                 f"({1000 * np.linalg.norm(fk_p - rel_p):.0f} mm off)")
            for name, angle in zip(chain.actuator_names, sol):
                q[t1.index(name)] = math.degrees(float(angle))
        return q

    @property
    def active(self) -> bool:
        return self.side is not None

    def start(self, side: str, speed_mps: float, q_measured_deg: np.ndarray) -> float:
        """Begin a kick with the ``side`` leg for a launch speed (m/s; clamped to the stated
        range); returns the kick's duration (s)."""
        if side not in self._targets:
            raise ValueError(f"kick side must be 'left' or 'right', not {side!r}")
        p = self.p
        swing = p.swing_s(float(speed_mps))
        self._frames = [(_cycles(swing if i == p.swing else f["s"]), q)
                        for i, (f, q) in enumerate(zip(p.frames, self._targets[side]))]
        self.side = side
        self._seg = 0
        self._k = 0
        self._from = np.asarray(q_measured_deg, dtype=float).copy()
        return sum(n for n, _ in self._frames) * DT

    def step(self, gyro_rad: np.ndarray | None = None) -> np.ndarray | None:
        """This cycle's commands (n, 5: q deg, dq deg/s, kp, kd, tau), or None once the stance is reached.
        ``gyro_rad`` (the torso's rate, rad/s, torso frame, as perceived) feeds back into the support
        leg's hip and ankle, pitch from its y and roll from its x component."""
        if self.side is None:
            return None
        side = self.side
        n, target = self._frames[self._seg]
        self._k += 1
        ph = math.pi * self._k / n
        s = 0.5 - 0.5 * math.cos(ph)
        ds = 0.5 * math.sin(ph) * math.pi / (n * DT)
        self.out[:, 0] = self._from + s * (target - self._from)
        self.out[:, 1] = ds * (target - self._from)
        if gyro_rad is not None:
            gx, gy = float(gyro_rad[0]), float(gyro_rad[1])
            i = self._i_sup[side]
            k = self.gyro_gain
            self.out[i[[0, 1, 4, 5]], 0] += np.degrees(k * np.array([gy, gx, gy, gx]))
        if self._k >= n:
            self._from = target
            self._seg += 1
            self._k = 0
            if self._seg >= len(self._frames):
                self.side = None
        return self.out


# -- offline trials (the tuner, the tests and the measurements share them) -----------------------------

FALL_COS = math.cos(math.radians(45.0))


def settle(sim, walk, yaw: float = 0.0, seconds: float = 2.0):
    """Beam the offline T1 at the origin turned by ``yaw`` (rad) and let the walk stand ``seconds``."""
    obs = sim.reset(0.0, 0.0, yaw)
    walk.reset(obs.q_deg)
    walk.command(0.0, 0.0, 0.0)
    for _ in range(int(round(seconds / DT))):
        obs = sim.cycle(walk.step(np.radians(obs.gyro_dps), obs.acc))
    return obs


def trial(sim, walk, kick: Kick, side: str = LEFT, speed_mps: float | None = None, seed: int = 0,
          direction_rad: float = 0.0, hold_s: float = 1.5, roll_s: float = 10.0, perturb: bool = True,
          offset_m: tuple[float, float] = (0.0, 0.0)) -> dict:
    """One kick in the offline model (:class:`services.motion.offline.OfflineT1`).

    The T1 is beamed with a seeded yaw of ±3 deg, stands 2 s in the walk, the ball is put at
    :func:`kick_spot` (±2 cm, seeded; plus ``offset_m``, x and y in m) in the robot's frame, the kick plays and the walk stands
    ``hold_s`` after it; the ball then rolls until it stops (or ``roll_s``). Returns ``launch_mps``
    (the ball's top horizontal speed), ``distance_m`` (ball start to rest), ``direction_err_deg``
    (ball's travel against the heading turned by ``direction_rad``), ``fell`` (torso z axis over
    45 deg from vertical during the kick or the hold), ``seconds`` (the kick's duration) and
    ``touched`` (the ball moved)."""
    from services.motion.offline import torso_up
    from shared.geometry import yaw_of_quaternion

    rng = np.random.default_rng(seed)
    yaw0 = math.radians(rng.uniform(-3.0, 3.0)) if perturb else 0.0
    dxy = rng.uniform(-0.02, 0.02, 2) if perturb else np.zeros(2)
    obs = settle(sim, walk, yaw0)
    speed = max_speed_mps(kick.p) if speed_mps is None else speed_mps
    d, m = sim.data, sim.model
    pos, quat = sim.torso_pose()
    heading = yaw_of_quaternion(quat)
    bx, by = kick_spot(direction_rad, side, kick.p, kick.walk)
    bx += dxy[0] + offset_m[0]
    by += dxy[1] + offset_m[1]
    c, s_ = math.cos(heading), math.sin(heading)
    r = ball_radius()
    b0 = np.array([pos[0] + c * bx - s_ * by, pos[1] + s_ * bx + c * by])
    d.qpos[sim._ball_q:sim._ball_q + 3] = (b0[0], b0[1], r)
    d.qpos[sim._ball_q + 3:sim._ball_q + 7] = (1.0, 0.0, 0.0, 0.0)
    d.qvel[sim._ball_v:sim._ball_v + 6] = 0.0
    sim._mj.mj_forward(m, d)
    seconds = kick.start(side, speed, obs.q_deg)
    fell = False
    top = 0.0
    t = 0.0
    while True:
        cmd = kick.step(np.radians(obs.gyro_dps))
        if cmd is None:
            break
        obs = sim.cycle(cmd)
        t += DT
        top = max(top, float(np.hypot(*d.qvel[sim._ball_v:sim._ball_v + 2])))
        if torso_up(sim.torso_pose()[1]) < FALL_COS:
            fell = True
            break
    fell_at = t if fell else None
    if not fell:
        walk.reset(obs.q_deg)
        walk.command(0.0, 0.0, 0.0)
        for _ in range(int(round(hold_s / DT))):
            obs = sim.cycle(walk.step(np.radians(obs.gyro_dps), obs.acc))
            t += DT
            top = max(top, float(np.hypot(*d.qvel[sim._ball_v:sim._ball_v + 2])))
            if torso_up(sim.torso_pose()[1]) < FALL_COS:
                fell = True
                fell_at = t
                break
    # the ball rolls on alone (the robot stands on as the walk holds it, or lies)
    hold = None if fell else walk
    while t < roll_s:
        v = float(np.hypot(*d.qvel[sim._ball_v:sim._ball_v + 2]))
        if v < 0.01 and t > seconds + 0.5:
            break
        if hold is not None:
            obs = sim.cycle(hold.step(np.radians(obs.gyro_dps), obs.acc))
        else:
            sim.cycle(None)
        t += DT
    b1 = d.qpos[sim._ball_q:sim._ball_q + 2].copy()
    move = b1 - b0
    dist = float(np.hypot(*move))
    if dist > 0.05:
        err = math.degrees(math.remainder(math.atan2(move[1], move[0]) - heading - direction_rad, 2 * math.pi))
    else:
        err = 180.0
    return {"launch_mps": top, "distance_m": dist, "direction_err_deg": err, "fell": fell,
            "fell_at_s": fell_at, "seconds": seconds, "touched": dist > 0.05, "yaw0_deg": math.degrees(yaw0)}


def measure(speeds=None, trials: int = 20, first_seed: int = 0, params: KickParams | None = None) -> dict:
    """Seeded kicks (:func:`trial`, left and right legs alternately) at each asked speed (m/s;
    default the stated minimum, middle and maximum): per speed the falls, the success fraction
    (stood, rolled >= 2 m, within 10 deg), the launch speed's median and the fraction within 20 % of
    the asked one, the median roll (m) and the median and largest direction errors (deg)."""
    from services.motion.offline import OfflineT1
    from services.motion.walk import Walk

    sim, walk = OfflineT1(), Walk()
    p = params or load_kick()
    kick = Kick(walk, p)
    lo, hi = min_speed_mps(p), max_speed_mps(p)
    speeds = speeds or sorted({round(lo, 3), round(0.5 * (lo + hi), 3), round(hi, 3)})
    out = {}
    for v in speeds:
        res = [trial(sim, walk, kick, LEFT if n % 2 == 0 else RIGHT, v, first_seed + n) for n in range(trials)]
        ok = [r for r in res if not r["fell"] and r["distance_m"] >= 2.0 and abs(r["direction_err_deg"]) <= 10.0]
        out[f"{v:.2f}"] = {
            "asked_mps": v, "trials": trials, "falls": sum(r["fell"] for r in res),
            "success_fraction": round(len(ok) / trials, 3),
            "launch_mps_median": round(float(np.median([r["launch_mps"] for r in res])), 3),
            "launch_within_20pct": round(float(np.mean([abs(r["launch_mps"] - v) <= 0.2 * v for r in res])), 3),
            "distance_m_median": round(float(np.median([r["distance_m"] for r in res])), 3),
            "direction_err_deg_median_abs": round(float(np.median([abs(r["direction_err_deg"]) for r in res])), 2),
            "direction_err_deg_max_abs": round(float(max(abs(r["direction_err_deg"]) for r in res)), 2),
            "seconds": round(float(res[0]["seconds"]), 2),
        }
    return out


if __name__ == "__main__":  # pragma: no cover - a measuring tool
    import argparse
    import sys

    ap = argparse.ArgumentParser(description="measure the T1 kick in the offline model")
    ap.add_argument("--params", default=None, help="kick parameter file (default params/t1_kick.json)")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=10000)
    ap.add_argument("--speed", type=float, action="append", help="asked launch speed, m/s (repeatable)")
    args = ap.parse_args()
    print(json.dumps(measure(args.speed, args.trials, args.first_seed, load_kick(args.params)), indent=2))
    sys.exit(0)
