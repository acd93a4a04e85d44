"""Why a game's cycles do not have exactly one Hero: one seeded game, its non-single cycles broken down.

    apollo3d bench hero [--players 3] [--seconds 20] [--seed 0] [--profile voting]
                        [--opponent-profile no-comm] [--trace FILE.jsonl]
                        [--tactic KEY=VALUE ...] [--opponent-tactic KEY=VALUE ...]
    apollo3d bench hero --rescore FILE.jsonl

``--rescore`` plays no game: it scores a trace written by ``--trace`` again
with the rule of this checkout (:class:`deploy.evaluation.HeroRule`), so a
changed rule can be compared on the same recorded games; the output has the
same shape, with ``profile`` and ``goals`` None (the trace does not hold
them). The trace keeps positions to the millimetre, so the same rule gives
the game's figures to within a cycle or so.

One :func:`~deploy.game.run_game` (fast mode, embedded server, Zenoh) that
writes its Hero trace (``GamePlan.hero_trace``,
:class:`deploy.evaluation.TracingEvaluator`): per PlayOn cycle and side what
:func:`deploy.evaluation.hero_cycle_reason` needs, the ball and every
player's true position, velocity and fallen flag; the bench reads it back.
Printed (JSON, last line of stdout), per side:

``hero``
    the summary's Hero block (``single_hero_fraction``, ``breakdown`` by
    reason, ``mean_players_near_ball``, ...).
``runs``
    the non-single cycles grouped into runs of consecutive cycles with the
    same reason: per reason the number of runs and their median and longest
    length (s) -- a few long runs (a chase after every kick) and many short
    flickers (a vote flipping) call for different fixes.
``nearest``
    for the zero-Hero cycles, the median distance (m), speed (m/s) and
    cosine between velocity and the direction to the ball of the standing
    player nearest the ball; for the multi-Hero cycles the median distance
    of the second Hero. ``zero_hero_elected``: in the zero-Hero cycles,
    what the Hero the team had elected (the trace's ``elected``) did, as
    shares of those ``cycles``: ``closing`` (standing and walking at the
    ball as rule 3 tests it, :func:`deploy.evaluation.closing_on_ball`, yet
    uncounted: farther than ``approach_m`` and neither the nearest nor the
    first to the ball -- for instance a defender going for a ball that has
    just rolled past a teammate, who would have to walk round it), ``still``,
    ``elsewhere`` (walking, not at the ball), ``fallen``, ``none`` (no vote,
    or no Hero elected). The first is the rule's blind spot, the others the
    behaviour's.
``first_to_ball``
    ``fraction``: the share of the side's PlayOn cycles in which the field
    player that can first be where the ball is (standing, not the goalie,
    earliest meeting at the rule's ``walk_speed_mps`` with the ball's decay,
    :func:`deploy.evaluation.first_to_meet`) acts as Hero; ``rolling_fraction``
    the same over the cycles with the ball rolling faster than
    ``ROLLING_MPS`` (0.2 m/s), where that player and the nearest one differ
    most; ``cycles`` and ``rolling_cycles`` their counts. A yardstick
    beside the rule: it says whether the team sends the player that gets
    there first, whether or not another one goes too (the rule's 4a counts
    that player, the goalie included, only when the nearest one is not
    going for the ball).

And for the game (``play``, from the same records): ``contested_fraction``,
the share of PlayOn cycles with a standing player of each side within
``CONTEST_M`` (0.5 m) of the ball -- two Heroes pushing the ball between
them, the scrum the Hero's escape kick breaks up -- ``longest_contest_s``,
and ``kicks_per_min``, rises of the ball's speed by more than
``KICK_RISE_MPS`` (1 m/s) from one cycle to the next per minute of PlayOn.
``kicks.<side>``: the kicks of each side (the kicker: the standing player
nearest the ball the cycle before) -- ``kicks``, ``kept_fraction`` (the
next standing player within ``TOUCH_M`` (0.35 m) of the ball, from
``KEPT_AFTER_S`` (0.3 s) to ``KEPT_WITHIN_S`` (8 s) after the kick, is of
the kicker's side; a kick nobody touches that soon counts as not kept),
and the same for the soft kicks (the ball slower than ``SOFT_KICK_MPS``, 5
m/s, after it: passes, the full kick being 6 m/s +- 8 %), ``soft_kicks``
and ``soft_kept_fraction``. Per side, ``play`` is the game summary's
(:meth:`deploy.evaluation.GameEvaluator.play_summary`): kicks, shots, shots
on target and the ball's territory.

``--trace`` also writes the per-cycle records (JSON lines) for a closer look;
each carries ``elected``, the Hero most of the side's agents elect in that
cycle by the team's observer (None without a vote or an observer: no-comm,
nearest), so a no-Hero cycle shows whether the team had chosen someone who
was not yet going for the ball, and ``by_agent``, the Hero each agent
elects by the same observer (unum -> Hero, 0: none), to find the agent that
disagrees with the others.
Deterministic for a seed up to the scheduling of the agents' processes
(fast mode waits for every answer, so the game replays).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import tempfile
from collections import defaultdict
from typing import Any, Iterable, Sequence

import numpy as np

import deploy.game as game
from deploy.cli import tactic_overrides
from deploy.evaluation import (
    KICK_RISE_MPS, HeroRule, TracingEvaluator, closing_on_ball, first_to_meet, kicker_side, meeting_times,
    read_trace,
)
from shared import ball_roll
from shared.schemas import AgentTruth, GroundTruth
from services.coordinator.hero_vote import GOALIE_UNUM

CYCLE_S = 0.02
#: a standing player of each side this near the ball (m): the ball is contested
CONTEST_M = 0.5
#: a ball faster than this (m/s) is rolling, for first_to_ball's rolling_fraction
ROLLING_MPS = 0.2
#: kicks.<side>: the next touch (a standing player this near the ball, m) in this window after a kick (s)
TOUCH_M = 0.35
KEPT_AFTER_S = 0.3
KEPT_WITHIN_S = 8.0
#: a kick leaving the ball slower than this (m/s) is a soft one (a pass)
SOFT_KICK_MPS = 5.0


def _nearest_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians of the nearest standing player's distance, speed and cosine (zero-Hero records)."""
    d, v, c = [], [], []
    for r in records:
        bx, by = r["ball"]
        standing = [p for p in r["players"] if not p[5]]
        if not standing:
            continue
        p = min(standing, key=lambda p: math.hypot(bx - p[1], by - p[2]))
        dist = math.hypot(bx - p[1], by - p[2])
        speed = math.hypot(p[3], p[4])
        d.append(dist)
        v.append(speed)
        c.append(((bx - p[1]) * p[3] + (by - p[2]) * p[4]) / (dist * speed) if dist * speed > 1e-9 else 0.0)
    med = lambda xs: round(float(np.median(xs)), 3) if xs else None  # noqa: E731
    return {"distance_m": med(d), "speed_mps": med(v), "cos_to_ball": med(c), "cycles": len(d)}


