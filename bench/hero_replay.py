"""Replay the Hero's decision offline from a Hero trace: what did the elected Hero believe, and what would it do?

    apollo3d bench hero_replay TRACE --side left [--cycles 1171-1210] [--unum 7]
                               [--min-run-s 0.6] [--tactic KEY=VALUE ...] [--scan]

A game's Hero trace (``apollo3d game --hero-trace``, every experiment game's
``hero-trace.jsonl``; :class:`deploy.evaluation.TracingEvaluator`) holds, per
PlayOn cycle and side, every player's true position and velocity, and every
agent's own pose and ball estimates. From these this tool rebuilds, for one
agent and cycle, what its coordinator had -- its pose and ball estimates as
published, and the other robots where they truly were (the tracker's own
tracks are not in the trace; the replay gives them to it exact, in the
agent's team frame) -- and calls
:func:`services.coordinator.tactics.decide_action` with ``Role.HERO``. It
then asks the evaluation's rule (:func:`deploy.evaluation.acting_heroes`)
whether the agent would count as an acting Hero had it walked at the
commanded velocity (the body-frame walk turned by the estimated heading into
the global frame) instead of the velocity it had.

Without ``--cycles`` the tool finds the side's runs of cycles without an
acting Hero lasting at least ``--min-run-s`` and replays each for the Hero
the team had elected (or the standing player nearest the ball, without a
vote). ``--tactic`` replays with changed tactic parameters next to the
checkout's defaults, so a proposed fix can be tried on recorded situations
before a game is spent on it; the game itself, with the opponents answering,
is the only test of the fix.

``--scan`` replays instead every cycle in which the side has a Hero to
replay (the elected one; without a vote, the standing player nearest the
ball), no-Hero or not, and scores the cycle as the game's figure does:
whether the side has exactly one acting Hero, that player walking as it
did, as replayed with the defaults and as replayed with ``--tactic``. A fix that wins back
the no-Hero runs but costs elsewhere shows here as ``lost`` cycles.

Printed (JSON, last line of stdout)::

    {"trace", "side", "tactic": {...},
     "runs": [{"cycles": [first, last], "unum", "reason",
               "ball_distance_m": median, "nearest_robot_m": median (other robots, ground plane),
               "acts": share of the run's cycles the agent acts as Hero as it walked (0 in a no-Hero run),
               "acts_replayed": the same at the replayed command, defaults,
               "acts_variant": the same with --tactic (null without),
               "rows": [[cycle, ball_distance_m, [true vx, vy], [replayed vx, vy], [variant vx, vy] | null], ...]}],
     "acts_replayed", "acts_variant": over every replayed cycle}

and with ``--scan``::

    {"trace", "side", "tactic": {...},
     "scan": {"cycles": replayed, "skipped",
              "single_as_played", "single_replayed", "single_variant": shares of the replayed cycles,
              "gained": [cycles single with the variant, not with the defaults], "lost": [the reverse]}}

Velocities are global-frame m/s. A cycle whose agent has no pose or ball
estimate at or up to ``ESTIMATE_SLACK_CYCLES`` before it is skipped (and
counted in ``skipped``).
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import json
import math
from collections import defaultdict
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from deploy.cli import tactic_overrides
from deploy.evaluation import CYCLE_S, HeroRule, acting_heroes, read_trace, read_trace_estimates
from shared.config import ConfigError, load
from shared.field import SIMSPARK_FIELD, FieldModel
from shared.schemas import (
    AgentId, AgentTruth, BallEstimate, GroundTruth, Percept, PlayerEstimate, Pose, WorldModel,
)
from shared.team_message import Role
from services.coordinator.tactics import TacticsParams, decide_action

#: an estimate this many cycles older than the replayed cycle still serves (the estimate batches' spacing)
ESTIMATE_SLACK_CYCLES = 5


@dataclass(frozen=True)
class Situation:
    """What one agent had in one cycle: its estimates (its team frame) and the truth of every robot (global)."""

    agent: AgentId
    cycle: int
    pose: Pose
    ball: BallEstimate
    truth: GroundTruth


class TraceIndex:
    """A Hero trace's records by cycle and side, and its estimates by agent (module docstring)."""

    def __init__(self, records: list[dict[str, Any]], estimates: list[dict[str, Any]]) -> None:
        self.by_cycle: dict[int, dict[str, dict[str, Any]]] = defaultdict(dict)
        for r in records:
            self.by_cycle[int(r["cycle"])][r["side"]] = r
        self.teams: dict[str, str] = {}
        #: (side, unum, what) -> (sorted cycles, values)
        self._est: dict[tuple[str, int, str], tuple[list[int], list[list[float]]]] = {}
        rows: dict[tuple[str, int, str], dict[int, list[float]]] = defaultdict(dict)
        for e in estimates:
            self.teams[e["side"]] = e["team"]
            for c, v in zip(e["cycles"], e["values"]):
                rows[(e["side"], int(e["unum"]), e["what"])][int(c)] = v
        for key, by_c in rows.items():
            cycles = sorted(by_c)
            self._est[key] = (cycles, [by_c[c] for c in cycles])

    def estimate(self, side: str, unum: int, what: str, cycle: int) -> list[float] | None:
        """The agent's latest ``what`` ("pose" or "ball") estimate at or shortly before ``cycle``."""
        cycles, values = self._est.get((side, unum, what), ([], []))
        i = bisect.bisect_right(cycles, cycle) - 1
        if i < 0 or cycle - cycles[i] > ESTIMATE_SLACK_CYCLES:
            return None
        return values[i]

    def truth(self, cycle: int) -> GroundTruth | None:
        sides = self.by_cycle.get(cycle)
        if not sides:
            return None
        any_side = next(iter(sides.values()))
        agents = [AgentTruth(team=side, side=side, unum=int(u), x=x, y=y, theta=0.0, fallen=bool(fallen), vx=vx, vy=vy)
                  for side, r in sides.items() for u, x, y, vx, vy, fallen in r["players"]]
        (bx, by), (bvx, bvy) = any_side["ball"], any_side["ball_v"]
        return GroundTruth(cycle, cycle * CYCLE_S, cycle * CYCLE_S, "PlayOn", (bx, by, 0.0), (bvx, bvy, 0.0), agents)

    def situation(self, side: str, unum: int, cycle: int) -> Situation | None:
        truth = self.truth(cycle)
        pose = self.estimate(side, unum, "pose", cycle)
        ball = self.estimate(side, unum, "ball", cycle)
        if truth is None or pose is None or ball is None:
            return None
        agent = AgentId(self.teams.get(side, side), unum, side)
        return Situation(agent, cycle, Pose(agent, cycle, pose[0], pose[1], pose[2], confidence=pose[3]),
                         BallEstimate(ball[0], ball[1], ball[2], ball[3], seen=bool(ball[4])), truth)


