"""The Hero experiment: the ground-truth Hero rule, the schedule and aggregation, and one real (tiny) run."""

from __future__ import annotations

import json
import subprocess

import pytest

from deploy.evaluation import GameEvaluator, HeroRule, acting_heroes, players_near_ball
from deploy.experiment import DEFAULT_PAIRINGS, aggregate, match_record, parse_pairings, schedule
from shared.config import ConfigError
from shared.schemas import AgentTruth, GroundTruth

from conftest import REPO, cli


def truth(agents: list[AgentTruth], ball=(0.0, 0.0), mode: str = "PlayOn", cycle: int = 1) -> GroundTruth:
    return GroundTruth(cycle=cycle, sim_time_s=cycle * 0.02, game_time_s=0.0, play_mode=mode,
                       ball=(ball[0], ball[1], 0.04), ball_velocity=(0.0, 0.0, 0.0), agents=agents)


def player(unum: int, x: float, y: float, vx: float = 0.0, vy: float = 0.0, side: str = "left",
           fallen: bool = False) -> AgentTruth:
    return AgentTruth(team="A" if side == "left" else "B", side=side, unum=unum, x=x, y=y, theta=0.0,
                      fallen=fallen, vx=vx, vy=vy)


# --- who acts as Hero, from the truth ----------------------------------------------------------------
def test_a_player_walking_at_the_ball_acts_as_hero():
    t = truth([player(2, -2.0, 0.0, vx=0.3), player(3, -1.6, 0.8, vx=0.3, vy=-0.3)])
    assert acting_heroes(t, "left") == [2, 3]  # straight at it, and about 18 degrees off (cos 0.95)


def test_the_nearest_player_chasing_a_ball_far_away_acts_as_hero_a_follower_does_not():
    # 5 m out (a kick's roll): only the side's nearest standing player counts, closing on it.
    t = truth([player(2, -5.0, 0.0, vx=0.6), player(3, -5.5, 0.5, vx=0.6), player(4, -4.0, 0.0, fallen=True)])
    assert acting_heroes(t, "left") == [2]
    assert acting_heroes(truth([player(2, -7.0, 0.0, vx=0.6)]), "left") == []  # beyond chase_m


def test_walking_to_where_a_rolling_ball_will_stop_is_going_for_it():
    rolling = GroundTruth(cycle=1, sim_time_s=0.02, game_time_s=0.0, play_mode="PlayOn", ball=(0.0, 0.0, 0.04),
                          ball_velocity=(0.0, 3.15, 0.0), agents=[player(2, 1.5, 1.5, vx=-0.3, vy=0.3)])
    # The ball stops 3 m up (3.15 / 1.05); the player walks at 45 degrees toward there, away from the ball.
    assert acting_heroes(rolling, "left") == [2]
    still = truth([player(2, 1.5, 1.5, vx=-0.3, vy=0.3)])
    assert acting_heroes(still, "left") == []


def test_cutting_off_a_ball_that_rolls_past_is_going_for_it():
    # The ball rolls up the y axis at 2 m/s (rest point 1.9 m up); the player 0.5 m beside its line, 1 m up,
    # steps across to meet it about 1 m up: 63 degrees off the ball and 61 degrees off its rest point.
    rolling = GroundTruth(cycle=1, sim_time_s=0.02, game_time_s=0.0, play_mode="PlayOn", ball=(0.0, 0.0, 0.04),
                          ball_velocity=(0.0, 2.0, 0.0), agents=[player(2, 0.5, 1.0, vx=-0.6)])
    assert acting_heroes(rolling, "left") == [2]
    assert acting_heroes(rolling, "left", HeroRule(intercept_max_s=0.0)) == []  # the control: without it


def test_meeting_points_follow_the_ball_s_decay():
    import numpy as np
    from deploy.evaluation import meeting_points
    xy = np.array([[1.2, 0.0], [0.0, 5.0], [0.0, -3.0]])
    pts = meeting_points(xy, np.array([0.0, 0.0]), np.array([0.0, 2.0]))
    rule = HeroRule()
    for (x, y), (mx, my) in zip(xy, pts):
        assert mx == pytest.approx(0.0)
        t = min(((mx - x) ** 2 + (my - y) ** 2) ** 0.5 / rule.walk_speed_mps, rule.intercept_max_s)
        # a fixed point, up to the iteration's convergence; the ball never passes its rest point
        assert my == pytest.approx(2.0 * -np.expm1(-rule.ball_decay_per_s * t) / rule.ball_decay_per_s, abs=0.1)
        assert 0.0 <= my < 2.0 / rule.ball_decay_per_s
    still = meeting_points(xy, np.array([1.0, 1.0]), np.array([0.0, 0.0]))
    assert np.allclose(still, [[1.0, 1.0]] * 3)
    with pytest.raises(ValueError):
        HeroRule(walk_speed_mps=0.0)
    with pytest.raises(ValueError):
        HeroRule(intercept_step_s=0.0)
    with pytest.raises(ValueError, match="first_to_ball"):
        HeroRule(first_to_ball=1)


