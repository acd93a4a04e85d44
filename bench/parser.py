"""Benchmark: the S-expression reader and the SimSpark perception parser.

Times :func:`shared.sexpr.parse` and
:func:`services.agent_io.simspark_percept.parse_perception` on every recorded
perception that carries a ``See`` (the largest messages: about 2 KB, the
ones a 50 Hz x 22-agent team parses every third cycle), each call timed on
its own with ``time.perf_counter_ns``. The order of the calls is shuffled
with ``--seed`` on every repeat so that no perception always runs warm
after its neighbour.

Prints one JSON object (``--json``: on one line) and returns it::

    python -m bench.parser --json
    {"perceptions": 389, "repeat": 20, "mean_bytes": ..., "sexpr_parse_us": {"median": ..,
     "p95": ..}, "parse_perception_us": {"median": .., "p95": ..}, ...}
"""

from __future__ import annotations

import argparse
import json
import platform
import random
import statistics
import sys
import time
from pathlib import Path

from services.agent_io.simspark_percept import parse_perception
from shared.schemas import AgentId
from shared.sexpr import parse

DEFAULT_FIXTURES = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "simspark"


def load_see_perceptions(fixtures: Path) -> list[tuple[bytes, AgentId]]:
    """Every ``has_see`` record of ``fixtures/*.jsonl`` as (raw bytes, agent)."""
    out = []
    for path in sorted(fixtures.glob("*.jsonl")):
        with open(path) as f:
            for line in f:
                record = json.loads(line)
                if record["has_see"]:
                    a = record["agent"]
                    out.append((record["raw"].encode("ascii"), AgentId(a["team"], a["unum"], a["side"])))
    if not out:
        raise SystemExit(f"no perception with See under {fixtures}")
    return out


def _percentile(sorted_values: list[float], q: float) -> float:
    """The q-quantile (0..1) by linear interpolation between order statistics."""
    position = q * (len(sorted_values) - 1)
    low = int(position)
    high = min(low + 1, len(sorted_values) - 1)
    return sorted_values[low] + (sorted_values[high] - sorted_values[low]) * (position - low)


def _summary(samples_ns: list[int]) -> dict:
    us = sorted(s / 1000.0 for s in samples_ns)
    return {
        "median": round(statistics.median(us), 1),
        "p95": round(_percentile(us, 0.95), 1),
        "mean": round(statistics.fmean(us), 1),
        "min": round(us[0], 1),
    }


def run(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m bench.parser", description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20, help="passes over all perceptions (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the call order shuffle")
    parser.add_argument("--json", action="store_true", help="print the result on one line")
    parser.add_argument("--fixtures", type=Path, default=DEFAULT_FIXTURES, help="folder of *.jsonl recordings")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")

    perceptions = load_see_perceptions(args.fixtures)
    rng = random.Random(args.seed)
    clock = time.perf_counter_ns

    # warm-up pass: imports, caches, the regex compile
    for raw, agent in perceptions:
        parse_perception(raw, agent)

    sexpr_ns: list[int] = []
    percept_ns: list[int] = []
    order = list(range(len(perceptions)))
    for _ in range(args.repeat):
        rng.shuffle(order)
        for i in order:
            raw, agent = perceptions[i]
            t0 = clock()
            parse(raw)
            t1 = clock()
            parse_perception(raw, agent)
            t2 = clock()
            sexpr_ns.append(t1 - t0)
            percept_ns.append(t2 - t1)

    result = {
        "benchmark": "parser",
        "perceptions": len(perceptions),
        "repeat": args.repeat,
        "seed": args.seed,
        "mean_bytes": round(statistics.fmean(len(raw) for raw, _ in perceptions), 1),
        "sexpr_parse_us": _summary(sexpr_ns),
        "parse_perception_us": _summary(percept_ns),
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
    }
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    run(sys.argv[1:])
