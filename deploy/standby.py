"""A standby interpreter: a process that has imported every service and waits to become one (fast restarts).

Starting a service process costs seconds on a loaded 2-core machine, almost
all of it importing numpy, scipy (through filterpy) and zenoh; a restarted
localizer would miss its 2 s of game time on that alone. The
:class:`~deploy.supervisor.Supervisor` therefore keeps one standby
(``python -m deploy.standby``) started ahead of time: it imports the
services' modules, says ``ready`` on stdout (a pipe to the supervisor), then
blocks on one line of stdin. To restart a process
the supervisor writes the job there as JSON ``{"args": [...], "log":
path, "env": {...}, "cwd": dir}``: the standby points its stdout and stderr at the log,
sets the environment, and runs ``apollo3d <args>`` in place, so it *is* the
restarted process (same pid, own process group). End of input without a job:
it exits 0.

No Zenoh session is opened before the job (``os.fork`` is never used
either), so nothing of the standby's start leaks into the service.
"""

from __future__ import annotations

import importlib
import json
import os
import sys


def preload() -> None:
    """Import what every service needs (the slow part of a start)."""
    for module in ("numpy", "zenoh", "deploy.cli"):
        importlib.import_module(module)
    from deploy.registry import SERVICES

    for entry in SERVICES.values():
        entry.load()
    # The localizer's line distance maps take a CPU second or more: cache both team frames now.
    from services.localizer.observation import field_geometry
    from shared.field import field_by_name

    simspark = field_by_name("simspark")
    for side in ("left", "right"):
        field_geometry(simspark.in_team_frame(side))


def main() -> int:
    preload()
    # The supervisor waits for this line before it hands out a job (stdout is its pipe until then).
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    line = sys.stdin.readline()
    if not line.strip():
        return 0
    job = json.loads(line)
    args = [str(a) for a in job["args"]]
    sys.stdout.flush()
    sys.stderr.flush()
    log = os.open(job["log"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.dup2(log, 1)
    os.dup2(log, 2)
    os.close(log)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    os.environ.update({str(k): str(v) for k, v in job.get("env", {}).items()})
    if job.get("cwd"):
        os.chdir(job["cwd"])
    sys.argv = ["apollo3d", *args]
    from deploy.cli import main as cli_main

    return cli_main(args)


if __name__ == "__main__":
    sys.exit(main())