def test_meeting_points_do_not_swing_for_a_fast_ball_coming_at_the_player():
    import numpy as np
    from deploy.evaluation import meeting_points, meeting_times
    # A 4 m/s ball rolls at a player 3 m ahead of it: they meet on its way, a little short of the player.
    xy = np.array([[3.0, 0.0]])
    t = meeting_times(xy, np.zeros(2), np.array([4.0, 0.0]))[0]
    (mx, my), = meeting_points(xy, np.zeros(2), np.array([4.0, 0.0]))
    rule = HeroRule()
    assert 0.0 < t < 1.5 and my == pytest.approx(0.0)
    assert mx == pytest.approx(4.0 * -np.expm1(-rule.ball_decay_per_s * t) / rule.ball_decay_per_s)
    assert 3.0 - mx == pytest.approx(rule.walk_speed_mps * t, abs=0.05)  # it walked there in that time


def test_walking_past_away_slowly_or_far_is_not_acting_as_hero():
    t = truth([
        player(2, -2.0, 0.0, vy=0.3),  # across: cos 0
        player(3, -2.0, 0.0, vx=-0.3),  # away
        player(4, -2.0, 0.0, vx=0.1),  # too slow
        player(5, -3.1, 0.0, vx=0.5),  # 3.1 m out: more than the 1 m chase slack behind the nearest (2 m)
        player(6, -1.0, 0.0, vx=0.5, fallen=True),  # sliding while fallen
    ])
    assert acting_heroes(t, "left") == []


def test_the_nearest_chaser_counts_when_a_nearer_teammate_walks_elsewhere():
    # 2 walks across 1 cm nearer the ball; 5 goes for it from 3 m: one Hero, unless the slack is 0.
    chase = [player(2, -2.99, 0.0, vy=0.5), player(5, -3.0, 0.0, vx=0.5), player(7, -3.5, 0.5, vx=0.5)]
    assert acting_heroes(truth(chase), "left") == [5]  # only the nearest chaser beyond 2 m
    assert acting_heroes(truth(chase), "left", HeroRule(chase_slack_m=0.0)) == []
    assert acting_heroes(truth(chase), "left", HeroRule(chase_slack_m=0.5)) == [5]
    # Beyond the slack it is nobody's ball: 2 at 1.5 m stands still, 5 at 3 m closes.
    far = [player(2, -1.5, 0.0), player(5, -3.0, 0.0, vx=0.5)]
    assert acting_heroes(truth(far), "left") == []
    ev = GameEvaluator()
    ev.on_truth(truth(chase, cycle=1))
    ev.on_truth(truth(far, cycle=2))
    got = ev.hero_summary("left")
    assert got["single_hero_fraction"] == pytest.approx(0.5) and got["single_hero_fraction_strict"] == 0.0
    with pytest.raises(ValueError, match="chase_slack_m"):
        HeroRule(chase_slack_m=-1.0)


def rolling_truth(agents: list[AgentTruth], ball=(0.0, 0.0), ball_v=(0.0, 0.0), cycle: int = 1) -> GroundTruth:
    return GroundTruth(cycle=cycle, sim_time_s=cycle * 0.02, game_time_s=0.0, play_mode="PlayOn",
                       ball=(ball[0], ball[1], 0.04), ball_velocity=(ball_v[0], ball_v[1], 0.0), agents=agents)


