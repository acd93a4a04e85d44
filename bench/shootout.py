"""Does the Hero score? Seeded attacks on a goal, in process: the world, the Hero, a goalie and defenders.

    apollo3d bench shootout [--trials 100] [--seed 0] [--defenders 1] [--seconds 12] [--possession]
                            [--tactic KEY=VALUE ...] [--opponent-tactic KEY=VALUE ...]

Every 60 s game of issue 6 ended 0:0 or 1:0, and a traced one showed why
in part: the voting team had the ball in its attacking third 66 % of the
game and within 4 m of the goal 10 %, but shot once. A game takes 6 min of
wall time and mixes everything; this bench isolates the last metres, so an
attacking change can be measured in a minute, on the same seeds.

One trial (seed ``seed + i``): the embedded server's kinematic world
(:class:`services.simulator.world.World`, with its walk, kick noise, ball
physics, posts, nets and falls) and ``1 + 1 + defenders`` robots deciding
every 0.02 s cycle with the coordinator's own :func:`~services.coordinator.
tactics.decide_action` on perfect perception (the true poses and ball, in
each team's frame; perception and the vote are other benches' business):

* the attacker (left 9) plays ``HERO``, starting 1.5-3.5 m from the ball on
  its own side, within 60 degrees of the line from the goal through the
  ball, facing the ball (a loose ball: whoever is nearer tends to win it);
  with ``--possession`` 0.25-0.5 m behind the ball within 20 degrees of
  that line, facing the goal (it has the ball: what does it make of it?);
* the ball lies still at x in [7, 12] m, |y| <= 4 m (global frame, the left
  team attacks +x, the goal line at x = 15);
* the goalie (right 1) plays ``GOALIE``: its formation slot and the
  tracker's predicted goal-line crossing, as in a game;
* each defender (right 2, 3, ...) plays ``HERO`` for its own team (it goes
  for the ball and kicks it toward the left goal), starting 1-3 m from the
  ball on the goal's side.

A trial ends with a ``goal`` (the ball in the goal, :meth:`FieldModel.in_goal`),
``cleared`` (the ball 6 m back from where it started, or kicked by the
defence out of the 6 m around its start), ``out`` (over a line, not in the
goal), ``own_goal``, or ``timeout`` after ``seconds``. A shot is an
attacker's kick whose free roll reaches the goal line
(:func:`deploy.evaluation.free_roll_shot`), on target inside the mouth.

Output (JSON, last line of stdout): ``goal_rate``, ``goals``, ``trials``,
``outcomes`` (count per end), ``shots``, ``on_target``, ``kicks``,
``median_time_to_goal_s``, ``attacker_falls``, and the arguments.
Deterministic for a seed and arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from collections import Counter
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from bench.inprocess import BALL_COV, CYCLE_S, apply_action, perfect_view, tactics_params
from deploy.evaluation import free_roll_shot
from services.coordinator.formation import FormationKind, make_formation
from services.coordinator.tactics import TacticsParams, decide_action
from services.simulator.world import AgentState, World, WorldParams
from services.tracker.ball import BallModel, TrackerInputError
from services.tracker.prediction import predict_ball
from shared.field import SIMSPARK_FIELD
from shared.team_message import Role

ATTACKER = ("left", 9)
GOALIE = ("right", 1)


@dataclass(frozen=True)
class Trial:
    outcome: str
    time_s: float
    kicks: int
    shots: int
    on_target: int
    attacker_falls: int


def _decide(world: World, a: AgentState, role: Role, cycle: int, params: TacticsParams,
            players: int) -> Any:
    field = SIMSPARK_FIELD.in_team_frame(a.side)
    percept, pose, world_model = perfect_view(world, a, cycle)
    target = None
    prediction = None
    if role == Role.GOALIE:
        ball = world_model.ball
        target = tuple(make_formation(FormationKind.DEFEND, (ball.x, ball.y), field, players,
                                      params.formation).targets[0])
        try:
            prediction = predict_ball(np.array([ball.x, ball.y, ball.vx, ball.vy]),
                                      np.array(BALL_COV).reshape(4, 4), BallModel(), field)
        except TrackerInputError:
            prediction = None
    return decide_action(percept.agent, field, percept, pose, world_model, role, target, prediction, params,
                         players=players)


def run_trial(seed: int, defenders: int, seconds: float, attack: TacticsParams, defence: TacticsParams,
              possession: bool = False) -> Trial:
    """One attack (module docstring); ``attack``/``defence``: the two teams' tactic parameters."""
    rng = np.random.default_rng(seed)
    field = SIMSPARK_FIELD
    world = World(field, WorldParams(), np.random.default_rng(seed + 1_000_003))
    bx, by = rng.uniform(7.0, 12.0), rng.uniform(-4.0, 4.0)
    world.set_ball(bx, by)
    goal_dir = math.atan2(-by, field.half_length - bx)  # from the ball to the goal's centre
    # The attacker on its own side of the ball, facing it.
    spread, (near, far) = (math.radians(20), (0.25, 0.5)) if possession else (math.pi / 3, (1.5, 3.5))
    back = goal_dir + math.pi + rng.uniform(-spread, spread)
    r = rng.uniform(near, far)
    world.add_agent("left", ATTACKER[1])
    ax, ay = bx + r * math.cos(back), by + r * math.sin(back)
    world.move_agent("left", ATTACKER[1], ax, ay, goal_dir if possession else math.atan2(by - ay, bx - ax))
    world.add_agent("right", GOALIE[1])
    world.move_agent("right", GOALIE[1], field.half_length - 0.5, 0.0, math.pi)
    for k in range(defenders):
        unum = 2 + k
        world.add_agent("right", unum)
        ang = goal_dir + rng.uniform(-math.pi / 3, math.pi / 3)
        d = rng.uniform(1.0, 3.0)
        dx, dy = bx + d * math.cos(ang), by + d * math.sin(ang)
        world.move_agent("right", unum, dx, dy, math.atan2(by - dy, bx - dx))
    roles = {ATTACKER: Role.HERO, GOALIE: Role.GOALIE, **{("right", 2 + k): Role.HERO for k in range(defenders)}}
    kicks = shots = on_target = falls = 0
    cycles = int(round(seconds / CYCLE_S))
    outcome = "timeout"
    for cycle in range(1, cycles + 1):
        for key, a in world.agents.items():
            apply_action(world, a, _decide(world, a, roles[key], cycle, attack if a.side == "left" else defence, 11))
        for e in world.step(CYCLE_S):
            if e.kind == "fall" and (e.side, e.unum) == ATTACKER:
                falls += 1
            if e.kind != "kick":
                continue
            if e.side == "left":
                kicks += 1
                b = world.ball
                shot, on = free_roll_shot((b.x, b.y), (b.vx, b.vy), field.half_length, field.goal_half_width)
                shots += shot
                on_target += on
            elif math.hypot(world.ball.x - bx, world.ball.y - by) > 6.0 or world.ball.vx < -1.0:
                outcome = "cleared"  # the defence kicked it away
        b = world.ball
        scored = field.in_goal(b.x, b.y, b.z)
        if scored:
            outcome = "goal" if scored > 0 else "own_goal"
        elif abs(b.x) > field.half_length or abs(b.y) > field.half_width:
            outcome = "out"
        elif b.x < bx - 6.0:
            outcome = "cleared"
        if outcome != "timeout":
            return Trial(outcome, round(cycle * CYCLE_S, 2), kicks, shots, on_target, falls)
    return Trial(outcome, round(seconds, 2), kicks, shots, on_target, falls)


