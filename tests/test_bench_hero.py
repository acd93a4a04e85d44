"""bench hero's trace: each PlayOn record carries the Hero most of the side's agents elect (the observer's view)."""

from __future__ import annotations

import pytest

from bench.hero import play_stats
from deploy.evaluation import TracingEvaluator
from shared.schemas import AgentTruth, GroundTruth, SchemaError, TeamAgreement


def _truth(cycle: int) -> GroundTruth:
    agents = [AgentTruth("A", "left", 2, -0.3, 0.0, 0.0), AgentTruth("A", "left", 3, -4.0, 0.0, 0.0),
              AgentTruth("B", "right", 2, 3.0, 0.0, 0.0)]
    return GroundTruth(cycle, cycle * 0.02, 0.0, "PlayOn", (0.0, 0.0, 0.04), (0.0, 0.0, 0.0), agents)


def test_records_carry_the_majority_elected_hero_per_side():
    ev = TracingEvaluator()
    ev.team_sides = {"A": "left", "B": "right"}
    ev.on_truth(_truth(1))  # no observer heard yet
    # Three agents elect 2, one elects 3, one none: the majority is 2; ties would go to the lowest unum.
    ev.on_agreement(TeamAgreement("A", 1, {"1": 2, "2": 2, "3": 3, "4": 2, "5": 0}))
    ev.on_agreement(TeamAgreement("Other", 1, {"1": 9}))  # not a team of this game: ignored
    ev.on_truth(_truth(2))
    ev.on_agreement(TeamAgreement("A", 2, {"1": 3, "2": 2}))
    ev.on_agreement(TeamAgreement("B", 2, {"1": 0}))  # nobody elects anyone (no-comm, nearest)
    ev.on_truth(_truth(3))
    by = {(r["cycle"], r["side"]): r for r in ev.records}
    assert by[(1, "left")]["elected"] is None and by[(1, "right")]["elected"] is None
    assert by[(2, "left")]["elected"] == 2 and by[(2, "left")]["heroes"] == [2]
    assert by[(3, "left")]["elected"] == 2  # a 1:1 tie goes to the lower unum
    assert by[(3, "right")]["elected"] is None
    # beside the majority, each agent's own Hero (0: none), to find the one agent that disagrees
    assert by[(1, "left")]["by_agent"] == {}
    assert by[(2, "left")]["by_agent"] == {1: 2, 2: 2, 3: 3, 4: 2, 5: 0}
    assert by[(3, "right")]["by_agent"] == {1: 0}


def test_a_garbled_listener_key_is_a_schema_error_and_changes_nothing():
    ev = TracingEvaluator()
    ev.team_sides = {"A": "left"}
    ev.on_agreement(TeamAgreement("A", 1, {"1": 2, "2": 2}))
    with pytest.raises(SchemaError, match="hero_by_agent"):
        ev.on_agreement(TeamAgreement("A", 2, {"1": 3, "x": 3}))
    assert ev.elected["left"] == 2 and ev.by_agent["left"] == {1: 2, 2: 2}


def _record(cycle, side, ball, ball_v, players):
    return {"cycle": cycle, "side": side, "reason": "single", "heroes": [], "elected": None, "by_agent": {},
            "ball": list(ball), "ball_v": list(ball_v),
            "players": [[u, x, y, 0.0, 0.0, fallen] for u, x, y, fallen in players]}


def test_play_stats_count_contested_cycles_their_longest_run_and_kicks():
    records = []
    for c in range(1, 51):  # 1 s of play
        contested = 10 <= c < 20 or 30 <= c < 35  # 0.2 s, then 0.1 s
        right_x = 0.3 if contested else 2.0
        speed = 5.0 if c in (25, 40) else 0.0  # two kicks (the speed rises, then drops back)
        records.append(_record(c, "left", (0.0, 0.0), (speed, 0.0), [(2, -0.3, 0.0, False)]))
        records.append(_record(c, "right", (0.0, 0.0), (speed, 0.0), [(2, right_x, 0.0, False)]))
    s = play_stats(records)
    assert s["cycles"] == 50 and s["contested_fraction"] == 0.3
    assert s["longest_contest_s"] == 0.2
    assert s["kicks_per_min"] == 120.0
    # a fallen player next to the ball does not contest it; no records, no figures
    fallen = [dict(r, players=[[2, 0.3, 0.0, 0.0, 0.0, True]]) if r["side"] == "right" else r for r in records]
    assert play_stats(fallen)["contested_fraction"] == 0.0
    assert play_stats([])["contested_fraction"] is None


def test_first_to_ball_counts_whether_the_player_the_ball_rolls_to_acts_as_hero():
    from bench.hero import analyse
    # The ball rolls at 5 m/s toward +x from the kicker (8, beside it); the forward (11) waits down its path,
    # the goalie (1) stands nearer the ball's stop than anyone but is never the one.
    players = [(8, -0.3, 0.0, False), (11, 4.0, 0.3, False), (1, 4.6, 0.0, False)]
    rolling = [_record(c, "left", (0.0, 0.0), (5.0, 0.0), players) for c in range(1, 5)]
    for r, heroes in zip(rolling, ([11], [8], [8, 11], [])):
        r["heroes"] = heroes
    still = _record(5, "left", (0.0, 0.0), (0.0, 0.0), players)  # lying still: the kicker is first
    still["heroes"] = [8]
    fig = analyse([*rolling, still], "left")["first_to_ball"]
    assert fig == {"fraction": 0.6, "rolling_fraction": 0.5, "cycles": 5, "rolling_cycles": 4}
    # The forward fallen and the kicker going: the kicker is the first standing field player.
    down = [dict(r, heroes=[8], players=[[11, 4.0, 0.3, 0.0, 0.0, True], *r["players"][:1], *r["players"][2:]])
            for r in rolling]
    assert analyse(down, "left")["first_to_ball"]["rolling_fraction"] == 1.0
    assert analyse([dict(r, heroes=[8]) for r in rolling], "left")["first_to_ball"]["rolling_fraction"] == 0.0
    assert analyse([], "left")["first_to_ball"] == {"fraction": None, "rolling_fraction": None, "cycles": 0,
                                                    "rolling_cycles": 0}


