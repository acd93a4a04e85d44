"""One T1's motion core for agent_io: the coordinator's walk and head in, the cycle's joint commands out.

Data path (rcssservermj, every cycle): the percept's gyro and accelerometer
and the action's ``walk`` (vx m/s forward, vy m/s left, ω rad/s
counter-clockwise, body frame) and ``head`` (pan rad positive left, tilt rad
positive up) -> :class:`~services.motion.walk.Walk` -> one PD target per
actuator, ``(<actuator> q_deg dq_deg_s kp kd tau)``, sent in full every cycle
(the server resets every gain when anyone joins).

The walk clamps the command to its measured profile (:meth:`Walk.profile`);
the head's two rows are the action's target instead of the walk's. A beam
leaves every joint at 0 on the server: :meth:`MotionCore.restart` makes the
next cycle blend from the joints it then measures into the walk's stance.

Falls: an attitude filter (:class:`shared.attitude.AttitudeFilter`, the
localizer's) follows the torso's up direction from the gyro and the
accelerometer. Once the torso lies on its front or its back
(:func:`services.motion.getup.lying_side`) and has turned slower than
``STILL_DPS`` for the get-up's ``settle_s``, the core plays the get-up from
that side (:class:`services.motion.getup.GetUp`) whatever the action asks,
then hands back to the walk from the joints it measures. A robot lying on
its side waits until it rolls onto the front or the back. The action's
``get_up`` is therefore implied. A get-up whose measured success is below
``services.motion.getup.MIN_SUCCESS`` is not played: the robot lies still
for the referee to stand it up at the touchline (``getups_skipped``).

The server resetting every joint to 0 (a beam, the referee's drop) ends any
motion in progress: the walk starts again from the zero joints.
"""

from __future__ import annotations

import math
import time

import numpy as np

from services.motion.getup import GetUp, keyframe_vector, load_getup, lying_side
from shared.attitude import AttitudeFilter, LYING_TILT_RAD
from shared.robots import T1, JointReset, RobotModel
from shared.schemas import Percept

__all__ = ["MotionCore", "encode", "STILL_DPS"]

#: a lying torso that turns slower than this (deg/s, gyro norm) has come to rest
STILL_DPS = 40.0
#: the gains of lying flat (N m/rad, N m s/rad): enough to straighten the legs, soft enough not to bounce
FLAT_KP = 50.0
FLAT_KD = 2.0
#: a kick asked starts once the walk has stopped, if that takes no longer than this (s): a stop from
#: 0.4 m/s takes 1.5 s offline, from 0.15 m/s 0.9 s
KICK_COMMIT_S = 2.5
_UPRIGHT_COS = math.cos(LYING_TILT_RAD)


_FORMATS: dict[tuple[str, ...], str] = {}


def encode(names, cmd: np.ndarray, parsed: bool = False) -> tuple[str, np.ndarray | None]:
    """Joint commands ``cmd`` (n, 5: q deg, dq deg/s, kp, kd, tau) as the server's text for the
    actuators ``names``; with ``parsed`` also the numbers as the server reads them back (n, 5).
    One format string per actuator list, applied once: the server's text is half the motion core's
    CPU when formatted field by field."""
    key = tuple(names)
    fmt = _FORMATS.get(key)
    if fmt is None:
        fmt = _FORMATS[key] = "".join("(%s %%.4f %%.4f %%.3f %%.3f %%.3f)" % n for n in key)
    text = fmt % tuple(cmd.ravel().tolist())
    if not parsed:
        return text, None
    sent = np.array([[float(v) for v in part.split()[1:]] for part in text[1:-1].split(")(")])
    return text, sent


