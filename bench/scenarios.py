"""How does the team answer a rolling ball? Seeded trainer-driven scenarios, two whole teams in process.

    apollo3d bench scenarios [--trials 40] [--seed 0] [--kind mixed|pass|loose]
                             [--seconds 4] [--settle-s 1.5]
                             [--profile voting] [--opponent-profile voting]
                             [--tactic KEY=VALUE ...] [--opponent-tactic KEY=VALUE ...]
                             [--variant KEY=VALUE ...] [--jobs N] [--trace FILE.jsonl]

Issue 6's one-Hero figure is measured on 60 s games that take 7 minutes of
wall time each and differ by ±0.03-0.08 between two replays of one seed
(the services run as processes over Zenoh, and their timing is not
replayable). In the traces, most cycles without exactly one Hero follow a
ball rolling past players: a kick or a pass rolls at the Hero from the front
or behind, or past formation players who then walk toward where it stops.
This bench plays those situations alone, replayably, so a change to the
tactics can be judged in minutes on the same seeds.

One trial (seed ``seed + i``), global frame, the tested team on the left
attacking +x:

1. the ball lies still at x in [-9, 9] m, |y| <= 5 m; both teams stand at
   their formation's slots for it (:mod:`services.coordinator.formation`,
   each in its own team frame), jittered by ``JITTER_M`` (0.3 m sd), facing
   the ball;
2. for ``settle_s`` the trainer holds the ball where it lies while everyone
   plays (the team elects its Hero, agrees on roles, walks to its slots);
3. the trainer then rolls it (``kind``; ``mixed`` draws one of the two per
   trial, by the seed's parity):

   * ``pass``: at a field player of the tested team 2-5.5 m from the ball,
     the line passing within 1 m of it, the speed such that the free roll
     ends 1 m short of it to 3 m beyond it (at most the kick's 6 m/s): the
     ball coming at a player from the front or from behind, the receive
     (rolled ``loose`` when no such player stands there);
   * ``loose``: in a uniform direction at 1.5-6 m/s: a clearance, a
     deflection, a kick rolling past players;
4. the next ``seconds`` of play are scored as the game scores them
   (:class:`deploy.evaluation.GameEvaluator`, the same rule and
   breakdown), ending early when the ball leaves the field.

Every agent runs the coordinator's own :class:`~services.coordinator.
tactics.Tactician` (vote, roles, understudy, behaviour) each 0.02 s cycle
on perfect perception (:mod:`bench.inprocess`), and the team messages
travel as in a game: each agent composes its 20 bytes in its turn
(:class:`~services.coordinator.team_channel.TeamChannelAgent`), the
server's say/hear rules (:class:`services.channel_emulator.rules.
ChannelRules`: one teammate message heard per two cycles, delivered the
next cycle) carry them, and the listeners decode them. The world is the
embedded server's (:class:`services.simulator.world.World`: walk limits,
slip, kicks, falls, collisions). So what differs from a game is
perception (perfect here) and the processes' timing (lockstep here).

``--variant`` plays every trial a second time with those tactic parameters
for the tested team (on top of ``--tactic``), on the same seed: the output
then gains ``variant`` (its figures) and ``paired`` (the mean per-trial
difference of the one-Hero fraction, variant minus base, its standard
error and the trials it won, lost and tied). Deterministic for a seed and
arguments.

Output (JSON, last line of stdout): ``hero`` (the tested team's
:meth:`~deploy.evaluation.GameEvaluator.hero_summary` over all scored
cycles), ``by_kind`` (the same per roll kind), ``per_trial`` (the one-Hero
fraction of each trial, in seed order, for pairing runs by hand),
``opponent_hero``, ``trial_sd``, ``messages_heard`` (team messages the
tested team's agents decoded), ``first_touch`` (a change that makes the
figure look better by walking at the ball for show would not get there
sooner: ``ours_first_fraction``, the share of trials in which a player of
the tested team reached the rolled ball, within the rule's ``contact_m``,
before any opponent, ties half; ``median_s``, its median time from the
roll; ``untouched``, trials nobody reached it in) and the arguments.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import statistics
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from bench.inprocess import (
    CYCLE_S, TEAM_NAMES, agent_id, apply_action, ground_truth, in_frame, perfect_view, tactics_params,
)
from deploy.evaluation import GameEvaluator, TracingEvaluator, write_trace_line
from services.channel_emulator.rules import ChannelRules, Listener, Utterance
from services.coordinator.formation import FormationSelector, make_formation
from services.coordinator.tactics import Profile, TacticsParams, Tactician, is_fallen
from services.coordinator.team_channel import TeamChannelAgent
from services.simulator.world import World, WorldParams
from shared.field import SIMSPARK_FIELD, FieldModel
from shared.schemas import Hear, TeamAgreement
from shared.team_message import Role
from shared.turn_taking import TurnSchedule

KINDS = ("pass", "loose")
#: sd of the players' start around their slots (m)
JITTER_M = 0.3
#: ``pass``: the receiver's distance from the ball (m), the line's offset from it (m), where the roll ends
#: relative to it along the line (m)
PASS_DISTANCE_M = (2.0, 5.5)
PASS_OFFSET_M = 1.0
PASS_OVERRUN_M = (-1.0, 3.0)
#: ``loose``: the roll's speed (m/s)
LOOSE_SPEED_MPS = (1.5, 6.0)
#: the kick's top speed (m/s)
MAX_SPEED_MPS = 6.0


@dataclass
class _Agent:
    side: str
    unum: int
    tactician: Tactician
    channel: TeamChannelAgent | None


def _team(side: str, players: int, profile: Profile, params: TacticsParams, field: FieldModel) -> list[_Agent]:
    team_field = field.in_team_frame(side)
    out = []
    for unum in range(1, players + 1):
        me = agent_id(side, unum)
        # One slot per player, as the coordinator service schedules it: a team of 7 speaks every 14 cycles.
        channel = None if profile == Profile.NO_COMM else TeamChannelAgent(team_field, me, TurnSchedule(players))
        out.append(_Agent(side, unum, Tactician(me, team_field, players, profile, params), channel))
    return out


def _place(world: World, side: str, players: int, ball: tuple[float, float], params: TacticsParams,
           field: FieldModel, rng: np.random.Generator) -> None:
    """``side``'s players at their formation slots for the ball, jittered, facing it (global frame)."""
    team_field = field.in_team_frame(side)
    bx, by = in_frame(side, *ball)
    kind = FormationSelector(team_field, params.formation).update((bx, by))
    targets = make_formation(kind, (bx, by), team_field, players, params.formation).targets
    for unum in range(1, players + 1):
        tx, ty = targets[unum - 1]
        if unum != 1:
            tx, ty = tx + rng.normal(0.0, JITTER_M), ty + rng.normal(0.0, JITTER_M)
        gx, gy = in_frame(side, tx, ty)
        gx = min(max(gx, -field.half_length + 0.2), field.half_length - 0.2)
        gy = min(max(gy, -field.half_width + 0.2), field.half_width - 0.2)
        world.add_agent(side, unum)
        world.move_agent(side, unum, gx, gy, math.atan2(ball[1] - gy, ball[0] - gx))


