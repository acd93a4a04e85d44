"""A supervisor of local processes: start, watch, restart with backoff, stop, leave no orphan.

Every child runs in its own process group (``start_new_session``) with its
stdout and stderr in ``<run_dir>/logs/<name>.log``. A child that exits with a
non-zero code (or is killed) while it should be running is restarted after a backoff that doubles up to
``max_backoff_s`` (and resets once a child has stayed up for a while); the
restarts are counted. :meth:`Supervisor.stop` sends SIGTERM to every group,
waits ``grace_s`` and SIGKILLs what is left, so Ctrl-C leaves nothing behind.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger("deploy.supervisor")


@dataclass
class ProcessSpec:
    """One supervised command: ``name`` (unique; also the log file's name) and its argv."""

    name: str
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)
    restart: bool = True
    #: the liveliness keys this process declares when healthy
    alive_keys: list[str] = field(default_factory=list)


@dataclass
class _Child:
    spec: ProcessSpec
    process: asyncio.subprocess.Process | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff_s: float = 0.0
    exits: list[int] = field(default_factory=list)


class Supervisor:
    def __init__(
        self,
        run_dir: Path,
        initial_backoff_s: float = 0.2,
        max_backoff_s: float = 5.0,
        grace_s: float = 3.0,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.log_dir = self.run_dir / "logs"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.initial_backoff_s = initial_backoff_s
        self.max_backoff_s = max_backoff_s
        self.grace_s = grace_s
        self.children: dict[str, _Child] = {}
        self._watchers: list[asyncio.Task] = []
        self._stopping = False

    @property
    def restarts(self) -> int:
        return sum(c.restarts for c in self.children.values())

    def pids(self) -> dict[str, int]:
        return {n: c.process.pid for n, c in self.children.items() if c.process and c.process.returncode is None}

    async def start(self, spec: ProcessSpec) -> None:
        if spec.name in self.children:
            raise ValueError(f"a process named {spec.name!r} is already supervised")
        child = _Child(spec, backoff_s=self.initial_backoff_s)
        self.children[spec.name] = child
        await self._spawn(child)
        self._watchers.append(asyncio.get_running_loop().create_task(self._watch(child), name=f"watch:{spec.name}"))

    async def _spawn(self, child: _Child) -> None:
        spec = child.spec
        logfile = open(self.log_dir / f"{spec.name}.log", "ab")
        try:
            # Every child carries the run directory, so tools (and tests) can find a game's processes.
            env = {
                **os.environ,
                "APOLLO3D_RUN_DIR": str(self.run_dir.resolve()),
                # A child stops by itself when this supervisor dies, even by SIGKILL (no orphans).
                "APOLLO3D_PARENT_PID": str(os.getpid()),
                **spec.env,
            }
            child.process = await asyncio.create_subprocess_exec(
                *spec.argv,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=logfile,
                stderr=asyncio.subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        finally:
            logfile.close()
        child.started_at = time.monotonic()

    async def _watch(self, child: _Child) -> None:
        while True:
            assert child.process is not None
            code = await child.process.wait()
            child.exits.append(code)
            # Exit code 0 is a deliberate stop (the simulator after (killsim)); anything else is a crash.
            if self._stopping or not child.spec.restart or code == 0:
                return
            up_for = time.monotonic() - child.started_at
            if up_for > 10.0:
                child.backoff_s = self.initial_backoff_s
            log.warning(
                "process exited; restarting",
                extra={"fields": {"name": child.spec.name, "code": code, "backoff_s": child.backoff_s}},
            )
            await asyncio.sleep(child.backoff_s)
            if self._stopping:
                return
            child.backoff_s = min(child.backoff_s * 2, self.max_backoff_s)
            child.restarts += 1
            await self._spawn(child)

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one child's process group (for tests and chaos)."""
        proc = self.children[name].process
        if proc is not None and proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)

    async def stop(self) -> None:
        """SIGTERM every process group, wait ``grace_s``, SIGKILL the rest; wait for all."""
        self._stopping = True
        live = [c.process for c in self.children.values() if c.process and c.process.returncode is None]
        for proc in live:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + self.grace_s
        for proc in live:
            remaining = max(0.0, deadline - time.monotonic())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(proc.wait(), remaining)
        for proc in live:
            if proc.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                await proc.wait()
            else:
                # The leader is gone; make sure nothing it started lingers in its group.
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(proc.pid, signal.SIGKILL)
        for task in self._watchers:
            task.cancel()
        for task in self._watchers:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._watchers.clear()
