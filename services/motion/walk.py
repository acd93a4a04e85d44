"""Omnidirectional walk of the T1: footsteps from a commanded (vx, vy, ω),
the CoM by ZMP preview control of the linear inverted pendulum
(:mod:`.preview`), feet and torso through the closed-form leg IK
(:mod:`.ik`), and gyro feedback at the ankles and hips.

Frames and units:

* odometry frame ``O``: on the floor, fixed where the walk was reset
  (x forward, y left, z up, metres, yaw counter-clockwise in radians);
  feet are the centres of their soles on the floor, ``(x, y, yaw)`` in O;
* the command ``(vx, vy, ω)`` is in the robot's own frame: m/s forward
  and to the left, rad/s counter-clockwise;
* the torso frame ``T`` as in :mod:`.t1_model`; the gyro reading is T's
  angular rate in T (rad/s): ``gx`` positive rolls to the right side down,
  ``gy`` positive pitches nose down.

Footsteps (``Ts`` the step time): a step moves the walk's centre pose
``c`` by ``(vx Ts, 2 vy Ts, 2 ω Ts)`` in c's frame, where the lateral and
turning parts go only with the steps of the foot on the side they move
toward (left for vy > 0 or ω > 0) and the other foot closes up, so the
feet never cross and the mean speed is (vx, vy, ω). The swing foot lands
on ``c ⊕ (0, ±W/2, 0)``. The command the steps use follows the asked one
with the acceleration limits per step (``a Ts``).

ZMP reference: at each step's start a double-support ramp of
``ds_ratio Ts`` from the previous support foot's ZMP point to the new one,
then held; a start ramps it from the feet's midpoint to the first support
foot, a stop back to the midpoint (the walk stops once the command is 0
and both feet stand at their nominal places). The reference is rebuilt
every cycle ``N`` cycles ahead from the same (deterministic) footstep rule,
so the preview sees every step the walk will take under the present
command.

Balance: joint targets get ``k · gyro`` added: hip pitch and ankle pitch
from ``gy``, hip roll and ankle roll from ``gx`` (gains in rad per rad/s);
and ``k · tilt`` from the torso's estimated pitch error (against
``torso_pitch``) and roll, a complementary filter of the integrated gyro
and the accelerometer's gravity direction (at rest the accelerometer reads
``(−g sin θ, g cos θ sin φ, g cos θ cos φ)`` for pitch θ (nose down
positive) and roll φ (left side up positive), so ``θ = atan2(−ax, az)``,
``φ = atan2(ay, az)``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from services.motion.ik import LegIK
from shared.geometry import rot_y, rot_z
from services.motion.preview import PreviewController
from services.motion.t1_model import T1Model, com_in_torso, load_t1

DT = 0.02
STAND, START, WALK, STOP = 0, 1, 2, 3
LEFT, RIGHT = 0, 1
_SIGN = (1.0, -1.0)


@dataclass
class WalkParams:
    """Walk parameters (SI units: s, m, rad, N m/rad); :meth:`check` names a bad one."""

    step_s: float = 0.34          # duration of one step, s
    ds_ratio: float = 0.2         # fraction of a step on both feet
    start_s: float = 0.4          # weight shift before the first step, s
    stop_s: float = 0.4           # weight shift back to the middle after the last, s
    torso_z: float = 0.62         # torso origin above the floor, m
    torso_pitch: float = 0.05     # forward lean of the torso, rad
    width: float = 0.21           # lateral distance of the sole centres, m
    lift: float = 0.05            # swing foot's peak height, m
    zmp_x: float = 0.0            # ZMP point forward of the sole centre, m
    zmp_in: float = 0.01          # ZMP point inward of the sole centre, m
    com_x: float = 0.0            # CoM correction forward in the torso frame, m
    preview_s: float = 1.6        # preview horizon, s
    preview_r: float = 1e-6       # jerk weight of the preview cost (ZMP weight 1)
    vx_max: float = 0.6           # m/s
    vx_min: float = -0.4          # m/s
    vy_max: float = 0.3           # m/s
    omega_max: float = 1.2        # rad/s
    acc_x: float = 0.6            # m/s²
    acc_y: float = 0.6            # m/s²
    acc_omega: float = 2.0        # rad/s²
    kp_leg: float = 150.0
    kd_leg: float = 3.0
    kp_arm: float = 30.0
    kd_arm: float = 1.0
    shoulder_roll: float = 1.31   # arms down: left -this, right +this, rad
    arm_swing: float = 0.0        # shoulder pitch per metre of the other foot's lead, rad/m
    gyro_ankle_pitch: float = 0.0
    gyro_ankle_roll: float = 0.0
    gyro_hip_pitch: float = 0.0
    gyro_hip_roll: float = 0.0
    tilt_hip_pitch: float = 0.0   # hip pitch per rad of torso pitch error, rad/rad
    tilt_hip_roll: float = 0.0    # hip roll per rad of torso roll, rad/rad
    tilt_ankle_pitch: float = 0.0
    tilt_ankle_roll: float = 0.0
    tilt_filter: float = 0.02     # accelerometer weight per cycle of the tilt estimate
    blend_s: float = 0.5          # from the measured joints to the walk's stance, s

    def check(self) -> "WalkParams":
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"walk parameter {what} (services/motion/walk.py WalkParams)")

        need(0.1 <= self.step_s <= 1.0, f"step_s must be 0.1..1.0 s, got {self.step_s}")
        need(0.0 <= self.ds_ratio < 0.8, f"ds_ratio must be 0..0.8, got {self.ds_ratio}")
        need(self.start_s >= DT and self.stop_s >= DT, f"start_s and stop_s must be >= {DT} s")
        need(0.3 <= self.torso_z <= 0.68, f"torso_z must be 0.3..0.68 m, got {self.torso_z}")
        need(0.1 <= self.width <= 0.4, f"width must be 0.1..0.4 m, got {self.width}")
        need(0.0 <= self.lift <= 0.15, f"lift must be 0..0.15 m, got {self.lift}")
        need(self.preview_s >= 0.4, f"preview_s must be >= 0.4 s, got {self.preview_s}")
        need(self.preview_r > 0.0, f"preview_r must be > 0, got {self.preview_r}")
        need(self.vx_max >= 0.0 >= self.vx_min, "needs vx_min <= 0 <= vx_max")
        need(self.vy_max >= 0.0 and self.omega_max >= 0.0, "vy_max and omega_max must be >= 0")
        need(min(self.acc_x, self.acc_y, self.acc_omega) > 0.0, "acc_x, acc_y, acc_omega must be > 0")
        need(min(self.kp_leg, self.kd_leg, self.kp_arm, self.kd_arm) >= 0.0, "gains must be >= 0")
        need(self.blend_s >= 0.0, f"blend_s must be >= 0 s, got {self.blend_s}")
        need(0.0 <= self.tilt_filter <= 1.0, f"tilt_filter must be 0..1, got {self.tilt_filter}")
        return self

    @classmethod
    def from_dict(cls, data: dict) -> "WalkParams":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown walk parameters {unknown}; known: {sorted(known)}")
        return cls(**{k: float(v) for k, v in data.items()}).check()

    def to_dict(self) -> dict:
        return asdict(self)


DEFAULT_PARAMS_FILE = Path(__file__).with_name("params") / "t1_walk.json"


def load_params(path: Path | str | None = None) -> WalkParams:
    """The tuned walk parameters (``params/t1_walk.json``'s ``params``), or the
    defaults when no file has been written yet."""
    path = Path(path) if path is not None else DEFAULT_PARAMS_FILE
    if not path.exists():
        if path == DEFAULT_PARAMS_FILE:
            return WalkParams().check()
        raise FileNotFoundError(f"no walk parameter file at {path}")
    data = json.loads(path.read_text())
    return WalkParams.from_dict(data.get("params", data))


def _pose_add(c, dx: float, dy: float, dth: float):
    """c ⊕ (dx, dy, dth): a displacement in c's own frame."""
    cs, sn = math.cos(c[2]), math.sin(c[2])
    return [c[0] + cs * dx - sn * dy, c[1] + sn * dx + cs * dy, c[2] + dth]


def _ramp(v: float, target: float, dv: float) -> float:
    return v + min(dv, max(-dv, target - v))


class Walk:
    """The walking-pattern generator; one :meth:`step` per 20 ms cycle."""

    def __init__(self, params: WalkParams | None = None, t1: T1Model | None = None) -> None:
        self.p = p = (params or load_params()).check()
        self.t1 = t1 = t1 or load_t1()
        self.ik = (LegIK(t1.left), LegIK(t1.right))
        self.sole = (t1.left.sole_offset.copy(), t1.right.sole_offset.copy())
        self.step_n = max(2, int(round(p.step_s / DT)))
        self.ds_n = max(1, int(round(p.ds_ratio * self.step_n)))
        self.start_n = max(1, int(round(p.start_s / DT)))
        self.stop_n = max(1, int(round(p.stop_s / DT)))
        self.blend_n = int(round(p.blend_s / DT))
        self.Ts = self.step_n * DT
        self.com = self._stance_com()
        self.com[0] += p.com_x
        zc = p.torso_z + self.com[2]
        self.pc = PreviewController(zc, DT, int(round(p.preview_s / DT)), r=p.preview_r)
        n = len(t1.actuators)
        self.out = np.zeros((n, 5))
        self.q = np.zeros(n)
        self.q_prev = np.zeros(n)
        self.q_blend = np.zeros(n)
        idx = t1.index
        self.i_leg = (np.array([idx(a) for a in t1.left.actuator_names]),
                      np.array([idx(a) for a in t1.right.actuator_names]))
        legs = {a for a in t1.actuators if a[1:3] == "le" or a == "te1"}
        self.out[:, 2] = [p.kp_leg if a in legs else p.kp_arm for a in t1.actuators]
        self.out[:, 3] = [p.kd_leg if a in legs else p.kd_arm for a in t1.actuators]
        self.i_lsr, self.i_rsr = idx("lae2"), idx("rae2")
        self.i_lsp, self.i_rsp = idx("lae1"), idx("rae1")
        # the joints the walk holds at 0 (head, elbows, waist; the shoulder pitch without arm swing):
        # written every cycle, or a reset's blend from measured joints would leave them where it ended
        legs_and_roll = set(self.i_leg[0]) | set(self.i_leg[1]) | {self.i_lsr, self.i_rsr}
        self.i_rest = np.array([i for i in range(n) if i not in legs_and_roll])
        self._plan = np.zeros((max(self.step_n, self.start_n, self.stop_n) + self.pc.horizon + 1, 2))
        self.reset()

    # -- stance ------------------------------------------------------------

    def _stance_com(self) -> np.ndarray:
        """CoM in the torso frame at the stance (two fixed-point passes:
        the stance depends on where the CoM is)."""
        com = com_in_torso({})
        for _ in range(2):
            q = self._stance_joints(com)
            com = com_in_torso(q)
        return com

    def _stance_joints(self, com: np.ndarray) -> dict[str, float]:
        p = self.p
        Rt = rot_y(p.torso_pitch)
        pt = np.array([0.0, 0.0, p.torso_z]) - Rt @ np.array([com[0], com[1], 0.0])
        pt[2] = p.torso_z
        q = {}
        for side in (LEFT, RIGHT):
            ik = self.ik[side]
            ik.q[:] = 0.0
            ik.q[3] = 0.6
            sole = np.array([0.0, _SIGN[side] * p.width / 2.0, 0.0])
            link = sole - self.sole[side]
            sol = ik.solve(Rt.T @ (link - pt), Rt.T, passes=8)
            for name, angle in zip(ik.chain.actuator_names, sol):
                q[name] = float(angle)
        return q

    def reset(self, q_measured_deg: np.ndarray | None = None) -> None:
        """Stand still at the odometry origin; the joint targets blend from
        ``q_measured_deg`` (server order, degrees) into the stance over
        ``blend_s``."""
        p = self.p
        self.mode = STAND
        self.i = 0
        self.sup = RIGHT
        self.c = [0.0, 0.0, 0.0]
        self.feet = [[0.0, p.width / 2.0, 0.0], [0.0, -p.width / 2.0, 0.0]]
        self.swing_from = [0.0, 0.0, 0.0]
        self.swing_to = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.target = [0.0, 0.0, 0.0]
        self.z_from = [0.0, 0.0]
        self.z_to = [0.0, 0.0]
        self.seg_n, self.ramp_n = 1, 1
        self.pc.reset(0.0, 0.0)
        self.seg_id = 0
        self._plan_key = None
        self.cycle = 0
        self.pitch = self.p.torso_pitch
        self.roll = 0.0
        for ik in self.ik:
            ik.q[:] = 0.0
            ik.q[3] = 0.6
        if q_measured_deg is not None:
            self.q_blend[:] = np.radians(q_measured_deg)
        else:
            self.q_blend[:] = np.nan
        self.q_prev[:] = np.nan

    @property
    def standing(self) -> bool:
        """Standing still in the stance: no step under way, a stop ended, the blend from a reset done."""
        return self.mode == STAND and self.cycle > self.blend_n and all(abs(v) < 1e-9 for v in self.v)

    def stance_deg(self) -> np.ndarray:
        """The joint targets of standing still (deg, actuator order): the first cycle after a reset
        without a blend. Leaves the walk reset."""
        self.reset()
        q = self.step().copy()[:, 0]
        self.reset()
        return q

    # -- footsteps -----------------------------------------------------------

    def _zmp_point(self, foot, side: int):
        p = self.p
        cs, sn = math.cos(foot[2]), math.sin(foot[2])
        dy = -_SIGN[side] * p.zmp_in
        return [foot[0] + cs * p.zmp_x - sn * dy, foot[1] + sn * p.zmp_x + cs * dy]

    @staticmethod
    def _middle(feet):
        return [(feet[0][0] + feet[1][0]) / 2.0, (feet[0][1] + feet[1][1]) / 2.0]

    def _nominal(self, feet, c) -> bool:
        w = self.p.width / 2.0
        for side in (LEFT, RIGHT):
            f = _pose_add(c, 0.0, _SIGN[side] * w, 0.0)
            if abs(f[0] - feet[side][0]) > 1e-3 or abs(f[1] - feet[side][1]) > 1e-3 or abs(f[2] - feet[side][2]) > 1e-3:
                return False
        return True

    def _transition(self, mode, sup, feet, c, v, z_to, target):
        """The segment after the present one. Pure: returns (mode, sup, feet,
        c, v, z_from, z_to, seg_n, ramp_n, swing_target or None)."""
        p = self.p
        moving = abs(target[0]) + abs(target[1]) + abs(target[2]) > 1e-6
        if mode in (STAND, STOP):
            if not moving:
                mid = self._middle(feet)
                return STAND, sup, feet, c, v, z_to, mid, 1, 1, None
            # the first swing foot is the one on the side the robot moves or turns to
            first_swing = LEFT if (target[1] > 1e-6 or (abs(target[1]) <= 1e-6 and target[2] > 1e-6)) else RIGHT
            if target[1] < -1e-6 or (abs(target[1]) <= 1e-6 and target[2] < -1e-6):
                first_swing = RIGHT
            sup = 1 - first_swing
            return START, sup, feet, c, v, z_to, self._zmp_point(feet[sup], sup), self.start_n, self.start_n, None
        Ts = self.Ts
        if mode == START:
            new_sup = sup
        else:
            new_sup = 1 - sup  # the swing foot has landed
            v = [_ramp(v[0], target[0], p.acc_x * Ts), _ramp(v[1], target[1], p.acc_y * Ts),
                 _ramp(v[2], target[2], p.acc_omega * Ts)]
            if not moving and abs(v[0]) + abs(v[1]) + abs(v[2]) < 1e-9 and self._nominal(feet, c):
                return STOP, new_sup, feet, c, v, z_to, self._middle(feet), self.stop_n, self.stop_n, None
        swing = 1 - new_sup
        s = _SIGN[swing]
        dy = 2.0 * v[1] * Ts if v[1] * s > 0.0 else 0.0
        dth = 2.0 * v[2] * Ts if v[2] * s > 0.0 else 0.0
        c = _pose_add(c, v[0] * Ts, dy, dth)
        to = _pose_add(c, 0.0, s * p.width / 2.0, 0.0)
        z_new = self._zmp_point(feet[new_sup], new_sup)
        if swing == LEFT:
            feet = [to, feet[1]]
        else:
            feet = [feet[0], to]
        return WALK, new_sup, feet, c, v, z_to, z_new, self.step_n, self.ds_n, to

    def _fill_ref(self) -> None:
        """The ZMP reference for the next N cycles into the preview's buffer.

        The plan from the present segment's start depends only on the state
        at that start and on the asked command, so it is computed once per
        segment (or command change) for the segment plus the horizon, and each
        cycle takes its window."""
        key = (self.seg_id, self.target[0], self.target[1], self.target[2])
        if key != self._plan_key:
            self._plan_key = key
            self._plan_rows(self._plan[: self.seg_n + self.pc.horizon])
        a = self.i + 1
        self.pc.ref[:] = self._plan[a:a + self.pc.horizon]

    def _plan_rows(self, ref: np.ndarray) -> None:
        """Row r: the ZMP reference at the present segment's cycle r (and on into the next segments)."""
        N = ref.shape[0]
        row = 0
        mode, sup, feet, c, v = self.mode, self.sup, self.feet, self.c, self.v
        z_from, z_to, seg_n, ramp_n = self.z_from, self.z_to, self.seg_n, self.ramp_n
        # the feet of the present WALK step as they will be after it (swing landed)
        if mode == WALK:
            feet = [self.swing_to, feet[1]] if sup == RIGHT else [feet[0], self.swing_to]
        a = 0
        while row < N:
            count = min(seg_n - a, N - row)
            if count > 0:
                k = np.arange(a + 1, a + 1 + count, dtype=float) / ramp_n
                np.minimum(k, 1.0, out=k)
                ref[row:row + count, 0] = z_from[0] + (z_to[0] - z_from[0]) * k
                ref[row:row + count, 1] = z_from[1] + (z_to[1] - z_from[1]) * k
                row += count
            if row >= N:
                break
            mode, sup, feet, c, v, z_from, z_to, seg_n, ramp_n, _ = self._transition(
                mode, sup, feet, c, v, z_to, self.target)
            a = 0
            if mode == STAND:
                ref[row:, 0] = z_to[0]
                ref[row:, 1] = z_to[1]
                break

    # -- the cycle -------------------------------------------------------------

    def profile(self) -> dict:
        """What the coordinator may ask for: the command limits (m/s, rad/s),
        the acceleration limits (m/s², rad/s², applied per step) and the
        step time (s). Measured speeds are in the parameter file's
        ``measured``."""
        p = self.p
        return {"vx_max": p.vx_max, "vx_min": p.vx_min, "vy_max": p.vy_max, "omega_max": p.omega_max,
                "acc_x": p.acc_x, "acc_y": p.acc_y, "acc_omega": p.acc_omega, "step_s": self.Ts,
                "combined": "diamond"}

    def scaled(self, vx: float, vy: float, omega: float) -> tuple[float, float, float]:
        """The command the walk executes for an asked (vx m/s, vy m/s, ω rad/s): each clamped to its limit,
        then the three scaled together into the diamond ``|vx|/vx_lim + |vy|/vy_max + |ω|/omega_max <= 1``
        (``vx_lim`` is vx_max forward, −vx_min backward). The limits hold one axis at a time; combined at
        the surface of the ellipsoid (the same sum of squares) the walk fell in 3 of 6 offline walks to a
        pose with the coordinator's ``walk_to`` (a command that turns and sidesteps a little every cycle at
        full speed), in none of 24 with the diamond."""
        p = self.p
        vx = min(p.vx_max, max(p.vx_min, vx))
        vy = min(p.vy_max, max(-p.vy_max, vy))
        omega = min(p.omega_max, max(-p.omega_max, omega))
        lim = p.vx_max if vx >= 0.0 else -p.vx_min
        r = 0.0
        if lim > 0.0:
            r += abs(vx) / lim
        if p.vy_max > 0.0:
            r += abs(vy) / p.vy_max
        if p.omega_max > 0.0:
            r += abs(omega) / p.omega_max
        if r > 1.0:
            vx, vy, omega = vx / r, vy / r, omega / r
        return vx, vy, omega

    def command(self, vx: float, vy: float, omega: float) -> None:
        """Ask for (vx m/s, vy m/s, ω rad/s), executed as :meth:`scaled` makes it."""
        self.target = list(self.scaled(vx, vy, omega))

    def step(self, gyro: np.ndarray | None = None, acc: np.ndarray | None = None) -> np.ndarray:
        """Advance 20 ms; ``gyro`` is the torso's rate in rad/s and ``acc`` the
        accelerometer in m/s² (both torso frame, as perceived).
        Returns the (n, 5) command in server units (q deg, dq deg/s, kp, kd,
        tau) for every actuator; the array is reused by the next call."""
        p = self.p
        # advance the segment
        self.i += 1
        if self.i >= self.seg_n:
            if self.mode == WALK:
                self.feet[1 - self.sup] = self.swing_to
            (self.mode, self.sup, feet, self.c, self.v, self.z_from, self.z_to,
             self.seg_n, self.ramp_n, to) = self._transition(
                self.mode, self.sup, self.feet, self.c, self.v, self.z_to, self.target)
            if to is not None:
                self.swing_from = self.feet[1 - self.sup]
                self.swing_to = to
            self.i = 0
            self.seg_id += 1
        self._fill_ref()
        x = self.pc.step()
        self.cycle += 1
        # feet now
        lift = 0.0
        feet = self.feet
        if self.mode == WALK:
            sw = 1 - self.sup
            ph = (self.i + 1 - self.ds_n) / (self.step_n - self.ds_n)
            ph = min(1.0, max(0.0, ph))
            s = 0.5 - 0.5 * math.cos(math.pi * ph)
            lift = p.lift * (0.5 - 0.5 * math.cos(2.0 * math.pi * ph))
            a, b = self.swing_from, self.swing_to
            swing = [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s]
            feet = [swing, feet[1]] if sw == LEFT else [feet[0], swing]
        else:
            sw = -1
        # torso: yaw the mean of the feet's, CoM over the preview's
        yaw = 0.5 * (feet[0][2] + feet[1][2])
        Rt = rot_z(yaw) @ rot_y(p.torso_pitch)
        com = self.com
        pt = np.array([x[0, 0], x[0, 1], p.torso_z]) - Rt @ com
        pt[2] = p.torso_z
        RtT = Rt.T
        q = self.q
        for side in (LEFT, RIGHT):
            f = feet[side]
            Rf = rot_z(f[2])
            link = np.array([f[0], f[1], lift if side == sw else 0.0]) - Rf @ self.sole[side]
            q[self.i_leg[side]] = self.ik[side].solve(RtT @ (link - pt), RtT @ Rf, passes=2)
        q[self.i_rest] = 0.0
        q[self.i_lsr] = -p.shoulder_roll
        q[self.i_rsr] = p.shoulder_roll
        if p.arm_swing:
            lead = (feet[LEFT][0] - feet[RIGHT][0]) * math.cos(yaw) + (feet[LEFT][1] - feet[RIGHT][1]) * math.sin(yaw)
            q[self.i_lsp] = p.arm_swing * lead
            q[self.i_rsp] = -p.arm_swing * lead
        if gyro is not None:
            gx, gy = float(gyro[0]), float(gyro[1])
            for side in (LEFT, RIGHT):
                il = self.i_leg[side]
                q[il[0]] += p.gyro_hip_pitch * gy
                q[il[1]] += p.gyro_hip_roll * gx
                q[il[4]] += p.gyro_ankle_pitch * gy
                q[il[5]] += p.gyro_ankle_roll * gx
            self.pitch += gy * DT
            self.roll += gx * DT
            if acc is not None and acc[2] > 1.0:
                a = p.tilt_filter
                self.pitch += a * (math.atan2(-float(acc[0]), float(acc[2])) - self.pitch)
                self.roll += a * (math.atan2(float(acc[1]), float(acc[2])) - self.roll)
            ep = self.pitch - p.torso_pitch
            er = self.roll
            for side in (LEFT, RIGHT):
                il = self.i_leg[side]
                q[il[0]] += p.tilt_hip_pitch * ep
                q[il[1]] += p.tilt_hip_roll * er
                q[il[4]] += p.tilt_ankle_pitch * ep
                q[il[5]] += p.tilt_ankle_roll * er
        if self.cycle <= self.blend_n and not np.isnan(self.q_blend[0]):
            w = self.cycle / self.blend_n
            q[:] = self.q_blend + (q - self.q_blend) * w
        out = self.out
        out[:, 0] = np.degrees(q)
        if np.isnan(self.q_prev[0]):
            out[:, 1] = 0.0
        else:
            out[:, 1] = np.degrees(q - self.q_prev) / DT
        self.q_prev[:] = q
        return out