def _roll(world: World, kind: str, rng: np.random.Generator, decay: float) -> tuple[float, float, str]:
    """The trainer's roll of ``kind`` (module docstring): the ball's new velocity (global, m/s) and the kind
    rolled (a ``pass`` without a field player at the right distance is rolled ``loose``)."""
    b = world.ball
    if kind == "pass":
        lo, hi = PASS_DISTANCE_M
        mates = [a for a in world.agents.values()
                 if a.side == "left" and a.unum != 1 and lo <= math.hypot(a.x - b.x, a.y - b.y) <= hi]
        if mates:
            a = mates[int(rng.integers(len(mates)))]
            d = math.hypot(a.x - b.x, a.y - b.y)
            ux, uy = (a.x - b.x) / d, (a.y - b.y) / d
            off = rng.uniform(-PASS_OFFSET_M, PASS_OFFSET_M)
            tx, ty = a.x - uy * off, a.y + ux * off  # a point beside the receiver, across the line
            heading = math.atan2(ty - b.y, tx - b.x)
            roll = math.hypot(tx - b.x, ty - b.y) + rng.uniform(*PASS_OVERRUN_M)
            speed = min(max(roll, 0.5) * decay, MAX_SPEED_MPS)
            return speed * math.cos(heading), speed * math.sin(heading), "pass"
    heading = rng.uniform(-math.pi, math.pi)
    speed = rng.uniform(*LOOSE_SPEED_MPS)
    return speed * math.cos(heading), speed * math.sin(heading), "loose"