def _to_team(side: str, x: float, y: float) -> tuple[float, float]:
    """A global-frame point or vector in ``side``'s team frame (the right team's is the global one mirrored)."""
    return (x, y) if side == "left" else (-x, -y)


def world_of(s: Situation) -> WorldModel:
    """The agent's world model: its ball estimate, and every other robot exactly where it was (its team frame)."""
    players = []
    for a in s.truth.agents:
        if a.side == s.agent.side and a.unum == s.agent.unum:
            continue
        x, y = _to_team(s.agent.side, a.x, a.y)
        vx, vy = _to_team(s.agent.side, a.vx, a.vy)
        players.append(PlayerEstimate(team=a.team, unum=a.unum, teammate=a.side == s.agent.side, x=x, y=y,
                                      vx=vx, vy=vy, age_s=0.0))
    return WorldModel(s.agent, s.cycle, ball=s.ball, players=players)


def replay_velocity(s: Situation, field: FieldModel, params: TacticsParams) -> tuple[float, float]:
    """The Hero's commanded walk in ``s`` as a global-frame ground velocity (m/s; a kick: zero)."""
    percept = Percept(s.agent, s.cycle, s.cycle * CYCLE_S, s.cycle * CYCLE_S, "PlayOn")
    action = decide_action(s.agent, field.in_team_frame(s.agent.side), percept, s.pose, world_of(s), Role.HERO, None,
                           params=params)
    if action.walk is None or action.kick is not None:
        return (0.0, 0.0)
    vx, vy, _ = action.walk
    c, sn = math.cos(s.pose.theta), math.sin(s.pose.theta)
    return _to_team(s.agent.side, c * vx - sn * vy, sn * vx + c * vy)  # team -> global: the same mirror


def _walking(truth: GroundTruth, side: str, unum: int, velocity: tuple[float, float] | None) -> GroundTruth:
    """``truth`` with ``unum`` of ``side`` walking at the global ``velocity`` (m/s; None: ``truth`` as it is)."""
    if velocity is None:
        return truth
    agents = [dataclasses.replace(a, vx=velocity[0], vy=velocity[1]) if a.side == side and a.unum == unum
              else a for a in truth.agents]
    return dataclasses.replace(truth, agents=agents)


def acts_at(truth: GroundTruth, side: str, unum: int, velocity: tuple[float, float] | None,
            rule: HeroRule = HeroRule()) -> bool:
    """Whether ``unum`` of ``side`` acts as Hero by ``rule`` in ``truth``, walking at ``velocity`` (None: as it did)."""
    return unum in acting_heroes(_walking(truth, side, unum, velocity), side, rule)