def test_the_first_to_a_kicked_ball_counts_when_the_nearest_watches_it_go():
    # A kick: the ball leaves the kicker (2, 1 m behind it, standing still) at 4 m/s along +x and stops 3.8 m
    # on. The forward 9, 3.5 m up the path and 2.5 m beyond the slack, walks back to meet it: it is first.
    kick = [player(2, -1.0, 0.0), player(9, 3.5, 0.3, vx=-0.5)]
    t = rolling_truth(kick, ball_v=(4.0, 0.0))
    assert acting_heroes(t, "left") == [9]
    assert acting_heroes(t, "left", HeroRule(first_to_ball=False)) == []  # the control: the rule of sessions 5-7
    # The first to the ball walking elsewhere is nobody; a follower behind it that closes is not the first.
    assert acting_heroes(rolling_truth([player(2, -1.0, 0.0), player(9, 3.5, 0.3, vy=0.5)], ball_v=(4.0, 0.0)),
                         "left") == []
    assert acting_heroes(rolling_truth([player(2, -1.0, 0.0), player(9, 3.5, 0.3), player(7, -3.5, 0.0, vx=0.6)],
                                       ball_v=(4.0, 0.0)), "left") == []
    # A still ball's first is the nearest: a chaser from 3 m beyond the slack is still nobody's Hero.
    assert acting_heroes(rolling_truth([player(2, -1.5, 0.0), player(5, -3.0, 0.0, vx=0.5)]), "left") == []
    # The nearest closing keeps it: one Hero, not two.
    assert acting_heroes(rolling_truth([player(2, -1.0, 0.0, vx=0.6), player(9, 3.5, 0.3, vx=-0.5)],
                                       ball_v=(4.0, 0.0)), "left") == [2]
    ev = GameEvaluator()
    ev.on_truth(t)
    got = ev.hero_summary("left")
    assert got["single_hero_fraction"] == 1.0
    assert got["single_hero_fraction_nearest_chase"] == got["single_hero_fraction_strict"] == 0.0


def test_a_player_on_the_ball_acts_as_hero_whatever_it_does():
    t = truth([player(2, 0.3, 0.0), player(3, 0.0, 0.2, fallen=True), player(4, 0.0, 0.5)], ball=(0.0, 0.0))
    assert acting_heroes(t, "left") == [2]  # a fallen player acts as nothing; 4 is not the nearest
    # The nearest standing player on the ball's doorstep (0.6 m) lines up, whatever it does.
    assert acting_heroes(truth([player(4, 0.0, 0.5), player(5, 0.0, -0.55)]), "left") == [4]


def test_a_player_that_just_kicked_the_ball_away_still_acts_as_hero():
    ev = GameEvaluator()
    ev.on_truth(truth([player(2, -0.2, 0.0)], cycle=1))  # on the ball
    ev.on_truth(truth([player(2, -0.2, 0.0)], ball=(2.0, 0.0), cycle=20))  # kicked 2 m away, standing still
    ev.on_truth(truth([player(2, -0.2, 0.0)], ball=(3.0, 0.0), cycle=60))  # 0.8 s on: the kick motion is over
    got = ev.hero_summary("left")
    assert got["playon_cycles"] == 3 and got["single_hero_fraction"] == pytest.approx(2 / 3, abs=1e-5)
    assert got["breakdown"] == {"single": pytest.approx(2 / 3, abs=1e-5), "none:still": pytest.approx(1 / 3, abs=1e-5)}


def test_a_kicker_held_by_its_kick_yields_to_a_teammate_going_for_the_ball():
    ev = GameEvaluator()
    ev.on_truth(truth([player(2, -0.2, 0.0), player(9, 3.0, 0.0)], cycle=1))  # 2 on the ball
    # 0.2 s on the ball rolls at 4 m/s toward 9, which walks to meet it; 2 stands still in its kick motion.
    kicked = rolling_truth([player(2, -0.2, 0.0), player(9, 3.0, 0.0, vx=-0.4)], ball=(0.8, 0.0), ball_v=(4.0, 0.0),
                           cycle=11)
    ev.on_truth(kicked)
    assert ev.last_heroes["left"] == ([9], "single")
    strict = GameEvaluator(HeroRule(kicker_yields=False))  # the control: the kicker counted too
    strict.on_truth(truth([player(2, -0.2, 0.0), player(9, 3.0, 0.0)], cycle=1))
    strict.on_truth(kicked)
    assert strict.last_heroes["left"][0] == [2, 9]
    # Nobody going for it yet: the kicker is the Hero.
    ev.on_truth(rolling_truth([player(2, -0.2, 0.0), player(9, 3.0, 0.0)], ball=(1.0, 0.0), ball_v=(3.8, 0.0),
                              cycle=12))
    assert ev.last_heroes["left"] == ([2], "single")
    # The rule of sessions 5-7 counts the kicker alone throughout (9 is 2.2 m out, beyond its slack): one Hero too.
    assert ev.hero_summary("left")["single_hero_fraction_nearest_chase"] == 1.0
    with pytest.raises(ValueError, match="kicker_yields"):
        HeroRule(kicker_yields=None)


def test_sides_are_counted_apart_and_near_ball_uses_1_m():
    t = truth([player(2, 0.3, 0.0), player(3, 0.9, 0.0), player(4, 1.2, 0.0),
               player(2, -0.3, 0.0, side="right")])
    assert acting_heroes(t, "left") == [2] and acting_heroes(t, "right") == [2]
    assert players_near_ball(t, "left") == 2 and players_near_ball(t, "right") == 1
    with pytest.raises(ValueError, match="side"):
        acting_heroes(t, "middle")
    with pytest.raises(ValueError, match="min_cos"):
        HeroRule(min_cos=2.0)


