"""``apollo3d soak``: a long fast game, watched for leaks and slow-downs.

Reported (``--json``: one line):

* ``rss_mib``: every supervised process's resident set (``VmRSS`` of
  ``/proc/<pid>/status``, MiB) after a warm-up (``warmup_fraction`` of the
  game: caches fill and the first allocations settle) and at the end, with
  ``growth_pct`` per process and for the sum (``rss_growth_pct``). A
  process restarted in between is reported with ``restarted: true`` and
  left out of the sum's growth (its two figures are of two processes).
* ``lag``: wall seconds per 100 cycles in each tenth of the game
  (``segments``), the first and the last tenth after the warm-up and their
  ``growth_pct``, and the server's ``late_cycles`` (real-time mode). In fast
  mode the cycle rate is the agents' answer rate, so a service that slows
  down over time shows as a growing wall time per 100 cycles. On a shared
  machine the wall time also follows the other processes' load, so
  ``cpu_per_100_cycles_s`` gives the same for the CPU seconds (user +
  system, ``/proc/<pid>/stat``) the game's own processes spent: work per
  cycle that grows is a slow-down of ours.
* ``dropped``: every service's status counters that count a message
  dropped, refused, skipped or late, summed over the game's services
  (their final status), and the deploy's own undecodable payloads.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deploy.game import GameContext, GamePlan, TeamPlan, run_game

#: status counters that count a message lost, refused or late (any service)
DROP_COUNTERS = (
    "inbox_dropped",
    "decode_errors",
    "handler_errors",
    "parse_errors",
    "bad_frames",
    "lost_to_capacity",
    "late_says",
    "late_actions",
    "decision_timeouts",
    "syn_timeouts",
    "pose_timeouts",
    "stale_estimates",
    "percepts_skipped",
    "rejected_percepts",
)
CYCLE_S = 0.02


class RssError(OSError):
    """A process's resident set could not be read."""


