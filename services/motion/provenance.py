"""Where a tuned parameter file came from: the commit, the date and the versions of what produced it."""

from __future__ import annotations

import datetime as dt
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = ["provenance"]

ROOT = Path(__file__).resolve().parents[2]


def provenance() -> dict:
    """``{"date", "commit", "versions": {rcsssmj, mujoco, cma}}`` for a tuner's history entry (a version
    that is not installed reads as null; outside a git checkout the commit is empty)."""
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    versions = {}
    for name in ("rcsssmj", "mujoco", "cma"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {"date": dt.date.today().isoformat(), "commit": commit, "versions": versions}