def _step_agent(world: World, ag: _Agent, cycle: int, heard: list, utterances: list) -> int | None:
    """One agent's cycle: hear, decide, act, say in its turn. Returns the Hero it believes in."""
    a = world.agents[(ag.side, ag.unum)]
    percept, pose, model = perfect_view(world, a, cycle)
    if ag.channel is not None:
        for hear in heard:
            ag.channel.on_hear(hear)
    reports = ag.channel.latest().values() if ag.channel is not None else ()
    decision = ag.tactician.step(percept, pose, model, reports)
    apply_action(world, a, decision.action)
    if ag.channel is None:
        return decision.hero
    roles = list(decision.proposal) + [Role.UNKNOWN] * (ag.channel.schedule.players - len(decision.proposal))
    vote = decision.vote
    ball = model.ball
    text = ag.channel.compose(cycle, (pose.x, pose.y, pose.theta, pose.confidence), (ball.x, ball.y), True,
                              is_fallen(percept, ag.tactician.params.behaviour), roles,
                              vote.hero if vote is not None else None, vote.weight if vote is not None else 0.0)
    if text is not None:
        utterances.append(Utterance(TEAM_NAMES[ag.side], ag.unum, text, (a.x, a.y)))
        ag.tactician.remember_sent(ag.channel.decode_sent(text), cycle)
    return decision.hero


@dataclass(frozen=True)
class TrialResult:
    """One trial: its roll ``kind``, the tested team's one-Hero fraction over its ``cycles`` scored cycles,
    the team messages its agents decoded (``heard``; 0 in ``no-comm``) and when each side first reached
    the ball (``first_touch_s``)."""

    kind: str
    single_hero_fraction: float | None
    cycles: int
    heard: int
    #: seconds from the roll until a standing player of each side first came within the rule's contact_m of
    #: the ball (None: not within the trial)
    first_touch_s: dict[str, float | None] = dataclasses.field(default_factory=dict)


