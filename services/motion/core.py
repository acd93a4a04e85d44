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
Kick and get-up are not here yet: agent_io counts them as unavailable.
"""

from __future__ import annotations

import math
import time

import numpy as np

from shared.robots import T1, RobotModel
from shared.schemas import Percept

__all__ = ["MotionCore", "encode"]


def encode(names, cmd: np.ndarray, parsed: bool = False) -> tuple[str, np.ndarray | None]:
    """Joint commands ``cmd`` (n, 5: q deg, dq deg/s, kp, kd, tau) as the server's text for the
    actuators ``names``; with ``parsed`` also the numbers as the server reads them back (n, 5)."""
    parts = []
    sent = np.zeros_like(cmd) if parsed else None
    for i, name in enumerate(names):
        fields = ("%.4f" % cmd[i, 0], "%.4f" % cmd[i, 1], "%.3f" % cmd[i, 2], "%.3f" % cmd[i, 3], "%.3f" % cmd[i, 4])
        if sent is not None:
            sent[i] = [float(f) for f in fields]
        parts.append(f"({name} {' '.join(fields)})")
    return "".join(parts), sent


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
        #: thread CPU (s) of the last step, for the motion_ms gauge
        self.last_cpu_s = 0.0

    def profile(self) -> dict:
        """The walk's command and acceleration limits (see :meth:`Walk.profile`)."""
        return self.walk.profile()

    def restart(self) -> None:
        """The joints were reset (a beam, a new connection): blend from what is measured next."""
        self._restart = True

    def step(
        self,
        percept: Percept,
        walk: tuple[float, float, float] | None,
        head: tuple[float, float],
    ) -> str:
        """This cycle's joint commands (every actuator) for the ``walk`` command and the ``head`` target."""
        t0 = time.thread_time()
        w = self.walk
        if self._restart:
            measured = np.array([math.degrees(percept.joints_rad.get(j, 0.0)) for j in self._joints])
            w.reset(measured)
            self._restart = False
        vx, vy, omega = walk if walk is not None else (0.0, 0.0, 0.0)
        w.command(vx, vy, omega)
        cmd = w.step(np.radians(np.asarray(percept.gyro_dps, dtype=float)), np.asarray(percept.acc_mps2, dtype=float))
        r = self.robot
        pan = min(max(head[0], r.pan_limits[0]), r.pan_limits[1])
        tilt = min(max(head[1], r.tilt_limits[0]), r.tilt_limits[1])
        cmd[self._i_pan, 0] = math.degrees(pan)
        cmd[self._i_tilt, 0] = math.degrees(tilt / r.tilt_joint_sign)
        cmd[self._i_pan, 1] = cmd[self._i_tilt, 1] = 0.0
        text, _ = encode(self._names, cmd)
        self.last_cpu_s = time.thread_time() - t0
        return text