def test_kick_outcomes_say_which_side_touches_the_ball_next():
    records = []
    # Left's 2 kicks at cycle 10 (5.5 m/s); at cycle 40 its 3 is at the ball: kept. Right's 2 kicks softly at
    # cycle 60 (3 m/s); left's 3 touches it next (cycle 90): not kept. A touch within 0.3 s does not count.
    for c in range(1, 121):
        ball = (0.0, 0.0) if c < 40 else (2.0, 0.0) if c < 90 else (4.0, 0.0)
        speed = 5.5 if c == 10 else 3.0 if c == 60 else 0.0
        left = [(2, -0.3 if c < 40 else -3.0, 0.0, False), (3, 2.2 if 40 <= c < 50 else 4.2 if c >= 90 else 6.0,
                                                          0.0, False)]
        right = [(2, 2.5 if 40 <= c < 90 else 9.0, 0.0, False)]
        records.append(_record(c, "left", ball, (speed, 0.0), left))
        records.append(_record(c, "right", ball, (speed, 0.0), right))
    k = play_stats(records)["kicks"]
    assert k["left"] == {"kicks": 1, "kept_fraction": 1.0, "soft_kicks": 0, "soft_kept_fraction": None}
    assert k["right"] == {"kicks": 1, "kept_fraction": 0.0, "soft_kicks": 1, "soft_kept_fraction": 0.0}
    assert play_stats([])["kicks"] == {}


def test_a_trace_rescored_with_the_same_rule_gives_the_same_figures_and_another_rule_others():
    from bench.hero import analyse, rescore
    from deploy.evaluation import HeroRule
    ev = TracingEvaluator()
    ev.team_sides = {"A": "left", "B": "right"}
    ev.on_agreement(TeamAgreement("A", 1, {"1": 3, "2": 3}))
    for c in range(1, 40):  # 2 has kicked the ball toward 3, which walks to meet it from cycle 10
        agents = [AgentTruth("A", "left", 2, -0.3, 0.0, 0.0),
                  AgentTruth("A", "left", 3, 3.0, 0.2, 0.0, vx=-0.4 if c >= 10 else 0.0),
                  AgentTruth("B", "right", 2, 4.0, 2.0, 0.0)]
        ev.on_truth(GroundTruth(c, c * 0.02, 0.0, "PlayOn", (0.05 * c, 0.0, 0.04), (2.5, 0.0, 0.0), agents))
    again = rescore(ev.records)
    for side in ("left", "right"):
        assert again["sides"][side]["hero"] == ev.hero_summary(side)
        assert again["sides"][side]["play"] == ev.play_summary(side)
        assert again["sides"][side]["first_to_ball"] == analyse(ev.records, side)["first_to_ball"]
    assert again["play"]["cycles"] == 39 and again["sides"]["left"]["profile"] is None
    # The rule of sessions 5-7 keeps the kicker as the Hero while 3 goes for the ball: 3, the first to
    # the ball, is credited less often.
    old = rescore(ev.records, HeroRule(first_to_ball=False, kicker_yields=False))
    assert old["sides"]["left"]["first_to_ball"]["fraction"] < again["sides"]["left"]["first_to_ball"]["fraction"]


def test_rescoring_a_file_that_is_no_trace_says_so(tmp_path):
    from bench.hero import run
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"cycle": 1, "side": "left"}\nnot json\n')
    for path in (bad, tmp_path / "missing.jsonl"):
        with pytest.raises(SystemExit, match="not a readable trace"):
            run(["--rescore", str(path)])


def test_zero_hero_elected_says_what_the_elected_hero_did_when_nobody_counted():
    from bench.hero import analyse
    # The ball has rolled past the midfielder (7, 1 m from it, walking back to its slot); the defender the team
    # elected (4, 4 m away) walks at where the ball will stop: no acting Hero by the rule, the elected one closing.
    def rec(cycle, elected, v4, fallen4=False):
        r = _record(cycle, "left", (-3.0, 0.0), (-2.0, 0.0), [])
        r.update(reason="none:not_facing", elected=elected,
                 players=[[7, -3.0, 1.0, 0.3, 0.3, False], [4, -7.0, 0.0, *v4, fallen4]])
        return r
    records = [rec(1, 4, (0.5, 0.0)), rec(2, 4, (0.5, 0.0)), rec(3, 4, (0.0, 0.05)), rec(4, 4, (0.0, -0.5)),
               rec(5, 4, (0.0, 0.0), fallen4=True), rec(6, None, (0.5, 0.0)), rec(7, 9, (0.5, 0.0))]
    fig = analyse(records, "left")["nearest"]["zero_hero_elected"]
    assert fig == {"cycles": 7, "closing": round(2 / 7, 4), "still": round(1 / 7, 4),
                   "elsewhere": round(1 / 7, 4), "fallen": round(1 / 7, 4), "none": round(2 / 7, 4)}
    # Single cycles are not counted; without any zero-Hero cycle there are no shares.
    assert analyse([dict(records[0], reason="single", heroes=[4])], "left")["nearest"]["zero_hero_elected"] == {
        "cycles": 0, "closing": None, "still": None, "elsewhere": None, "fallen": None, "none": None}
