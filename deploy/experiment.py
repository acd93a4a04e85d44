"""``apollo3d experiment hero``: does the weighted Hero vote remove the multiple Heroes? Seeded games, per profile.

Games. For each game index ``i`` in ``0..games-1`` (seed ``base_seed + i``)
every pairing is played once, a normal :func:`~deploy.game.run_game` with its
own run directory ``<experiment dir>/g<i>-<left>-vs-<right>``. The default
pairings are ``voting`` against ``nearest`` and against ``no-comm``, and each
profile against itself. On odd game indices the two sides swap, so over an
even number of games every profile kicks off from both halves.

Aggregation (:func:`aggregate`), per profile over every side it played
(a self-play game gives two sides, counted as one game): ``goals_for`` /
``goals_against`` summed; ``single_hero_fraction`` (and beside it
``single_hero_fraction_strict``, only the nearest player chasing, and
``single_hero_fraction_nearest_chase``, the rule without the first to the
ball: :mod:`deploy.evaluation`'s rule 4),
``mean_players_near_ball``, ``agreement_s`` averaged over the sides that
have the figure (None when none has); ``role_conflicts`` summed (the
observer's conflict onsets); ``games`` the number of games the profile played
in. The figures of one side are those of ``teams.<side>.hero`` in the game's
summary (see :mod:`deploy.evaluation` and :mod:`services.coordinator.observer`).

Output: progress on stderr, the JSON ``{"profiles": {...}, "matches": [...]}``
as the last line of stdout (``--json``) or a table.

``--merge A.json B.json ...`` plays nothing: it joins the ``matches`` of
earlier experiments (their ``experiment.json``) and aggregates them as one,
so 20 long games can be played in parts (``--games 10 --seed 0``, then
``--games 10 --seed 10``: with an even base seed every game keeps the seed
and sides it has in one run). The same seed and pairing twice, or parts of
different lengths of game, are refused.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from shared.config import ConfigError

__all__ = [
    "PROFILES",
    "DEFAULT_PAIRINGS",
    "parse_pairings",
    "schedule",
    "side_figures",
    "match_record",
    "aggregate",
    "run_hero_experiment",
    "main",
]

PROFILES = ("voting", "nearest", "no-comm")
DEFAULT_PAIRINGS: tuple[tuple[str, str], ...] = (
    ("voting", "nearest"),
    ("voting", "no-comm"),
    ("voting", "voting"),
    ("nearest", "nearest"),
    ("no-comm", "no-comm"),
)
#: averaged per profile; the rest of the figures are summed
_AVERAGED = ("single_hero_fraction", "single_hero_fraction_strict", "single_hero_fraction_nearest_chase",
             "mean_players_near_ball", "agreement_s")


def parse_pairings(text: str) -> tuple[tuple[str, str], ...]:
    """``"voting:nearest,voting:no-comm"`` -> the pairs; ConfigError for an unknown profile or bad syntax."""
    pairs = []
    for item in (t.strip() for t in text.split(",")):
        left, sep, right = item.partition(":")
        if not sep or left not in PROFILES or right not in PROFILES:
            raise ConfigError(
                f"pairing {item!r} must be <profile>:<profile> with profiles in {', '.join(PROFILES)}"
            )
        pairs.append((left, right))
    if not pairs:
        raise ConfigError("no pairing given")
    return tuple(pairs)


@dataclass(frozen=True)
class ScheduledGame:
    index: int
    seed: int
    left: str
    right: str


def schedule(games: int, base_seed: int, pairings: Sequence[tuple[str, str]]) -> list[ScheduledGame]:
    """Every game of the experiment in play order (module docstring: seeds and side swaps)."""
    if games < 1:
        raise ConfigError(f"games must be >= 1, not {games}")
    out = []
    for i in range(games):
        for left, right in pairings:
            if i % 2:
                left, right = right, left
            out.append(ScheduledGame(i, base_seed + i, left, right))
    return out


def side_figures(summary: dict[str, Any], side: str) -> dict[str, Any]:
    """One side's figures from a game summary: its profile, goals for and against, and its ``hero`` block."""
    teams = summary["teams"]
    other = "right" if side == "left" else "left"
    mine = teams[side]
    hero = mine.get("hero", {})
    return {
        "profile": mine["profile"],
        "goals_for": int(mine.get("goals", 0)),
        "goals_against": int(teams.get(other, {}).get("goals", 0)),
        "single_hero_fraction": hero.get("single_hero_fraction"),
        "single_hero_fraction_strict": hero.get("single_hero_fraction_strict"),
        "single_hero_fraction_nearest_chase": hero.get("single_hero_fraction_nearest_chase"),
        "mean_players_near_ball": hero.get("mean_players_near_ball"),
        "role_conflicts": hero.get("role_conflicts"),
        "agreement_s": hero.get("agreement_s"),
    }


