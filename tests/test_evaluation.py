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


def test_play_tally_counts_kicks_shots_on_target_and_where_the_ball_was():
    from deploy.evaluation import free_roll_shot
    from shared.field import SIMSPARK_FIELD
    hl = SIMSPARK_FIELD.half_length
    # cycle -> (ball, velocity after, the kicker's side): left kicks from 3 m before the right goal's line at the
    # mouth's centre (on target), wide of the post (a shot off target), and too softly to get there (1.5 m/s
    # rolls 1.4 m); right kicks from 5 m before the left goal's line (a 6 m/s kick rolls 5.7 m): on target.
    kicks = {10: ((hl - 3.0, 0.0), (6.0, 0.0), "left"), 30: ((hl - 3.0, 0.0), (6.0, 4.0), "left"),
             50: ((hl - 3.0, 0.0), (1.5, 0.0), "left"), 70: ((-hl + 5.0, 0.5), (-6.0, 0.0), "right")}
    ev, ball = GameEvaluator(), (0.0, 0.0)
    for c in range(1, 91):
        kick, next_kick = kicks.get(c), kicks.get(c + 1)
        if next_kick:  # the ball is put at the kick's spot the cycle before, the kicker beside it
            ball = next_kick[0]
        velocity = kick[1] if kick else (0.0, 0.0)
        kicker = (next_kick or kick or (None, None, "left"))[2]
        beside, away = (ball[0], ball[1] - 0.2), (ball[0], ball[1] + 5.0)
        agents = [AgentTruth("A", "left", 2, *(beside if kicker == "left" else away), 0.0),
                  AgentTruth("B", "right", 2, *(beside if kicker == "right" else away), 0.0)]
        ev.on_truth(GroundTruth(c, c * 0.02, 0.0, "PlayOn", (*ball, 0.04), (*velocity, 0.0), agents))
    left, right = ev.play_summary("left"), ev.play_summary("right")
    assert (left["kicks"], left["shots"], left["on_target"]) == (3, 2, 1)
    assert (right["kicks"], right["shots"], right["on_target"]) == (1, 1, 1)
    # the ball sat on the centre spot for 8 cycles, in left's attacking third for 60, in right's for the last 22
    assert left["attacking_third_fraction"] == round(60 / 90, 5)
    assert right["attacking_third_fraction"] == round(22 / 90, 5)
    assert left["mean_ball_advance_m"] == -right["mean_ball_advance_m"] > 0
    # no PlayOn cycle, no figures; a ball rolling away from the goal is no shot
    assert GameEvaluator().play_summary("left")["attacking_third_fraction"] is None
    assert free_roll_shot((hl - 1.0, 0.0), (-6.0, 0.0), hl, 1.05) == (False, False)
    assert free_roll_shot((hl - 1.0, 0.0), (0.0, 6.0), hl, 1.05) == (False, False)


def test_play_tally_sees_no_kick_across_a_gap_in_play_on():
    agents = [AgentTruth("A", "left", 2, -0.2, 0.0, 0.0)]
    ev = GameEvaluator()
    ev.on_truth(GroundTruth(1, 0.02, 0.0, "PlayOn", (0.0, 0.0, 0.04), (0.0, 0.0, 0.0), agents))
    ev.on_truth(GroundTruth(2, 0.04, 0.0, "KickOff_Left", (0.0, 0.0, 0.04), (0.0, 0.0, 0.0), agents))
    ev.on_truth(GroundTruth(3, 0.06, 0.0, "PlayOn", (0.0, 0.0, 0.04), (6.0, 0.0, 0.0), agents))
    assert ev.play_summary("left")["kicks"] == 0
    ev.on_truth(GroundTruth(4, 0.08, 0.0, "PlayOn", (0.1, 0.0, 0.04), (6.0, 0.0, 0.0), agents))
    ev.on_truth(GroundTruth(5, 0.10, 0.0, "PlayOn", (0.2, 0.0, 0.04), (0.0, 0.0, 0.0), agents))
    ev.on_truth(GroundTruth(6, 0.12, 0.0, "PlayOn", (0.2, 0.0, 0.04), (6.0, 0.0, 0.0), agents))
    assert ev.play_summary("left")["kicks"] == 1  # the rise at cycle 6, not the one across the kick-off


def test_a_kick_between_two_players_at_the_ball_goes_to_the_side_it_was_kicked_for():
    from deploy.evaluation import kicker_side
    from shared.field import SIMSPARK_FIELD
    assert kicker_side(0.25, 0.60, -5.0) == "left"  # clearly nearer: the direction does not matter
    assert kicker_side(0.29, 0.27, 5.0) == "left"  # a tie: a ball sent toward +x is left's
    assert kicker_side(0.27, 0.29, -5.0) == "right"
    # The traced game's shot at the post: the attacker 2 cm farther than the defender beside it.
    hl = SIMSPARK_FIELD.half_length
    ev = GameEvaluator()
    attacker, defender = AgentTruth("A", "left", 11, hl - 3.0, 1.21 - 0.29, 0.0), AgentTruth("B", "right", 4, hl - 3.0,
                                                                                            1.21 + 0.27, 0.0)
    ev.on_truth(GroundTruth(1, 0.02, 0.0, "PlayOn", (hl - 3.0, 1.21, 0.04), (0.0, 0.0, 0.0), [attacker, defender]))
    ev.on_truth(GroundTruth(2, 0.04, 0.0, "PlayOn", (hl - 2.9, 1.1, 0.04), (4.55, -4.01, 0.0), [attacker, defender]))
    left = ev.play_summary("left")
    assert (left["kicks"], left["shots"]) == (1, 1) and ev.play_summary("right")["kicks"] == 0


def test_motion_summary_counts_falls_lying_time_and_walked_metres_but_not_beams():
    ev = GameEvaluator()
    rows = [  # (x, fallen) of the left player per cycle
        (0.00, False), (0.05, False), (0.10, False), (0.10, True), (0.10, True), (0.10, False),
        (5.00, False),  # a beam: not walked
        (5.05, False), (5.05, True),
    ]
    for c, (x, fallen) in enumerate(rows):
        ev.on_truth(GroundTruth(c, c * 0.02, 0.0, "PlayOn", ball=(2.0, 1.0, 0.04), ball_velocity=(0.0, 0.0, 0.0),
                                agents=[AgentTruth("A", "left", 1, x, 0.0, 0.0, fallen=fallen)]))
    m = ev.motion_summary("left")
    assert m["falls"] == 2
    assert m["fallen_fraction"] == pytest.approx(3 / 9, abs=1e-4)
    assert m["walked_m"] == pytest.approx(0.15, abs=1e-6)
    assert m["falls_per_player_minute"] == pytest.approx(2 / (9 * 0.02 / 60), rel=1e-3)
    assert ev.motion_summary("right")["fallen_fraction"] is None
