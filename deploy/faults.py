"""Surviving faults: restart what froze, tell a router gap from a death, and time every recovery.

The :class:`~deploy.supervisor.Supervisor` already restarts a process that
exits (a crash, a SIGKILL) with backoff. :class:`LivenessWatch` adds what
only liveliness can tell, polling every ``period_s`` (wall seconds):

* **Frozen process.** A process still running whose liveliness tokens (its
  ``alive_keys``) were all declared since it started and have been gone for
  ``grace_s`` is stopped, e.g. by SIGSTOP or a dead lock: it is killed with
  SIGKILL, and the supervisor restarts it (``frozen_restarts``). Zenoh
  drops a frozen process's token only when its transport lease expires
  (10 s by default), so this takes lease + grace. A process that never
  declared its tokens since it started is only slow to start (a loaded
  machine): it is restarted after ``start_timeout_s``.
* **Router gap.** When the router dies, every remote token reads as deleted
  at once and comes back after the router restarts and the clients
  reconnect. That is not every process dying: while the router process is
  down, or while every expected token is missing at once, nothing is
  restarted; the gap is timed from the router's death (or from the moment
  the tokens vanished: the deploy's own link can break too) to every token
  being back (``router_gaps``), and the grace of every process starts again
  after it. If some tokens are back and others are not ``grace_s`` after
  the router's restart, the gap ends there and the frozen rule takes over.
* **Recovery time.** Every outage of a process (its death seen by the
  supervisor, a :meth:`LivenessWatch.kill` by chaos, or a frozen restart)
  is timed from the kill or death to the process being *back*: all its
  tokens declared again and each per-agent service it hosts producing
  again (a new percept, pose, world model or action after the outage, seen
  by an :class:`OutputProbe`). Times are in game seconds (server cycles x
  0.02 s, from the deploy's clock at the kill to the cycle of the first new
  output) and in wall seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import statistics
import time
from dataclasses import dataclass
from typing import Any

from shared import keys
from shared.schemas import Action, Percept, Pose, SchemaError, WorldModel, decode

from deploy.supervisor import Supervisor

log = logging.getLogger("deploy.faults")

CYCLE_S = 0.02
#: the deploy's router process (one host); with several hosts they are "router-<host>"
ROUTER = "router"


def is_router(name: str) -> bool:
    return name == ROUTER or name.startswith(ROUTER + "-")

#: per-agent service -> (its output key function, the message it puts there)
SERVICE_OUTPUTS = {
    "agent_io": (keys.percept, Percept),
    "localizer": (keys.pose, Pose),
    "tracker": (keys.world, WorldModel),
    "coordinator": (keys.action, Action),
}


def agent_service(alive_key: str) -> tuple[str, int, str] | None:
    """``apollo3d/<team>/agent/<unum>/alive/<svc>`` -> (team, unum, svc); None for any other key."""
    parts = alive_key.split("/")
    unum = keys.agent_unum(alive_key)
    if unum is None or len(parts) != 6 or parts[4] != "alive":
        return None
    return parts[1], unum, parts[5]


@dataclass
class Outage:
    """One process down and back: ``cause`` is "exit" (it died), "chaos" (killed on purpose), "frozen"
    (its tokens went while it ran) or "stuck" (never up after a start)."""

    name: str
    cause: str
    down_at: float
    down_cycle: int | None
    back_at: float | None = None
    back_cycle: int | None = None

    @property
    def recovered(self) -> bool:
        return self.back_at is not None

    @property
    def recovery_s(self) -> float | None:
        """Game seconds from the kill (or death) to the first new output, None if unknown."""
        if self.back_cycle is None or self.down_cycle is None:
            return None
        return round(max(0, self.back_cycle - self.down_cycle) * CYCLE_S, 3)

    @property
    def recovery_wall_s(self) -> float | None:
        return round(self.back_at - self.down_at, 3) if self.back_at is not None else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "cause": self.cause,
            "down_cycle": self.down_cycle,
            "back_cycle": self.back_cycle,
            "recovery_s": self.recovery_s,
            "recovery_wall_s": self.recovery_wall_s,
        }


@dataclass
class RouterGap:
    """The router down and every token back: wall seconds and game seconds (the deploy's clock)."""

    down_at: float
    down_cycle: int | None
    #: the router process died (or was killed): not over before it runs again
    router_died: bool = False
    back_at: float | None = None
    back_cycle: int | None = None

    def as_dict(self) -> dict[str, Any]:
        game = None
        if self.back_cycle is not None and self.down_cycle is not None:
            game = round(max(0, self.back_cycle - self.down_cycle) * CYCLE_S, 3)
        return {
            "gap_s": round(self.back_at - self.down_at, 3) if self.back_at is not None else None,
            "gap_game_s": game,
        }


class OutputProbe:
    """Waits for the first message on each output key of a process's per-agent services.

    Declared when the outage starts, so whatever arrives comes from the new
    process; records the cycle of the first message of each key and is
    closed once every key has one. The callbacks run on Zenoh's threads and
    hand over to the event loop.
    """

    def __init__(self, session, loop: asyncio.AbstractEventLoop, alive_keys: list[str]) -> None:
        self.first_cycle: dict[str, int] = {}
        self._subs: list[Any] = []
        self._schemas: dict[str, type] = {}
        for alive in alive_keys:
            found = agent_service(alive)
            if found is None or found[2] not in SERVICE_OUTPUTS:
                continue
            team, unum, svc = found
            key_of, schema = SERVICE_OUTPUTS[svc]
            key = key_of(team, unum)
            self._schemas[key] = schema

            def on_sample(sample, key=key) -> None:
                try:
                    loop.call_soon_threadsafe(self._on_message, key, sample.payload.to_bytes())
                except RuntimeError:  # the loop is closing
                    pass

            self._subs.append(session.declare_subscriber(key, on_sample))

    def _on_message(self, key: str, payload: bytes) -> None:
        if key in self.first_cycle:
            return
        try:
            self.first_cycle[key] = decode(payload, self._schemas[key]).cycle
        except SchemaError:
            pass

    @property
    def done(self) -> bool:
        return len(self.first_cycle) == len(self._schemas)

    @property
    def cycle(self) -> int | None:
        """The cycle by which every output was back (the latest of the first ones)."""
        return max(self.first_cycle.values()) if self.first_cycle else None

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        self._subs.clear()


@dataclass
class _Open:
    outage: Outage
    probe: OutputProbe | None


class LivenessWatch:
    """The deploy's fault handling over liveliness (see the module doc).

    ``monitor`` needs ``alive`` (the set of live token keys) and ``clock``
    (the latest :class:`~shared.schemas.GameClock`, or None); ``session`` is
    the deploy's Zenoh session (for the output probes; None: tokens only).
    """

    def __init__(
        self,
        supervisor: Supervisor,
        monitor,
        session=None,
        grace_s: float = 3.0,
        period_s: float = 0.05,
        start_timeout_s: float = 60.0,
    ) -> None:
        if grace_s <= 0 or period_s <= 0 or start_timeout_s <= 0:
            raise ValueError(
                f"grace_s, period_s and start_timeout_s must be positive, got {grace_s}, {period_s}, {start_timeout_s}"
            )
        self.sup = supervisor
        self.mon = monitor
        self.session = session
        self.grace_s = grace_s
        self.period_s = period_s
        self.start_timeout_s = start_timeout_s
        self.outages: list[Outage] = []
        self.router_gaps: list[RouterGap] = []
        self.frozen_restarts = 0
        self._open: dict[str, _Open] = {}
        self._gap: RouterGap | None = None
        self._missing_since: dict[str, float] = {}
        #: per process, the start time of the run whose tokens were all seen (it was up)
        self._up_start: dict[str, float] = {}
        self._exits_seen = {name: len(c.exits) for name, c in supervisor.children.items()}

    # --- what others call ----------------------------------------------------------------
    def kill(self, name: str, cause: str = "chaos") -> None:
        """SIGKILL process ``name`` now and time its recovery (the router: a timed gap)."""
        if is_router(name):
            self._open_gap(time.monotonic(), router_died=True)
        else:
            self._open_outage(name, cause, time.monotonic())
        self.sup.kill(name, signal.SIGKILL)

    def is_down(self, name: str) -> bool:
        """Whether ``name`` is in an outage (the router: in a gap) right now."""
        return self._gap is not None if is_router(name) else name in self._open

    @property
    def in_gap(self) -> bool:
        return self._gap is not None

    async def run(self) -> None:
        """Poll until cancelled."""
        try:
            while True:
                self.step(time.monotonic())
                await asyncio.sleep(self.period_s)
        finally:
            for entry in self._open.values():
                if entry.probe is not None:
                    entry.probe.close()

    # --- one poll -------------------------------------------------------------------------
    def _cycle(self) -> int | None:
        clock = self.mon.clock
        return clock.cycle if clock is not None else None

    def _watched(self) -> dict[str, list[str]]:
        return {n: c.spec.alive_keys for n, c in self.sup.children.items() if not is_router(n) and c.spec.alive_keys}

    def step(self, now: float) -> None:
        """One look at the supervisor and the tokens: gaps, exits, recoveries, frozen processes."""
        watched = self._watched()
        alive = self.mon.alive
        self._watch_router(now, watched, alive)
        self._watch_exits(now)
        self._watch_recoveries(now, alive)
        if self._gap is None:
            self._watch_frozen(now, watched, alive)

    def _watch_router(self, now: float, watched: dict[str, list[str]], alive: set[str]) -> None:
        all_keys = [k for ks in watched.values() for k in ks]
        routers = {n: c for n, c in self.sup.children.items() if is_router(n)}
        router_down = any(not self.sup.running(n) for n in routers)
        for name, router in routers.items():
            seen = len(router.exits)
            if seen > self._exits_seen.get(name, 0):
                self._exits_seen[name] = seen
                self._open_gap(router.exit_times[-1], router_died=True)
        if self._gap is None and (router_down or (all_keys and not any(k in alive for k in all_keys))):
            # Every token at once: the router (or our own link to it), not every process.
            self._open_gap(now)
        if self._gap is None or router_down:
            return
        if self._gap.router_died and not any(c.started_at > self._gap.down_at for c in routers.values()):
            return  # killed but not reaped yet: its clients' tokens may still read as alive
        # Back when every token of every process not itself down is declared again, or, when some
        # are back but not all, ``grace_s`` after the router's restart: the rest may really be
        # frozen, and the frozen rule takes over.
        waiting = [k for n, ks in watched.items() if n not in self._open for k in ks if k not in alive]
        some_back = any(k in alive for k in all_keys)
        since = max([self._gap.down_at] + [c.started_at for c in routers.values()])
        if not waiting or (some_back and now - since > self.grace_s):
            self._gap.back_at = now
            self._gap.back_cycle = self._cycle()
            log.warning("router gap over", extra={"fields": self._gap.as_dict()})
            self._gap = None
            # The tokens are back: every process's grace starts again from here.
            self._missing_since.clear()

    def _open_gap(self, down_at: float, router_died: bool = False) -> None:
        if self._gap is not None:
            self._gap.router_died |= router_died
            return
        self._gap = RouterGap(down_at, self._cycle(), router_died)
        self.router_gaps.append(self._gap)
        log.warning("router gap: every remote token reads as deleted; waiting for the reconnection")

    def _watch_exits(self, now: float) -> None:
        for name, child in self.sup.children.items():
            if is_router(name):
                continue
            seen = len(child.exits)
            if seen <= self._exits_seen.get(name, 0):
                continue
            self._exits_seen[name] = seen
            if child.exits[-1] != 0:
                self._open_outage(name, "exit", child.exit_times[-1])

    def _open_outage(self, name: str, cause: str, down_at: float) -> None:
        if name in self._open:
            return
        child = self.sup.children[name]
        outage = Outage(name, cause, down_at, self._cycle())
        loop = asyncio.get_running_loop() if self.session is not None else None
        probe = OutputProbe(self.session, loop, child.spec.alive_keys) if loop is not None else None
        self._open[name] = _Open(outage, probe)
        self.outages.append(outage)

    def _watch_recoveries(self, now: float, alive: set[str]) -> None:
        for name in list(self._open):
            entry = self._open[name]
            child = self.sup.children[name]
            # Not back before a process started after the outage runs (not the one we killed).
            if not self.sup.running(name) or child.started_at <= entry.outage.down_at:
                continue
            if not all(k in alive for k in child.spec.alive_keys):
                continue
            if entry.probe is not None and not entry.probe.done:
                continue
            entry.outage.back_at = now
            entry.outage.back_cycle = entry.probe.cycle if entry.probe is not None else None
            if entry.outage.back_cycle is None:
                entry.outage.back_cycle = self._cycle()
            if entry.probe is not None:
                entry.probe.close()
            del self._open[name]
            log.warning("process back", extra={"fields": entry.outage.as_dict()})

    def _watch_frozen(self, now: float, watched: dict[str, list[str]], alive: set[str]) -> None:
        for name, alive_keys in watched.items():
            child = self.sup.children[name]
            if not self.sup.running(name):
                self._missing_since.pop(name, None)
                continue
            if all(k in alive for k in alive_keys):
                self._missing_since.pop(name, None)
                if name not in self._open:
                    # Up since this start (while an outage is open the tokens may be the dead one's).
                    self._up_start[name] = child.started_at
                continue
            if self._up_start.get(name) == child.started_at:
                # It was up and its tokens went: frozen (or its session broke) after the grace.
                since = self._missing_since.setdefault(name, now)
                if now - since > self.grace_s:
                    self._restart_stuck(name, "frozen")
            elif now - child.started_at > self.start_timeout_s:
                # Never up since it started: a slow start on a loaded machine, until the start timeout.
                self._restart_stuck(name, "stuck")

    def _restart_stuck(self, name: str, cause: str) -> None:
        log.warning("the process runs but its tokens are gone: restarting", extra={"fields": {"name": name, "cause": cause}})
        self.frozen_restarts += 1
        self._missing_since.pop(name, None)
        self.kill(name, cause=cause)

    # --- report ---------------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Restarts, frozen restarts, router restarts and gaps, every outage and the recovery times."""
        recovered = [o.recovery_s for o in self.outages if o.recovered and o.recovery_s is not None]
        children = self.sup.children
        return {
            "restarts": sum(c.restarts for n, c in children.items() if not is_router(n)),
            "frozen_restarts": self.frozen_restarts,
            "standby_restarts": self.sup.standby_restarts,
            "router_restarts": sum(c.restarts for n, c in children.items() if is_router(n)),
            "router_gaps": [g.as_dict() for g in self.router_gaps],
            "outages": [o.as_dict() for o in self.outages],
            "unrecovered": sum(1 for o in self.outages if not o.recovered),
            "recovery_s": {
                "median": round(statistics.median(recovered), 3) if recovered else None,
                "max": round(max(recovered), 3) if recovered else None,
            },
        }
