"""Wait for the message of a given cycle: how a service keeps its inputs in step.

The tracker needs the pose of the percept's cycle, the coordinator the pose
and the world model of it. Waiting for exactly that cycle (for at most a
timeout, then taking the newest) makes a decision depend on the data and not
on which message happened to arrive first, so a seeded fast game replays
the real-time one.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Generic, Protocol, TypeVar


class _HasCycle(Protocol):
    cycle: int


M = TypeVar("M", bound=_HasCycle)


class ByCycle(Generic[M]):
    """The last ``keep`` messages of one stream, by cycle, with a wait for a cycle."""

    def __init__(self, keep: int = 32) -> None:
        self.keep = keep
        self.by_cycle: dict[int, M] = {}
        self.latest: M | None = None
        self._arrived = asyncio.Event()

    def put(self, message: M) -> None:
        self.by_cycle[message.cycle] = message
        if self.latest is None or message.cycle >= self.latest.cycle:
            self.latest = message
        self._arrived.set()
        if len(self.by_cycle) > 2 * self.keep:
            for cycle in sorted(self.by_cycle)[: -self.keep]:
                del self.by_cycle[cycle]

    async def wait_for(self, cycle: int, timeout_s: float) -> tuple[M | None, bool]:
        """(the message of ``cycle``, True), or (the newest one, False) after ``timeout_s``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while cycle not in self.by_cycle:
            remaining = deadline - loop.time()
            if remaining <= 0:
                return self.latest, False
            self._arrived.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._arrived.wait(), remaining)
        return self.by_cycle[cycle], True
