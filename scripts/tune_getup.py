#!/usr/bin/env python3
"""Search the T1's get-up keyframes with CMA-ES (``cma`` on PyPI) in the offline model
(``services/motion/offline.py``: rcsssmj's world, control law and action delay) and write the best
as a versioned parameter file.

    .venv/bin/python scripts/tune_getup.py --side front --seed 0 --generations 40 \\
        --start services/motion/params/t1_getup.json --out services/motion/params/t1_getup.json

Needs ``pip install -e '.[mujoco,tune]'``. One process. Every number of the start file's keyframes
of ``--side`` is searched except the joints of the front's last keyframe (the walk's stance; its
duration is searched): joint angles in units of
30 deg, durations in units of 0.3 s (at least 0.1 s each). The cost of a candidate is the mean over
``--trials`` seeded lying poses (:func:`services.motion.getup.lay_down`; the same seeds for every
candidate of a run) of

* a get-up that ends standing (:func:`services.motion.getup.trial`): its duration in seconds;
* otherwise 10 - the highest torso-up value reached - 2 × the highest torso height reached
  relative to standing - the same two at the end of the hold (so that getting further, and staying
  there, counts before anything succeeds);
* from the back, a roll that does not end on the front (the up direction's torso-x component
  ``up_x`` above -0.8, :func:`services.motion.getup.roll_trial`): 14 - 2 × (1 - ``up_x``).

From the back only the roll's keyframes (``frames.back``) are searched; the front's follow them.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.motion.getup import BALANCE_KEYS, GetUp, GetUpParams, roll_trial, standing_height, trial  # noqa: E402
from services.motion.offline import OfflineT1  # noqa: E402
from services.motion.provenance import provenance  # noqa: E402
from services.motion.walk import Walk  # noqa: E402

ANGLE_UNIT = 30.0
TIME_UNIT = 0.3
MIN_S = 0.1


#: units and boxes of the searched numbers that are not joint angles nor durations
OTHER_UNITS = {"b": (1.0, 0.0, 1.0), "hp": (1.0, -3.0, 3.0), "ap": (1.0, -3.0, 3.0),
               "hp_rate": (0.05, -0.5, 0.5), "ap_rate": (0.05, -0.5, 0.5)}


#: the first keyframes of the motion that are not searched (``--fixed``)
FIXED = [0]


def slots(params: GetUpParams, side: str) -> list[tuple[int, str]]:
    """(keyframe index, key) of every searched number; index -1: a balance gain (searched from the front only)."""
    frames = params.frames[side]
    out = [(-1, k) for k in BALANCE_KEYS] if side == "front" else []
    out += [(i, k) for i, f in enumerate(frames[:-1]) if i >= FIXED[0] for k in sorted(f)]
    # the front's last keyframe is the walk's stance: only its duration is searched
    out += [(len(frames) - 1, k) for k in sorted(frames[-1]) if side == "back" or k == "s"]
    return out


def _unit(i: int, k: str) -> float:
    if i < 0 or k == "b":
        return OTHER_UNITS[k][0]
    return TIME_UNIT if k == "s" else ANGLE_UNIT


def _value(params: GetUpParams, side: str, i: int, k: str) -> float:
    return params.balance[k] if i < 0 else params.frames[side][i][k]


def to_x(params: GetUpParams, side: str) -> np.ndarray:
    return np.array([_value(params, side, i, k) / _unit(i, k) for i, k in slots(params, side)])


def bounds(params: GetUpParams, side: str, lower_deg: dict, upper_deg: dict) -> list[list[float]]:
    """CMA-ES's box, in the search's units: each joint's range (the left side's; a mirrored right
    joint's range mirrored), each duration 0.1-1.5 s. Outside a joint's range the target would be
    clipped, and a search drifts where its cost does not change."""
    lo, hi = [], []
    for i, k in slots(params, side):
        if i < 0 or k == "b":
            unit, a, b = OTHER_UNITS[k]
            lo.append(a / unit)
            hi.append(b / unit)
        elif k == "s":
            lo.append(MIN_S / TIME_UNIT)
            hi.append(1.5 / TIME_UNIT)
        else:
            lo.append(lower_deg[k] / ANGLE_UNIT)
            hi.append(upper_deg[k] / ANGLE_UNIT)
    return [lo, hi]


def joint_ranges(walk) -> tuple[dict, dict]:
    """Per keyframe joint name (``sp``, ``l_hr``, ``waist``, ...): its range in degrees as the keyframe
    file writes it (a right-side ``r_`` joint in its own sign; a symmetric one the left side's)."""
    from services.motion.getup import SINGLE_JOINTS, SYMMETRIC_JOINTS

    lo_deg, hi_deg = walk.t1.limits_deg()
    index = {a: i for i, a in enumerate(walk.t1.actuators)}
    lower, upper = {}, {}
    for name, (left, right, sign) in SYMMETRIC_JOINTS.items():
        lower[name] = lower["l_" + name] = lo_deg[index[left]]
        upper[name] = upper["l_" + name] = hi_deg[index[left]]
        a, b = sorted((sign * lo_deg[index[right]], sign * hi_deg[index[right]]))
        lower["r_" + name], upper["r_" + name] = a, b
        # a symmetric value must fit both sides
        lower[name], upper[name] = max(lower[name], a), min(upper[name], b)
    for name, act in SINGLE_JOINTS.items():
        lower[name], upper[name] = lo_deg[index[act]], hi_deg[index[act]]
    return lower, upper


def to_params(base: GetUpParams, side: str, x: np.ndarray) -> GetUpParams:
    data = copy.deepcopy(base.to_dict())
    for (i, k), v in zip(slots(base, side), x):
        if i < 0:
            data.setdefault("balance", {})[k] = round(float(v * _unit(i, k)), 4)
        elif k == "s":
            data["frames"][side][i][k] = round(max(MIN_S, v * TIME_UNIT), 3)
        else:
            data["frames"][side][i][k] = round(float(v * _unit(i, k)), 3 if k == "b" else 2)
    return GetUpParams(data)


def cost(params: GetUpParams, side: str, sim, walk, stance, seeds) -> tuple[float, dict]:
    getup = GetUp(sim.actuators, stance, params, limits_deg=walk.t1.limits_deg(),
                  pitch_ref_deg=math.degrees(walk.p.torso_pitch))
    stand_z = standing_height(sim, walk)
    total, ok, secs = 0.0, 0, []
    for seed in seeds:
        if side == "back":
            # the roll first: progress from the back (up_x +1) to the front (-1) counts before the whole get-up works
            rolled = roll_trial(sim, getup, seed)["up_x"]
            if rolled > -0.8:
                total += 14.0 - 2.0 * (1.0 - rolled)
                continue
        r = trial(sim, walk, getup, side, seed)
        if r["success"]:
            total += r["seconds"]
            ok += 1
            secs.append(r["seconds"])
        else:
            total += 10.0 - max(0.0, r["max_up"]) - 2.0 * min(1.0, r["max_z"] / stand_z) \
                - max(0.0, r["up_end"]) - 2.0 * min(1.0, r["z_end"] / stand_z)
    return total / len(seeds), {"success": ok, "trials": len(seeds), "median_s": float(np.median(secs)) if secs else None}



def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--side", choices=("front", "back"), required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--sigma", type=float, default=0.3)
    ap.add_argument("--trials", type=int, default=4, help="lying poses per candidate")
    ap.add_argument("--fixed", type=int, default=0, help="the first N keyframes stay as the start file has them")
    ap.add_argument("--start", default=str(ROOT / "services/motion/params/t1_getup.json"))
    ap.add_argument("--out", default=str(ROOT / "services/motion/params/t1_getup.json"))
    args = ap.parse_args(argv)
    try:
        import cma
    except ImportError:
        print("scripts/tune_getup.py needs cma: pip install -e '.[mujoco,tune]'", file=sys.stderr)
        return 2
    FIXED[0] = args.fixed
    start = json.loads(Path(args.start).read_text())
    base = GetUpParams(start.get("params", start))
    sim, walk = OfflineT1(), Walk()
    stance = walk.stance_deg()
    seeds = [1000 * args.seed + i for i in range(args.trials)]
    box = bounds(base, args.side, *joint_ranges(walk))
    x0 = np.clip(to_x(base, args.side), box[0], box[1])
    base = to_params(base, args.side, x0)
    best = (cost(base, args.side, sim, walk, stance, seeds), x0)
    print(f"start: cost {best[0][0]:.3f} {best[0][1]}", flush=True)
    es = cma.CMAEvolutionStrategy(x0, args.sigma, {"seed": args.seed + 1, "popsize": args.popsize, "verbose": -9,
                                                   "bounds": box})
    t0 = time.time()
    for gen in range(args.generations):
        xs = es.ask()
        costs = []
        for x in xs:
            c = cost(to_params(base, args.side, x), args.side, sim, walk, stance, seeds)
            costs.append(c[0])
            if c[0] < best[0][0]:
                best = (c, np.array(x))
                # a checkpoint, so that a search stopped early still leaves its best
                Path(args.out + ".best.json").write_text(json.dumps(
                    {"params": to_params(base, args.side, best[1]).to_dict(), "cost": best[0][0], "trials": best[0][1]}, indent=2))
        es.tell(xs, costs)
        print(f"gen {gen}: min {min(costs):.3f} best {best[0][0]:.3f} {best[0][1]} ({time.time() - t0:.0f} s)", flush=True)
    tuned = to_params(base, args.side, best[1])
    check_seeds = [5000 + 1000 * args.seed + i for i in range(8)]
    held_out = cost(tuned, args.side, sim, walk, stance, check_seeds)[1]
    history = start.get("history", [])
    history.append({
        "side": args.side,
        "command": "scripts/tune_getup.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "seed": args.seed, "generations": args.generations, "popsize": args.popsize, "trials": args.trials,
        "cost": round(best[0][0], 4), "tuning_trials": best[0][1], "held_out_trials": held_out,
        **provenance(),
    })
    Path(args.out).write_text(json.dumps({"params": tuned.to_dict(), "history": history}, indent=2) + "\n")
    print(f"wrote {args.out}: {best[0]} held out {held_out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