def run_trial(seed: int, kind: str, seconds: float, settle_s: float, profile: Profile, opponent: Profile,
              params: TacticsParams, opponent_params: TacticsParams, evaluator: GameEvaluator,
              players: int = 11) -> TrialResult:
    """One scenario (module docstring) scored into ``evaluator``; the trial's own one-Hero fraction."""
    rng = np.random.default_rng(seed)
    field = SIMSPARK_FIELD
    world = World(field, WorldParams(), np.random.default_rng(seed + 1_000_003))
    if kind == "mixed":
        kind = KINDS[seed % len(KINDS)]
    ball = (rng.uniform(-9.0, 9.0), rng.uniform(-5.0, 5.0))
    world.set_ball(*ball)
    _place(world, "left", players, ball, params, field, rng)
    _place(world, "right", players, ball, opponent_params, field, rng)
    agents = _team("left", players, profile, params, field) + _team("right", players, opponent, opponent_params,
                                                                      field)
    rules = ChannelRules()
    listeners = [Listener(TEAM_NAMES[ag.side], ag.unum, ag.side) for ag in agents]
    pending: dict[tuple[str, int], list[Hear]] = {}
    settle = int(round(settle_s / CYCLE_S))
    total = settle + int(round(seconds / CYCLE_S))
    before = (evaluator.hero_cycles["left"], evaluator.single_hero_cycles["left"])
    touch: dict[str, float | None] = {"left": None, "right": None}
    for cycle in range(1, total + 1):
        if cycle <= settle:
            world.set_ball(*ball)
        elif cycle == settle + 1:
            vx, vy, kind = _roll(world, kind, rng, params.hero.ball_decay_per_s)
            world.set_ball(world.ball.x, world.ball.y, vx=vx, vy=vy)
        utterances: list[Utterance] = []
        believed: dict[str, dict[str, int]] = {"left": {}, "right": {}}
        for ag in agents:
            heard = pending.pop((TEAM_NAMES[ag.side], ag.unum), [])
            believed[ag.side][str(ag.unum)] = _step_agent(world, ag, cycle, heard, utterances) or 0
        positions = [Listener(ls.team, ls.unum, ls.side, (world.agents[(ls.side, ls.unum)].x,
                                                          world.agents[(ls.side, ls.unum)].y)) for ls in listeners]
        outcome = rules.step(cycle, utterances, positions)
        for d in outcome.deliveries:
            team, unum = d.listener
            side = "left" if team == TEAM_NAMES["left"] else "right"
            pending.setdefault(d.listener, []).append(Hear(agent_id(side, unum), outcome.delivery_cycle, d.team,
                                                           outcome.delivery_cycle * CYCLE_S, d.is_self,
                                                           d.direction_deg, d.message,
                                                           d.speaker if not d.is_self else None))
        world.step(CYCLE_S)
        if cycle > settle:
            b = world.ball
            if abs(b.x) > field.half_length or abs(b.y) > field.half_width:
                break
            for a in world.agents.values():
                if touch.get(a.side) is None and not a.fallen \
                        and math.hypot(a.x - b.x, a.y - b.y) <= evaluator.hero_rule.contact_m:
                    touch[a.side] = round((cycle - settle) * CYCLE_S, 2)
            if isinstance(evaluator, TracingEvaluator):
                # The trace's "elected" and "by_agent": here each agent's own belief, not the observer's.
                for side, team in TEAM_NAMES.items():
                    evaluator.team_sides[team] = side
                    evaluator.on_agreement(TeamAgreement(team, cycle, believed[side]))
            evaluator.on_truth(ground_truth(world, cycle))
    n = evaluator.hero_cycles["left"] - before[0]
    single = evaluator.single_hero_cycles["left"] - before[1]
    heard = sum(ag.channel.decoded for ag in agents if ag.side == "left" and ag.channel is not None)
    return TrialResult(kind, round(single / n, 5) if n else None, n, heard, touch)