class MotionCore:
    """The walk of one agent (not thread-safe); ``step`` once per perception."""

    def __init__(self, robot: RobotModel = T1, walk=None) -> None:
        from services.motion.walk import Walk, load_params  # needs mujoco (the T1 model is read from rcsssmj)

        self.robot = robot
        self.walk = walk if walk is not None else Walk(load_params())
        names = self.walk.t1.actuators
        joint_of = dict(zip(robot.actuators, robot.joints))
        missing = [a for a in names if a not in joint_of]
        if missing:
            raise ValueError(f"the walk drives actuators robot {robot.name!r} does not have: {missing}")
        self._names = names
        self._joints = [joint_of[a] for a in names]
        self._i_pan = names.index(robot.pan_actuator)
        self._i_tilt = names.index(robot.tilt_actuator)
        self._restart = True
        self._beamed = False
        #: thread CPU (s) of the last step, for the motion_ms gauge
        self.last_cpu_s = 0.0

        self.getup = GetUp(names, self.walk.stance_deg(), load_getup(), limits_deg=self.walk.t1.limits_deg(),
                           pitch_ref_deg=math.degrees(self.walk.p.torso_pitch))
        #: the kick, or None with ``kick_error`` saying why there is none
        self.kick = None
        self.kick_error = ""
        try:
            from services.motion.kick import Kick, load_kick

            self.kick = Kick(self.walk, load_kick())
        except (FileNotFoundError, ValueError, KeyError) as exc:
            self.kick_error = f"no kick: {exc}"
        #: kicks played (started); the server's drops seen (every joint set to 0 from one cycle to the next)
        self.kicks = 0
        self.drops = 0
        self._reset = JointReset()
        #: a kick asked and not yet started: (speed m/s, foot, server time asked s)
        self._kick_pending: tuple[float, str, float] | None = None
        self._time_s = 0.0
        self.attitude = AttitudeFilter()
        #: falls seen (upright -> lying), get-ups started, get-ups that ended upright
        self.falls = 0
        self.getups = 0
        self.getups_done = 0
        #: falls the core did not get up from because the motion is not good enough (MIN_SUCCESS)
        self.getups_skipped = 0
        #: lying flat: every joint at 0 but the arms along the body (the get-up's flat pose), soft
        self._flat = np.zeros((len(names), 5))
        self._flat[:, 0] = keyframe_vector(names, {"sr": -75.0}, np.zeros(len(names)))
        self._flat[:, 2] = FLAT_KP
        self._flat[:, 3] = FLAT_KD
        self._upright = True
        self._lying_flat = False
        self._still_s = 0.0
        self._q = np.zeros(len(names))

    @property
    def state(self) -> str:
        """``walk``, ``kick`` (playing a kick), ``getup`` (playing a get-up) or ``fallen`` (lying, waiting to
        come to rest)."""
        if self.getup.active:
            return "getup"
        if self.kick is not None and self.kick.active:
            return "kick"
        return "walk" if self._upright else "fallen"

    def profile(self) -> dict:
        """The walk's command and acceleration limits (see :meth:`Walk.profile`)."""
        return self.walk.profile()

    def restart(self, beamed: bool = False) -> None:
        """A new connection (blend from the joints measured next), or a beam sent with this cycle's
        commands (``beamed``): the server sets every joint to 0 and stands the robot up in the physics step
        the next commands act in, while the next perception still shows the robot before the beam, so the
        walk starts from 0 at once and a get-up in progress ends."""
        self._restart = True
        self._beamed = beamed
        if beamed:
            self._lying_flat = False
            self._kick_pending = None
            self.getup.side = None
            if self.kick is not None:
                self.kick.side = None
            self.attitude.reset()
            self._upright = True
            self._still_s = 0.0

    def step(
        self,
        percept: Percept,
        walk: tuple[float, float, float] | None,
        head: tuple[float, float],
        kick: tuple[float, float] | None = None,
        kick_foot: str | None = None,
    ) -> str:
        """This cycle's joint commands (every actuator) for the ``walk`` command and the ``head`` target.

        ``kick`` (speed m/s, direction rad from the heading, counter-clockwise) asks for a kick with the
        ``kick_foot`` leg ("left" default, "right"): the walk stops, and once it stands (within
        ``KICK_COMMIT_S`` of the ask) the kick plays to its end whatever the next actions ask; the walk
        then goes on from the joints measured. A kick asked while the robot lies, gets up or kicks is
        ignored."""
        t0 = time.thread_time()
        w = self.walk
        joints = percept.joints_rad
        q = self._q
        for i, j in enumerate(self._joints):
            q[i] = math.degrees(joints.get(j, 0.0))
        gyro = percept.gyro_dps
        self._time_s = percept.server_time_s
        if self._reset.update(joints.values()):
            # the server put the robot down upright with every joint at 0 (the referee's drop of a robot
            # too long on the ground, a beam by a trainer): whatever was playing is over
            self.restart(beamed=True)
            self.drops += 1
        self.attitude.update(percept.server_time_s, gyro, percept.acc_mps2)
        cmd = self._getup_step(q, gyro)
        if cmd is None:
            cmd = self._kick_step(q, gyro, kick, kick_foot)
        if cmd is not None:
            text, _ = encode(self._names, cmd)
            self.last_cpu_s = time.thread_time() - t0
            return text
        if self._restart:
            w.reset(np.zeros_like(q) if self._beamed else q)
            self._restart = self._beamed = False
        stopping = kick is not None or self._kick_pending is not None
        vx, vy, omega = walk if walk is not None and self._upright and not stopping else (0.0, 0.0, 0.0)
        w.command(vx, vy, omega)
        cmd = w.step(np.radians(np.asarray(gyro, dtype=float)), np.asarray(percept.acc_mps2, dtype=float))
        r = self.robot
        pan = min(max(head[0], r.pan_limits[0]), r.pan_limits[1])
        tilt = min(max(head[1], r.tilt_limits[0]), r.tilt_limits[1])
        cmd[self._i_pan, 0] = math.degrees(pan)
        cmd[self._i_tilt, 0] = math.degrees(tilt / r.tilt_joint_sign)
        cmd[self._i_pan, 1] = cmd[self._i_tilt, 1] = 0.0
        text, _ = encode(self._names, cmd)
        self.last_cpu_s = time.thread_time() - t0
        return text

    def _getup_step(self, q_deg: np.ndarray, gyro_dps) -> np.ndarray | None:
        """The get-up's command this cycle, or None when the walk drives the joints."""
        gu = self.getup
        if gu.active:
            cmd = gu.step(gyro_dps, self.attitude.up)
            if not gu.active:
                # the last keyframe is the walk's stance: the walk goes on from what is measured next
                self._restart = True
                self._still_s = 0.0
                if self.attitude.up[2] > _UPRIGHT_COS:
                    self.getups_done += 1
                    self._upright = True
            return cmd
        up = self.attitude.up
        if up[2] > _UPRIGHT_COS:
            if not self._upright:
                self._upright = True
                if self._lying_flat:
                    self._lying_flat = False
                    self._restart = True  # the walk goes on from the flat joints
            self._still_s = 0.0
            return None
        if self._upright:
            self._upright = False
            self.falls += 1
        if self._lying_flat:
            return self._flat  # until the referee (or a push) stands the robot up
        side = lying_side(up)
        rate = math.sqrt(gyro_dps[0] ** 2 + gyro_dps[1] ** 2 + gyro_dps[2] ** 2)
        self._still_s = self._still_s + 0.02 if side is not None and rate < STILL_DPS else 0.0
        if side is None or self._still_s < gu.p.settle_s:
            return None
        if not gu.enabled(side):
            # lie flat and still: the referee stands the robot up at the touchline once its torso has been
            # below 0.15 m for 15 s (services.motion.getup, MIN_SUCCESS); the stance's bent legs would
            # prop a robot lying on its front 0.21 m up
            self.getups_skipped += 1
            self._lying_flat = True
            return self._flat
        return self._start_getup(side, q_deg, gyro_dps)

    def _start_getup(self, side: str, q_deg: np.ndarray, gyro_dps) -> np.ndarray:
        gu = self.getup
        self.getups += 1
        gu.start(side, q_deg)
        return gu.step(gyro_dps, self.attitude.up)

    def _kick_step(self, q_deg: np.ndarray, gyro_dps, kick, kick_foot) -> np.ndarray | None:
        """The kick's command this cycle, or None when the walk drives the joints (stopping first for a kick)."""
        k = self.kick
        if k is None:
            return None
        if k.active:
            cmd = k.step(np.radians(np.asarray(gyro_dps, dtype=float)))
            if not k.active:
                self._restart = True  # the last keyframe is the stance: the walk goes on from there
            return cmd
        now = self._time_s
        if kick is not None and self._upright:
            # a kick asked is a kick committed: the walk steps on while it stops (5-12 cm), which may carry
            # the ball out of the window the coordinator asked it in
            self._kick_pending = (float(kick[0]), kick_foot if kick_foot in ("left", "right") else "left", now)
        pending = self._kick_pending
        if pending is None:
            return None
        if not self._upright or now - pending[2] > KICK_COMMIT_S:
            self._kick_pending = None
            return None
        if self._restart or not self.walk.standing:
            return None
        self._kick_pending = None
        self.kicks += 1
        k.start(pending[1], pending[0], q_deg)
        return k.step(np.radians(np.asarray(gyro_dps, dtype=float)))