def rss_mib(pid: int) -> float:
    """Resident set size of process ``pid`` in MiB, from ``/proc/<pid>/status`` (Linux)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError as exc:
        raise RssError(f"cannot read the memory of process {pid}: {exc.strerror}") from None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0  # kB
    raise RssError(f"process {pid} reports no VmRSS (a zombie?)")


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds process ``pid`` has used, from ``/proc/<pid>/stat`` (Linux)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError as exc:
        raise RssError(f"cannot read the CPU time of process {pid}: {exc.strerror}") from None
    # Fields after the command name (which may hold spaces, inside parentheses): utime and stime
    # are the 14th and 15th of the line, in clock ticks.
    fields = text.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _rss_all(pids: dict[str, int]) -> dict[str, tuple[int, float]]:
    out = {}
    for name, pid in pids.items():
        try:
            out[name] = (pid, rss_mib(pid))
        except RssError:
            continue
    return out


def _pct(start: float, end: float) -> float | None:
    return round(100.0 * (end - start) / start, 2) if start > 0 else None


@dataclass
class SoakRecord:
    """What the soak hook sampled: clock samples (cycle, wall s) and the two memory samples."""

    warmup_fraction: float = 0.1
    clock: list[tuple[int, float]] = field(default_factory=list)
    #: (cycle, CPU seconds of every game process so far), sampled with the clock
    cpu: list[tuple[int, float]] = field(default_factory=list)
    rss_start: dict[str, tuple[int, float]] = field(default_factory=dict)
    rss_end: dict[str, tuple[int, float]] = field(default_factory=dict)
    status_counters: dict[str, dict[str, int]] = field(default_factory=dict)


def soak_hook(record: SoakRecord, sample_period_s: float = 0.5):
    """The :data:`~deploy.game.GameHook` that samples the clock, the memory at warm-up and at the end."""

    async def hook(ctx: GameContext) -> None:
        try:
            while ctx.monitor.clock is None:
                await asyncio.sleep(0.05)
            start = ctx.monitor.clock.cycle
            warmup_cycles = ctx.plan.seconds * record.warmup_fraction / CYCLE_S
            #: the last CPU time seen of every process of the game (a restarted one keeps its dead pid's)
            cpu_by_pid: dict[int, float] = {}
            while True:
                clock = ctx.monitor.clock
                record.clock.append((clock.cycle, time.monotonic()))
                for pid in ctx.supervisor.pids().values():
                    with contextlib.suppress(RssError):
                        cpu_by_pid[pid] = cpu_seconds(pid)
                record.cpu.append((clock.cycle, sum(cpu_by_pid.values())))
                if not record.rss_start and clock.cycle - start >= warmup_cycles:
                    record.rss_start = _rss_all(ctx.supervisor.pids())
                await asyncio.sleep(sample_period_s)
        finally:
            # Cancelled at the end of the game, before the server stops: everything still runs.
            record.rss_end = _rss_all(ctx.supervisor.pids())
            record.status_counters = {key: dict(st.counters) for key, st in ctx.monitor.status.items()}

    return hook


def lag_report(samples: list[tuple[int, float]], warmup_fraction: float, segments: int = 10) -> dict[str, Any]:
    """Seconds (wall or CPU: the samples' second item) per 100 cycles in ``segments`` equal spans of cycles."""
    if len(samples) < 2 or samples[-1][0] <= samples[0][0]:
        return {"segments": [], "start": None, "end": None, "growth_pct": None}
    first, last = samples[0][0], samples[-1][0]
    edges = [first + (last - first) * i / segments for i in range(segments + 1)]
    cycles = [c for c, _ in samples]
    walls = [w for _, w in samples]

    def wall_at(cycle: float) -> float:
        # Linear interpolation between the samples around ``cycle``.
        for i in range(1, len(cycles)):
            if cycles[i] >= cycle:
                c0, c1, w0, w1 = cycles[i - 1], cycles[i], walls[i - 1], walls[i]
                return w0 if c1 == c0 else w0 + (w1 - w0) * (cycle - c0) / (c1 - c0)
        return walls[-1]

    per100 = [
        round(100.0 * (wall_at(b) - wall_at(a)) / (b - a), 4) if b > a else None for a, b in zip(edges, edges[1:])
    ]
    first_kept = min(int(round(warmup_fraction * segments)), segments - 1)
    start, end = per100[first_kept], per100[-1]
    return {
        "segments": per100,
        "start": start,
        "end": end,
        "growth_pct": _pct(start, end) if start is not None and end is not None else None,
    }


def soak_report(summary: dict[str, Any], record: SoakRecord) -> dict[str, Any]:
    """The soak's figures (module doc) from the game's summary and the hook's samples."""
    processes: dict[str, Any] = {}
    kept_start = kept_end = 0.0
    for name in sorted(set(record.rss_start) | set(record.rss_end)):
        start, end = record.rss_start.get(name), record.rss_end.get(name)
        row: dict[str, Any] = {
            "start": round(start[1], 1) if start else None,
            "end": round(end[1], 1) if end else None,
        }
        if start and end:
            row["restarted"] = start[0] != end[0]
            if not row["restarted"]:
                row["growth_pct"] = _pct(start[1], end[1])
                kept_start += start[1]
                kept_end += end[1]
        processes[name] = row
    growths = [r["growth_pct"] for r in processes.values() if r.get("growth_pct") is not None]
    dropped: dict[str, int] = {}
    for counters in record.status_counters.values():
        for name, value in counters.items():
            if name in DROP_COUNTERS or name.startswith("rejected_"):
                dropped[name] = dropped.get(name, 0) + int(value)
    dropped["bad_payloads"] = summary.get("bad_payloads", 0)
    return {
        "sim_seconds": summary.get("sim_seconds"),
        "wall_seconds": summary.get("wall_seconds"),
        "realtime_factor": summary.get("realtime_factor"),
        "rss_mib": {
            "processes": processes,
            "total_start": round(kept_start, 1),
            "total_end": round(kept_end, 1),
        },
        "rss_growth_pct": _pct(kept_start, kept_end) if kept_start else None,
        "rss_growth_max_pct": max(growths) if growths else None,
        "lag": {
            "wall_per_100_cycles_s": lag_report(record.clock, record.warmup_fraction),
            "cpu_per_100_cycles_s": lag_report(record.cpu, record.warmup_fraction),
            "late_cycles": summary.get("late_cycles", 0),
        },
        "dropped": dict(sorted(dropped.items())),
        "restarts": summary.get("faults", {}).get("restarts", 0),
        "run_dir": summary.get("run_dir"),
    }


async def run_soak(plan: GamePlan, warmup_fraction: float = 0.1) -> dict[str, Any]:
    record = SoakRecord(warmup_fraction=warmup_fraction)
    summary = await run_game(plan, during=soak_hook(record))
    report = soak_report(summary, record)
    (Path(summary["run_dir"]) / "soak.json").write_text(json.dumps(report, indent=2))
    return report


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="apollo3d soak", description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=30.0, help="game minutes (default 30)")
    p.add_argument("--players", type=int, default=3, help="players per team (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--layout", choices=["process-per-agent", "process-per-service"], default="process-per-agent")
    p.add_argument("--warmup", type=float, default=0.1, help="share of the game before the first memory sample")
    p.add_argument("--run-dir", default="", help="where the game goes (default runs/<time>-soak-seed<seed>)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON line")
    return p


def main(argv: list[str] | None = None) -> int:
    from shared.service import setup_logging

    args = build_parser().parse_args(argv)
    if not 0.0 <= args.warmup < 1.0:
        raise SystemExit(f"apollo3d soak: --warmup must be in [0, 1), not {args.warmup}")
    setup_logging("warning")
    plan = GamePlan(
        seconds=args.minutes * 60.0,
        fast=True,
        seed=args.seed,
        # Halves long enough that the game is still being played at the end (a soak of the
        # league's 2 x 300 s would spend its second part in GameOver); the clock stops in
        # the breaks, so the game time is shorter than the simulated time.
        simulator_settings={"half_time_s": max(300.0, args.minutes * 60.0)},
        layout=args.layout,
        run_dir=args.run_dir or f"runs/{time.strftime('%Y%m%d-%H%M%S')}-soak-seed{args.seed}",
        json_output=args.json,
        teams=[TeamPlan("Apollo3D", "left", args.players), TeamPlan("Opponent", "right", args.players)],
    )
    report = asyncio.run(run_soak(plan, args.warmup))
    if args.json:
        print(json.dumps(report))
    else:
        lag = report["lag"]["wall_per_100_cycles_s"]
        print(
            f"soak: {report['sim_seconds']} s simulated in {report['wall_seconds']} s; RSS "
            f"{report['rss_mib']['total_start']} -> {report['rss_mib']['total_end']} MiB "
            f"({report['rss_growth_pct']} %, worst process {report['rss_growth_max_pct']} %); "
            f"wall per 100 cycles {lag['start']} -> {lag['end']} s ({lag['growth_pct']} %); dropped {report['dropped']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