def match_record(game: ScheduledGame, summary: dict[str, Any]) -> dict[str, Any]:
    """One game's entry of ``matches``."""
    left, right = side_figures(summary, "left"), side_figures(summary, "right")
    return {
        "seed": game.seed,
        "left_profile": left["profile"],
        "right_profile": right["profile"],
        "score": [left["goals_for"], right["goals_for"]],
        "left": left,
        "right": right,
        "sim_seconds": summary.get("sim_seconds"),
        "run_dir": summary.get("run_dir"),
    }


def aggregate(matches: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per profile, the figures over all its games (module docstring); profiles that did not play are left out."""
    sides: dict[str, list[dict[str, Any]]] = {}
    games: dict[str, int] = {}
    for m in matches:
        for side in ("left", "right"):
            sides.setdefault(m[side]["profile"], []).append(m[side])
        for profile in {m["left"]["profile"], m["right"]["profile"]}:
            games[profile] = games.get(profile, 0) + 1
    out: dict[str, dict[str, Any]] = {}
    for profile in [p for p in PROFILES if p in sides] + sorted(set(sides) - set(PROFILES)):
        rows = sides[profile]
        figures: dict[str, Any] = {}
        for name in _AVERAGED:
            values = [r[name] for r in rows if r.get(name) is not None]
            figures[name] = round(sum(values) / len(values), 5) if values else None
        conflicts = [r["role_conflicts"] for r in rows if r.get("role_conflicts") is not None]
        figures["role_conflicts"] = sum(conflicts) if conflicts else None
        figures["goals_for"] = sum(r["goals_for"] for r in rows)
        figures["goals_against"] = sum(r["goals_against"] for r in rows)
        figures["games"] = games[profile]
        out[profile] = {k: figures[k] for k in (
            "single_hero_fraction", "mean_players_near_ball", "role_conflicts", "agreement_s",
            "goals_for", "goals_against", "games", "single_hero_fraction_strict", "single_hero_fraction_nearest_chase",
        )}
    return out


async def run_hero_experiment(
    games: int,
    seconds: float,
    fast: bool,
    players: int = 11,
    layout: str = "process-per-agent",
    base_seed: int = 0,
    pairings: Sequence[tuple[str, str]] = DEFAULT_PAIRINGS,
    out_dir: str = "",
) -> dict[str, Any]:
    """Play the experiment's games one after the other; returns ``{"profiles", "matches"}``.

    The same JSON is written to ``<experiment dir>/experiment.json``.
    """
    from deploy.game import GamePlan, TeamPlan, run_game

    root = Path(out_dir or f"runs/experiment-hero-{time.strftime('%Y%m%d-%H%M%S')}")
    root.mkdir(parents=True, exist_ok=True)
    plan_games = schedule(games, base_seed, pairings)
    matches = []
    for n, g in enumerate(plan_games, 1):
        print(f"[{n}/{len(plan_games)}] seed {g.seed}: {g.left} vs {g.right}", file=sys.stderr, flush=True)
        plan = GamePlan(
            seconds=seconds, fast=fast, seed=g.seed, layout=layout,
            teams=[TeamPlan("Apollo3D", "left", players, g.left), TeamPlan("Opponent", "right", players, g.right)],
            run_dir=str(root / f"g{g.index}-{g.left}-vs-{g.right}"),
        )
        summary = await run_game(plan)
        if summary.get("interrupted"):
            raise KeyboardInterrupt
        record = match_record(g, summary)
        matches.append(record)
        print(f"    score {record['score'][0]}:{record['score'][1]}  single hero "
              f"{record['left']['single_hero_fraction']} / {record['right']['single_hero_fraction']}",
              file=sys.stderr, flush=True)
    result = {"profiles": aggregate(matches), "matches": matches}
    (root / "experiment.json").write_text(json.dumps(result, indent=2))
    print(f"experiment: {root}/experiment.json", file=sys.stderr, flush=True)
    return result


def merge_results(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One experiment from the ``{"profiles", "matches"}`` of several (module docstring, ``--merge``)."""
    matches: list[dict[str, Any]] = []
    seen: set[tuple[Any, ...]] = set()
    lengths = set()
    for result in results:
        for m in result["matches"]:
            key = (m["seed"], m["left_profile"], m["right_profile"])
            if key in seen:
                raise ConfigError(f"seed {key[0]}: {key[1]} vs {key[2]} is in more than one of the experiments")
            seen.add(key)
            if m.get("sim_seconds") is not None:
                lengths.add(round(float(m["sim_seconds"])))
            matches.append(m)
    if len(lengths) > 1:
        raise ConfigError(f"the experiments played games of different lengths ({sorted(lengths)} s)")
    matches.sort(key=lambda m: (m["seed"], m["left_profile"], m["right_profile"]))
    return {"profiles": aggregate(matches), "matches": matches}


def print_table(result: dict[str, Any]) -> None:
    cols = ("single_hero_fraction", "single_hero_fraction_strict", "single_hero_fraction_nearest_chase",
            "mean_players_near_ball", "role_conflicts", "agreement_s", "goals_for", "goals_against", "games")
    print(f"{'profile':<9} " + " ".join(f"{c:>34}" for c in cols))
    for profile, fig in result["profiles"].items():
        print(f"{profile:<9} " + " ".join(f"{str(fig[c]):>34}" for c in cols))


def main(argv: Sequence[str] | None = None) -> int:
    """``apollo3d experiment hero ...`` (argv after ``experiment``)."""
    from shared.service import setup_logging

    p = argparse.ArgumentParser(prog="apollo3d experiment", description="seeded experiment games")
    p.add_argument("which", choices=["hero"])
    p.add_argument("--games", type=int, default=1, help="seeds to play every pairing with (default 1)")
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per game (default 60)")
    p.add_argument("--fast", action="store_true", help="run as fast as the agents answer")
    p.add_argument("--seed", type=int, default=0, help="base seed: game i uses seed + i (default 0)")
    p.add_argument("--players", type=int, default=11, help="players per team (default 11)")
    p.add_argument("--layout", choices=["process-per-service", "process-per-agent"], default="process-per-agent")
    p.add_argument("--pairings", default=None,
                   help="left:right profile pairs, comma separated (default: voting:nearest,voting:no-comm,"
                        "voting:voting,nearest:nearest,no-comm:no-comm)")
    p.add_argument("--run-dir", default="", help="the experiment directory (default runs/experiment-hero-<time>)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on the last line of stdout")
    p.add_argument("--merge", nargs="+", default=None, metavar="EXPERIMENT_JSON",
                   help="play nothing: aggregate the matches of these experiment.json files as one experiment")
    args = p.parse_args(list(argv) if argv is not None else None)
    setup_logging("warning")
    if args.merge:
        parts = []
        for path in args.merge:
            try:
                with open(path) as f:
                    part = json.load(f)
                if not isinstance(part, dict) or not isinstance(part.get("matches"), list):
                    raise ValueError("no matches list")
            except (OSError, ValueError) as exc:
                raise ConfigError(f"--merge {path}: not an experiment.json ({exc})") from None
            parts.append(part)
        try:
            result = merge_results(parts)
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"--merge: a match lacks its fields ({exc})") from None
        if args.json:
            print(json.dumps(result))
        else:
            print_table(result)
        return 0
    pairings = parse_pairings(args.pairings) if args.pairings else DEFAULT_PAIRINGS
    result = asyncio.run(run_hero_experiment(
        args.games, args.seconds, args.fast, args.players, args.layout, args.seed, pairings, args.run_dir,
    ))
    if args.json:
        print(json.dumps(result))
    else:
        print_table(result)
    return 0
