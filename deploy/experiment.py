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
``mean_players_near_ball``, ``agreement_s`` and ``attacking_third_fraction``
averaged over the sides that have the figure (None when none has);
``role_conflicts`` (the observer's conflict onsets), ``shots`` and
``on_target`` summed; ``games`` the number of games the profile played
in. The figures of one side are those of ``teams.<side>.hero`` in the game's
summary, and ``shots``, ``on_target`` and ``attacking_third_fraction`` those
of its ``teams.<side>.play`` (see :mod:`deploy.evaluation` and
:mod:`services.coordinator.observer`).

Output: progress on stderr, the JSON ``{"profiles": {...}, "matches": [...]}``
as the last line of stdout (``--json``) or a table.

Beside ``profiles`` (per profile over all its games), ``pairings`` compares
the two profiles of each pairing game by game, from the first profile's
view: ``wins``/``draws``/``losses``, ``goal_difference`` (summed), and
``single_hero_better`` (games in which its ``single_hero_fraction`` was the
higher) with ``single_hero_difference`` (the mean of the per-game
differences) and its standard error ``single_hero_difference_se``. Self-play pairings are left out.

Reproducibility. ``code`` records the checkout that played the games
(``commit``, and ``dirty`` when tracked files differed from it: None
outside a git checkout). ``experiment.json`` is rewritten after every game
(``complete`` false until the last), so an interrupted experiment keeps
what it played; ``--resume`` with the same ``--run-dir`` plays only the
scheduled games that file lacks, and refuses when the checkout, the length
of game or the team size differ from the file's.

``--merge A.json B.json ...`` plays nothing: it joins the ``matches`` of
earlier experiments (their ``experiment.json``) and aggregates them as one,
so 20 long games can be played in parts (``--games 10 --seed 0``, then
``--games 10 --seed 10``: with an even base seed every game keeps the seed
and sides it has in one run). The same seed and pairing twice, parts of
different lengths of game, or parts played by different commits
(unless ``--allow-mixed-code``) are refused; a part without ``code`` (older
files) is counted in ``code.unknown_parts``. Parts played with different
``--tactic`` are refused too.

``--tactic PROFILE:KEY=VALUE`` sets one tactic parameter
(:class:`~services.coordinator.tactics.TacticsParams`) for every team that
plays the profile, on either side; ``tactics`` in the result records them,
per profile. Compare a variant with the defaults by playing it against
the same opponent as an earlier experiment.

Every game also writes its Hero trace, ``<game dir>/hero-trace.jsonl``
(:class:`deploy.evaluation.TracingEvaluator`: per PlayOn cycle and side the
ball, every player, the acting Heroes and whom the team elected, and every
agent's pose and ball estimates; about 8 MB per 60 s 11-v-11 game), named
in its match as ``hero_trace``: a game that went
badly can be looked into afterwards (``apollo3d bench hero --rescore
FILE``), and a revised Hero rule scored on the games already played.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import subprocess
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
    "compare_pairings",
    "parse_profile_tactics",
    "code_version",
    "run_hero_experiment",
    "merge_results",
    "main",
]

PROFILES = ("voting", "nearest", "no-comm")
#: each game's Hero trace, in its run directory
HERO_TRACE = "hero-trace.jsonl"
DEFAULT_PAIRINGS: tuple[tuple[str, str], ...] = (
    ("voting", "nearest"),
    ("voting", "no-comm"),
    ("voting", "voting"),
    ("nearest", "nearest"),
    ("no-comm", "no-comm"),
)
#: averaged per profile; the rest of the figures are summed
_AVERAGED = ("single_hero_fraction", "single_hero_fraction_strict", "single_hero_fraction_nearest_chase",
             "mean_players_near_ball", "agreement_s", "attacking_third_fraction")
#: summed per profile over the sides that have the figure (None when none has)
_SUMMED = ("role_conflicts", "shots", "on_target")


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
    play = mine.get("play") or {}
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
        # kicks at the goal and where the ball was (the summary's teams.<side>.play; None in older summaries)
        "shots": play.get("shots"),
        "on_target": play.get("on_target"),
        "attacking_third_fraction": play.get("attacking_third_fraction"),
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
        "hero_trace": summary.get("hero_trace"),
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
        for name in _SUMMED:
            values = [r[name] for r in rows if r.get(name) is not None]
            figures[name] = sum(values) if values else None
        figures["goals_for"] = sum(r["goals_for"] for r in rows)
        figures["goals_against"] = sum(r["goals_against"] for r in rows)
        figures["games"] = games[profile]
        out[profile] = {k: figures[k] for k in (
            "single_hero_fraction", "mean_players_near_ball", "role_conflicts", "agreement_s",
            "goals_for", "goals_against", "games", "single_hero_fraction_strict", "single_hero_fraction_nearest_chase",
            "shots", "on_target", "attacking_third_fraction",
        )}
    return out


def compare_pairings(matches: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per pairing of two different profiles, ``"<a> vs <b>"``, the game-by-game comparison (module docstring).

    The pairing's name orders the profiles as :data:`PROFILES` does, so a
    pairing played with sides swapped on odd seeds is one entry.
    """
    rank = {p: i for i, p in enumerate(PROFILES)}
    out: dict[str, dict[str, Any]] = {}
    for m in matches:
        sides = {m["left"]["profile"]: m["left"], m["right"]["profile"]: m["right"]}
        if len(sides) < 2:
            continue
        a, b = sorted(sides, key=lambda p: (rank.get(p, len(rank)), p))
        row = out.setdefault(f"{a} vs {b}", {"games": 0, "wins": 0, "draws": 0, "losses": 0,
                                              "goal_difference": 0, "single_hero_better": 0,
                                              "_differences": []})
        mine, theirs = sides[a], sides[b]
        diff = mine["goals_for"] - mine["goals_against"]
        row["games"] += 1
        row["goal_difference"] += diff
        row["wins" if diff > 0 else "losses" if diff < 0 else "draws"] += 1
        if mine.get("single_hero_fraction") is not None and theirs.get("single_hero_fraction") is not None:
            d = mine["single_hero_fraction"] - theirs["single_hero_fraction"]
            row["_differences"].append(d)
            row["single_hero_better"] += d > 0
    for row in out.values():
        diffs = row.pop("_differences")
        mean = sum(diffs) / len(diffs) if diffs else None
        row["single_hero_difference"] = round(mean, 5) if diffs else None
        # The standard error of that mean (sample standard deviation / sqrt(n)); None below two games.
        row["single_hero_difference_se"] = (
            round(math.sqrt(sum((d - mean) ** 2 for d in diffs) / (len(diffs) - 1) / len(diffs)), 5)
            if len(diffs) > 1 else None)
    return out


def code_version(root: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The checkout that plays: ``{"commit": sha, "dirty": bool}``, both None outside a git checkout.

    ``dirty``: a tracked file differs from the commit (untracked files, such
    as run directories, do not count).
    """
    where = Path(root) if root is not None else Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        status = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit or None, "dirty": bool(status.strip())}


def _result(matches: list[dict[str, Any]], code: dict[str, Any], complete: bool,
            tactics: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"profiles": aggregate(matches), "matches": matches, "pairings": compare_pairings(matches),
            "code": code, "complete": complete, "tactics": tactics or {}}


def parse_profile_tactics(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``["voting:formation.forward_lead_m=3.5", ...]`` -> per profile its coordinator settings (``--tactic``).

    Every team that plays the profile gets them, on either side. ConfigError
    for an unknown profile or parameter (:func:`deploy.cli.tactic_overrides`).
    """
    from deploy.cli import tactic_overrides

    grouped: dict[str, list[str]] = {}
    for item in items:
        profile, sep, override = item.partition(":")
        if not sep or profile not in PROFILES:
            raise ConfigError(f"--tactic {item!r} must be <profile>:<key>=<value> with a profile in "
                              f"{', '.join(PROFILES)}")
        grouped.setdefault(profile, []).append(override)
    return {profile: tactic_overrides(overrides, f"--tactic {profile}")
            for profile, overrides in grouped.items()}


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _resumable(path: Path, code: dict[str, Any], seconds: float, players: int,
               scheduled: set[tuple[int, str, str]], tactics: dict[str, Any]) -> list[dict[str, Any]]:
    """The matches of an earlier, interrupted run of this experiment (``--resume``); ConfigError if it differs."""
    try:
        earlier = json.loads(path.read_text())
        matches = earlier["matches"]
        if not isinstance(matches, list):
            raise TypeError("matches is not a list")
    except FileNotFoundError:
        return []
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"--resume: {path} is not an experiment.json ({exc})") from None
    if earlier.get("code") != code:
        raise ConfigError(f"--resume: {path} was played by {earlier.get('code')}, this checkout is {code}")
    if earlier.get("tactics", {}) != tactics:
        raise ConfigError(f"--resume: {path} was played with --tactic {earlier.get('tactics')}, not {tactics}")
    for m in matches:
        if m.get("sim_seconds") is not None and round(float(m["sim_seconds"])) != round(seconds):
            raise ConfigError(f"--resume: {path} holds {m['sim_seconds']} s games, not {seconds} s")
        if m.get("players") is not None and m["players"] != players:
            raise ConfigError(f"--resume: {path} holds {m['players']}-player teams, not {players}")
        if (m["seed"], m["left_profile"], m["right_profile"]) not in scheduled:
            raise ConfigError(f"--resume: {path} holds seed {m['seed']}: {m['left_profile']} vs "
                              f"{m['right_profile']}, which this experiment does not schedule")
    return matches


async def run_hero_experiment(
    games: int,
    seconds: float,
    fast: bool,
    players: int = 11,
    layout: str = "process-per-agent",
    base_seed: int = 0,
    pairings: Sequence[tuple[str, str]] = DEFAULT_PAIRINGS,
    out_dir: str = "",
    resume: bool = False,
    tactics: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Play the experiment's games one after the other; returns ``{"profiles", "matches", "pairings", ...}``.

    The same JSON is written to ``<experiment dir>/experiment.json`` after
    every game. ``resume``: keep the matches of that file and play only the
    others (module docstring, "Reproducibility"). ``tactics``: per profile
    the coordinator settings its teams play with (:func:`parse_profile_tactics`).
    """
    from deploy.game import GamePlan, TeamPlan, run_game

    root = Path(out_dir or f"runs/experiment-hero-{time.strftime('%Y%m%d-%H%M%S')}")
    root.mkdir(parents=True, exist_ok=True)
    path = root / "experiment.json"
    code = code_version()
    plan_games = schedule(games, base_seed, pairings)
    scheduled = {(g.seed, g.left, g.right) for g in plan_games}
    tactics = tactics or {}
    matches = _resumable(path, code, seconds, players, scheduled, tactics) if resume else []
    done = {(m["seed"], m["left_profile"], m["right_profile"]) for m in matches}
    for n, g in enumerate(plan_games, 1):
        if (g.seed, g.left, g.right) in done:
            print(f"[{n}/{len(plan_games)}] seed {g.seed}: {g.left} vs {g.right}: played already",
                  file=sys.stderr, flush=True)
            continue
        print(f"[{n}/{len(plan_games)}] seed {g.seed}: {g.left} vs {g.right}", file=sys.stderr, flush=True)
        plan = GamePlan(
            seconds=seconds, fast=fast, seed=g.seed, layout=layout,
            teams=[TeamPlan("Apollo3D", "left", players, g.left, tactics.get(g.left, {})),
                   TeamPlan("Opponent", "right", players, g.right, tactics.get(g.right, {}))],
            run_dir=str(root / f"g{g.index}-{g.left}-vs-{g.right}"),
            # Every game keeps its Hero trace: a bad game can be looked into, and rescored by a later rule.
            hero_trace=HERO_TRACE,
        )
        summary = await run_game(plan)
        if summary.get("interrupted"):
            raise KeyboardInterrupt
        record = match_record(g, summary)
        record["players"] = players
        matches.append(record)
        # Rewritten after every game: an interrupted experiment keeps what it played (--resume).
        _write_atomically(path, json.dumps(_result(matches, code, complete=False, tactics=tactics), indent=2))
        print(f"    score {record['score'][0]}:{record['score'][1]}  single hero "
              f"{record['left']['single_hero_fraction']} / {record['right']['single_hero_fraction']}",
              file=sys.stderr, flush=True)
    matches.sort(key=lambda m: (m["seed"], m["left_profile"], m["right_profile"]))
    result = _result(matches, code, complete=True, tactics=tactics)
    _write_atomically(path, json.dumps(result, indent=2))
    print(f"experiment: {path}", file=sys.stderr, flush=True)
    return result


def merge_results(results: Sequence[dict[str, Any]], allow_mixed_code: bool = False) -> dict[str, Any]:
    """One experiment from the ``{"profiles", "matches"}`` of several (module docstring, ``--merge``)."""
    matches: list[dict[str, Any]] = []
    seen: set[tuple[Any, ...]] = set()
    lengths = set()
    commits: set[str] = set()
    unknown = 0
    dirty = False
    tactics = [json.dumps(r.get("tactics", {}), sort_keys=True) for r in results]
    if len(set(tactics)) > 1:
        raise ConfigError(f"the experiments were played with different --tactic ({', '.join(sorted(set(tactics)))})")
    for result in results:
        code = result.get("code") or {}
        if code.get("commit"):
            commits.add(code["commit"])
            dirty = dirty or bool(code.get("dirty"))
        else:
            unknown += 1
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
    if len(commits) > 1 and not allow_mixed_code:
        raise ConfigError(f"the experiments were played by different commits ({', '.join(sorted(commits))}); "
                          "--allow-mixed-code merges them anyway")
    matches.sort(key=lambda m: (m["seed"], m["left_profile"], m["right_profile"]))
    # One commit only when every part says it was that one: a part without ``code`` may have been another.
    code_out = {"commit": next(iter(commits)) if len(commits) == 1 and not unknown else None,
                "commits": sorted(commits),
                "dirty": dirty, "parts": len(results), "unknown_parts": unknown}
    return _result(matches, code_out, complete=all(r.get("complete", True) for r in results),
                   tactics=results[0].get("tactics", {}) if results else {})


def print_table(result: dict[str, Any]) -> None:
    """The experiment as Markdown tables: per profile, per pairing, then every game."""
    cols = ("single_hero_fraction", "single_hero_fraction_strict", "single_hero_fraction_nearest_chase",
            "mean_players_near_ball", "role_conflicts", "agreement_s", "goals_for", "goals_against", "games",
            "shots", "on_target", "attacking_third_fraction")
    print("| profile | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for profile, fig in result["profiles"].items():
        print(f"| {profile} | " + " | ".join(str(fig.get(c)) for c in cols) + " |")
    pairings = result.get("pairings") or {}
    if pairings:
        print()
        print("| pairing | games | won | drawn | lost | goal difference | single Hero better | mean difference ± se |")
        print("|---|---|---|---|---|---|---|---|")
        for name, row in pairings.items():
            print(f"| {name} | {row['games']} | {row['wins']} | {row['draws']} | {row['losses']} | "
                  f"{row['goal_difference']:+d} | {row['single_hero_better']} | "
                  f"{row['single_hero_difference']} ± {row['single_hero_difference_se']} |")
    print()
    print("| seed | left | right | score | single Hero left | single Hero right | shots left | shots right |")
    print("|---|---|---|---|---|---|---|---|")
    for m in result["matches"]:
        left, right = m["left"], m["right"]
        print(f"| {m['seed']} | {m['left_profile']} | {m['right_profile']} | {m['score'][0]}:{m['score'][1]} | "
              f"{left.get('single_hero_fraction')} | {right.get('single_hero_fraction')} | "
              f"{left.get('shots')} | {right.get('shots')} |")
    code = result.get("code") or {}
    if code:
        print()
        known = code.get("commit") or ", ".join(code.get("commits") or []) or "unknown"
        print(f"code: {known}" + (f" and {code['unknown_parts']} part(s) without a recorded commit"
                                  if code.get("unknown_parts") and known != "unknown" else "")
              + (" (dirty)" if code.get("dirty") else "")
              + ("" if result.get("complete", True) else "; incomplete: the experiment was interrupted"))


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
    p.add_argument("--tactic", action="append", default=[], metavar="PROFILE:KEY=VALUE",
                   help="a tactic parameter for every team of one profile, e.g. "
                        "voting:formation.forward_lead_m=3.5 (repeatable)")
    p.add_argument("--resume", action="store_true",
                   help="keep the games the run dir's experiment.json already holds and play only the others")
    p.add_argument("--merge", nargs="+", default=None, metavar="EXPERIMENT_JSON",
                   help="play nothing: aggregate the matches of these experiment.json files as one experiment")
    p.add_argument("--allow-mixed-code", action="store_true",
                   help="with --merge: accept parts played by different commits")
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
            result = merge_results(parts, allow_mixed_code=args.allow_mixed_code)
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"--merge: a match lacks its fields ({exc})") from None
        if args.json:
            print(json.dumps(result))
        else:
            print_table(result)
        return 0
    pairings = parse_pairings(args.pairings) if args.pairings else DEFAULT_PAIRINGS
    if args.resume and not args.run_dir:
        raise ConfigError("--resume needs the --run-dir of the experiment to resume")
    tactics = parse_profile_tactics(args.tactic)
    result = asyncio.run(run_hero_experiment(
        args.games, args.seconds, args.fast, args.players, args.layout, args.seed, pairings, args.run_dir,
        resume=args.resume, tactics=tactics,
    ))
    if args.json:
        print(json.dumps(result))
    else:
        print_table(result)
    return 0
