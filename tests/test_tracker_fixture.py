"""The tracker on real rcssserver3d perceptions: tests/fixtures/simspark/rolling_ball.jsonl.

The agent stands still at (-8, 0) facing +x while the ball rolls (two runs of
3 s). This is the tracker's test, not the localizer's: the pose is the
truth's. Truth has 2 decimals and comes from the server only in the records
with a ``See`` (``source == "server"``); only those are compared.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from shared.field import SIMSPARK_FIELD
from shared.schemas import AgentId
from services.agent_io.simspark_percept import parse_perception
from services.tracker.ball import BallModel, FiniteDifferenceBall
from services.tracker.world_tracker import WorldTracker

FIXTURE = Path(__file__).parent / "fixtures" / "simspark" / "rolling_ball.jsonl"


def runs() -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    with FIXTURE.open() as f:
        for line in f:
            record = json.loads(line)
            out.setdefault(record["block"], []).append(record)
    return out


def truth_frames(records: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Cycle indices and ball (x, y) of the records whose truth the server sent."""
    server = [r for r in records if r["truth"]["source"] == "server"]
    return (np.array([r["cycle_index"] for r in server]),
            np.array([r["truth"]["ball_xyz"][:2] for r in server], dtype=float))


def test_decay_fitted_on_the_real_server_is_the_model_default():
    """Least squares of the model's positions (each run's initial state free) on the truth."""
    data = [truth_frames(records) for records in runs().values()]

    def residuals(theta):
        decay, friction = theta[:2]
        model = BallModel(decay_per_cycle=min(decay, 1 - 1e-9), rolling_friction_mps2=max(friction, 0.0))
        out = []
        for i, (cycles, xy) in enumerate(data):
            s = theta[2 + 4 * i: 6 + 4 * i].copy()
            states = [s]
            for _ in range(cycles[-1] - cycles[0]):
                states.append(model.step(states[-1]))
            out.append((np.array(states)[cycles - cycles[0], :2] - xy).ravel())
        return np.concatenate(out)

    start = [0.985, 0.01]
    for cycles, xy in data:
        start += list(xy[0]) + list((xy[1] - xy[0]) / ((cycles[1] - cycles[0]) * 0.02))
    fit = least_squares(residuals, start, bounds=([0.9, 0.0] + [-np.inf] * 8, [1.0, 1.0] + [np.inf] * 8))
    decay, friction = fit.x[:2]
    assert decay == pytest.approx(BallModel().decay_per_cycle, abs=5e-4)  # fitted 0.9790
    assert friction < 0.01  # m/s^2: no measurable constant friction
    assert np.sqrt(np.mean(fit.fun**2)) < 0.004  # the truth's own 0.01 m rounding is 2.9 mm rms
    # Both runs keep 5/7 of the velocity the trainer set (slide to roll), one or two cycles later.
    for records, i in zip(runs().values(), range(2)):
        commanded = math.hypot(*records[0]["setup"]["ball_cmd"]["vel"][:2])
        fitted = math.hypot(*fit.x[4 + 4 * i: 6 + 4 * i])
        assert fitted / commanded == pytest.approx(BallModel().slide_to_roll_ratio, abs=0.03)


def track(records: list[dict], baseline: bool = False) -> tuple[WorldTracker, np.ndarray, np.ndarray]:
    """Run a tracker over one run; returns it, the truth frames (cycle_index, x, y) and estimates (x, y, vx, vy)."""
    agent = AgentId(**records[0]["agent"])
    tracker = WorldTracker(SIMSPARK_FIELD, agent, ball_filter=FiniteDifferenceBall() if baseline else None)
    truth, est = [], []
    for r in records:
        percept = parse_perception(r["raw"].encode(), agent).percept
        t = r["truth"]
        tracker.on_percept(percept, (t["self_xyz"][0], t["self_xyz"][1], math.radians(t["self_yaw_deg"])))
        if t["source"] == "server":
            b = tracker.world(percept.cycle).ball
            truth.append([r["cycle_index"], *t["ball_xyz"][:2]])
            est.append([b.x, b.y, b.vx, b.vy])
    return tracker, np.array(truth), np.array(est)


def velocity_truth(truth: np.ndarray) -> tuple[slice, np.ndarray]:
    """Central differences over +-2 truth frames (0.24 s): the rounding's error is about 0.03 m/s."""
    c, xy = truth[:, 0], truth[:, 1:]
    v = (xy[4:] - xy[:-4]) / ((c[4:] - c[:-4]) * 0.02)[:, None]
    return slice(2, -2), v


@pytest.mark.parametrize("block", ["roll01", "roll02"])
def test_ball_on_the_real_server(block):
    tracker, truth, est = track(runs()[block])
    err = np.hypot(*(est[:, :2] - truth[:, 1:]).T)
    assert np.sqrt(np.mean(err**2)) <= 0.015  # target 0.03 m; measured 0.010 (roll01), 0.007 (roll02)
    inner, v = velocity_truth(truth)
    v_err = np.hypot(*(est[inner, 2:] - v).T)
    assert np.sqrt(np.mean(v_err**2)) < 0.06  # measured 0.036, 0.031 m/s
    assert tracker.ball.counters["gate_events"] == 0
    # Kalman against the finite-difference baseline on the same perceptions.
    _, _, est_fd = track(runs()[block], baseline=True)
    v_err_fd = np.hypot(*(est_fd[inner, 2:] - v).T)
    assert np.sqrt(np.mean(v_err**2)) < 0.5 * np.sqrt(np.mean(v_err_fd**2))


def test_players_on_the_real_server():
    records = runs()["roll01"]
    tracker, _, _ = track(records)
    est = {(p.team, p.unum): p for p in tracker.world(tracker.cycle).players}
    assert set(est) == {("Apollo3D", 2), ("Opp", 1)}  # not Apollo3D 1: that is the observer's own arms
    for other in records[0]["setup"]["others_global"]:
        p = est[(other["team"], other["unum"])]
        assert (p.x, p.y) == pytest.approx(tuple(other["xy"]), abs=0.1)
        assert math.hypot(p.vx, p.vy) < 0.1 and not p.lost
    assert tracker.counters["own_body_ignored"] == tracker.counters["vision_frames"]