def no_hero_runs(index: TraceIndex, side: str, min_cycles: int) -> list[tuple[int, int, str]]:
    """The side's runs of consecutive cycles with no acting Hero (reason ``none:*``), at least ``min_cycles`` long."""
    runs: list[tuple[int, int, str]] = []
    start = prev = None
    reason = ""
    for c in sorted(index.by_cycle):
        r = index.by_cycle[c].get(side)
        none = r is not None and str(r.get("reason", "")).startswith("none")
        if none and start is not None and c == prev + 1:
            prev = c
            continue
        if start is not None and prev - start + 1 >= min_cycles:
            runs.append((start, prev, reason))
        start, prev, reason = (c, c, r["reason"]) if none else (None, None, "")
    if start is not None and prev - start + 1 >= min_cycles:
        runs.append((start, prev, reason))
    return runs


def hero_of(index: TraceIndex, side: str, cycle: int) -> int | None:
    """The Hero the side had elected at ``cycle``; without a vote, its standing field player nearest the ball."""
    r = index.by_cycle[cycle][side]
    if r.get("elected"):
        return int(r["elected"])
    bx, by = r["ball"]
    standing = [(math.hypot(x - bx, y - by), int(u)) for u, x, y, _, _, fallen in r["players"] if not fallen]
    return min(standing)[1] if standing else None


def replay_run(index: TraceIndex, side: str, first: int, last: int, unum: int | None, field: FieldModel,
               params: TacticsParams, variant: TacticsParams | None) -> dict[str, Any]:
    """One run of cycles replayed (module docstring); ``unum`` None: the side's Hero at the first cycle."""
    unum = unum if unum is not None else hero_of(index, side, first)
    rows, acts, acts_rep, acts_var, dist, near = [], [], [], [], [], []
    skipped = 0
    for c in range(first, last + 1):
        s = index.situation(side, unum, c) if unum is not None else None
        if s is None:
            skipped += 1
            continue
        me = next(a for a in s.truth.agents if a.side == side and a.unum == unum)
        ball = s.truth.ball
        dist.append(math.hypot(me.x - ball[0], me.y - ball[1]))
        others = [math.hypot(a.x - me.x, a.y - me.y) for a in s.truth.agents if a is not me]
        near.append(min(others) if others else math.inf)
        v_rep = replay_velocity(s, field, params)
        v_var = replay_velocity(s, field, variant) if variant is not None else None
        acts.append(acts_at(s.truth, side, unum, None))
        acts_rep.append(acts_at(s.truth, side, unum, v_rep))
        if v_var is not None:
            acts_var.append(acts_at(s.truth, side, unum, v_var))
        rows.append([c, round(dist[-1], 3), [round(me.vx, 3), round(me.vy, 3)], [round(v, 3) for v in v_rep],
                     [round(v, 3) for v in v_var] if v_var is not None else None])

    def share(xs: list[bool]) -> float | None:
        return round(sum(xs) / len(xs), 3) if xs else None

    return {"cycles": [first, last], "unum": unum, "reason": index.by_cycle[first][side].get("reason"),
            "ball_distance_m": round(float(np.median(dist)), 3) if dist else None,
            "nearest_robot_m": round(float(np.median(near)), 3) if near else None,
            "acts": share(acts), "acts_replayed": share(acts_rep),
            "acts_variant": share(acts_var) if variant is not None else None,
            "skipped": skipped, "rows": rows, "_n": (len(acts_rep), sum(acts_rep), sum(acts_var))}


def single_at(truth: GroundTruth, side: str, unum: int, velocity: tuple[float, float] | None,
              rule: HeroRule = HeroRule(), recent_touch: frozenset[int] = frozenset()) -> bool:
    """Whether ``side`` has exactly one acting Hero in ``truth``, ``unum`` walking at ``velocity`` (None: as it did).

    ``recent_touch``: as :func:`deploy.evaluation.acting_heroes` (the kickers held by their kick).
    """
    return len(acting_heroes(_walking(truth, side, unum, velocity), side, rule, recent_touch)) == 1


