"""``apollo3d chaos``: a game during which services (and once the router) are killed, next to one without.

Two games with the same seed and plan: first the baseline, then the chaos
game, during which :func:`kill_schedule` SIGKILLs a seeded sequence of the
agents' processes (``random.Random(seed)``: the same seed kills the same
processes at the same game times) and the router once. A kill waits until
the previous victim is back (at most ``settle_timeout_s`` wall seconds), so
each recovery is timed alone. The supervisor restarts every victim; the
:class:`~deploy.faults.LivenessWatch` times each recovery from the kill to
the process being back (tokens declared, and every per-agent service it
hosts producing again), in game seconds (cycles x 0.02 s).

Output (``--json``: one line)::

    {"kills", "restarts", "recovery_s": {"median", "max"}, "router_restarts",
     "with_chaos": {"localization": {...}, "hero": {...}},
     "without_chaos": {"localization": {...}, "hero": {...}},
     "events": [...], "router_gaps": [...], "unrecovered", "stale_estimate_cycles",
     "games": {...}}

Victims: in the process-per-agent layout an agent's process (all four of
its services die together and the agent re-localizes from vision); in the
process-per-service layout any one per-agent service (the others keep
running: a restarted localizer starts from the last pose the coordinator
kept).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import statistics
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from deploy.faults import ROUTER, agent_service
from deploy.game import GameContext, GamePlan, TeamPlan, run_game

CYCLE_S = 0.02


@dataclass(frozen=True)
class Kill:
    """One scheduled SIGKILL: ``at_s`` game seconds after the first cycle, of process ``name``."""

    at_s: float
    name: str


def kill_schedule(
    seconds: float,
    victims: list[str],
    rng: random.Random,
    kills: int | None = None,
    router: bool = True,
    first_s: float = 3.0,
    last_margin_s: float = 4.0,
) -> list[Kill]:
    """A seeded schedule: ``kills`` processes drawn from ``victims`` and the router once.

    Kill times are spread evenly over ``[first_s, seconds - last_margin_s]``
    (game seconds), each jittered by up to a quarter of the spacing, so the
    last victim has time to come back before the game ends; the router takes
    one of the slots at random. ``kills`` defaults to one per 5 game seconds
    (at least 2).
    """
    if not victims:
        raise ValueError("no process to kill")
    window = seconds - last_margin_s - first_s
    if window <= 0:
        raise ValueError(
            f"a {seconds} s game leaves no time for kills: it needs more than {first_s + last_margin_s} s"
        )
    n = max(2, int(seconds / 5.0)) if kills is None else kills
    if n < 1:
        raise ValueError(f"kills must be at least 1, not {n}")
    names = [rng.choice(sorted(victims)) for _ in range(n)]
    if router:
        names[rng.randrange(n)] = ROUTER
    spacing = window / n
    times = [first_s + spacing * (i + 0.5) + rng.uniform(-spacing / 4, spacing / 4) for i in range(n)]
    return [Kill(round(t, 3), name) for t, name in zip(times, names)]


def victims_of(ctx: GameContext) -> list[str]:
    """The supervised processes that host per-agent services (never the server, the channel, the observer)."""
    return sorted(
        name
        for name, child in ctx.supervisor.children.items()
        if child.spec.alive_keys and all(agent_service(k) is not None for k in child.spec.alive_keys)
    )


@dataclass
class ChaosRun:
    """What the chaos hook did: the kills sent (game seconds since the first cycle)."""

    schedule: list[Kill] = field(default_factory=list)
    sent: list[dict[str, Any]] = field(default_factory=list)
    context: GameContext | None = None
    #: cycles the coordinators acted on a pose marked stale, from their last status (a restarted
    #: coordinator starts again from 0, so this is a lower bound)
    stale_estimate_cycles: int = 0


def _game_seconds(ctx: GameContext, start_cycle: int) -> float:
    clock = ctx.monitor.clock
    return (clock.cycle - start_cycle) * CYCLE_S if clock is not None else 0.0


def chaos_hook(run: ChaosRun, seed: int, kills: int | None, settle_timeout_s: float = 20.0):
    """The :data:`~deploy.game.GameHook` that carries out a seeded kill schedule."""

    async def hook(ctx: GameContext) -> None:
        run.context = ctx
        try:
            while ctx.monitor.clock is None:
                await asyncio.sleep(0.05)
            start = ctx.monitor.clock.cycle
            run.schedule = kill_schedule(ctx.plan.seconds, victims_of(ctx), random.Random(seed), kills)
            for kill in run.schedule:
                while _game_seconds(ctx, start) < kill.at_s:
                    await asyncio.sleep(0.02)
                # One outage at a time, so each recovery is timed alone.
                deadline = time.monotonic() + settle_timeout_s
                while (ctx.watch.in_gap or any(ctx.watch.is_down(n) for n in ctx.supervisor.children)) and (
                    time.monotonic() < deadline
                ):
                    await asyncio.sleep(0.05)
                ctx.watch.kill(kill.name)
                run.sent.append({"at_s": round(_game_seconds(ctx, start), 3), "name": kill.name})
            await asyncio.Event().wait()  # until the game ends
        finally:
            run.stale_estimate_cycles = sum(
                int(st.counters.get("stale_estimate_cycles", 0))
                for st in ctx.monitor.status.values()
                if st.service == "coordinator"
            )

    return hook


def _figures(summary: dict[str, Any]) -> dict[str, Any]:
    return {"localization": summary.get("localization", {}), "hero": summary.get("hero", {})}


def chaos_report(baseline: dict[str, Any], chaos: dict[str, Any], run: ChaosRun) -> dict[str, Any]:
    """The fixed-shape report (module doc) from the two games' summaries and the kills sent."""
    faults = chaos.get("faults", {})
    outages = [o for o in faults.get("outages", []) if o["cause"] == "chaos"]
    recovered = [o["recovery_s"] for o in outages if o["recovery_s"] is not None]
    events = [dict(sent) for sent in run.sent]
    # The outages of the kills, in order (a router kill is a gap, not an outage).
    by_name: dict[str, list[dict[str, Any]]] = {}
    for o in outages:
        by_name.setdefault(o["name"], []).append(o)
    for event in events:
        if event["name"] != ROUTER and by_name.get(event["name"]):
            o = by_name[event["name"]].pop(0)
            event.update(recovery_s=o["recovery_s"], recovery_wall_s=o["recovery_wall_s"])
    return {
        "kills": len(run.sent),
        "restarts": faults.get("restarts", 0),
        "recovery_s": {
            "median": round(statistics.median(recovered), 3) if recovered else None,
            "max": round(max(recovered), 3) if recovered else None,
        },
        "router_restarts": faults.get("router_restarts", 0),
        "with_chaos": _figures(chaos),
        "without_chaos": _figures(baseline),
        "events": events,
        "router_gaps": faults.get("router_gaps", []),
        "unrecovered": faults.get("unrecovered", 0),
        "stale_estimate_cycles": run.stale_estimate_cycles,
        "games": {
            name: {
                "run_dir": s.get("run_dir"),
                "sim_seconds": s.get("sim_seconds"),
                "wall_seconds": s.get("wall_seconds"),
                "players_connected": s.get("teams", {}).get("left", {}).get("players_connected"),
                "decision_timeouts": s.get("teams", {}).get("left", {}).get("decision_timeouts"),
            }
            for name, s in (("without_chaos", baseline), ("with_chaos", chaos))
        },
    }


