"""The walk driven in the offline T1 (:mod:`.offline`): a command schedule
in, the torso's path and the measured speeds out. Used by the tuner
(``scripts/tune_walk.py``), the tests and the measurements in
``experiments/motion-t1/``.

Measured from the exact torso pose (world frame): speeds are the torso's
displacement over the measuring window, each cycle's step turned into that
cycle's heading frame (m/s), the turn rate the unwrapped yaw change (rad/s); a fall
is the torso's z axis more than 60 deg from vertical or the torso origin
below 0.35 m.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from services.motion.offline import OfflineT1, torso_up
from shared.geometry import yaw_of_quaternion
from services.motion.walk import Walk, WalkParams

FALL_HEIGHT = 0.35


def run(walk: Walk, sim: OfflineT1, schedule: Callable[[float], tuple[float, float, float]],
        seconds: float, *, feedback: bool = True, start_at_zero_joints: bool = True,
        beam: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> dict:
    """Beam at ``beam`` (x m, y m, theta rad; joints at 0, as the server's beam
    leaves them), then walk with ``schedule(t) -> (vx, vy, ω)`` for ``seconds``.

    Returns ``pos`` (K+1, 3), ``yaw`` (K+1,) unwrapped, ``fell`` (cycle or
    None), ``ms_per_cycle`` (the walk's CPU time per cycle: this thread's
    CPU clock, so a busy machine does not inflate it)."""
    obs = sim.reset(*beam)
    walk.reset(obs.q_deg if start_at_zero_joints else None)
    n = int(round(seconds / sim.timestep))
    pos = np.zeros((n + 1, 3))
    yaw = np.zeros(n + 1)
    p, qt = sim.torso_pose()
    pos[0], yaw[0] = p, yaw_of_quaternion(qt)
    fell = None
    spent = 0.0
    gyro = np.zeros(3)
    for k in range(n):
        t = k * sim.timestep
        vx, vy, w = schedule(t)
        t0 = time.thread_time()
        walk.command(vx, vy, w)
        if feedback:
            np.radians(obs.gyro_dps, out=gyro)
            cmd = walk.step(gyro, obs.acc)
        else:
            cmd = walk.step(None)
        spent += time.thread_time() - t0
        obs = sim.cycle(cmd)
        p, qt = sim.torso_pose()
        pos[k + 1] = p
        y = yaw_of_quaternion(qt)
        yaw[k + 1] = yaw[k] + math.remainder(y - yaw[k], 2.0 * math.pi)
        if torso_up(qt) < 0.5 or p[2] < FALL_HEIGHT:
            fell = k + 1
            pos = pos[:k + 2]
            yaw = yaw[:k + 2]
            break
    return {"pos": pos, "yaw": yaw, "fell": fell, "ms_per_cycle": 1e3 * spent / max(1, len(pos) - 1)}


def speed(result: dict, t0: float, t1: float, dt: float = 0.02) -> tuple[float, float, float]:
    """Mean (vx, vy) in the robot's own heading frame (m/s; each cycle's
    displacement turned by that cycle's yaw) and ω (rad/s) over [t0, t1] s."""
    pos, yaw = result["pos"], result["yaw"]
    a, b = int(round(t0 / dt)), min(int(round(t1 / dt)), len(pos) - 1)
    if b <= a:
        return 0.0, 0.0, 0.0
    d = np.diff(pos[a:b + 1, :2], axis=0)
    h = 0.5 * (yaw[a:b] + yaw[a + 1:b + 1])
    c, s = np.cos(h), np.sin(h)
    T = (b - a) * dt
    return (float(np.sum(c * d[:, 0] + s * d[:, 1])) / T, float(np.sum(-s * d[:, 0] + c * d[:, 1])) / T,
            (yaw[b] - yaw[a]) / T)


def constant(vx: float, vy: float, w: float):
    """A schedule holding (vx, vy, ω) from t = 0.5 s (standing before)."""
    def f(t: float):
        return (vx, vy, w) if t >= 0.5 else (0.0, 0.0, 0.0)
    return f


def make(params: WalkParams | None = None) -> tuple[Walk, OfflineT1]:
    return Walk(params), OfflineT1()