def run_scenarios(trials: int, seed: int = 0, kind: str = "mixed", seconds: float = 4.0, settle_s: float = 1.5,
                  profile: Profile | str = Profile.VOTING, opponent: Profile | str = Profile.VOTING,
                  params: TacticsParams | None = None, opponent_params: TacticsParams | None = None,
                  players: int = 11, jobs: int = 1, trace: str | None = None) -> dict[str, Any]:
    """``trials`` scenarios on seeds ``seed .. seed + trials - 1``; the figures of the module docstring.

    ``jobs`` > 1 plays the trials in that many processes; the figures are the same. ``trace``: write
    the scored cycles' Hero trace there (:class:`deploy.evaluation.TracingEvaluator`'s records, each
    with its ``trial``, the seed; ``elected`` / ``by_agent`` are the agents' own beliefs).
    """
    if trials < 1 or not seconds > 0.0 or settle_s < 0.0:
        raise ValueError("trials must be >= 1, seconds > 0 and settle_s >= 0")
    if kind not in (*KINDS, "mixed"):
        raise ValueError(f"kind must be one of {', '.join((*KINDS, 'mixed'))}, not {kind!r}")
    profile, opponent = Profile(profile), Profile(opponent)
    params, opponent_params = params or TacticsParams(), opponent_params or TacticsParams()
    overall = GameEvaluator()
    by_kind = {k: GameEvaluator() for k in KINDS}
    global _TRIAL_PARAMS
    args = [(seed + i, kind, seconds, settle_s, profile, opponent, players, bool(trace)) for i in range(trials)]
    _TRIAL_PARAMS = (params, opponent_params)
    if jobs > 1 and trials > 1:
        with ProcessPoolExecutor(min(jobs, trials), mp_context=multiprocessing.get_context("fork")) as pool:
            done = list(pool.map(_scored_trial, args))
    else:
        done = [_scored_trial(a) for a in args]
    results = []
    for r, counts, _ in done:  # in seed order, whichever process played them
        _merge(overall, counts)
        _merge(by_kind[r.kind], counts)
        results.append(r)
    if trace:
        with open(trace, "w", encoding="utf-8") as f:
            for _, _, records in done:
                for record in records:
                    write_trace_line(f, record)
    fractions = [r.single_hero_fraction for r in results if r.single_hero_fraction is not None]
    return {
        "trials": trials, "seed": seed, "kind": kind, "seconds": seconds, "settle_s": settle_s,
        "profile": str(profile), "opponent_profile": str(opponent),
        "hero": overall.hero_summary("left"),
        "by_kind": {k: {**e.hero_summary("left"), "trials": sum(r.kind == k for r in results)}
                    for k, e in by_kind.items()},
        "opponent_hero": overall.hero_summary("right"),
        "per_trial": [r.single_hero_fraction for r in results],
        "messages_heard": sum(r.heard for r in results),
        "first_touch": _first_touch(results),
        "trial_sd": round(statistics.stdev(fractions), 4) if len(fractions) > 1 else None,
    }


def _first_touch(results: Sequence[TrialResult]) -> dict[str, Any]:
    """Who reached the rolled ball first: the tested team's share of the trials (a tie counts half), the
    median seconds it took when it did, and the trials nobody reached it."""
    ours = [r.first_touch_s.get("left") for r in results]
    theirs = [r.first_touch_s.get("right") for r in results]
    first = 0.0
    for a, b in zip(ours, theirs):
        if a is not None and (b is None or a < b):
            first += 1.0
        elif a is not None and a == b:
            first += 0.5
    reached = [a for a in ours if a is not None]
    return {"ours_first_fraction": round(first / len(results), 4) if results else None,
            "median_s": statistics.median(reached) if reached else None,
            "untouched": sum(a is None and b is None for a, b in zip(ours, theirs))}


_COUNTERS = ("hero_cycles", "single_hero_cycles", "no_hero_cycles", "near_ball_sum", "single_hero_cycles_variant",
             "hero_reasons")


#: the two teams' tactic parameters of the run in progress: the worker processes are forked with them (the
#: parameters hold read-only mappings, which do not pickle)
_TRIAL_PARAMS: tuple[TacticsParams, TacticsParams] = (TacticsParams(), TacticsParams())


def _scored_trial(args: tuple) -> tuple[TrialResult, dict[str, Any], list[dict[str, Any]]]:
    """:func:`run_trial` on its own evaluator: the result, the evaluator's Hero counts (picklable) and,
    when ``args[9]`` (trace) is true, the trial's Hero-trace records, each with its ``trial`` (seed)."""
    seed, kind, seconds, settle_s, profile, opponent, players, trace = args
    params, opponent_params = _TRIAL_PARAMS
    probe = TracingEvaluator(keep=True) if trace else GameEvaluator()
    result = run_trial(seed, kind, seconds, settle_s, profile, opponent, params, opponent_params, probe, players)
    records = [{**r, "trial": seed} for r in probe.records] if trace else []
    return result, {name: getattr(probe, name) for name in _COUNTERS}, records


