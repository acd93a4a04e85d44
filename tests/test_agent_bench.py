"""The agent benchmark (bench/agent.py): its JSON contract and its determinism.

Short runs only (a few seconds); no timing is asserted: the speed figures are
the benchmark's output, not a test.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import pytest

from bench import agent as bench
from deploy.cli import BENCHES

CYCLES = "80"


def _run(argv: list[str]) -> tuple[dict, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        result = bench.run(argv)
    return result, out.getvalue()


@pytest.fixture(scope="module")
def short() -> tuple[dict, str]:
    return _run(["--json", "--seed", "3", "--cycles", CYCLES])


def test_registered_as_a_bench() -> None:
    assert BENCHES["agent"] == "bench.agent"


def test_prints_one_json_object_with_the_issue_keys(short) -> None:
    result, text = short
    assert text.count("\n") == 1 and json.loads(text) == result
    assert set(result["cpu_ms_per_cycle"]) >= {"mean", "p50", "p99"}
    assert set(result["stages"]) == {
        "parse", "localizer_motion", "localizer_vision_frame", "tracker", "coordinator", "messaging"}
    for stage in result["stages"].values():
        assert set(stage) == {"mean", "p99"}
        assert all(math.isfinite(v) and v >= 0.0 for v in stage.values())
    assert result["seed"] == 3 and result["cycles"] == int(CYCLES)
    assert result["vision_frames"] == math.ceil(int(CYCLES) / 3)
    # the agent localizes and tracks the ball: errors are those of a working agent
    assert 0.0 <= result["localization"]["rmse_m"] < 0.05
    assert result["ball"]["rmse_m"] is not None and 0.0 <= result["ball"]["rmse_m"] < 1.0
    assert result["cpu_ms_per_cycle"]["p50"] <= result["cpu_ms_per_cycle"]["p99"]


def test_same_seed_same_accuracy(short) -> None:
    again, _ = _run(["--json", "--seed", "3", "--cycles", CYCLES])
    for key in ("localization", "ball", "said", "vision_frames"):
        assert again[key] == short[0][key]


def test_right_side_agent_runs() -> None:
    result, _ = _run(["--json", "--seed", "1", "--cycles", "60", "--side", "right", "--unum", "2"])
    assert result["agent"] == {"side": "right", "unum": 2}
    assert result["localization"]["rmse_m"] < 0.05


def test_bad_unum_is_refused() -> None:
    with pytest.raises(SystemExit):
        _run(["--unum", "12"])