def random_commands(seed: int, seconds: float, profile: dict):
    """A command changed every 1-3 s at random within ``profile`` (seeded)."""
    rng = np.random.default_rng(seed)
    times, cmds, t = [], [], 0.5
    while t < seconds:
        times.append(t)
        cmds.append((rng.uniform(profile["vx_min"], profile["vx_max"]),
                     rng.uniform(-profile["vy_max"], profile["vy_max"]),
                     rng.uniform(-profile["omega_max"], profile["omega_max"])))
        t += rng.uniform(1.0, 3.0)
    return piecewise(times, cmds)


def piecewise(times: list[float], cmds: list[tuple[float, float, float]]):
    """The schedule ``t -> command`` holding ``cmds[i]`` from ``times[i]`` (s, ascending) on; 0 before the first."""

    def f(t: float):
        c = (0.0, 0.0, 0.0)
        for ti, ci in zip(times, cmds):
            if t >= ti:
                c = ci
        return c
    return f


def beams(seed: int, n: int) -> list[tuple[float, float, float]]:
    """``n`` seeded beam poses in the own half (x, y m; theta rad): the walk is
    chaotic enough that one start says little, so every figure is taken
    from several."""
    rng = np.random.default_rng(seed)
    return [(float(rng.uniform(-12.0, -2.0)), float(rng.uniform(-8.0, 8.0)), float(rng.uniform(-math.pi, math.pi)))
            for _ in range(n)]


def measure(params_path: str | None = None, seconds: float = 20.0, seeds: int = 5, first_seed: int = 0,
            runs: int = 3) -> dict:
    """The offline figures: each scenario ``runs`` times ``seconds`` long from
    seeded beams, speeds (the mean over the runs that did not fall) sustained
    over the 10 s from 5 s on; ``seeds`` runs of random commands (seeds
    ``first_seed`` ..., each from its own seeded beam)."""
    from services.motion.walk import load_params

    p = load_params(params_path)
    walk, sim = Walk(p), OfflineT1()
    profile = {"vx_max": p.vx_max, "vx_min": p.vx_min, "vy_max": p.vy_max, "omega_max": p.omega_max}
    out: dict = {"robot": "T1", "model": "offline (rcsssmj world, server control law and delay)",
                 "seconds": seconds, "runs": runs}
    ms = []
    cases = {
        "forward": (p.vx_max, 0.0, 0.0), "backward": (p.vx_min, 0.0, 0.0),
        "left": (0.0, p.vy_max, 0.0), "right": (0.0, -p.vy_max, 0.0),
        "turn_left": (0.0, 0.0, p.omega_max), "turn_right": (0.0, 0.0, -p.omega_max),
    }
    for i, (name, cmd) in enumerate(cases.items()):
        vs, fell = [], []
        for b in beams(1000 * (first_seed + 1) + i, runs):
            r = run(walk, sim, constant(*cmd), seconds, beam=b)
            ms.append(r["ms_per_cycle"])
            if r["fell"] is None:
                vs.append(speed(r, 5.0, 15.0))
            else:
                fell.append(round(r["fell"] * sim.timestep, 2))
        v = np.mean(vs, axis=0) if vs else (math.nan, math.nan, math.nan)
        out[name] = {"command": cmd, "falls": len(fell), "fell_s": fell,
                     "vx_mps": round(float(v[0]), 3), "vy_mps": round(float(v[1]), 3),
                     "turn_dps": round(math.degrees(float(v[2])), 1)}
    falls = []
    for seed in range(first_seed, first_seed + seeds):
        r = run(walk, sim, random_commands(seed, seconds, profile), seconds, beam=beams(seed, 1)[0])
        ms.append(r["ms_per_cycle"])
        falls.append(None if r["fell"] is None else round(r["fell"] * sim.timestep, 2))
    out["random_commands"] = {"runs": seeds, "first_seed": first_seed, "falls": sum(f is not None for f in falls),
                              "fell_s": falls}
    out["motion_ms_per_cycle"] = round(float(np.mean(ms)), 3)
    return out


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description="the walk's figures in the offline T1")
    ap.add_argument("--params", default=None, help="parameter file (default services/motion/params/t1_walk.json)")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seeds", type=int, default=5, help="random-command runs")
    ap.add_argument("--first-seed", type=int, default=0, help="seed of the first random-command run")
    ap.add_argument("--runs", type=int, default=3, help="runs (beams) per constant-command scenario")
    a = ap.parse_args()
    print(json.dumps(measure(a.params, a.seconds, a.seeds, a.first_seed, a.runs)))