def _elected_stats(records: list[dict[str, Any]], side: str, rule: HeroRule = HeroRule()) -> dict[str, Any]:
    """What the elected Hero did in the zero-Hero records (module docstring, ``nearest.zero_hero_elected``)."""
    counts = {"closing": 0, "still": 0, "elsewhere": 0, "fallen": 0, "none": 0}
    for r in records:
        p = next((p for p in r["players"] if p[0] == r.get("elected")), None)
        if p is None:
            counts["none"] += 1
        elif p[5]:
            counts["fallen"] += 1
        elif math.hypot(p[3], p[4]) <= rule.min_speed_mps:
            counts["still"] += 1
        else:
            xy, v = np.array([p[1:3]], dtype=float), np.array([p[3:5]], dtype=float)
            ball, ball_v = np.array(r["ball"], dtype=float), np.array(r["ball_v"], dtype=float)
            counts["closing" if closing_on_ball(xy, v, ball, ball_v, side, rule)[0] else "elsewhere"] += 1
    n = len(records)
    return {"cycles": n, **{k: round(c / n, 4) if n else None for k, c in counts.items()}}


def _runs(records: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Runs of consecutive cycles with the same non-single reason: count, median and longest length (s)."""
    lengths: dict[str, list[int]] = defaultdict(list)
    prev_cycle, prev_reason, n = None, None, 0
    for r in records + [{"cycle": None, "reason": None}]:
        if r["reason"] == prev_reason and prev_cycle is not None and r["cycle"] == prev_cycle + 1:
            n += 1
        else:
            if prev_reason not in (None, "single"):
                lengths[prev_reason].append(n)
            n = 1
        prev_cycle, prev_reason = r["cycle"], r["reason"]
    return {
        k: {"runs": len(v), "median_s": round(float(np.median(v)) * CYCLE_S, 3), "max_s": round(max(v) * CYCLE_S, 3)}
        for k, v in sorted(lengths.items())
    }


def _first_to_ball(records: list[dict[str, Any]], rule: HeroRule = HeroRule()) -> dict[str, Any]:
    """The ``first_to_ball`` figures of one side's records (module docstring)."""
    hits = cycles = rolling_hits = rolling = 0
    for r in records:
        field_players = [p for p in r["players"] if not p[5] and p[0] != GOALIE_UNUM]
        if not field_players:
            continue
        xy = np.array([[p[1], p[2]] for p in field_players])
        ball, v = np.array(r["ball"], dtype=float), np.array(r["ball_v"], dtype=float)
        t = meeting_times(xy, ball, v, rule)
        met = ball_roll.rolled(ball, v, t, rule.ball_decay_per_s)
        first = field_players[first_to_meet(xy, t, met, np.ones(len(xy), dtype=bool))][0]
        hit = int(first in r["heroes"])
        cycles += 1
        hits += hit
        if math.hypot(*v) > ROLLING_MPS:
            rolling += 1
            rolling_hits += hit
    return {
        "fraction": round(hits / cycles, 4) if cycles else None,
        "rolling_fraction": round(rolling_hits / rolling, 4) if rolling else None,
        "cycles": cycles, "rolling_cycles": rolling,
    }


def analyse(records: list[dict[str, Any]], side: str, rule: HeroRule = HeroRule()) -> dict[str, Any]:
    """The ``runs`` and ``nearest`` figures of ``side`` (module docstring)."""
    mine = [r for r in records if r["side"] == side]
    zero = [r for r in mine if r["reason"].startswith("none")]
    second = []
    for r in mine:
        if len(r["heroes"]) >= 2:
            bx, by = r["ball"]
            d = sorted(math.hypot(bx - p[1], by - p[2]) for p in r["players"] if p[0] in r["heroes"])
            second.append(d[1])
    return {
        "runs": _runs(mine),
        "nearest": {
            "zero_hero": _nearest_stats(zero),
            "zero_hero_elected": _elected_stats(zero, side, rule),
            "multi_hero_second_distance_m": round(float(np.median(second)), 3) if second else None,
        },
        "first_to_ball": _first_to_ball(mine, rule),
    }


def play_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    """``contested_fraction``, ``longest_contest_s`` and ``kicks_per_min`` of the game (module docstring).

    Only cycles with a record of both sides count; a gap in the cycles ends
    a contest and is not a kick.
    """
    by_side: dict[str, dict[int, dict[str, Any]]] = defaultdict(dict)
    for r in records:
        by_side[r["side"]][r["cycle"]] = r
    cycles = sorted(set(by_side["left"]) & set(by_side["right"]))
    if not cycles:
        return {"contested_fraction": None, "longest_contest_s": None, "kicks_per_min": None, "cycles": 0,
                "kicks": {}}

    def nearest(r: dict[str, Any]) -> float:
        bx, by = r["ball"]
        return min((math.hypot(bx - p[1], by - p[2]) for p in r["players"] if not p[5]), default=math.inf)

    contested = run_len = longest = kicks = 0
    prev_cycle, prev_speed = None, None
    kick_events: list[tuple[int, str, float]] = []  # (cycle, kicker's side, ball speed after)
    for c in cycles:
        left, right = by_side["left"][c], by_side["right"][c]
        consecutive = prev_cycle is not None and c == prev_cycle + 1
        if nearest(left) < CONTEST_M and nearest(right) < CONTEST_M:
            contested += 1
            run_len = run_len + 1 if consecutive else 1
            longest = max(longest, run_len)
        else:
            run_len = 0
        speed = math.hypot(*left["ball_v"])
        if consecutive and speed - prev_speed > KICK_RISE_MPS:
            kicks += 1
            before = by_side["left"][prev_cycle], by_side["right"][prev_cycle]
            kick_events.append((c, kicker_side(nearest(before[0]), nearest(before[1]), left["ball_v"][0]), speed))
        prev_cycle, prev_speed = c, speed
    minutes = len(cycles) * CYCLE_S / 60.0
    return {
        "contested_fraction": round(contested / len(cycles), 4),
        "longest_contest_s": round(longest * CYCLE_S, 3),
        "kicks_per_min": round(kicks / minutes, 2),
        "cycles": len(cycles),
        "kicks": _kick_outcomes(kick_events, cycles, by_side, nearest),
    }


def _kick_outcomes(kick_events, cycles, by_side, nearest) -> dict[str, dict[str, Any]]:
    """``kicks.<side>`` of :func:`play_stats` (module docstring)."""
    kept: dict[str, list[bool]] = {"left": [], "right": []}
    soft: dict[str, list[bool]] = {"left": [], "right": []}
    index = {c: i for i, c in enumerate(cycles)}
    for c, side, speed in kick_events:
        toucher = None
        for c2 in cycles[index[c]:]:
            if c2 - c > KEPT_WITHIN_S / CYCLE_S:
                break
            if c2 - c < KEPT_AFTER_S / CYCLE_S:
                continue
            d = {s: nearest(by_side[s][c2]) for s in ("left", "right")}
            first = min(d, key=d.get)
            if d[first] <= TOUCH_M:
                toucher = first
                break
        kept[side].append(toucher == side)
        if speed < SOFT_KICK_MPS:
            soft[side].append(toucher == side)

    def share(xs: list[bool]) -> float | None:
        return round(sum(xs) / len(xs), 3) if xs else None

    return {s: {"kicks": len(kept[s]), "kept_fraction": share(kept[s]), "soft_kicks": len(soft[s]),
                "soft_kept_fraction": share(soft[s])} for s in ("left", "right")}


def rescore(records: Iterable[dict[str, Any]], rule: HeroRule = HeroRule()) -> dict[str, Any]:
    """The bench's figures for a recorded trace, scored again with ``rule`` (module docstring)."""
    by_cycle: dict[int, dict[str, dict[str, Any]]] = defaultdict(dict)
    for r in records:
        by_cycle[int(r["cycle"])][r["side"]] = r
    evaluator = TracingEvaluator(rule)
    for cycle in sorted(by_cycle):
        sides = by_cycle[cycle]
        any_side = next(iter(sides.values()))
        agents = [AgentTruth(team=side, side=side, unum=int(u), x=x, y=y, theta=0.0, fallen=bool(fallen), vx=vx, vy=vy)
                  for side, r in sides.items() for u, x, y, vx, vy, fallen in r["players"]]
        (bx, by), (bvx, bvy) = any_side["ball"], any_side["ball_v"]
        for side, r in sides.items():  # the observer's view as recorded
            evaluator.elected[side] = r.get("elected")
            evaluator.by_agent[side] = r.get("by_agent", {})
        evaluator.on_truth(GroundTruth(cycle, cycle * CYCLE_S, cycle * CYCLE_S, "PlayOn", (bx, by, 0.0),
                                       (bvx, bvy, 0.0), agents))
    out: dict[str, Any] = {"play": play_stats(evaluator.records), "sides": {}}
    for side in sorted({r["side"] for r in evaluator.records}):
        out["sides"][side] = {"profile": None, "goals": None, "hero": evaluator.hero_summary(side),
                              "play": evaluator.play_summary(side),
                              **analyse(evaluator.records, side, rule)}
    return out


def run(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="apollo3d bench hero", description=__doc__.splitlines()[0])
    p.add_argument("--players", type=int, default=3)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", default="voting", choices=["voting", "nearest", "no-comm", "skeleton"])
    p.add_argument("--opponent-profile", default="no-comm", choices=["voting", "nearest", "no-comm", "skeleton"])
    p.add_argument("--tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="a tactic parameter of the left team (TacticsParams), e.g. formation.forward_lead_m=3.5")
    p.add_argument("--opponent-tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="the same for the right team")
    p.add_argument("--trace", default="", help="write the per-cycle records here (JSON lines)")
    p.add_argument("--json", action="store_true", help="accepted for symmetry with the other benches")
    p.add_argument("--rescore", default="", metavar="TRACE",
                   help="play no game: score this --trace file again with the current rule")
    args = p.parse_args(list(argv) if argv is not None else None)
    if args.rescore:
        try:
            result = rescore(read_trace(args.rescore))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"bench hero --rescore {args.rescore}: not a readable trace ({exc})") from None
        print(json.dumps({"rescored": args.rescore, **result}))
        return

    n = args.players
    run_dir = tempfile.mkdtemp(prefix="bench-hero-")
    plan = game.GamePlan(
        seconds=args.seconds, fast=True, seed=args.seed,
        teams=[game.TeamPlan("Apollo3D", "left", n, args.profile, tactic_overrides(args.tactic)),
               game.TeamPlan("Opponent", "right", n, args.opponent_profile,
                             tactic_overrides(args.opponent_tactic, "--opponent-tactic"))],
        run_dir=run_dir,
        # The game writes the trace as it plays (deploy.evaluation.TracingEvaluator); the bench reads it back.
        hero_trace=os.path.abspath(args.trace) if args.trace else "hero-trace.jsonl",
    )
    summary = asyncio.run(game.run_game(plan))
    records = read_trace(summary["hero_trace"])
    out = {"players": n, "seconds": args.seconds, "seed": args.seed, "play": play_stats(records),
           "sides": {}}
    for side in ("left", "right"):
        team = summary["teams"][side]
        out["sides"][side] = {"profile": team["profile"], "goals": team["goals"], "hero": team["hero"],
                              "play": team.get("play"), "tactics": team.get("tactics"),
                              **analyse(records, side)}
    print(json.dumps(out))


if __name__ == "__main__":
    run()
