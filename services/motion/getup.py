"""Getting the T1 up: fall detection from the IMU and keyframe get-up motions from the front and the back.

A get-up is a short sequence of whole-body poses (keyframes) played with
stiff PD targets: the server's control law (kp (q - q_meas) + kd (dq -
dq_meas), clamped at each joint's torque limit) does the rest. Between two
keyframes the targets follow a raised-cosine blend over the keyframe's
duration, so each segment starts and ends at rest. The first segment blends
from the joints measured when the motion starts, the last keyframe is the
walk's stance, and the walk takes over from there (:meth:`Walk.reset` with
the measured joints).

Keyframes name joints symmetrically (``sp`` shoulder pitch, ``sr`` shoulder
roll, ``ep`` elbow pitch, ``ey`` elbow yaw, ``hp`` hip pitch, ``hr`` hip roll,
``hy`` hip yaw, ``kn`` knee, ``ap`` ankle pitch, ``ar`` ankle roll, ``waist``,
``head`` pitch), in degrees on the left side; the right side mirrors the
roll and yaw joints (sign flipped). ``l_<name>`` or ``r_<name>`` sets one
side only (a roll over is not symmetric). Signs are the MJCF's: a negative
``sp`` or ``hp`` moves the arm or thigh forward, a positive ``kn`` bends the
knee, a negative ``ap`` lifts the toes, ``sr`` -75 holds the left arm along
the body (0 is straight out sideways).

Which side the robot lies on comes from the gravity direction in the torso
frame (x forward, y left, z up; the accelerometer reads the world's up
direction at rest): on the front the up direction is the torso's -x, on the
back its +x. The fall detector reads the attitude filter's up vector
(:class:`shared.attitude.AttitudeFilter`, the same filter and the same
``LYING_TILT_RAD`` the localizer uses) and asks for ``settle_s`` of lying
with little rotation before it starts a get-up, so a robot still tumbling
does not start one from a pose it is about to leave.

Parameters live in ``params/t1_getup.json`` with the command and seed that
produced them (``scripts/tune_getup.py``), and with ``measured``: the success of
each motion in the offline model on held-out falls. A motion that gets the robot
up in fewer than ``MIN_SUCCESS`` of them is not played (:attr:`GetUp.enabled`):
rcssservermj's referee stands a robot up at the touchline after 15 s with its
torso on the ground (``ground_max_time``), but only while the torso lies below
0.15 m; a failed attempt lifts it (the T1's searched keyframe get-ups end on hands
and feet, 0.3 m up) and so keeps the robot out of the game for good.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from shared.attitude import LYING_TILT_RAD

__all__ = ["FRONT", "BACK", "ROLL", "GetUp", "GetUpParams", "lying_side", "load_getup", "SYMMETRIC_JOINTS"]

FRONT, BACK = "front", "back"
#: the first part of the get-up from the back: the roll onto the front, alone (for tuning it)
ROLL = "roll"
DT = 0.02

#: symmetric joint names -> (left actuator, right actuator, right sign)
SYMMETRIC_JOINTS = {
    "sp": ("lae1", "rae1", 1.0),
    "sr": ("lae2", "rae2", -1.0),
    "ep": ("lae3", "rae3", 1.0),
    "ey": ("lae4", "rae4", -1.0),
    "hp": ("lle1", "rle1", 1.0),
    "hr": ("lle2", "rle2", -1.0),
    "hy": ("lle3", "rle3", -1.0),
    "kn": ("lle4", "rle4", 1.0),
    "ap": ("lle5", "rle5", 1.0),
    "ar": ("lle6", "rle6", -1.0),
}
#: the balance feedback's gains: hip and ankle pitch (deg) per deg of torso pitch error and per deg/s of
#: pitch rate
BALANCE_KEYS = ("hp", "ap", "hp_rate", "ap_rate")
#: joints with one actuator
SINGLE_JOINTS = {"waist": "te1", "head": "he2", "pan": "he1"}

DEFAULT_FILE = Path(__file__).with_name("params") / "t1_getup.json"
#: the least held-out success (fraction of offline falls) for a get-up to be played
MIN_SUCCESS = 0.5


def lying_side(up: tuple[float, float, float]) -> str | None:
    """``FRONT`` or ``BACK`` when the torso's z axis is more than ``LYING_TILT_RAD`` from the world's
    vertical and the up direction ``up`` (torso frame, unit) points out of its back or its chest; None otherwise
    (upright, or lying on a side: the get-ups start from the front or the back only)."""
    if up[2] > math.cos(LYING_TILT_RAD):
        return None
    if abs(up[0]) < abs(up[1]):
        return None
    return FRONT if up[0] < 0.0 else BACK


def keyframe_vector(actuators, frame: dict, base: np.ndarray) -> np.ndarray:
    """One keyframe's joint targets (deg, actuator order) from its named joints over ``base``."""
    q = base.copy()
    index = {a: i for i, a in enumerate(actuators)}
    for name, value in frame.items():
        if name in ("s", "b"):
            continue
        side = None
        if name[:2] in ("l_", "r_"):
            side, name = name[0], name[2:]
        if name in SYMMETRIC_JOINTS:
            left, right, sign = SYMMETRIC_JOINTS[name]
            if side in (None, "l"):
                q[index[left]] = float(value)
            if side in (None, "r"):
                q[index[right]] = sign * float(value)
        elif name in SINGLE_JOINTS and side is None:
            q[index[SINGLE_JOINTS[name]]] = float(value)
        else:
            raise ValueError(f"unknown get-up joint {name!r} in a keyframe; known: {sorted(SYMMETRIC_JOINTS) + sorted(SINGLE_JOINTS)} (with l_/r_ for one side)")
    return q