def test_the_evaluator_counts_playon_cycles_once():
    ev = GameEvaluator()
    one = [player(2, 0.3, 0.0), player(3, 5.0, 0.0)]
    two = [player(2, 0.3, 0.0), player(3, 0.0, 0.3)]
    ev.on_truth(truth(one, mode="KickOff_Left", cycle=1))  # not PlayOn
    ev.on_truth(truth(one, cycle=2))
    ev.on_truth(truth(one, cycle=2))  # a repeat
    ev.on_truth(truth(two, cycle=3))
    ev.on_truth(truth([player(3, 5.0, 0.0)], cycle=40))  # nobody on the ball (the touch of cycle 3 is 0.74 s old)
    ev.on_truth(truth([player(2, 0.0, 0.0, side="right")], cycle=5))  # none of ours: not our cycle
    got = ev.hero_summary("left")
    assert got["playon_cycles"] == 3
    assert got["single_hero_fraction"] == pytest.approx(1 / 3, abs=1e-5)  # rounded to 5 digits
    assert got["multi_hero_fraction"] == pytest.approx(1 / 3, abs=1e-5)
    assert got["no_hero_fraction"] == pytest.approx(1 / 3, abs=1e-5)
    assert got["mean_players_near_ball"] == pytest.approx((1 + 2 + 0) / 3, abs=1e-4)
    assert ev.hero_summary("right")["playon_cycles"] == 1


# --- schedule and aggregation --------------------------------------------------------------------------
def test_the_schedule_seeds_games_and_swaps_sides_on_odd_indices():
    games = schedule(2, 10, [("voting", "nearest")])
    assert [(g.seed, g.left, g.right) for g in games] == [(10, "voting", "nearest"), (11, "nearest", "voting")]
    assert len(schedule(1, 0, DEFAULT_PAIRINGS)) == 5
    with pytest.raises(ConfigError):
        schedule(0, 0, DEFAULT_PAIRINGS)


def test_pairings_parse_and_refuse_unknown_profiles():
    assert parse_pairings("voting:no-comm, nearest:voting") == (("voting", "no-comm"), ("nearest", "voting"))
    for bad in ("voting", "voting:skeleton", "voting:"):
        with pytest.raises(ConfigError):
            parse_pairings(bad)


def fake_summary(left: str, right: str, score: tuple[int, int], hero_left: dict, hero_right: dict) -> dict:
    return {"sim_seconds": 60.0, "run_dir": "x", "teams": {
        "left": {"profile": left, "goals": score[0], "hero": hero_left},
        "right": {"profile": right, "goals": score[1], "hero": hero_right},
    }}


def hero(single, near, conflicts, agreement):
    return {"single_hero_fraction": single, "mean_players_near_ball": near, "role_conflicts": conflicts,
            "agreement_s": agreement}


def test_aggregation_sums_goals_and_averages_fractions_per_profile():
    games = schedule(1, 0, [("voting", "nearest"), ("voting", "no-comm"), ("voting", "voting")])
    summaries = [
        fake_summary("voting", "nearest", (2, 1), hero(0.9, 1.0, 2, 0.1), hero(0.5, 2.0, 7, 0.4)),
        fake_summary("voting", "no-comm", (1, 0), hero(0.8, 1.2, 0, 0.3), hero(0.4, 2.2, 0, None)),
        fake_summary("voting", "voting", (0, 3), hero(1.0, 0.8, 1, None), hero(0.9, 1.0, 1, 0.2)),
    ]
    matches = [match_record(g, s) for g, s in zip(games, summaries)]
    assert matches[0]["score"] == [2, 1] and matches[0]["left_profile"] == "voting"
    assert matches[1]["right"]["goals_against"] == 1
    got = aggregate(matches)
    assert list(got) == ["voting", "nearest", "no-comm"]
    v = got["voting"]
    assert v["games"] == 3  # the self-play game once
    assert (v["goals_for"], v["goals_against"]) == (2 + 1 + 0 + 3, 1 + 0 + 3 + 0)
    assert v["single_hero_fraction"] == pytest.approx((0.9 + 0.8 + 1.0 + 0.9) / 4)
    assert v["mean_players_near_ball"] == pytest.approx((1.0 + 1.2 + 0.8 + 1.0) / 4)
    assert v["agreement_s"] == pytest.approx((0.1 + 0.3 + 0.2) / 3)  # sides without the figure left out
    assert v["role_conflicts"] == 4
    assert got["no-comm"] == {"single_hero_fraction": 0.4, "mean_players_near_ball": 2.2, "role_conflicts": 0,
                              "agreement_s": None, "goals_for": 0, "goals_against": 1, "games": 1,
                              "single_hero_fraction_strict": None,  # the fake summaries leave them out
                              "single_hero_fraction_nearest_chase": None, "shots": None, "on_target": None,
                              "attacking_third_fraction": None}
    assert got["nearest"]["role_conflicts"] == 7 and got["nearest"]["goals_for"] == 1


