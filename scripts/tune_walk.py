#!/usr/bin/env python3
"""Search the T1 walk's parameters with CMA-ES (``cma`` on PyPI) in the
offline model (``services/motion/offline.py``: rcsssmj's world, control
law and action delay), and write the best as a versioned parameter file.

    .venv/bin/python scripts/tune_walk.py --seed 0 --generations 40 \
        --out services/motion/params/t1_walk.json

Needs ``pip install -e '.[mujoco,tune]'``. One process, no pool (the
machine is shared). The cost of a parameter vector is the sum over the
scenarios (:func:`scenarios`: forward, backward, sideways, turning, an
arc, and three seeded sequences of changing commands ending in a stop) of

* a fall: 10 + 10 × the fraction of the run not walked (the command
  sequences ending in a stop count a fall double);
* otherwise the tracking error of the sustained velocity from 3 s on:
  ``|v - v_cmd| / 0.1 m/s`` per axis and ``|ω - ω_cmd| / 0.3 rad/s``
  (each scenario's own target counts double).

The search starts from the file given by ``--start`` (or the defaults);
each searched parameter moves within ``SPACE``'s bounds, scaled to [0, 1].
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.motion.evaluate import piecewise, run, speed  # noqa: E402
from services.motion.provenance import provenance  # noqa: E402
from services.motion.offline import OfflineT1  # noqa: E402
from services.motion.walk import Walk, WalkParams, load_params  # noqa: E402

#: parameter: (low, high) searched bounds
SPACE = {
    "step_s": (0.22, 0.40),
    "ds_ratio": (0.05, 0.40),
    "torso_z": (0.55, 0.65),
    "torso_pitch": (-0.10, 0.25),
    "width": (0.18, 0.26),
    "lift": (0.02, 0.08),
    "zmp_x": (-0.03, 0.04),
    "zmp_in": (-0.02, 0.03),
    "com_x": (-0.04, 0.04),
    "kp_leg": (150.0, 450.0),
    "kd_leg": (1.0, 8.0),
    "gyro_ankle_pitch": (-0.2, 0.2),
    "gyro_ankle_roll": (-0.2, 0.2),
    "gyro_hip_pitch": (-0.2, 0.2),
    "gyro_hip_roll": (-0.2, 0.2),
    "arm_swing": (0.0, 2.0),
    "tilt_hip_pitch": (-1.0, 1.0),
    "tilt_hip_roll": (-1.0, 1.0),
    "tilt_ankle_pitch": (-1.0, 1.0),
    "tilt_ankle_roll": (-1.0, 1.0),
}

#: Limits the tuned walk states (the coordinator plans with them).
PROFILE = {"vx_max": 0.7, "vx_min": -0.45, "vy_max": 0.35, "omega_max": 2.0}


def _sequence(seed: int, seconds: float):
    """A command changed every 1-3 s at random within the profile's box (the
    walk scales it into its ellipsoid), 0 for the last 2 s."""
    rng = np.random.default_rng(seed)
    times, cmds, t = [], [], 0.5
    while t < seconds - 2.0:
        times.append(t)
        cmds.append((rng.uniform(PROFILE["vx_min"], PROFILE["vx_max"]),
                     rng.uniform(-1, 1) * PROFILE["vy_max"],
                     rng.uniform(-1, 1) * PROFILE["omega_max"]))
        t += rng.uniform(1.0, 3.0)
    times.append(seconds - 2.0)
    cmds.append((0.0, 0.0, 0.0))
    return piecewise(times, cmds)


def _const(cmd):
    return lambda t: cmd if t >= 0.5 else (0.0, 0.0, 0.0)


def scenarios(seconds: float, seed: int):
    return [
        ("forward", _const((0.7, 0.0, 0.0)), (0.7, 0.0, 0.0)),
        ("backward", _const((-0.4, 0.0, 0.0)), (-0.4, 0.0, 0.0)),
        ("sideways", _const((0.0, 0.3, 0.0)), (0.0, 0.3, 0.0)),
        ("turn", _const((0.0, 0.0, 2.0)), (0.0, 0.0, 2.0)),
        ("arc", _const((0.4, 0.0, -0.6)), (0.4, 0.0, -0.6)),
        ("sequence", _sequence(seed, seconds), None),
        ("sequence2", _sequence(seed + 1000, seconds), None),
        ("sequence3", _sequence(seed + 2000, seconds), None),
    ]


def evaluate(params: WalkParams, sim: OfflineT1, seconds: float, seed: int) -> tuple[float, dict]:
    walk = Walk(params)
    total, report = 0.0, {}
    for name, schedule, target in scenarios(seconds, seed):
        r = run(walk, sim, schedule, seconds)
        walked = (len(r["pos"]) - 1) * sim.timestep
        if r["fell"] is not None:
            cost = (10.0 + 10.0 * (1.0 - walked / seconds)) * (2.0 if target is None else 1.0)
            report[name] = {"fell_s": round(walked, 2)}
        elif target is None:
            # the sequence: it must not fall, and it must end standing still
            end = r["pos"][-1] - r["pos"][-int(0.5 / sim.timestep)]
            cost = float(np.linalg.norm(end[:2])) / 0.05
            report[name] = {"ok": True}
        else:
            v = speed(r, 3.0, seconds)
            err = np.array([abs(v[0] - target[0]) / 0.1, abs(v[1] - target[1]) / 0.1, abs(v[2] - target[2]) / 0.3])
            main = int(np.argmax(np.abs(np.array(target) / np.array([0.1, 0.1, 0.3]))))
            err[main] *= 2.0
            cost = float(err.sum())
            report[name] = {"v": [round(x, 3) for x in v]}
        total += cost
    return total, report


def to_params(base: WalkParams, x: np.ndarray) -> WalkParams:
    d = base.to_dict()
    for (name, (lo, hi)), xi in zip(SPACE.items(), x):
        d[name] = lo + (hi - lo) * float(min(1.0, max(0.0, xi)))
    d.update(PROFILE)
    return WalkParams.from_dict(d)


def to_x(p: WalkParams) -> np.ndarray:
    d = p.to_dict()
    return np.array([(min(hi, max(lo, d[n])) - lo) / (hi - lo) for n, (lo, hi) in SPACE.items()])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="CMA-ES's and the command sequence's seed")
    ap.add_argument("--generations", type=int, default=40)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--sigma", type=float, default=0.15, help="initial step in the [0, 1]-scaled space")
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each scenario, s")
    ap.add_argument("--start", type=Path, default=None, help="parameter file to start from")
    ap.add_argument("--out", type=Path, default=ROOT / "services/motion/params/t1_walk.json")
    ap.add_argument("--budget-s", type=float, default=3600.0, help="stop after this much wall time")
    args = ap.parse_args(argv)
    try:
        import cma
    except ImportError:
        print("scripts/tune_walk.py needs cma: pip install -e '.[mujoco,tune]'", file=sys.stderr)
        return 2
    base = load_params(args.start) if args.start else WalkParams()
    sim = OfflineT1()
    x0 = to_x(base)
    es = cma.CMAEvolutionStrategy(x0, args.sigma, {
        "seed": args.seed + 1,  # cma treats seed 0 as "random"
        "popsize": args.popsize, "bounds": [0.0, 1.0], "verbose": -9,
    })
    best = (math.inf, None, None)
    f0, rep0 = evaluate(to_params(base, x0), sim, args.seconds, args.seed)
    best = (f0, x0, rep0)
    print(json.dumps({"generation": 0, "best": round(f0, 3), "report": rep0}), flush=True)
    t_start = time.time()
    for g in range(1, args.generations + 1):
        xs = es.ask()
        fs = []
        for x in xs:
            f, rep = evaluate(to_params(base, x), sim, args.seconds, args.seed)
            fs.append(f)
            if f < best[0]:
                best = (f, np.array(x), rep)
        es.tell(xs, fs)
        print(json.dumps({"generation": g, "median": round(float(np.median(fs)), 3), "best": round(best[0], 3),
                          "report": best[2], "elapsed_s": round(time.time() - t_start, 1)}), flush=True)
        _write(args, base, best)
        if time.time() - t_start > args.budget_s:
            break
    _write(args, base, best)
    return 0


def _write(args, base: WalkParams, best) -> None:
    doc = {
        "format": 1,
        "robot": "T1",
        "command": "scripts/tune_walk.py " + " ".join(sys.argv[1:]),
        "seed": args.seed,
        "cost": round(best[0], 4),
        "report": best[2],
        **provenance(),
        "written": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "params": to_params(base, best[1]).to_dict(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main())
