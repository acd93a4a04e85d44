"""A supervisor of local processes: start, watch, restart with backoff, stop, leave no orphan.

Every child runs in its own process group (``start_new_session``) with its
stdout and stderr in ``<run_dir>/logs/<name>.log``. A child that exits with a
non-zero code (or is killed) while it should be running is restarted after a backoff that doubles up to
``max_backoff_s`` (and resets once a child has stayed up for a while); the
restarts are counted. With ``standbys`` a restart is served by a standby
interpreter that already imported the services (:mod:`deploy.standby`):
it takes a fraction of a second instead of several. :meth:`Supervisor.stop` sends SIGTERM to every group,
waits ``grace_s`` and SIGKILLs what is left, so Ctrl-C leaves nothing behind.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import sys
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
    #: working directory (a server that writes its logs where it runs); empty: the deploy's
    cwd: str = ""
    #: the deploy waits for this process's alive_keys before it starts the next one
    gate: bool = False


@dataclass
class _Child:
    spec: ProcessSpec
    process: asyncio.subprocess.Process | None = None
    started_at: float = 0.0
    restarts: int = 0
    backoff_s: float = 0.0
    exits: list[int] = field(default_factory=list)
    #: time.monotonic() of each exit, in step with ``exits``
    exit_times: list[float] = field(default_factory=list)


class Supervisor:
    def __init__(
        self,
        run_dir: Path,
        initial_backoff_s: float = 0.2,
        max_backoff_s: float = 5.0,
        grace_s: float = 3.0,
        standbys: int = 0,
        standby_delay_s: float = 3.0,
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
        #: how many standby interpreters (deploy.standby) to keep for restarts; a used one is
        #: replaced ``standby_delay_s`` later, not while the restarted process starts
        if standbys < 0:
            raise ValueError(f"standbys must be >= 0, not {standbys}")
        self.standbys = standbys
        self.standby_delay_s = standby_delay_s
        #: standbys that said they have imported everything (of no use before), oldest first
        self._ready: list[asyncio.subprocess.Process] = []
        #: every standby not handed a job yet (for the stop)
        self._unused: set[asyncio.subprocess.Process] = set()
        self._standby_tasks: set[asyncio.Task] = set()
        self._standbys_started = False
        #: restarts served by a standby
        self.standby_restarts = 0

    @property
    def restarts(self) -> int:
        return sum(c.restarts for c in self.children.values())

    def pids(self) -> dict[str, int]:
        return {n: c.process.pid for n, c in self.children.items() if c.process and c.process.returncode is None}

    def running(self, name: str) -> bool:
        """Whether ``name``'s process is running right now (False while it waits for its restart)."""
        proc = self.children[name].process
        return proc is not None and proc.returncode is None

    async def start(self, spec: ProcessSpec) -> None:
        if spec.name in self.children:
            raise ValueError(f"a process named {spec.name!r} is already supervised")
        child = _Child(spec, backoff_s=self.initial_backoff_s)
        self.children[spec.name] = child
        await self._spawn(child)
        self._watchers.append(asyncio.get_running_loop().create_task(self._watch(child), name=f"watch:{spec.name}"))
        if not self._standbys_started:
            self._standbys_started = True
            for _ in range(self.standbys):
                self._schedule_standby(0.0)

    def _env(self, spec_env: dict[str, str]) -> dict[str, str]:
        return {
            **os.environ,
            # Every child carries the run directory, so tools (and tests) can find a game's processes.
            "APOLLO3D_RUN_DIR": str(self.run_dir.resolve()),
            # A child stops by itself when this supervisor dies, even by SIGKILL (no orphans).
            "APOLLO3D_PARENT_PID": str(os.getpid()),
            **spec_env,
        }

    async def _spawn(self, child: _Child) -> None:
        spec = child.spec
        if await self._spawn_from_standby(child):
            return
        logfile = open(self.log_dir / f"{spec.name}.log", "ab")
        try:
            child.process = await asyncio.create_subprocess_exec(
                *spec.argv,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=logfile,
                stderr=asyncio.subprocess.STDOUT,
                env=self._env(spec.env),
                cwd=spec.cwd or None,
                start_new_session=True,
            )
        finally:
            logfile.close()
        child.started_at = time.monotonic()

    def _schedule_standby(self, delay_s: float) -> None:
        task = asyncio.get_running_loop().create_task(self._start_standby(delay_s), name="standby")
        self._standby_tasks.add(task)
        task.add_done_callback(self._standby_tasks.discard)

    async def _start_standby(self, delay_s: float) -> None:
        """Start a standby interpreter (after ``delay_s``) that imports the services and waits for a job."""
        await asyncio.sleep(delay_s)
        if self._stopping:
            return
        logfile = open(self.log_dir / "standby.log", "ab")
        try:
            standby = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "deploy.standby",
                stdin=asyncio.subprocess.PIPE,
                stdout=asyncio.subprocess.PIPE,
                stderr=logfile,
                env=self._env({}),
                start_new_session=True,
            )
        finally:
            logfile.close()
        self._unused.add(standby)
        assert standby.stdout is not None
        # Its one line on stdout: the imports are done. Until then a restart starts cold.
        if await standby.stdout.readline() == b"ready\n":
            self._ready.append(standby)

    async def _spawn_from_standby(self, child: _Child) -> bool:
        """Hand a restart of ``child`` to the standby, if one is up and the command is ``apollo3d ...``."""
        spec = child.spec
        cli = [sys.executable, "-m", "deploy.cli"]
        # Kept for the services (the heavy imports); the router starts fast enough cold.
        if child.process is None or spec.argv[:3] != cli or not spec.alive_keys:
            return False
        while self._ready and self._ready[0].returncode is not None:
            self._unused.discard(self._ready.pop(0))
        if not self._ready:
            return False
        standby = self._ready.pop(0)
        self._unused.discard(standby)
        self._schedule_standby(self.standby_delay_s)
        job = {
            "args": spec.argv[3:],
            "log": str((self.log_dir / f"{spec.name}.log").resolve()),
            "env": spec.env,
            "cwd": spec.cwd,
        }
        assert standby.stdin is not None
        try:
            standby.stdin.write((json.dumps(job) + "\n").encode())
            await standby.stdin.drain()
            standby.stdin.close()
        except (BrokenPipeError, ConnectionResetError):
            return False
        child.process = standby
        child.started_at = time.monotonic()
        self.standby_restarts += 1
        return True

    async def _watch(self, child: _Child) -> None:
        while True:
            assert child.process is not None
            code = await child.process.wait()
            child.exits.append(code)
            child.exit_times.append(time.monotonic())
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
        """Send ``sig`` to one child's process group (tests, chaos, and the liveliness watch's
        restart of a frozen process: a SIGKILL is a crash, so the child is restarted)."""
        proc = self.children[name].process
        if proc is not None and proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)

    async def stop(self) -> None:
        """SIGTERM every process group, wait ``grace_s``, SIGKILL the rest; wait for all."""
        self._stopping = True
        for task in list(self._standby_tasks):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        for standby in self._unused:
            if standby.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(standby.pid, signal.SIGKILL)
                await standby.wait()
        self._unused.clear()
        self._ready.clear()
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