# --- one real run ---------------------------------------------------------------------------------------------
@pytest.mark.integration
def test_one_tiny_experiment_runs_end_to_end(tmp_path):
    out = subprocess.run(
        cli("experiment", "hero", "--games", "1", "--seconds", "6", "--fast", "--players", "2", "--json",
            "--pairings", "voting:no-comm", "--run-dir", str(tmp_path / "exp")),
        cwd=REPO, capture_output=True, text=True, timeout=240,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(result) == {"profiles", "matches", "pairings", "code", "complete", "tactics"}  # the two, and more
    assert result["complete"] is True and result["pairings"]["voting vs no-comm"]["games"] == 1
    assert set(result["profiles"]) == {"voting", "no-comm"}
    for figures in result["profiles"].values():
        # the keys, and beside them the figures under the rule's variants
        assert set(figures) == {"single_hero_fraction", "mean_players_near_ball", "role_conflicts", "agreement_s",
                                "goals_for", "goals_against", "games", "single_hero_fraction_strict",
                                "single_hero_fraction_nearest_chase", "shots", "on_target",
                                "attacking_third_fraction"}
        assert isinstance(figures["shots"], int)  # the summary's play block reached the experiment
        assert figures["games"] == 1
    (match,) = result["matches"]
    assert (match["seed"], match["left_profile"], match["right_profile"]) == (0, "voting", "no-comm")
    assert "[1/1] seed 0: voting vs no-comm" in out.stderr
    summary = json.loads((tmp_path / "exp" / "g0-voting-vs-no-comm" / "summary.json").read_text())
    assert summary["sim_seconds"] >= 6.0
    for side in ("left", "right"):
        team = summary["teams"][side]
        assert team["services"]["alive"] == team["services"]["expected"] == 2 * 4 + 2  # the observer too
        assert team["hero"]["role_conflicts"] is not None  # its observer reported
        assert 0.0 <= team["plans_reused_fraction"] <= 1.0  # the coordinators' gauge reached the summary
    assert summary["hero"] == summary["teams"]["left"]["hero"]
    assert set(summary["teams"]["left"]["play"]) == {"kicks", "shots", "on_target", "attacking_third_fraction",
                                                     "mean_ball_advance_m"}
    assert json.loads((tmp_path / "exp" / "experiment.json").read_text()) == result
    # The game's Hero trace: a line per PlayOn cycle and side, scoring again to the summary's figures.
    from bench.hero import rescore
    from deploy.evaluation import read_trace
    trace = tmp_path / "exp" / "g0-voting-vs-no-comm" / "hero-trace.jsonl"
    assert match["hero_trace"] == summary["hero_trace"] == str(trace)
    records = read_trace(trace)
    again = rescore(records)
    for side in ("left", "right"):
        hero = summary["teams"][side]["hero"]
        assert sum(r["side"] == side for r in records) == hero["playon_cycles"] > 0
        # positions kept to the millimetre: the same rule within a cycle or two
        assert abs(again["sides"][side]["hero"]["single_hero_fraction"] - hero["single_hero_fraction"]) \
            <= 2 / hero["playon_cycles"]
    # voting's observer was heard: the trace says whom the team elected
    assert any(r["elected"] is not None for r in records if r["side"] == "left")
    # and what every agent believed: pose and ball batches of all four agents
    from deploy.evaluation import read_trace_estimates
    batches = read_trace_estimates(trace)
    assert {(b["side"], b["unum"], b["what"]) for b in batches} == {
        (side, unum, what) for side in ("left", "right") for unum in (1, 2) for what in ("pose", "ball")}


def test_the_first_to_the_ball_among_players_who_cannot_meet_it_soon_is_the_nearest_to_where_it_goes():
    import numpy as np
    from deploy.evaluation import first_to_meet, meeting_points, meeting_times
    # A 6 m/s ball from the origin along +x; nobody meets it within the 4 s look-ahead: all tie at 4 s.
    xy = np.array([[-14.0, 0.0], [9.0, 6.0], [8.0, 4.0]])  # a goalie far behind, two far to the side
    ball, v = np.zeros(2), np.array([6.0, 0.0])
    t = meeting_times(xy, ball, v)
    assert np.allclose(t, HeroRule().intercept_max_s)
    assert first_to_meet(xy, t, meeting_points(xy, ball, v), np.ones(3, dtype=bool)) == 2  # not the first in order
    assert first_to_meet(xy, t, meeting_points(xy, ball, v), np.array([True, True, False])) == 1


def test_experiments_played_in_parts_merge_into_one_and_overlaps_are_refused(tmp_path):
    from deploy.experiment import main, merge_results
    games = schedule(4, 0, [("voting", "no-comm")])
    scores = [(1, 0), (0, 0), (0, 1), (2, 0)]
    matches = []
    for g, score in zip(games, scores):
        vs = (hero(0.9, 0.5, 1, 0.1), hero(0.8, 0.6, 0, None))
        left_h, right_h = vs if g.left == "voting" else vs[::-1]
        matches.append(match_record(g, fake_summary(g.left, g.right, score, left_h, right_h)))
    first, second = {"matches": matches[:2]}, {"matches": matches[2:]}
    whole = {"profiles": aggregate(matches), "matches": matches}
    merged = merge_results([second, first])
    assert merged["profiles"] == whole["profiles"]
    assert [m["seed"] for m in merged["matches"]] == [0, 1, 2, 3]
    v = merged["profiles"]["voting"]
    # scores are left:right, and voting plays right on odd seeds
    assert (v["goals_for"], v["goals_against"], v["games"]) == (1 + 0 + 0 + 0, 0 + 0 + 1 + 2, 4)
    with pytest.raises(ConfigError, match="seed 0"):
        merge_results([first, first])
    longer = {"matches": [dict(matches[2], sim_seconds=30.0)]}
    with pytest.raises(ConfigError, match="lengths"):
        merge_results([first, longer])
    # from the command line, as files; a file that is no experiment is a clear error
    a, b, bad = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "bad.json"
    a.write_text(json.dumps(first))
    b.write_text(json.dumps(second))
    bad.write_text("[1, 2]")
    assert main(["hero", "--merge", str(a), str(b), "--json"]) == 0
    with pytest.raises(ConfigError, match="not an experiment.json"):
        main(["hero", "--merge", str(a), str(bad)])


# --- the experiment's bookkeeping: comparisons, the code that played, resuming -----------------------------------
def _matches(scores, pairing=("voting", "no-comm"), heroes=((0.9, 0.8),)):
    games = schedule(len(scores), 0, [pairing])
    out = []
    for i, (g, score) in enumerate(zip(games, scores)):
        mine, theirs = heroes[i % len(heroes)]
        vs = (hero(mine, 0.5, 1, 0.1), hero(theirs, 0.6, 0, None))
        left_h, right_h = vs if g.left == pairing[0] else vs[::-1]
        out.append(match_record(g, fake_summary(g.left, g.right, score, left_h, right_h)))
    return out


def test_pairings_compare_two_profiles_game_by_game_from_the_first_profile_s_view():
    from deploy.experiment import compare_pairings
    # left:right scores; voting plays right on odd seeds, so seed 1's 0:2 is a voting win
    matches = _matches([(1, 0), (0, 2), (0, 1), (0, 0)], heroes=((0.9, 0.8), (0.7, 0.75)))
    matches += [match_record(schedule(1, 0, [("voting", "voting")])[0],
                             fake_summary("voting", "voting", (3, 0), hero(1.0, 0, 0, None), hero(0.5, 0, 0, None)))]
    got = compare_pairings(matches)
    assert list(got) == ["voting vs no-comm"]  # self-play compares nothing
    row = got["voting vs no-comm"]
    assert (row["games"], row["wins"], row["draws"], row["losses"]) == (4, 2, 1, 1)
    assert row["goal_difference"] == 1 + 2 - 1 + 0
    assert row["single_hero_better"] == 2  # seeds 0 and 2 (0.9 > 0.8), not 1 and 3 (0.7 < 0.75)
    assert row["single_hero_difference"] == pytest.approx((0.1 - 0.05 + 0.1 - 0.05) / 4)
    # differences 0.1, -0.05, 0.1, -0.05: sample sd 0.0866, over sqrt(4)
    assert row["single_hero_difference_se"] == pytest.approx(0.0866025 / 2, abs=1e-5)
    # a pairing named either way round is the same entry
    assert list(compare_pairings(_matches([(0, 0)], pairing=("no-comm", "voting")))) == ["voting vs no-comm"]


def test_merging_parts_of_different_commits_is_refused_unless_asked_and_unknown_parts_are_counted():
    from deploy.experiment import merge_results
    m = _matches([(1, 0), (0, 0), (0, 1), (2, 0)])
    a = {"matches": m[:2], "code": {"commit": "a" * 40, "dirty": False}}
    b = {"matches": m[2:3], "code": {"commit": "b" * 40, "dirty": True}}
    old = {"matches": m[3:]}  # a file from before ``code`` was recorded
    with pytest.raises(ConfigError, match="different commits"):
        merge_results([a, b])
    mixed = merge_results([a, b], allow_mixed_code=True)
    assert mixed["code"] == {"commit": None, "commits": ["a" * 40, "b" * 40], "dirty": True, "parts": 2,
                             "unknown_parts": 0}
    same = merge_results([a, old])
    # a part without code may have been played by another commit: no single commit is claimed
    assert same["code"]["commit"] is None and same["code"]["commits"] == ["a" * 40]
    assert same["code"]["unknown_parts"] == 1
    assert merge_results([a, dict(a, matches=m[2:])])["code"]["commit"] == "a" * 40
    assert same["complete"] is True and len(same["matches"]) == 3


def test_the_code_version_is_the_checkout_s_commit_and_none_outside_git(tmp_path):
    from deploy.experiment import code_version
    here = code_version()
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:
        assert here["commit"] == head.stdout.strip() and isinstance(here["dirty"], bool)
    assert code_version(tmp_path) == {"commit": None, "dirty": None}


def test_an_interrupted_experiment_keeps_its_games_and_resume_plays_only_the_rest(tmp_path, monkeypatch):
    import asyncio
    import deploy.experiment as experiment
    import deploy.game as game
    played, crashes = [], [2]  # the seed whose game crashes, once

    async def fake_run_game(plan):
        played.append(plan.seed)
        left, right = (t.profile for t in plan.teams)
        if plan.seed in crashes:
            crashes.remove(plan.seed)
            raise RuntimeError("the machine went down")
        return dict(fake_summary(left, right, (plan.seed, 0), hero(0.9, 0.5, 0, None), hero(0.8, 0.5, 0, None)),
                    sim_seconds=plan.seconds)

    monkeypatch.setattr(game, "run_game", fake_run_game)
    monkeypatch.setattr(experiment, "code_version", lambda root=None: {"commit": "c" * 40, "dirty": False})
    run = lambda **kw: asyncio.run(experiment.run_hero_experiment(
        4, 60.0, True, 11, base_seed=0, pairings=[("voting", "no-comm")], out_dir=str(tmp_path), **kw))
    with pytest.raises(RuntimeError, match="went down"):
        run()
    kept = json.loads((tmp_path / "experiment.json").read_text())
    assert kept["complete"] is False and [m["seed"] for m in kept["matches"]] == [0, 1]
    played.clear()
    result = run(resume=True)
    assert played == [2, 3]  # seeds 0 and 1 are not played again
    assert result["complete"] is True and [m["seed"] for m in result["matches"]] == [0, 1, 2, 3]
    assert json.loads((tmp_path / "experiment.json").read_text()) == result
    # another checkout, another length of game, or games this schedule does not hold: refused
    monkeypatch.setattr(experiment, "code_version", lambda root=None: {"commit": "d" * 40, "dirty": False})
    with pytest.raises(ConfigError, match="played by"):
        run(resume=True)
    monkeypatch.setattr(experiment, "code_version", lambda root=None: {"commit": "c" * 40, "dirty": False})
    with pytest.raises(ConfigError, match="30"):
        asyncio.run(experiment.run_hero_experiment(4, 30.0, True, 11, pairings=[("voting", "no-comm")],
                                                   out_dir=str(tmp_path), resume=True))
    with pytest.raises(ConfigError, match="does not schedule"):
        asyncio.run(experiment.run_hero_experiment(2, 60.0, True, 11, pairings=[("voting", "no-comm")],
                                                   out_dir=str(tmp_path), resume=True))
    # without --resume the run starts over
    played.clear()
    run()
    assert played == [0, 1, 2, 3]


def test_shots_are_summed_and_the_attacking_third_averaged_per_profile():
    games = schedule(2, 0, [("voting", "no-comm")])
    summaries = []
    for g, (mine, theirs) in zip(games, [((3, 1, 0.30), (1, 0, 0.10)), ((2, 2, 0.20), (0, 0, 0.25))]):
        s = fake_summary(g.left, g.right, (0, 0), hero(0.9, 0.5, 0, None), hero(0.8, 0.5, 0, None))
        by_profile = {"voting": mine, "no-comm": theirs}
        for side in ("left", "right"):
            shots, on_target, third = by_profile[s["teams"][side]["profile"]]
            s["teams"][side]["play"] = {"shots": shots, "on_target": on_target, "attacking_third_fraction": third}
        summaries.append(s)
    got = aggregate(match_record(g, s) for g, s in zip(games, summaries))
    assert (got["voting"]["shots"], got["voting"]["on_target"]) == (5, 3)
    assert got["voting"]["attacking_third_fraction"] == pytest.approx(0.25)
    assert (got["no-comm"]["shots"], got["no-comm"]["on_target"]) == (1, 0)
    assert got["no-comm"]["attacking_third_fraction"] == pytest.approx(0.175)


def test_the_table_lists_profiles_pairings_and_every_game(tmp_path, capsys):
    from deploy.experiment import main
    part = tmp_path / "part.json"
    part.write_text(json.dumps({"matches": _matches([(1, 0), (0, 2)]), "code": {"commit": "e" * 40, "dirty": False}}))
    assert main(["hero", "--merge", str(part)]) == 0
    out = capsys.readouterr().out
    assert "| voting vs no-comm | 2 | 2 | 0 | 0 | +3 |" in out  # seed 1's 0:2 is voting's (it plays right)
    assert "| 0 | voting | no-comm | 1:0 |" in out and "| 1 | no-comm | voting | 0:2 |" in out
    assert f"code: {'e' * 40}" in out


def test_a_profile_s_tactic_goes_to_every_team_that_plays_it_and_parts_must_agree_on_it(tmp_path, monkeypatch):
    import asyncio
    import deploy.experiment as experiment
    import deploy.game as game
    from deploy.experiment import merge_results, parse_profile_tactics
    tactics = parse_profile_tactics(["voting:formation.forward_lead_m=3.5", "voting:hero.pass_max_m=4"])
    assert tactics == {"voting": {"tactics": {"formation": {"forward_lead_m": 3.5}, "hero": {"pass_max_m": 4}}}}
    for bad, why in (("formation.forward_lead_m=3.5", "<profile>:"), ("skeleton:hero.pass_max_m=1", "<profile>:"),
                     ("voting:hero.pass_max=1", "unknown setting")):
        with pytest.raises(ConfigError, match=why):
            parse_profile_tactics([bad])
    teams_seen = []

    async def fake_run_game(plan):
        teams_seen.append({t.profile: t.coordinator for t in plan.teams})
        left, right = (t.profile for t in plan.teams)
        return dict(fake_summary(left, right, (0, 0), hero(0.9, 0.5, 0, None), hero(0.8, 0.5, 0, None)),
                    sim_seconds=plan.seconds)

    monkeypatch.setattr(game, "run_game", fake_run_game)
    monkeypatch.setattr(experiment, "code_version", lambda root=None: {"commit": "c" * 40, "dirty": False})
    result = asyncio.run(experiment.run_hero_experiment(2, 60.0, True, 11, pairings=[("voting", "no-comm")],
                                                        out_dir=str(tmp_path), tactics=tactics))
    # on both sides (seed 1 swaps them), and only for voting
    assert teams_seen == [{"voting": tactics["voting"], "no-comm": {}}] * 2
    assert result["tactics"] == tactics
    with pytest.raises(ConfigError, match="--tactic"):
        asyncio.run(experiment.run_hero_experiment(2, 60.0, True, 11, pairings=[("voting", "no-comm")],
                                                   out_dir=str(tmp_path), resume=True))
    plain = {"matches": _matches([(0, 0)], pairing=("voting", "nearest"))}
    with pytest.raises(ConfigError, match="different --tactic"):
        merge_results([result, plain])
    assert merge_results([plain])["tactics"] == {}


def test_resuming_from_a_garbled_experiment_json_is_a_clear_error_and_plays_nothing(tmp_path, monkeypatch):
    import asyncio
    import deploy.experiment as experiment
    import deploy.game as game
    played = []

    async def fake_run_game(plan):
        played.append(plan.seed)
        raise AssertionError("nothing may be played")

    monkeypatch.setattr(game, "run_game", fake_run_game)
    for garbled in ("{not json", json.dumps({"matches": "many"}), json.dumps([1, 2])):
        (tmp_path / "experiment.json").write_text(garbled)
        with pytest.raises(ConfigError, match="not an experiment.json"):
            asyncio.run(experiment.run_hero_experiment(2, 60.0, True, 11, pairings=[("voting", "no-comm")],
                                                       out_dir=str(tmp_path), resume=True))
    assert played == []
    with pytest.raises(ConfigError, match="--run-dir"):
        experiment.main(["hero", "--resume", "--games", "1"])