class GetUpParams:
    """The two motions: ``frames[side]`` a list of keyframes ``{"s": seconds, <joint>: deg, ...}``;
    ``kp``, ``kd`` the gains of every joint during a get-up (N m/rad, N m s/rad)."""

    def __init__(self, data: dict) -> None:
        try:
            self.kp = float(data.get("kp", 250.0))
            self.kd = float(data.get("kd", 4.0))
            self.settle_s = float(data.get("settle_s", 0.3))
            self.balance = {k: float(data.get("balance", {}).get(k, 0.0)) for k in BALANCE_KEYS}
            #: per side: {"trials": n, "success": k} on held-out offline falls (absent: never measured)
            self.measured = {side: dict(v) for side, v in data.get("measured", {}).items()}
            self.frames = {side: [dict(f) for f in data["frames"][side]] for side in (FRONT, BACK)}
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"a get-up parameter file needs kp, kd and frames.front / frames.back keyframe lists ({exc})") from None
        for side, frames in self.frames.items():
            if not frames:
                raise ValueError(f"get-up {side!r} has no keyframes")
            for f in frames:
                if not (0.02 <= float(f.get("s", -1.0)) <= 5.0):
                    raise ValueError(f"get-up {side!r}: every keyframe needs a duration 's' of 0.02..5 s, got {f.get('s')!r}")
        unknown = sorted(set(data.get("balance", {})) - set(BALANCE_KEYS))
        if unknown:
            raise ValueError(f"unknown get-up balance gains {unknown}; known: {list(BALANCE_KEYS)}")
        for side, frames in self.frames.items():
            for f in frames:
                if not 0.0 <= float(f.get("b", 0.0)) <= 1.0:
                    raise ValueError(f"get-up {side!r}: a keyframe's balance weight 'b' must be 0..1, got {f['b']!r}")
        if self.kp <= 0.0 or self.kd < 0.0:
            raise ValueError(f"get-up gains must be kp > 0, kd >= 0; got {self.kp}, {self.kd}")

    def success_fraction(self, side: str) -> float | None:
        m = self.measured.get(side)
        if not m or not m.get("trials"):
            return None
        return float(m["success"]) / float(m["trials"])

    def duration(self, side: str) -> float:
        """Seconds the motion from ``side`` takes (keyframes only; the walk's blend follows)."""
        front = sum(float(f["s"]) for f in self.frames[FRONT])
        return front if side == FRONT else front + sum(float(f["s"]) for f in self.frames[BACK])

    def to_dict(self) -> dict:
        return {"kp": self.kp, "kd": self.kd, "settle_s": self.settle_s, "balance": dict(self.balance),
                "frames": self.frames, "measured": self.measured}