def scan(index: TraceIndex, side: str, field: FieldModel, params: TacticsParams,
         variant: TacticsParams | None, rule: HeroRule = HeroRule()) -> dict[str, Any]:
    """Every cycle of ``side`` with a Hero replayed and scored as the game's one-Hero figure (``--scan``).

    The cycles in order, so the kickers held by their kick are known as the
    game's evaluator knows them (:class:`deploy.evaluation.GameEvaluator`).
    """
    played, replayed, varied, gained, lost = [], [], [], [], []
    skipped = 0
    last_touch: dict[int, int] = {}
    for c in sorted(index.by_cycle):
        if side not in index.by_cycle[c]:
            continue
        truth = index.truth(c)
        for a in truth.agents:
            if a.side == side and not a.fallen and math.hypot(a.x - truth.ball[0], a.y - truth.ball[1]) <= rule.contact_m:
                last_touch[a.unum] = c
        touch = frozenset(u for u, t in last_touch.items() if c - t <= rule.kick_hold_s / CYCLE_S)
        unum = hero_of(index, side, c)
        s = index.situation(side, unum, c) if unum is not None else None
        if s is None:
            skipped += 1
            continue
        played.append(single_at(truth, side, unum, None, rule, touch))
        replayed.append(single_at(truth, side, unum, replay_velocity(s, field, params), rule, touch))
        if variant is not None:
            varied.append(single_at(truth, side, unum, replay_velocity(s, field, variant), rule, touch))
            if varied[-1] != replayed[-1]:
                (gained if varied[-1] else lost).append(c)

    def share(xs: list[bool]) -> float | None:
        return round(sum(xs) / len(xs), 4) if xs else None

    return {"cycles": len(played), "skipped": skipped, "single_as_played": share(played),
            "single_replayed": share(replayed), "single_variant": share(varied) if variant is not None else None,
            "gained": gained, "lost": lost}


def _cycles(text: str) -> tuple[int, int]:
    try:
        a, _, b = text.partition("-")
        first, last = int(a), int(b or a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--cycles wants FIRST-LAST (e.g. 1171-1210), got {text!r}") from None
    if last < first:
        raise argparse.ArgumentTypeError(f"--cycles: {last} is before {first}")
    return first, last


def run(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="apollo3d bench hero_replay", description=__doc__.splitlines()[0])
    p.add_argument("trace", help="a Hero trace with estimates (JSON lines)")
    p.add_argument("--side", choices=["left", "right"], required=True)
    p.add_argument("--cycles", type=_cycles, default=None, metavar="FIRST-LAST",
                   help="replay these cycles (default: every run without a Hero of at least --min-run-s)")
    p.add_argument("--unum", type=int, default=None, help="the agent to replay (default: the elected Hero)")
    p.add_argument("--min-run-s", type=float, default=0.6, help="the shortest no-Hero run replayed (default 0.6 s)")
    p.add_argument("--tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="replay also with this tactic parameter changed (TacticsParams), e.g. hero.pass_by_radius_m=0")
    p.add_argument("--scan", action="store_true",
                   help="replay every cycle with a Hero and score it as one acting Hero (module docstring)")
    p.add_argument("--rows", action="store_true", help="print every cycle's row (default: the runs' figures only)")
    p.add_argument("--json", action="store_true", help="accepted for symmetry with the other benches")
    args = p.parse_args(list(argv) if argv is not None else None)
    if not math.isfinite(args.min_run_s) or args.min_run_s < 0.0:
        raise SystemExit(f"bench hero_replay: --min-run-s must be a number >= 0, got {args.min_run_s}")
    try:
        variant = load(TacticsParams, tactic_overrides(args.tactic)["tactics"]) if args.tactic else None
    except ConfigError as exc:
        raise SystemExit(f"bench hero_replay: {exc}") from None
    try:
        index = TraceIndex(read_trace(args.trace), read_trace_estimates(args.trace))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(f"bench hero_replay {args.trace}: not a readable trace ({exc})") from None
    params = TacticsParams()
    if args.scan:
        print(json.dumps({"trace": args.trace, "side": args.side, "tactic": tactic_overrides(args.tactic),
                          "scan": scan(index, args.side, SIMSPARK_FIELD, params, variant)}))
        return
    if args.cycles is not None:
        spans = [(args.cycles[0], args.cycles[1])]
    else:
        spans = [(a, b) for a, b, _ in no_hero_runs(index, args.side, max(1, round(args.min_run_s / CYCLE_S)))]
    runs, n, n_rep, n_var = [], 0, 0, 0
    for first, last in spans:
        if first not in index.by_cycle or args.side not in index.by_cycle[first]:
            raise SystemExit(f"bench hero_replay: cycle {first} of {args.side} is not in {args.trace}")
        r = replay_run(index, args.side, first, last, args.unum, SIMSPARK_FIELD, params, variant)
        k, a, b = r.pop("_n")
        n, n_rep, n_var = n + k, n_rep + a, n_var + b
        if not args.rows:
            r.pop("rows")
        runs.append(r)
    print(json.dumps({"trace": args.trace, "side": args.side, "tactic": tactic_overrides(args.tactic),
                      "runs": runs, "acts_replayed": round(n_rep / n, 3) if n else None,
                      "acts_variant": round(n_var / n, 3) if n and variant is not None else None}))


if __name__ == "__main__":
    run()
