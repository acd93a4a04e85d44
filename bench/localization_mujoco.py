"""Benchmark: the localizer (and the ball tracker) against rcssservermj's own ground truth.

``apollo3d bench localization --server rcssservermj [--seed S] [--seconds S] [--players N] [--json]``
prints ONE JSON object::

    {"benchmark": "localization", "server": "rcssservermj", "seed", "live": {...}, "recordings": {...},
     "targets": {...}}

``live``: a real ``rcssservermj --no-render --no-realtime`` started by the
deploy (:func:`deploy.game.run_game` with ``server = "rcssservermj"``):
``players`` of our agents (default 3) and one opponent, beamed, standing
(there is no walk engine on that server yet) and scanning with the head,
the ball rolled to a random spot every 4 s by the monitor link, for
``seconds`` of simulated time. Its figures are the game summary's,
measured against the truth the server sends (the torso pose in every
perception, the ball on the monitor) over PlayOn: ``localization``
(``rmse_m``, ``p95_m``, ``heading_rmse_deg``, ``lost_fraction``, per agent)
and ``ball`` (seen and unseen).

``recordings``: the localizer replayed over the real-server recordings in
``tests/fixtures/mujoco`` (``apollo3d replay localization --server mujoco``),
scored against their truth after the first vision frame.

Targets (issue 7): localization <= 0.02 m and <= 0.5 deg, ball <= 0.05 m.
Reproducible by seed up to the server's own scheduling (its physics runs
in lockstep with the agents in sync mode).
"""

from __future__ import annotations

import asyncio
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from shared.geometry import yaw_of_quaternion

__all__ = ["run_rcssservermj", "replay_recordings"]

RECORDINGS = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "mujoco"
TARGET_M, TARGET_DEG, BALL_TARGET_M = 0.02, 0.5, 0.05


def replay_recordings(directory: Path = RECORDINGS) -> dict:
    """Per recording: the replayed localizer's errors against the truth, after the first vision frame."""
    from services.localizer.replay import replay_localization

    out = {}
    for path in sorted(directory.glob("*.jsonl")):
        records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        errors, headings, seen_vision = [], [], set()
        for record, result in zip(records, replay_localization(str(path), "mujoco")):
            block = record["block"]
            if record.get("has_see"):
                seen_vision.add(block)
            truth = record.get("truth") or {}
            if block not in seen_vision or "torso_xyz" not in truth:
                continue
            x, y, _z = truth["torso_xyz"]
            theta = yaw_of_quaternion(truth["torso_quat"])
            if record["agent"]["side"] == "right":
                x, y, theta = -x, -y, theta + math.pi
            errors.append(math.hypot(result["x"] - x, result["y"] - y))
            headings.append(math.degrees(abs(math.remainder(math.radians(result["theta_deg"]) - theta, math.tau))))
        if errors:
            out[path.stem] = {
                "rmse_m": round(float(np.sqrt(np.mean(np.square(errors)))), 4),
                "p95_m": round(float(np.percentile(errors, 95)), 4),
                "max_m": round(max(errors), 4),
                "heading_rmse_deg": round(float(np.sqrt(np.mean(np.square(headings)))), 3),
                "samples": len(errors),
            }
    return out


def run_rcssservermj(seed: int = 0, seconds: float = 30.0, players: int = 3, run_dir: str = "") -> dict:
    """The benchmark's result (module docstring) without printing it."""
    from deploy.game import GamePlan, TeamPlan, run_game

    t0 = time.perf_counter()
    directory = run_dir or tempfile.mkdtemp(prefix="apollo3d-bench-mj-")
    plan = GamePlan(
        seconds=seconds,
        fast=True,
        seed=seed,
        server="rcssservermj",
        teams=[TeamPlan("Apollo3D", "left", players=players), TeamPlan("Opponent", "right", players=1)],
        run_dir=directory,
        roll_ball_every_s=4.0,
        start_timeout_s=300.0,
    )
    summary = asyncio.run(run_game(plan))
    loc, ball = summary["localization"], summary["ball"]
    result = {
        "benchmark": "localization",
        "server": "rcssservermj",
        "seed": seed,
        "live": {
            "players": players,
            "sim_seconds": summary["sim_seconds"],
            "wall_seconds": summary["wall_seconds"],
            "localization": loc,
            "ball": ball,
            "run_dir": directory,
        },
        "recordings": replay_recordings(),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    ours = [v for k, v in loc.get("per_agent", {}).items() if k.startswith("Apollo3D/")]
    result["targets"] = {
        "localization_p95_le_0.02_m": bool(ours) and all((v["p95_m"] or 1e9) <= TARGET_M for v in ours),
        "heading_p95_le_0.5_deg": bool(ours) and all((v["heading_p95_deg"] or 1e9) <= TARGET_DEG for v in ours),
        "ball_seen_p95_le_0.05_m": (ball["p95_m"] or 1e9) <= BALL_TARGET_M,
    }
    return result