def load_getup(path: Path | str | None = None) -> GetUpParams:
    path = Path(path) if path is not None else DEFAULT_FILE
    data = json.loads(path.read_text())
    return GetUpParams(data.get("params", data))


class GetUp:
    """Plays one get-up; :meth:`start` then :meth:`step` once per cycle until it returns None."""

    def __init__(self, actuators, stance_deg: np.ndarray, params: GetUpParams | None = None,
                 limits_deg: tuple[np.ndarray, np.ndarray] | None = None, pitch_ref_deg: float = 0.0) -> None:
        """``limits_deg`` (lower, upper; actuator order) clips every keyframe to the joints' ranges;
        ``pitch_ref_deg`` is the stance's torso pitch (nose down positive), which the balance holds."""
        self.p = params or load_getup()
        self.actuators = tuple(actuators)
        self.stance = np.asarray(stance_deg, dtype=float)
        def build(frames, base):
            out = []
            for f in frames:
                q = keyframe_vector(self.actuators, f, base)
                if limits_deg is not None:
                    q = np.clip(q, limits_deg[0], limits_deg[1])
                out.append((max(1, int(round(float(f["s"]) / DT))), q, float(f.get("b", 0.0))))
            return out

        front = build(self.p.frames[FRONT], self.stance)
        # the last keyframe is the stance, whatever the file says of the joints it does not name
        front[-1] = (front[-1][0], self.stance.copy(), front[-1][2])
        # the roll from the back starts from a flat pose: joints it does not name stay at 0, arms along the body
        flat = keyframe_vector(self.actuators, {"sr": -75.0}, np.zeros(len(self.actuators)))
        roll = build(self.p.frames[BACK], flat)
        self._targets = {FRONT: front, ROLL: roll, BACK: roll + front}
        self.out = np.zeros((len(self.actuators), 5))
        self.out[:, 2] = self.p.kp
        self.out[:, 3] = self.p.kd
        self.side: str | None = None
        idx = {a: i for i, a in enumerate(self.actuators)}
        self._i_hp = [idx[a] for a in SYMMETRIC_JOINTS["hp"][:2]]
        self._i_ap = [idx[a] for a in SYMMETRIC_JOINTS["ap"][:2]]
        #: the torso pitch the balance holds (deg, nose down positive): the stance's
        self.pitch_ref_deg = float(pitch_ref_deg)
        self._seg = 0
        self._k = 0
        self._from = self.stance.copy()

    @property
    def active(self) -> bool:
        return self.side is not None

    def enabled(self, side: str) -> bool:
        """Whether the motion from ``side`` is played: its held-out success is at least ``MIN_SUCCESS``."""
        f = self.p.success_fraction(side)
        return f is not None and f >= MIN_SUCCESS

    def start(self, side: str, q_measured_deg: np.ndarray) -> None:
        if side not in self._targets:  # FRONT, BACK or ROLL
            raise ValueError(f"no get-up from {side!r}; known: {sorted(self._targets)}")
        self.side = side
        self._seg = 0
        self._k = 0
        self._from = np.asarray(q_measured_deg, dtype=float).copy()

    def step(self, gyro_dps=None, up=None) -> np.ndarray | None:
        """This cycle's commands (n, 5: q deg, dq deg/s, kp, kd, tau), or None once the last keyframe is reached.

        ``gyro_dps`` (torso rate, torso frame, deg/s) and ``up`` (the world's up direction in the torso frame)
        feed the balance of keyframes with a weight ``b``: hip and ankle pitch move by
        ``b (k_hp e + k_hp_rate gy)`` and ``b (k_ap e + k_ap_rate gy)`` (deg), ``e`` the torso's pitch (deg,
        nose down positive, ``atan2(-up_x, up_z)``) less the stance's, ``gy`` the pitch rate (deg/s, nose
        down positive)."""
        if self.side is None:
            return None
        frames = self._targets[self.side]
        n, target, weight = frames[self._seg]
        self._k += 1
        s = 0.5 - 0.5 * math.cos(math.pi * self._k / n)
        q = self.out[:, 0]
        q[:] = self._from + s * (target - self._from)
        if weight > 0.0 and up is not None and gyro_dps is not None:
            e = math.degrees(math.atan2(-up[0], up[2])) - self.pitch_ref_deg
            b = self.p.balance
            dh = weight * (b["hp"] * e + b["hp_rate"] * gyro_dps[1])
            da = weight * (b["ap"] * e + b["ap_rate"] * gyro_dps[1])
            q[self._i_hp] += dh
            q[self._i_ap] += da
        self.out[:, 1] = 0.0
        if self._k >= n:
            self._from = target.copy()
            self._seg += 1
            self._k = 0
            if self._seg >= len(frames):
                self.side = None
        return self.out