def _merge(into: GameEvaluator, counts: dict[str, Any]) -> None:
    """Add one trial's Hero ``counts`` (:func:`_scored_trial`) to ``into``: both sides, variants, breakdown."""
    for name in ("hero_cycles", "single_hero_cycles", "no_hero_cycles", "near_ball_sum"):
        for side in ("left", "right"):
            getattr(into, name)[side] += counts[name][side]
    for variant, per_side in counts["single_hero_cycles_variant"].items():
        for side, n in per_side.items():
            into.single_hero_cycles_variant[variant][side] += n
    for side in ("left", "right"):
        into.hero_reasons[side].update(counts["hero_reasons"][side])


def paired(base: Sequence[float | None], variant: Sequence[float | None]) -> dict[str, Any]:
    """Variant minus base, per trial (trials scored in both): mean, standard error, won / lost / tied."""
    diffs = [v - b for b, v in zip(base, variant) if b is not None and v is not None]
    if not diffs:
        return {"trials": 0, "mean_difference": None, "se": None, "won": 0, "lost": 0, "tied": 0}
    se = statistics.stdev(diffs) / math.sqrt(len(diffs)) if len(diffs) > 1 else None
    return {"trials": len(diffs), "mean_difference": round(statistics.fmean(diffs), 5),
            "se": round(se, 5) if se is not None else None,
            "won": sum(d > 1e-9 for d in diffs), "lost": sum(d < -1e-9 for d in diffs),
            "tied": sum(abs(d) <= 1e-9 for d in diffs)}


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="apollo3d bench scenarios", description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kind", default="mixed", choices=(*KINDS, "mixed"))
    p.add_argument("--seconds", type=float, default=4.0, help="scored play after the roll (simulated s)")
    p.add_argument("--settle-s", type=float, default=1.5, help="play with the ball held before the roll (s)")
    p.add_argument("--players", type=int, default=11, help="players per team")
    p.add_argument("--profile", default="voting", choices=[str(x) for x in Profile])
    p.add_argument("--opponent-profile", default="voting", choices=[str(x) for x in Profile])
    p.add_argument("--tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="a tactic parameter of the tested team (TacticsParams), e.g. keep_off_ball_m=3")
    p.add_argument("--opponent-tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="the same for the opponent")
    p.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE",
                   help="replay every trial with this tactic parameter too, and compare (paired by seed)")
    p.add_argument("--jobs", type=int, default=1, help="play the trials in this many processes (same figures)")
    p.add_argument("--trace", metavar="FILE.jsonl", help="write the base run's Hero trace (one record per cycle)")
    p.add_argument("--json", action="store_true", help="(the output is always JSON)")
    args = p.parse_args(list(argv) if argv is not None else None)
    if args.players < 2:
        p.error("--players must be at least 2")
    if args.jobs < 1:
        p.error("--jobs must be at least 1")
    common = dict(trials=args.trials, seed=args.seed, kind=args.kind, seconds=args.seconds, settle_s=args.settle_s,
                  profile=args.profile, opponent=args.opponent_profile,
                  opponent_params=tactics_params(args.opponent_tactic, "--opponent-tactic"), players=args.players,
                  jobs=args.jobs)
    out = run_scenarios(params=tactics_params(args.tactic, "--tactic"), trace=args.trace, **common)
    out["tactic"], out["opponent_tactic"] = list(args.tactic), list(args.opponent_tactic)
    if args.variant:
        var = run_scenarios(params=tactics_params([*args.tactic, *args.variant], "--variant"), **common)
        out["variant"] = {"tactic": list(args.variant), "hero": var["hero"], "by_kind": var["by_kind"],
                          "per_trial": var["per_trial"], "first_touch": var["first_touch"]}
        out["paired"] = paired(out["per_trial"], var["per_trial"])
    print(json.dumps(out))
    return out
