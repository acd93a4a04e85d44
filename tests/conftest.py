"""Shared fixtures: a real Zenoh router process on a free port, and helpers to run services."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.schemas import decode as _decode

REPO = Path(__file__).resolve().parent.parent
FIXTURES = Path(__file__).resolve().parent / "fixtures"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on port {port}")


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "deploy.cli", *args]


def spawn(argv: list[str], log_path: Path, env: dict | None = None) -> subprocess.Popen:
    """Start a process in its own session, output to ``log_path``."""
    log = open(log_path, "ab")
    return subprocess.Popen(
        argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        start_new_session=True, env={**os.environ, **(env or {})},
    )


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode


def processes_with_env(name: str, value: str) -> list[int]:
    """PIDs of live processes whose environment has ``name=value`` (Linux /proc)."""
    needle = f"{name}={value}".encode()
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes()
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if needle in env.split(b"\0") and ") Z " not in stat:
            out.append(int(entry.name))
    return out


class Collector:
    """Decoded messages of one key expression, appended from Zenoh's threads."""

    def __init__(self, session, key: str, schema=None, liveliness: bool = False):
        self.items: list = []
        self.bad = 0

        def on_sample(sample):
            if liveliness:
                self.items.append((str(sample.key_expr), str(sample.kind)))
                return
            try:
                msg = _decode(sample.payload.to_bytes(), schema) if schema else sample.payload.to_bytes()
            except Exception:
                self.bad += 1
                return
            self.items.append((str(sample.key_expr), msg))

        if liveliness:
            self.sub = session.liveliness().declare_subscriber(key, on_sample, history=True)
        else:
            self.sub = session.declare_subscriber(key, on_sample)

    def close(self):
        self.sub.undeclare()


async def wait_until(predicate, timeout_s: float = 60.0, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.05)


@pytest.fixture
def router(tmp_path):
    """A real Zenoh router process; yields its endpoint."""
    port = free_port()
    proc = spawn(cli("router", "--listen", f"tcp/127.0.0.1:{port}"), tmp_path / "router.log")
    try:
        wait_port(port)
        yield f"tcp/127.0.0.1:{port}"
    finally:
        stop(proc)


@pytest.fixture
def zenoh_session(router):
    import zenoh

    from shared.config import ZenohSettings, zenoh_config

    session = zenoh.open(zenoh_config(ZenohSettings(connect=[router])))
    try:
        yield session
    finally:
        session.close()
