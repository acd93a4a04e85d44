"""``apollo3d replay tracking``: the localizer and the tracker offline over a real-server recording.

tests/fixtures/simspark/rolling_ball.jsonl: the agent at (-8, 0) facing +x
(left team: the team frame is the global one) while the ball rolls; truth
with 2 decimals, sent by the server in the records with a ``See``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from services.tracker.replay import ReplayError, main, replay_tracking

FIXTURE = Path(__file__).parent / "fixtures" / "simspark" / "rolling_ball.jsonl"


def _records(n: int | None = None) -> list[dict]:
    with FIXTURE.open() as f:
        records = [json.loads(line) for line in f]
    return records if n is None else records[:n]


def _write(path: Path, records: list[dict]) -> str:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    return str(path)


@pytest.fixture(scope="module")
def replayed() -> tuple[list[dict], list[dict]]:
    return _records(), list(replay_tracking(str(FIXTURE)))


def test_one_result_per_record_in_order(replayed):
    records, results = replayed
    assert [r["i"] for r in results] == list(range(len(records)))
    for result in results:
        assert set(result) == {"i", "ball", "stop"}
        assert set(result["ball"]) == {"x", "y", "vx", "vy"} and set(result["stop"]) == {"x", "y"}


def test_ball_while_visible_is_within_5_cm_of_the_truth(replayed):
    records, results = replayed
    errors = []
    for record, result in zip(records, results):
        if record["truth"]["source"] != "server" or "(B (pol" not in record["raw"]:
            continue
        truth = record["truth"]["ball_xyz"]
        errors.append(math.hypot(result["ball"]["x"] - truth[0], result["ball"]["y"] - truth[1]))
    assert len(errors) > 90  # the ball is in view in every See of both runs
    assert max(errors) <= 0.05
    assert math.sqrt(sum(e * e for e in errors) / len(errors)) <= 0.02


def test_the_ball_rolls_and_stops_where_predicted(replayed):
    records, results = replayed
    last_of_run = [
        i for i in range(len(records)) if i + 1 == len(records) or records[i + 1]["block"] != records[i]["block"]
    ]
    for end in last_of_run:
        truth = records[end]["truth"]["ball_xyz"]
        mid = results[end - 100]  # 2 s before the end of the run: still rolling
        assert math.hypot(mid["ball"]["vx"], mid["ball"]["vy"]) > 0.1
        # the prediction 2 s ahead points where the ball is at the end, nearly stopped (measured 0.05 and 0.11 m:
        # the second run's ball still rolls about 0.1 m after its last record)
        assert math.hypot(mid["stop"]["x"] - truth[0], mid["stop"]["y"] - truth[1]) < 0.2


def test_no_ball_before_it_is_seen(tmp_path):
    without_see = [r for r in _records(12) if not r["has_see"]][:2]
    results = list(replay_tracking(_write(tmp_path / "blind.jsonl", without_see)))
    assert results == [{"i": 0, "ball": None, "stop": None}, {"i": 1, "ball": None, "stop": None}]


def test_replay_reads_only_agent_raw_and_beam(tmp_path):
    records = _records(12)
    tampered = []
    for r in records:
        t = dict(r)
        t["truth"] = {"self_xyz": [9.0, 9.0, 0.5], "self_yaw_deg": 90.0, "ball_xyz": [0.0, 0.0, 0.04]}
        t["setup"] = None
        t["has_see"] = not r["has_see"]
        tampered.append(t)
    original = replay_tracking(_write(tmp_path / "original.jsonl", records))
    changed = replay_tracking(_write(tmp_path / "changed.jsonl", tampered))
    assert list(original) == list(changed)


def test_main_prints_json_lines(tmp_path, capsys):
    path = _write(tmp_path / "short.jsonl", _records(6))
    assert main([path, "--json"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(line)["i"] for line in lines] == list(range(6))


def test_bad_input_names_the_line(tmp_path, capsys):
    records = _records(4)
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps(records[0]) + "\n{not json\n")
    with pytest.raises(ReplayError, match=r"bad.jsonl:2: not JSON"):
        list(replay_tracking(str(bad)))
    backwards = _write(tmp_path / "backwards.jsonl", [records[3], records[0]])
    with pytest.raises(ReplayError, match=r"backwards.jsonl:2: refused by the tracker"):
        list(replay_tracking(backwards))
    assert main([str(bad), "--json"]) == 2
    assert "bad.jsonl:2" in capsys.readouterr().err
    with pytest.raises(ReplayError, match="bad perception"):  # a SimSpark recording is no rcssservermj one
        list(replay_tracking(str(bad), server="mujoco"))
