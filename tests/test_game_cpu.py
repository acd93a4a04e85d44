"""The game summary's ``cpu``: each agent's CPU per cycle and the cores the game kept busy (deploy/game.py)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from deploy.game import CpuMeter, process_cpu_s

BUSY = [sys.executable, "-c", "import time\nend = time.time() + 30\nwhile time.time() < end: pass"]


def test_process_cpu_grows_with_work_and_is_none_for_a_process_that_is_gone() -> None:
    before = process_cpu_s(os.getpid())
    end = time.process_time() + 0.1
    while time.process_time() < end:
        pass
    after = process_cpu_s(os.getpid())
    assert before is not None and after is not None and after >= before + 0.05
    done = subprocess.Popen([sys.executable, "-c", "pass"])
    done.wait()
    assert process_cpu_s(done.pid) is None


def test_meter_groups_processes_by_agent_and_leaves_out_restarted_agents() -> None:
    procs = {name: subprocess.Popen(BUSY) for name in ("Left-1", "Right-2-localizer", "Right-2-tracker", "router")}
    try:
        meter = CpuMeter(["Left", "Right"])
        pids = {name: p.pid for name, p in procs.items()}
        meter.start(pids, cycle=100)
        time.sleep(0.6)
        restarted = subprocess.Popen(BUSY)  # Left-1 "restarted": another pid under the same name
        time.sleep(0.2)
        meter.stop({**pids, "Left-1": restarted.pid}, cycle=140)
        restarted.kill()
        restarted.wait()
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
    s = meter.summary()
    assert s["cycles"] == 40 and s["agents"] == 1 and s["agents_restarted"] == 1
    # Right-2: two processes of ~0.8 s CPU each over 40 cycles (on a loaded machine less)
    assert s["per_agent_cycle_ms"]["mean"] == s["per_agent_cycle_ms"]["max"] > 0.0
    assert s["per_agent_cycle_ms"]["mean"] <= 2 * 1e3 * 1.0 / 40
    assert 0.0 < s["total_cores"] <= os.cpu_count() + 0.5
    assert s["processes"] == 5  # four supervised processes and the deploy itself


def test_meter_without_both_snapshots_reports_nothing() -> None:
    meter = CpuMeter(["Left"])
    assert meter.summary() == {"per_agent_cycle_ms": None, "total_cores": None}
    meter.stop({}, cycle=10)  # no start: nothing measured
    assert meter.summary()["total_cores"] is None
