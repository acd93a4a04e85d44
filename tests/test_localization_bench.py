"""The localization benchmark (bench/localization.py): its JSON contract, determinism, and the filter's lead.

One ``--quick`` run (a few seconds) is shared by the tests of the module; the
determinism test makes a second one. No timing is asserted (speed figures
are the benchmark's output, not a test).
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

from bench import localization as bench
from shared.schemas import Percept

SCENARIOS = ("standing", "walking", "turning", "sideline", "crowded", "kidnap", "fall", "walking_real")
METRICS = ("rmse_m", "p95_m", "heading_rmse_deg", "recovery_s")
#: values that are wall-clock measurements (everything else must repeat exactly for a seed)
TIMINGS = ("update_ms", "vision_update_ms", "in_run_update_ms", "wall_s", "update_ms_all_median")


def _run(argv: list[str]) -> tuple[dict, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        result = bench.run(argv)
    return result, out.getvalue()


@pytest.fixture(scope="module")
def quick() -> tuple[dict, str]:
    return _run(["--quick", "--json", "--seed", "0"])


def _scenario_blocks(result: dict) -> dict[str, dict]:
    return {
        "filter": result["scenarios"],
        "paper_algorithm1": result["baselines"]["paper_algorithm1"]["scenarios"],
        "flat_likelihood": result["baselines"]["flat_likelihood"]["scenarios"],
    }


def _without_timings(result: dict) -> dict:
    out = {k: v for k, v in result.items() if k not in TIMINGS}
    out["targets"] = {k: v for k, v in result["targets"].items() if k != "update_ms"}
    return out


def test_prints_one_json_object_equal_to_the_result(quick):
    result, printed = quick
    assert printed.count("\n") == 1  # --json: one line
    assert json.loads(printed) == result


def test_the_json_has_the_issue_4_shape_with_finite_numbers(quick):
    result, _ = quick
    assert {"scenarios", "update_ms", "mean_particles", "baselines"} <= set(result)
    assert set(result["baselines"]) == {"paper_algorithm1", "flat_likelihood"}
    for name, block in _scenario_blocks(result).items():
        assert tuple(block) == SCENARIOS, name
        for scenario, metrics in block.items():
            assert set(METRICS) <= set(metrics), (name, scenario)
            for key in ("rmse_m", "p95_m", "heading_rmse_deg"):
                value = metrics[key]
                assert isinstance(value, float) and math.isfinite(value) and value >= 0.0, (name, scenario, key)
            recovery = metrics["recovery_s"]
            if scenario in ("kidnap", "fall", "walking_real"):
                # null only when the filter never recovered, and then it says so
                assert recovery is None or (math.isfinite(recovery) and recovery >= 0.0)
                assert metrics["recovered"] is (recovery is not None)
            else:
                assert recovery is None
    for key in ("update_ms", "mean_particles"):
        assert isinstance(result[key], float) and math.isfinite(result[key]) and result[key] > 0.0
    # KLD-sampling adapts the count within its bounds
    assert 10.0 <= result["mean_particles"] <= 5000.0


def test_our_filter_recovers_from_the_kidnap_and_the_paper_algorithm_cannot(quick):
    result, _ = quick
    ours = result["scenarios"]["kidnap"]
    paper = result["baselines"]["paper_algorithm1"]["scenarios"]["kidnap"]
    assert ours["recovered"] is True and ours["recovery_s"] is not None
    # Algorithm 1 has no recovery: its particles stay where the agent was, 10 m away
    assert paper["recovered"] is False and paper["p95_m"] > 5.0


@pytest.mark.parametrize("scenario", ["standing", "walking"])
def test_our_filter_beats_both_baselines(quick, scenario):
    result, _ = quick
    ours = result["scenarios"][scenario]
    for name in ("paper_algorithm1", "flat_likelihood"):
        rival = result["baselines"][name]["scenarios"][scenario]
        assert ours["rmse_m"] < rival["rmse_m"], name
        assert ours["p95_m"] < rival["p95_m"], name


def test_the_same_seed_gives_the_same_json_apart_from_timings(quick):
    first, _ = quick
    second, _ = _run(["--quick", "--json", "--seed", "0"])
    assert _without_timings(second) == _without_timings(first)


def test_a_scenario_is_the_same_data_for_every_filter_and_other_seeds_differ():
    scenario = bench.SCENARIOS[bench.SCENARIO_NAMES.index("crowded")]
    a = bench.record_scenario(scenario, seed=3, quick=True)
    b = bench.record_scenario(scenario, seed=3, quick=True)
    c = bench.record_scenario(scenario, seed=4, quick=True)
    assert all(isinstance(p, Percept) for p in a.percepts)
    assert a.percepts == b.percepts and np.array_equal(a.truth, b.truth)
    assert a.percepts != c.percepts
    # the crowd pushes the agent: its true position moves while its odometry does not
    assert np.ptp(a.truth[:, 0]) + np.ptp(a.truth[:, 1]) > 0.01
    assert all(p.odometry == a.percepts[0].odometry for p in a.percepts)


def test_kidnap_recording_marks_the_move_and_the_truth_jumps():
    scenario = bench.SCENARIOS[bench.SCENARIO_NAMES.index("kidnap")]
    rec = bench.record_scenario(scenario, seed=0, quick=True)
    assert rec.moved_s is not None
    i = int(np.flatnonzero(rec.time_s >= rec.moved_s - 1e-9)[0])
    assert math.hypot(*(rec.truth[i, :2] - rec.truth[i - 1, :2])) > 5.0
    # nothing in the percepts announces it: same play mode, same odometry
    assert rec.percepts[i].play_mode == rec.percepts[i - 1].play_mode
    assert rec.percepts[i].odometry == rec.percepts[i - 1].odometry


def test_fall_recording_lies_down_gets_up_and_walks_on():
    scenario = bench.SCENARIOS[bench.SCENARIO_NAMES.index("fall")]
    rec = bench.record_scenario(scenario, seed=0, quick=True)
    assert rec.fell_s is not None and rec.up_s is not None
    # get-up sent 0.2 s after the fall, then 2 s of getting up
    assert rec.up_s - rec.fell_s == pytest.approx(2.2, abs=0.05)
    lying = [p for p, t in zip(rec.percepts, rec.time_s) if rec.fell_s <= t < rec.fell_s + 0.2]
    assert all(abs(p.acc_mps2[2]) < 1.0 for p in lying)  # the torso lies flat: gravity along a horizontal axis
    after = rec.time_s > rec.up_s + 0.5
    assert np.ptp(rec.truth[after, 0]) > 0.1  # walking again


def test_recovery_time_definition():
    t = np.arange(10) * 0.02
    error = np.array([0.0, 0.0, 5.0, 5.0, 0.05, 0.2, 0.05, 0.01, 0.01, 0.01])
    # stays below 0.1 m from index 6 on: 0.12 s - 0.04 s
    assert bench._recovery_s(t, error, since_s=0.04) == (pytest.approx(0.08), True)
    assert bench._recovery_s(t, np.zeros(10), since_s=0.04) == (0.0, True)
    error[-1] = 1.0
    assert bench._recovery_s(t, error, since_s=0.04) == (None, False)
    assert bench._recovery_s(t, error, since_s=None) == (None, None)


def test_bad_particle_count_is_refused():
    with pytest.raises(SystemExit):
        bench.run(["--quick", "--particles", "3"])


def test_walking_real_sways_the_torso_and_sends_no_odometry():
    """The real walk's conditions: a swaying, leaning torso, the head pitched down, no ODO, a fall."""
    scenario = bench.SCENARIOS[bench.SCENARIO_NAMES.index("walking_real")]
    rec = bench.record_scenario(scenario, seed=3, quick=True)
    assert all(p.odometry is None for p in rec.percepts)
    pitches = [p.acc_mps2 for p in rec.percepts[50:100]]
    assert np.std([a[0] for a in pitches]) > 1.0  # the steps' impacts and the sway
    assert all(abs(p.joints_rad["hj2"] - math.radians(-35.0)) < 0.05 for p in rec.percepts[100:150])
    assert rec.fell_s is not None and rec.up_s is not None