def run_shootout(trials: int, seed: int = 0, defenders: int = 1, seconds: float = 12.0,
                 attack: TacticsParams | None = None, defence: TacticsParams | None = None,
                 possession: bool = False) -> dict[str, Any]:
    """``trials`` attacks on seeds ``seed .. seed + trials - 1``; the figures of the module docstring."""
    if trials < 1 or defenders < 0 or not seconds > 0.0:
        raise ValueError("trials must be >= 1, defenders >= 0 and seconds > 0")
    attack, defence = attack or TacticsParams(), defence or TacticsParams()
    results = [run_trial(seed + i, defenders, seconds, attack, defence, possession) for i in range(trials)]
    goals = [t for t in results if t.outcome == "goal"]
    return {
        "trials": trials,
        "seed": seed,
        "defenders": defenders,
        "seconds": seconds,
        "possession": possession,
        "goals": len(goals),
        "goal_rate": round(len(goals) / trials, 4),
        "outcomes": dict(Counter(t.outcome for t in results).most_common()),
        "kicks": sum(t.kicks for t in results),
        "shots": sum(t.shots for t in results),
        "on_target": sum(t.on_target for t in results),
        "median_time_to_goal_s": statistics.median(t.time_s for t in goals) if goals else None,
        "attacker_falls": sum(t.attacker_falls for t in results),
    }


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(prog="apollo3d bench shootout", description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--defenders", type=int, default=1)
    p.add_argument("--seconds", type=float, default=12.0, help="a trial's time limit (simulated s)")
    p.add_argument("--possession", action="store_true", help="the attacker starts on the ball, facing the goal")
    p.add_argument("--tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="an attacking tactic parameter (TacticsParams), e.g. hero.shoot_range_m=3.5")
    p.add_argument("--opponent-tactic", action="append", default=[], metavar="KEY=VALUE",
                   help="the same for the goalie and the defenders")
    p.add_argument("--json", action="store_true", help="(the output is always JSON)")
    args = p.parse_args(list(argv) if argv is not None else None)
    out = run_shootout(args.trials, args.seed, args.defenders, args.seconds,
                       tactics_params(args.tactic, "--tactic"), tactics_params(args.opponent_tactic, "--opponent-tactic"),
                       args.possession)
    out["tactic"], out["opponent_tactic"] = list(args.tactic), list(args.opponent_tactic)
    print(json.dumps(out))
    return out