# -- offline trials (the tuner, the tests and the benchmark share them) ------------------------------------


_LYING: dict[tuple, tuple] = {}


def lay_down(sim, side: str, seed: int, settle_s: float = 1.0):
    """Put the offline T1 (:class:`services.motion.offline.OfflineT1`) on its ``side`` as a fall leaves it:
    dropped from 0.3 m with its torso turned 90 deg (± 12 deg of roll, a random yaw) about its y axis,
    joints at seeded random angles within ±20 deg of straight (arms along the body), limp (kp 20)
    for ``settle_s``. Returns the last observation. The settled state is kept per (sim, side, seed), so a
    search that tries many motions from the same poses simulates each fall once."""
    key = (id(sim), side, seed, settle_s)
    if key in _LYING:
        state, gain, bias, pending = _LYING[key]
        mj, d, m = sim._mj, sim.data, sim.model
        mj.mj_setState(m, d, state, mj.mjtState.mjSTATE_INTEGRATION | mj.mjtState.mjSTATE_WARMSTART)
        m.actuator_gainprm[:], m.actuator_biasprm[:] = gain, bias
        sim._pending = pending.copy()
        mj.mj_forward(m, d)
        return sim.observe()
    obs = _lay_down(sim, side, seed, settle_s)
    mj, d, m = sim._mj, sim.data, sim.model
    spec = mj.mjtState.mjSTATE_INTEGRATION | mj.mjtState.mjSTATE_WARMSTART
    state = np.empty(mj.mj_stateSize(m, spec))
    mj.mj_getState(m, d, state, spec)
    _LYING[key] = (state, m.actuator_gainprm.copy(), m.actuator_biasprm.copy(), sim._pending.copy())
    return obs


def _lay_down(sim, side: str, seed: int, settle_s: float):
    mj = sim._mj
    rng = np.random.default_rng(seed)
    sim.reset(0.0, 0.0, 0.0)
    m, d = sim.model, sim.data
    pitch = (math.pi / 2 if side == FRONT else -math.pi / 2) + rng.uniform(-0.1, 0.1)
    roll = rng.uniform(-0.2, 0.2)
    yaw = rng.uniform(-math.pi, math.pi)
    # q = yaw (z) * pitch (y) * roll (x)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    quat = (cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr, cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr)
    d.qpos[sim._root_q:sim._root_q + 3] = (0.0, 0.0, 0.3)
    d.qpos[sim._root_q + 3:sim._root_q + 7] = quat
    acts = sim.actuators
    q = rng.uniform(-20.0, 20.0, len(acts))
    q[acts.index("lae2")] += -75.0
    q[acts.index("rae2")] += 75.0
    for a in ("lle4", "rle4"):
        q[acts.index(a)] = abs(q[acts.index(a)])
    lo, hi = np.degrees(sim.model.jnt_range[[sim.model.actuator_trnid[i, 0] for i in sim._a_pos]]).T
    q = np.clip(q, lo, hi)
    d.qpos[sim._qadr] = np.radians(q)
    mj.mj_forward(m, d)
    cmd = np.zeros((len(acts), 5))
    cmd[:, 0] = q
    cmd[:, 2] = 20.0
    cmd[:, 3] = 1.0
    obs = sim.observe()
    for _ in range(int(round(settle_s / DT))):
        obs = sim.cycle(cmd)
    return obs


