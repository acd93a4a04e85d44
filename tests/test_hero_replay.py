"""bench hero_replay: the Hero's decision rebuilt from a trace's truth and estimates, scored by the evaluation's rule."""

from __future__ import annotations

import json
import math

import pytest

from bench import hero_replay
from deploy.evaluation import write_trace_line

FIRST, LAST = 100, 129  # 0.6 s


def _write_trace(path, side: str, hero_xy=(-0.8, 0.0), ball=(0.0, 0.0), opponent_xy=(3.0, 2.0)) -> None:
    """A still ball, our Hero standing still ``hero_xy`` from it (global frame), facing it; one opponent.

    For the right side the same scene is mirrored: the right team attacks -x, so its Hero stands at +x.
    """
    sgn = 1.0 if side == "left" else -1.0
    other = "right" if side == "left" else "left"
    hx, hy = sgn * hero_xy[0], sgn * hero_xy[1]
    with open(path, "w") as f:
        for c in range(FIRST, LAST + 1):
            write_trace_line(f, {"cycle": c, "side": side, "reason": "none:still", "heroes": [], "elected": 7,
                                 "by_agent": {}, "ball": list(ball), "ball_v": [0.0, 0.0],
                                 "players": [[7, hx, hy, 0.0, 0.0, False], [2, sgn * -8.0, 0.0, 0.0, 0.0, False]]})
            write_trace_line(f, {"cycle": c, "side": other, "reason": "none:far", "heroes": [], "elected": None,
                                 "by_agent": {}, "ball": list(ball), "ball_v": [0.0, 0.0],
                                 "players": [[9, opponent_xy[0], opponent_xy[1], 0.0, 0.0, False]]})
        cycles = list(range(FIRST, LAST + 1))
        # In the agent's team frame: the right team's is the global one mirrored.
        write_trace_line(f, {"kind": "estimates", "team": "Us", "side": side, "unum": 7, "what": "pose",
                             "cycles": cycles, "values": [[hero_xy[0], hero_xy[1], 0.0, 0.9]] * len(cycles)})
        write_trace_line(f, {"kind": "estimates", "team": "Us", "side": side, "unum": 7, "what": "ball",
                             "cycles": cycles, "values": [[sgn * ball[0], sgn * ball[1], 0.0, 0.0, 1]] * len(cycles)})


def _run(capsys, *argv: str) -> dict:
    hero_replay.run(list(argv))
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_hero_standing_behind_a_still_ball_would_walk_to_it_on_either_side(tmp_path, capsys, side):
    trace = tmp_path / "t.jsonl"
    _write_trace(trace, side)
    out = _run(capsys, str(trace), "--side", side, "--rows")
    (run,) = out["runs"]  # found as a no-Hero run of 30 cycles
    assert run["cycles"] == [FIRST, LAST] and run["unum"] == 7 and run["reason"] == "none:still"
    assert run["acts"] == 0.0 and run["acts_replayed"] == 1.0 and run["skipped"] == 0
    assert run["ball_distance_m"] == pytest.approx(0.8)
    # The replayed walk goes at the ball, in the global frame: +x for the left Hero, -x for the right one.
    _, _, _, (vx, vy), _ = run["rows"][0]
    assert math.copysign(1.0, vx) == (1.0 if side == "left" else -1.0) and abs(vy) < abs(vx)
    assert out["acts_replayed"] == 1.0 and out["acts_variant"] is None


def test_a_variant_replays_beside_the_defaults_and_a_bad_one_is_refused(tmp_path, capsys):
    trace = tmp_path / "t.jsonl"
    _write_trace(trace, "left")
    out = _run(capsys, str(trace), "--side", "left", "--cycles", f"{FIRST}-{FIRST + 9}",
               "--tactic", "behaviour.max_speed=0.1")
    (run,) = out["runs"]
    assert run["cycles"] == [FIRST, FIRST + 9]
    # At 0.1 m/s the walk is below the rule's 0.15 m/s: not an acting Hero.
    assert run["acts_replayed"] == 1.0 and run["acts_variant"] == 0.0
    assert out["tactic"] == {"tactics": {"behaviour": {"max_speed": 0.1}}}
    with pytest.raises(SystemExit, match="unknown setting"):
        hero_replay.run([str(trace), "--side", "left", "--tactic", "hero.no_such=1"])


def test_missing_estimates_are_skipped_and_a_bad_trace_or_cycle_is_a_clear_error(tmp_path, capsys):
    trace = tmp_path / "t.jsonl"
    _write_trace(trace, "left")
    out = _run(capsys, str(trace), "--side", "left", "--unum", "2", "--cycles", f"{FIRST}-{FIRST + 4}")
    assert out["runs"][0]["skipped"] == 5 and out["acts_replayed"] is None  # no estimates of player 2
    with pytest.raises(SystemExit, match="cycle 5 of left is not in"):
        hero_replay.run([str(trace), "--side", "left", "--cycles", "5-6"])
    bad = tmp_path / "bad.jsonl"
    bad.write_text("{not json}\n{}\n")
    with pytest.raises(SystemExit, match="not a readable trace"):
        hero_replay.run([str(bad), "--side", "left"])
    with pytest.raises(SystemExit):
        hero_replay.run([str(trace), "--side", "left", "--cycles", "9-3"])


def test_scan_scores_every_cycle_with_a_hero_as_one_acting_hero_and_names_the_cycles_a_variant_changes(
        tmp_path, capsys):
    trace = tmp_path / "t.jsonl"
    _write_trace(trace, "right")
    out = _run(capsys, str(trace), "--side", "right", "--scan", "--tactic", "behaviour.max_speed=0.1")
    scan = out["scan"]
    assert scan["cycles"] == LAST - FIRST + 1 and scan["skipped"] == 0
    # As played it stood still: no Hero; replayed it walks at the ball: the one Hero; at 0.1 m/s it is too slow.
    assert scan["single_as_played"] == 0.0 and scan["single_replayed"] == 1.0 and scan["single_variant"] == 0.0
    assert scan["lost"] == list(range(FIRST, LAST + 1)) and scan["gained"] == []
    assert "runs" not in out
    plain = _run(capsys, str(trace), "--side", "right", "--scan")["scan"]
    assert plain["single_variant"] is None and plain["gained"] == plain["lost"] == []
