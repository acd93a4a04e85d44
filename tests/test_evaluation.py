"""The deploy's evaluator and the estimate batcher: errors in the right frame, PlayOn only."""

import math

import pytest

from deploy.evaluation import GameEvaluator
from shared.estimate_log import EstimateBatcher
from shared.schemas import AgentId, AgentTruth, EstimateLog, GroundTruth, decode


def _truth(cycle, mode="PlayOn"):
    return GroundTruth(
        cycle, cycle * 0.02, 0.0, mode, ball=(2.0, 1.0, 0.04), ball_velocity=(1.0, 0.0, 0.0),
        agents=[AgentTruth("A", "left", 1, -3.0, 2.0, 0.5), AgentTruth("B", "right", 1, 4.0, -1.0, math.pi)],
    )


def test_batcher_emits_every_n_rows_and_round_trips():
    b = EstimateBatcher("pose", batch_cycles=3)
    agent = AgentId("A", 1)
    assert b.add(agent, 1, (0, 0, 0, 1)) is None
    assert b.add(agent, 2, (0, 0, 0, 1)) is None
    log = b.add(agent, 3, (1, 2, 3, 0.5))
    assert log is not None and log.cycles == [1, 2, 3]
    assert decode(log.encode()) == log
    assert b.flush(agent) is None
    with pytest.raises(ValueError):
        EstimateBatcher("pose", 0)


def test_errors_are_measured_in_each_agents_own_frame():
    ev = GameEvaluator()
    for c in range(10):
        ev.on_truth(_truth(c, "PlayOn" if c >= 5 else "BeforeKickOff"))
    left = AgentId("A", 1, "left")
    right = AgentId("B", 1, "right")
    cycles = list(range(10))
    # Left agent: 0.1 m off in x, heading exact. Right agent: exact in its mirrored frame.
    ev.on_log(EstimateLog(left, "pose", cycles, [(-2.9, 2.0, 0.5, 1.0)] * 10))
    ev.on_log(EstimateLog(right, "pose", cycles, [(-4.0, 1.0, 0.0, 1.0)] * 10))
    # Ball: the right agent sees it exactly (mirrored), the left one is 0.3 m off while not seeing it.
    ev.on_log(EstimateLog(right, "ball", cycles, [(-2.0, -1.0, -1.0, 0.0, 1.0)] * 10))
    ev.on_log(EstimateLog(left, "ball", cycles, [(2.3, 1.0, 1.0, 0.0, 0.0)] * 10))
    out = ev.summary()
    loc = out["localization"]
    assert loc["samples"] == 10  # PlayOn cycles only
    assert loc["rmse_m"] == pytest.approx(math.sqrt(0.01 / 2), abs=1e-4)
    assert loc["heading_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
    assert loc["lost_fraction"] == 0.0
    assert out["ball"]["rmse_m"] == pytest.approx(0.0, abs=1e-6)
    assert out["ball"]["rmse_unseen_m"] == pytest.approx(0.3, abs=1e-4)
    assert out["ball"]["velocity_rmse_mps"] == pytest.approx(0.0, abs=1e-6)


def test_rows_without_truth_are_counted_not_scored():
    ev = GameEvaluator()
    ev.on_log(EstimateLog(AgentId("A", 1), "pose", [99], [(0, 0, 0, 1)]))
    assert ev.unmatched_rows == 1 and ev.summary()["localization"]["rmse_m"] is None


def test_every_mode_counts_where_nobody_kicks_off_and_each_agent_is_reported():
    ev = GameEvaluator(estimate_modes=None)  # a server someone else referees: it may stay in BeforeKickOff
    for c in range(4):
        ev.on_truth(_truth(c, "BeforeKickOff"))
    ev.on_log(EstimateLog(AgentId("A", 1, "left"), "pose", [0, 1, 2, 3], [(-2.9, 2.0, 0.5, 1.0)] * 4))
    ev.on_log(EstimateLog(AgentId("B", 1, "right"), "pose", [0, 1, 2, 3], [(-4.0, 1.0, 0.0, 1.0)] * 4))
    loc = ev.summary()["localization"]
    assert loc["samples"] == 8 and loc["play_modes"] == "all"
    assert loc["per_agent"]["A/1"]["p95_m"] == pytest.approx(0.1, abs=1e-4)
    assert loc["per_agent"]["B/1"]["max_m"] == pytest.approx(0.0, abs=1e-6)
    assert GameEvaluator().summary()["localization"]["play_modes"] == ["PlayOn"]