_STAND_Z: dict[int, float] = {}


def standing_height(sim, walk) -> float:
    """The torso's height (m) of the walk's stance in the offline model, measured once per walk: 2 s after a beam."""
    key = id(walk)
    if key not in _STAND_Z:
        obs = sim.reset()
        walk.reset(obs.q_deg)
        for _ in range(100):
            obs = sim.cycle(walk.step(np.radians(obs.gyro_dps), obs.acc))
        _STAND_Z[key] = float(sim.torso_pose()[0][2])
    return _STAND_Z[key]


def trial(sim, walk, getup: "GetUp", side: str, seed: int, hold_s: float = 1.5) -> dict:
    """One get-up in the offline model from :func:`lay_down`'s pose, then ``hold_s`` standing in the walk.

    Returns ``success`` (upright, torso z axis within 25 deg of vertical, and the torso at least 85 % of
    its standing height through the last second), ``seconds`` (from the start of the motion to the walk
    taking over), ``up_end``, ``z_end`` (torso height, m), ``max_z`` and ``falls_back`` (lying again
    after having been up)."""
    from services.motion.offline import torso_up

    from shared.attitude import AttitudeFilter

    stand_z = standing_height(sim, walk)  # before the fall: measuring it resets the model
    obs = lay_down(sim, side, seed)
    getup.start(side, obs.q_deg)
    att = AttitudeFilter()
    t = 0.0
    max_z = 0.0
    max_up = -1.0
    while True:
        att.update(t, tuple(obs.gyro_dps), tuple(obs.acc))
        cmd = getup.step(obs.gyro_dps, att.up)
        if cmd is None:
            break
        obs = sim.cycle(cmd)
        t += DT
        p, q = sim.torso_pose()
        max_z = max(max_z, float(p[2]))
        max_up = max(max_up, torso_up(q))
    seconds = t
    walk.reset(obs.q_deg)
    walk.command(0.0, 0.0, 0.0)
    ok = True
    n_hold = int(round(hold_s / DT))
    for k in range(n_hold):
        cmd = walk.step(np.radians(obs.gyro_dps), obs.acc)
        obs = sim.cycle(cmd)
        p, q = sim.torso_pose()
        max_z = max(max_z, float(p[2]))
        if k >= n_hold - int(round(1.0 / DT)) and (torso_up(q) < math.cos(math.radians(25.0)) or p[2] < 0.85 * stand_z):
            ok = False
    p, q = sim.torso_pose()
    return {"success": ok, "seconds": seconds, "up_end": torso_up(q), "z_end": float(p[2]),
            "max_z": max_z, "max_up": max_up}


def torso_up_vector(quat) -> tuple[float, float, float]:
    """The world's up direction in the torso frame from the torso's quaternion (w x y z, world frame)."""
    w, x, y, z = (float(v) for v in quat)
    return (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def roll_trial(sim, getup: "GetUp", seed: int, hold_s: float = 0.5) -> dict:
    """The roll from the back alone (``ROLL``), from :func:`lay_down`'s pose on the back, then ``hold_s`` in
    its last keyframe. ``up_x`` is the up direction's torso-x component at the end: +1 on the back, -1 on
    the front (rolled over); ``seconds`` the roll's duration."""
    obs = lay_down(sim, BACK, seed)
    getup.start(ROLL, obs.q_deg)
    t = 0.0
    cmd = None
    while True:
        c = getup.step()
        if c is None:
            break
        cmd = c.copy()
        sim.cycle(cmd)
        t += DT
    for _ in range(int(round(hold_s / DT))):
        sim.cycle(cmd)
    up = torso_up_vector(sim.torso_pose()[1])
    return {"up_x": up[0], "seconds": t}