async def run_chaos(plan: GamePlan, kills: int | None = None) -> dict[str, Any]:
    """The baseline game, then the chaos game (same plan and seed); the report."""
    root = Path(plan.run_dir or f"runs/{time.strftime('%Y%m%d-%H%M%S')}-chaos-seed{plan.seed}")
    baseline = await run_game(replace(plan, run_dir=str(root / "without_chaos")))
    run = ChaosRun()
    chaos = await run_game(replace(plan, run_dir=str(root / "with_chaos")), during=chaos_hook(run, plan.seed, kills))
    report = chaos_report(baseline, chaos, run)
    (root / "chaos.json").write_text(json.dumps(report, indent=2))
    return report


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="apollo3d chaos", description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=30.0, help="game seconds of each game (default 30)")
    p.add_argument("--players", type=int, default=3, help="players per team (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the game and of the kill schedule")
    p.add_argument("--layout", choices=["process-per-agent", "process-per-service"], default="process-per-agent")
    p.add_argument("--kills", type=int, default=None, help="processes to kill (default one per 5 game s)")
    p.add_argument("--fast", action="store_true", default=True, help="fast mode (the default)")
    p.add_argument("--realtime", action="store_false", dest="fast", help="play in real time instead")
    p.add_argument("--run-dir", default="", help="where both games go (default runs/<time>-chaos-seed<seed>)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON line")
    return p


def main(argv: list[str] | None = None) -> int:
    from shared.service import setup_logging

    args = build_parser().parse_args(argv)
    setup_logging("warning")
    plan = GamePlan(
        seconds=args.seconds,
        fast=args.fast,
        seed=args.seed,
        layout=args.layout,
        run_dir=args.run_dir,
        json_output=args.json,
        teams=[TeamPlan("Apollo3D", "left", args.players), TeamPlan("Opponent", "right", args.players)],
    )
    report = asyncio.run(run_chaos(plan, args.kills))
    if args.json:
        print(json.dumps(report))
    else:
        print(
            f"chaos: {report['kills']} kills, {report['restarts']} restarts, {report['router_restarts']} router "
            f"restarts, recovery median {report['recovery_s']['median']} s max {report['recovery_s']['max']} s "
            f"(game time), {report['unrecovered']} not back"
        )
        for name in ("without_chaos", "with_chaos"):
            loc = report[name]["localization"]
            hero = report[name]["hero"]
            print(f"  {name:<13} localization rmse {loc.get('rmse_m')} m lost {loc.get('lost_fraction')}  "
                  f"single hero {hero.get('single_hero_fraction')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
