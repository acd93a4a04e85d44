#!/usr/bin/env python3
"""Search the T1's kick keyframes with CMA-ES (``cma`` on PyPI) in the offline model
(``services/motion/offline.py``: rcsssmj's world, control law and action delay), calibrate its
speed table and write the result as a versioned parameter file.

    .venv/bin/python scripts/tune_kick.py --seed 0 --generations 40 \\
        --start services/motion/params/t1_kick.json --out services/motion/params/t1_kick.json

Needs ``pip install -e '.[mujoco,tune]'``. One process, no pool (the machine is shared).

Searched: every number of the start file's keyframes except the last (the walk's stance), in
units of ``UNITS`` (so one sigma moves a length by a few centimetres, an angle by a tenth of a
radian, a duration by a tenth of a second), and the constants of ``GLOBALS``. The swing keyframe's
duration is searched as the fastest kick's. The cost of a candidate is the mean over ``--trials``
seeded kicks (:func:`services.motion.kick.trial`: ±3 deg robot yaw, ±2 cm ball; left and right
legs alternately; the same seeds for every candidate of a run) of

* a fall during the kick or the 1.5 s after it: 20 - 10 × the fraction of that time it stood;
* ``max(0, 6 - roll distance in m)`` (the benchmark asks a median of 5 m);
* ``min(|direction error|, 45 deg) / 5 deg``;
* ``0.3 ×`` the kick's duration in s;

with ``--slow-swing S`` every candidate also kicks the same seeds with a swing of S seconds (only
2 m of roll asked) and the two costs are averaged, so one set of keyframes holds from the slowest
to the fastest kick.

After the search, the speed table: the tuned kick with its swing lengthened in steps (``--table``)
gives the median launch speed of each over ``--calib`` seeds; from the swing with the fastest ball
on, the longer swings whose kicks all stood and whose balls are slower than the row before are kept.
The direction calibration (:func:`calibrate_direction`, skipped with ``--no-direction``) fits the
ball's direction against a sideways offset of the ball and moves the spot by the legs' mirrored
bias. The roll fit ``distance = a v + b v²`` comes from those
kicks. Held-out figures: ``--check`` fresh seeds at three asked speeds.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from services.motion.kick import LEFT, RIGHT, Kick, KickParams, trial  # noqa: E402
from services.motion.offline import OfflineT1  # noqa: E402
from services.motion.provenance import provenance  # noqa: E402
from services.motion.walk import Walk  # noqa: E402

#: search units of the keyframe keys
UNITS = {"s": 0.1, "shift": 0.1, "torso_x": 0.02, "torso_y": 0.02, "torso_z": 0.02, "torso_roll": 0.05,
         "torso_pitch": 0.05, "foot_x": 0.04, "foot_y": 0.02, "foot_z": 0.03, "foot_pitch": 0.1, "foot_yaw": 0.05}
#: searched constants and their units
GLOBALS = {"kp_leg": 100.0, "kd_leg": 2.0, "ball_gap_m": 0.02, "ball_y_m": 0.02,
           "gyro_ankle_roll": 0.03, "gyro_ankle_pitch": 0.03, "gyro_hip_roll": 0.03, "gyro_hip_pitch": 0.03}


def slots(params: KickParams) -> list[tuple]:
    """(keyframe index, key) of every searched keyframe number, then ("g", key) of the constants."""
    out = [(i, k) for i, f in enumerate(params.frames[:-1]) for k in sorted(f)]
    return out + [("g", k) for k in GLOBALS if params.values.get(k) is not None]


def to_x(params: KickParams) -> np.ndarray:
    return np.array([(params.values[k] / GLOBALS[k]) if i == "g" else params.frames[i][k] / UNITS[k]
                     for i, k in slots(params)])


def to_params(base: KickParams, x: np.ndarray) -> KickParams:
    """The candidate ``x`` as parameters (clipped into the file's ranges); raises ValueError if unusable."""
    from services.motion.kick import FRAME_KEYS, PARAM_RANGES

    data = copy.deepcopy(base.to_dict())
    for (i, k), v in zip(slots(base), x):
        if i == "g":
            lo, hi = PARAM_RANGES[k]
            data[k] = round(float(np.clip(v * GLOBALS[k], lo, hi)), 4)
        else:
            lo, hi = (0.06, 3.0) if k == "s" else FRAME_KEYS[k]
            data["frames"][i][k] = round(float(np.clip(v * UNITS[k], lo, hi)), 4)
    # the fastest kick: the searched swing
    data["speed_table"] = [[data["frames"][base.swing]["s"], 1.0]]
    return KickParams(data)


def run_trials(params: KickParams, sim, walk, seeds, speed=None) -> list[dict]:
    kick = Kick(walk, params)
    return [trial(sim, walk, kick, LEFT if n % 2 == 0 else RIGHT, speed, seed) for n, seed in enumerate(seeds)]


def cost_of(results: list[dict], hold_s: float = 1.5, distance_m: float = 6.0) -> float:
    total = 0.0
    for r in results:
        if r["fell"]:
            total += 20.0 - 10.0 * min(1.0, r["fell_at_s"] / (r["seconds"] + hold_s))
        total += max(0.0, distance_m - r["distance_m"])
        total += min(abs(r["direction_err_deg"]), 45.0) / 5.0
        total += 0.3 * r["seconds"]
    return total / len(results)


def summary(results: list[dict]) -> dict:
    ok = [r for r in results if not r["fell"] and abs(r["direction_err_deg"]) <= 10.0 and r["distance_m"] >= 2.0]
    return {
        "trials": len(results),
        "falls": sum(r["fell"] for r in results),
        "success_fraction": round(len(ok) / len(results), 3),
        "launch_mps_median": round(float(np.median([r["launch_mps"] for r in results])), 3),
        "distance_m_median": round(float(np.median([r["distance_m"] for r in results])), 3),
        "direction_err_deg_median_abs": round(float(np.median([abs(r["direction_err_deg"]) for r in results])), 2),
        "direction_err_deg_max_abs": round(float(max(abs(r["direction_err_deg"]) for r in results)), 2),
        "seconds": round(float(results[0]["seconds"]), 2),
    }


def calibrate(params: KickParams, sim, walk, seeds, factors) -> tuple[list, list, list]:
    """Speed table rows (swing s, median launch m/s) for the tuned swing lengthened by ``factors``,
    and every (launch, distance) pair of kicks that stood, for the roll fit."""
    fastest = params.frames[params.swing]["s"]
    rows, pairs, raw = [], [], []
    for f in factors:
        s = round(fastest * f, 3)
        data = params.to_dict()
        data["speed_table"] = [[s, 1.0]]
        res = run_trials(KickParams(data), sim, walk, seeds)
        up = [r for r in res if not r["fell"]]
        v = float(np.median([r["launch_mps"] for r in res]))
        raw.append({"swing_s": s, "launch_mps_median": round(v, 3), "falls": len(res) - len(up),
                    "distance_m_median": round(float(np.median([r["distance_m"] for r in res])), 3)})
        print(f"calibrate swing {s:.3f} s: launch {v:.2f} m/s, falls {len(res) - len(up)}", flush=True)
        pairs += [(r["launch_mps"], r["distance_m"]) for r in up if r["touched"]]
        if len(up) == len(res):
            rows.append([s, round(v, 3)])
    # a swing shorter than the one that gives the fastest ball only gives a slower one (the leg is
    # torque-bound and meets the ball early): the table starts at the fastest and keeps the longer
    # swings whose balls are slower than the row before
    if rows:
        top = max(range(len(rows)), key=lambda i: rows[i][1])
        kept = [rows[top]]
        for row in rows[top + 1:]:
            if row[1] < kept[-1][1] - 0.05:
                kept.append(row)
        rows = kept
    return rows, pairs, raw


def calibrate_direction(params: KickParams, sim, walk, seeds, offsets=(-0.04, -0.02, 0.0, 0.02, 0.04)) -> dict:
    """The ball's direction against a sideways offset of the ball from its spot: a least-squares
    slope (deg per m, one intercept per leg) over the fastest kicks at each offset. The gain
    (m/rad) moves the spot for a direction; the stated range is what the offsets that kept every
    kick up and within 10 deg of the fit reached."""
    rows = []
    for dy in offsets:
        kick = Kick(walk, params)
        for n, seed in enumerate(seeds):
            side = LEFT if n % 2 == 0 else RIGHT
            r = trial(sim, walk, kick, side, None, seed, offset_m=(0.0, dy))
            rows.append((dy, side, r))
    ok = [(dy, side, r) for dy, side, r in rows if not r["fell"] and r["touched"]]
    if len(ok) < 4:
        return {"gain_m_per_rad": None, "note": "too few kicks stood"}
    a = np.array([[dy, side == LEFT, side == RIGHT] for dy, side, _ in ok], dtype=float)
    e = np.array([r["direction_err_deg"] for _, _, r in ok])
    (slope, bias_l, bias_r), *_ = np.linalg.lstsq(a, e, rcond=None)
    resid = e - a @ np.array([slope, bias_l, bias_r])
    reach = 0.0
    for dy in offsets:
        at = [r for d, _, r in rows if d == dy]
        idx = [i for i, (d, _, _) in enumerate(ok) if d == dy]
        if len(idx) == len(at) and all(abs(resid[i]) <= 10.0 for i in idx):
            reach = max(reach, abs(slope * dy))
    out = {"slope_deg_per_m": round(float(slope), 2), "bias_deg": {"left": round(float(bias_l), 2), "right": round(float(bias_r), 2)},
           "residual_deg_rms": round(float(np.sqrt(np.mean(resid ** 2))), 2), "kicks": len(rows), "stood": len(ok)}
    if abs(slope) < 20.0:  # under 0.8 deg per 4 cm: the spot does not steer the ball
        out["gain_m_per_rad"] = None
        return out
    out["gain_m_per_rad"] = round(float(1.0 / np.radians(slope)), 4)
    # the legs' mirrored bias (the left leg's bias, the right's opposite) comes off the spot's ball_y_m
    mirrored = 0.5 * (bias_l - bias_r)
    out["ball_y_m_correction"] = round(float(mirrored / slope), 4) if abs(mirrored) > 2.0 else 0.0
    out["max_rad"] = round(float(min(0.5, np.radians(reach))), 4)
    print(f"direction: {out}", flush=True)
    return out


def candidate_cost(params: KickParams, sim, walk, seeds, slow_swing: float | None) -> float:
    """The fastest kick's cost; with ``slow_swing`` (s) the mean with that slower swing's kicks
    (which only need to roll ``SLOW_DISTANCE_M``), so that one set of keyframes holds across the
    speed range."""
    c = cost_of(run_trials(params, sim, walk, seeds))
    if slow_swing is None:
        return c
    data = params.to_dict()
    data["speed_table"] = [[slow_swing, 1.0]]
    slow = cost_of(run_trials(KickParams(data), sim, walk, seeds), distance_m=SLOW_DISTANCE_M)
    return 0.5 * (c + slow)


SLOW_DISTANCE_M = 2.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--sigma", type=float, default=0.5)
    ap.add_argument("--trials", type=int, default=4, help="kicks per candidate")
    ap.add_argument("--slow-swing", type=float, default=None,
                    help="also kick every candidate with this swing (s) and average the costs")
    ap.add_argument("--no-direction", action="store_true",
                    help="keep the start file's ball spot and direction gain (no direction calibration)")
    ap.add_argument("--minutes", type=float, default=1e9, help="stop the search after this wall time")
    ap.add_argument("--calib", type=int, default=6, help="kicks per speed-table row")
    ap.add_argument("--table", default="1,1.25,1.5,2,2.5,3", help="swing duration factors of the speed table")
    ap.add_argument("--check", type=int, default=20, help="held-out kicks per asked speed")
    ap.add_argument("--start", default=str(ROOT / "services/motion/params/t1_kick.json"))
    ap.add_argument("--out", default=str(ROOT / "services/motion/params/t1_kick.json"))
    args = ap.parse_args(argv)
    try:
        import cma
    except ImportError:
        print("scripts/tune_kick.py needs cma: pip install -e '.[mujoco,tune]'", file=sys.stderr)
        return 2
    start = json.loads(Path(args.start).read_text())
    base = KickParams(start.get("params", start))
    sim, walk = OfflineT1(), Walk()
    seeds = [1000 * args.seed + i for i in range(args.trials)]
    x0 = to_x(base)
    t0 = time.time()
    c0 = candidate_cost(to_params(base, x0), sim, walk, seeds, args.slow_swing)
    best = (c0, x0)
    print(f"start: cost {c0:.3f}, {len(x0)} numbers searched", flush=True)
    es = cma.CMAEvolutionStrategy(x0, args.sigma, {"seed": args.seed + 1, "popsize": args.popsize, "verbose": -9})
    gens = 0
    for gen in range(args.generations):
        if time.time() - t0 > 60.0 * args.minutes:
            break
        xs = es.ask()
        costs = []
        for x in xs:
            try:
                c = candidate_cost(to_params(base, x), sim, walk, seeds, args.slow_swing)
            except ValueError:
                c = 40.0  # a keyframe out of the legs' reach
            costs.append(c)
            if c < best[0]:
                best = (c, np.array(x))
        es.tell(xs, costs)
        gens += 1
        print(f"gen {gen}: min {min(costs):.3f} best {best[0]:.3f} ({time.time() - t0:.0f} s)", flush=True)
    tuned = to_params(base, best[1])
    factors = [float(f) for f in args.table.split(",")]
    calib_seeds = [3000 + 1000 * args.seed + i for i in range(args.calib)]
    rows, pairs, raw = calibrate(tuned, sim, walk, calib_seeds, factors)
    data = tuned.to_dict()
    if rows:
        data["speed_table"] = rows
    if len(pairs) >= 2:
        v = np.array([p[0] for p in pairs])
        d = np.array([p[1] for p in pairs])
        a, b = np.linalg.lstsq(np.stack([v, v * v], axis=1), d, rcond=None)[0]
        data["roll_fit"] = [round(float(a), 4), round(float(b), 4)]
    final = KickParams(data)
    direction = {"skipped": True} if args.no_direction else calibrate_direction(final, sim, walk, calib_seeds)
    if direction.get("gain_m_per_rad") is not None:
        data["direction_gain_m_per_rad"] = direction["gain_m_per_rad"]
        data["max_direction_rad"] = direction["max_rad"]
        data["ball_y_m"] = round(data.get("ball_y_m", 0.0) + direction["ball_y_m_correction"], 4)
        final = KickParams(data)
    vmin, vmax = min(r[1] for r in final.speed_table), max(r[1] for r in final.speed_table)
    check_seeds = [5000 + 1000 * args.seed + i for i in range(args.check)]
    held_out = {}
    for v in sorted({vmax, round(0.5 * (vmin + vmax), 3), vmin}, reverse=True):
        res = run_trials(final, sim, walk, check_seeds, speed=v)
        s = summary(res)
        s["asked_mps"] = v
        s["launch_within_20pct"] = round(float(np.mean([abs(r["launch_mps"] - v) <= 0.2 * v for r in res])), 3)
        held_out[f"{v:.2f}"] = s
        print(f"held out at {v:.2f} m/s: {s}", flush=True)

    history = start.get("history", [])
    history.append({
        "command": "scripts/tune_kick.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "seed": args.seed, "generations": gens, "popsize": args.popsize, "trials": args.trials,
        "slow_swing_s": args.slow_swing,
        "sigma": args.sigma, "cost": round(best[0], 4), "start_cost": round(c0, 4),
        "minutes": round((time.time() - t0) / 60.0, 1), "calibration": raw, "direction": direction,
        "held_out": held_out,
        **provenance(),
    })
    Path(args.out).write_text(json.dumps({"params": final.to_dict(), "history": history}, indent=2) + "\n")
    print(f"wrote {args.out}: cost {best[0]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
