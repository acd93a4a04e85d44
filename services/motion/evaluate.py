"""The walk driven in the offline T1 (:mod:`.offline`): a command schedule
in, the torso's path and the measured speeds out. Used by the tuner
(``scripts/tune_walk.py``), the tests and the measurements in
``experiments/motion-t1/``.

Measured from the exact torso pose (world frame): speeds are the torso's
displacement over the measuring window expressed in the robot's starting
heading frame (m/s), the turn rate the unwrapped yaw change (rad/s); a fall
is the torso's z axis more than 60 deg from vertical or the torso origin
below 0.35 m.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from services.motion.offline import OfflineT1, torso_up
from services.motion.walk import Walk, WalkParams

FALL_HEIGHT = 0.35


def yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def run(walk: Walk, sim: OfflineT1, schedule: Callable[[float], tuple[float, float, float]],
        seconds: float, *, feedback: bool = True, start_at_zero_joints: bool = True) -> dict:
    """Beam at the origin (joints at 0, as the server's beam leaves them),
    then walk with ``schedule(t) -> (vx, vy, ω)`` for ``seconds``.

    Returns ``pos`` (K+1, 3), ``yaw`` (K+1,) unwrapped, ``fell`` (cycle or
    None), ``ms_per_cycle`` (the walk's CPU time per cycle)."""
    obs = sim.reset()
    walk.reset(obs.q_deg if start_at_zero_joints else None)
    n = int(round(seconds / sim.timestep))
    pos = np.zeros((n + 1, 3))
    yaw = np.zeros(n + 1)
    p, qt = sim.torso_pose()
    pos[0], yaw[0] = p, yaw_of(qt)
    fell = None
    spent = 0.0
    gyro = np.zeros(3)
    for k in range(n):
        t = k * sim.timestep
        vx, vy, w = schedule(t)
        t0 = time.perf_counter()
        walk.command(vx, vy, w)
        if feedback:
            np.radians(obs.gyro_dps, out=gyro)
            cmd = walk.step(gyro)
        else:
            cmd = walk.step(None)
        spent += time.perf_counter() - t0
        obs = sim.cycle(cmd)
        p, qt = sim.torso_pose()
        pos[k + 1] = p
        y = yaw_of(qt)
        yaw[k + 1] = yaw[k] + math.remainder(y - yaw[k], 2.0 * math.pi)
        if torso_up(qt) < 0.5 or p[2] < FALL_HEIGHT:
            fell = k + 1
            pos = pos[:k + 2]
            yaw = yaw[:k + 2]
            break
    return {"pos": pos, "yaw": yaw, "fell": fell, "ms_per_cycle": 1e3 * spent / max(1, len(pos) - 1)}


def speed(result: dict, t0: float, t1: float, dt: float = 0.02) -> tuple[float, float, float]:
    """Mean (vx, vy) in the starting heading's frame (m/s) and ω (rad/s) over [t0, t1] s."""
    pos, yaw = result["pos"], result["yaw"]
    a, b = int(round(t0 / dt)), min(int(round(t1 / dt)), len(pos) - 1)
    if b <= a:
        return 0.0, 0.0, 0.0
    d = pos[b] - pos[a]
    c, s = math.cos(yaw[0]), math.sin(yaw[0])
    T = (b - a) * dt
    return (c * d[0] + s * d[1]) / T, (-s * d[0] + c * d[1]) / T, (yaw[b] - yaw[a]) / T


def constant(vx: float, vy: float, w: float, ramp_s: float = 0.0):
    """A schedule holding (vx, vy, ω) from t = 0.5 s (standing before)."""
    def f(t: float):
        return (vx, vy, w) if t >= 0.5 else (0.0, 0.0, 0.0)
    return f


def make(params: WalkParams | None = None) -> tuple[Walk, OfflineT1]:
    return Walk(params), OfflineT1()
