"""The game's Hero trace: one JSON line per PlayOn cycle and side, with whom the team elected, scored again later."""

from __future__ import annotations

import json

import pytest

from bench.hero import rescore
from deploy.evaluation import GameEvaluator, TracingEvaluator, read_trace, read_trace_estimates
from deploy.game import GameMonitor, GamePlan
from shared.config import ConfigError
from shared.schemas import AgentId, AgentTruth, EstimateLog, GroundTruth, TeamAgreement, encode


def _truth(cycle: int, mode: str = "PlayOn") -> GroundTruth:
    # Left's 2 walks at the ball; right's 2 stands 3 m away, still.
    agents = [AgentTruth("A", "left", 2, -0.6, 0.0, 0.0, vx=0.5), AgentTruth("A", "left", 3, -4.0, 0.0, 0.0),
              AgentTruth("B", "right", 2, 3.0, 0.0, 0.0)]
    return GroundTruth(cycle, cycle * 0.02, 0.0, mode, (0.0, 0.0, 0.04), (0.0, 0.0, 0.0), agents)


def test_the_monitor_writes_a_line_per_playon_cycle_and_side_with_the_team_s_elected_hero(tmp_path):
    path = tmp_path / "hero-trace.jsonl"
    mon = GameMonitor(hero_trace=path, teams={"A": "left", "B": "right"})
    assert isinstance(mon.evaluator, TracingEvaluator) and mon.evaluator.records == []  # streamed, not kept
    mon._on_truth("", None, encode(_truth(1, "BeforeKickOff")))  # not PlayOn: no line
    mon._on_agreement("", None, encode(TeamAgreement("A", 1, {"1": 2, "2": 2, "3": 3})))
    mon._on_truth("", None, encode(_truth(2)))
    mon._on_agreement("", None, b"\x93garbled")  # a garbled observer message: counted, the view kept
    assert mon.bad_payloads == 1
    mon._on_truth("", None, encode(_truth(3)))
    mon._on_truth("", None, encode(_truth(3)))  # the same cycle twice (a late resend): one line
    # What the agents believed, as their batches arrive (team frame): kept beside the cycle records.
    mon._on_eval("", None, encode(EstimateLog(AgentId("B", 2, "right"), "ball", [2, 3],
                                              [(0.01, 0.0, 0.0, 0.0, 1.0), (0.0, 0.02, 0.0, 0.0, 0.0)])))
    mon.close()
    (batch,) = read_trace_estimates(path)
    assert (batch["team"], batch["side"], batch["unum"], batch["what"]) == ("B", "right", 2, "ball")
    assert batch["cycles"] == [2, 3] and batch["values"][1] == [0.0, 0.02, 0.0, 0.0, 0.0]
    records = read_trace(path)
    assert [(r["cycle"], r["side"]) for r in records] == [(2, "left"), (2, "right"), (3, "left"), (3, "right")]
    left = [r for r in records if r["side"] == "left"]
    assert [r["elected"] for r in left] == [2, 2] and left[0]["by_agent"] == {"1": 2, "2": 2, "3": 3}
    assert left[0]["heroes"] == [2] and left[0]["reason"] == "single"
    assert [r["elected"] for r in records if r["side"] == "right"] == [None, None]  # no observer heard
    # The trace scores again to the game's own figures.
    again = rescore(records)
    for side in ("left", "right"):
        assert again["sides"][side]["hero"] == mon.evaluator.hero_summary(side)


def test_without_a_trace_the_monitor_keeps_the_plain_evaluator_and_writes_nothing(tmp_path):
    mon = GameMonitor(teams={"A": "left"})
    assert type(mon.evaluator) is GameEvaluator
    mon._on_truth("", None, encode(_truth(2)))
    mon._on_agreement("", None, encode(TeamAgreement("A", 2, {"1": 2})))  # nobody subscribed; harmless
    mon.close()
    assert list(tmp_path.iterdir()) == []


def test_reading_a_trace_skips_a_line_cut_by_a_kill_and_names_a_garbled_one(tmp_path):
    ev = TracingEvaluator()
    ev.team_sides = {"A": "left", "B": "right"}
    ev.on_truth(_truth(5))
    lines = [json.dumps(r) for r in ev.records]
    cut = tmp_path / "cut.jsonl"
    cut.write_text("\n".join(lines) + "\n" + lines[0][:40])  # the game killed mid write
    assert read_trace(cut) == ev.records
    garbled = tmp_path / "garbled.jsonl"
    garbled.write_text(lines[0] + "\n{oops\n" + lines[1] + "\n")
    with pytest.raises(ValueError, match="garbled.jsonl:2: not JSON"):
        read_trace(garbled)
    other = tmp_path / "other.jsonl"
    other.write_text('{"cycle": 1}\n')
    with pytest.raises(ValueError, match="other.jsonl:1: not a Hero-trace record"):
        read_trace(other)
    batch = tmp_path / "batch.jsonl"
    batch.write_text(lines[0] + '\n{"kind": "estimates", "side": "left"}\n')
    with pytest.raises(ValueError, match="batch.jsonl:2: an estimate batch needs"):
        read_trace_estimates(batch)


def test_a_trace_name_that_is_not_a_string_is_a_configuration_error():
    with pytest.raises(ConfigError, match="hero_trace"):
        GamePlan(hero_trace=5)  # type: ignore[arg-type]


def test_a_trace_file_that_cannot_be_opened_is_a_configuration_error(tmp_path):
    with pytest.raises(ConfigError, match="hero_trace: cannot write"):
        GameMonitor(hero_trace=tmp_path / "no" / "such" / "dir" / "t.jsonl")


class _FullDisk:
    def __init__(self, ok_lines: int) -> None:
        self.ok_lines, self.lines, self.closed = ok_lines, [], False

    def write(self, text: str) -> None:
        if len(self.lines) >= self.ok_lines:
            raise OSError(28, "No space left on device")
        self.lines.append(text)

    def close(self) -> None:
        self.closed = True


def test_a_failed_trace_write_stops_the_trace_counts_what_is_lost_and_the_evaluation_goes_on(tmp_path):
    mon = GameMonitor(hero_trace=tmp_path / "t.jsonl", teams={"A": "left", "B": "right"})
    mon._trace_file.close()
    disk = mon._trace_file = _FullDisk(ok_lines=3)
    for cycle in range(1, 5):  # 4 cycles x 2 sides = 8 records; the 4th write fails
        mon._on_truth("", None, encode(_truth(cycle)))
    assert len(disk.lines) == 3 and disk.closed and mon.trace_lost == 5
    assert mon.evaluator.hero_summary("left")["playon_cycles"] == 4  # the figures do not depend on the trace
    mon.close()
