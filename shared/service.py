"""The lifecycle every service shares: one Zenoh session per process, tokens, status, stop.

A :class:`Service` is an asyncio object with a ``main()`` coroutine. It never
opens a Zenoh session itself: :func:`run_services` opens one per process,
hands it to every service that process hosts and always closes it (a session
left open hangs the interpreter at exit). So the deploy can run each service
as its own OS process or several of one agent in one process without any code
change: that is location transparency.

Zenoh callbacks run on Zenoh's own threads. :class:`Inbox` hands their bytes
to the event loop with ``loop.call_soon_threadsafe`` and decodes them there;
a payload that does not decode is counted (``decode_errors``), logged at a
limited rate, and dropped, never raised into the service.

Services of one process that publish and subscribe to each other do not go
through Zenoh's threads: every publisher is declared for remote destinations
only and every subscriber for remote origins only (Zenoh's ``Locality``),
and the process's :class:`LocalBus` hands the message object itself to the
local subscribers on the event loop. Remote subscribers (other processes,
other hosts, evaluation tools) still get every message through Zenoh. On a
small machine this matters: each Zenoh delivery costs a thread hand-off and a
loop wake-up (about 0.3 ms of CPU measured here), while a local hand-off is a
``loop.call_soon``.

Stopping: SIGINT or SIGTERM cancels every service task; services clean up in
``finally`` blocks; the session is closed last. The whole stop takes well
under a second.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import gc
import json
import logging
import os
import signal
import sys
import time
from typing import Any, Callable, ClassVar, Iterable

from shared import keys
from shared.config import ZenohSettings, zenoh_config
from shared.schemas import Message, SchemaError, ServiceStatus, decode

__all__ = ["Service", "Inbox", "LocalBus", "Publisher", "run_services", "setup_logging", "RateLimitedLog"]

STATUS_PERIOD_S = 1.0
#: how long a new publisher puts every message before trusting Zenoh's matching status (s)
MATCHING_SETTLE_S = 1.0


# --- logging --------------------------------------------------------------------


class _JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        out = {
            "t": round(record.created, 3),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        extra = getattr(record, "fields", None)
        if extra:
            out.update(extra)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def setup_logging(level: str = "info") -> None:
    """Structured (one JSON object per line) logs on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_JsonFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


class RateLimitedLog:
    """Logs the first occurrence of each kind of problem, then at most once per ``period_s``.

    The suppressed count is reported with the next message, so nothing is hidden
    but a flood of identical errors cannot fill the disk.
    """

    def __init__(self, logger: logging.Logger, period_s: float = 5.0) -> None:
        self._log = logger
        self._period = period_s
        self._last: dict[str, float] = {}
        self._suppressed: collections.Counter[str] = collections.Counter()

    def warning(self, kind: str, msg: str, **fields: Any) -> None:
        now = time.monotonic()
        last = self._last.get(kind)
        if last is not None and now - last < self._period:
            self._suppressed[kind] += 1
            return
        self._last[kind] = now
        suppressed = self._suppressed.pop(kind, 0)
        if suppressed:
            fields["suppressed"] = suppressed
        self._log.warning(msg, extra={"fields": {"kind": kind, **fields}})


# --- the inbox: Zenoh thread -> event loop ------------------------------------------


class Inbox:
    """Samples of one subscription, decoded on the event loop.

    With a ``handler`` each valid message is passed to it on the loop as it
    arrives; without one, messages queue (at most ``maxsize``; the oldest is
    dropped and counted beyond that) for :meth:`get`. ``latest`` keeps only
    the newest message, for state that supersedes itself (a pose, a clock).
    """

    def __init__(
        self,
        service: "Service",
        key: str,
        schema: type | None,
        handler: Callable[[Any], None] | None,
        maxsize: int,
    ) -> None:
        self.key = key
        self._service = service
        self._schema = schema
        self._handler = handler
        self._queue: collections.deque = collections.deque(maxlen=maxsize)
        self._waiter: asyncio.Future | None = None
        self.received = 0
        self.dropped = 0
        self._subscriber = None

    # Runs on the event loop (scheduled from Zenoh's thread).
    def _deliver(self, key: str, payload: bytes) -> None:
        self.received += 1
        svc = self._service
        if self._schema is None:
            message: Any = payload
        else:
            try:
                message = decode(payload, self._schema)
            except SchemaError as exc:
                svc.count("decode_errors")
                svc.errors.warning(
                    f"decode:{self.key}", "dropped a payload that does not decode", key=key, error=str(exc)
                )
                return
        self._accept(key, message)

    # Runs on the event loop: a message object from a service of the same process.
    def _deliver_local(self, key: str, message: Any) -> None:
        if self._schema is None:
            self._deliver(key, message.encode() if isinstance(message, Message) else message)
            return
        if not isinstance(message, self._schema):
            self._deliver(key, message.encode() if isinstance(message, Message) else bytes(message))
            return
        self.received += 1
        self._accept(key, message)

    def _accept(self, key: str, message: Any) -> None:
        svc = self._service
        if self._handler is not None:
            try:
                self._handler(message)
            except Exception as exc:  # a bug in one handler must not stop the service
                svc.count("handler_errors")
                svc.last_error = f"{type(exc).__name__}: {exc}"
                svc.errors.warning(
                    f"handler:{self.key}", "handler failed", key=key, error=svc.last_error
                )
            return
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
            svc.count("inbox_dropped")
        self._queue.append(message)
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    async def get(self) -> Any:
        """The next message (waits for one)."""
        while not self._queue:
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None
        return self._queue.popleft()

    def get_nowait(self) -> Any | None:
        """The next message, or None when none is waiting."""
        return self._queue.popleft() if self._queue else None

    def drain(self) -> list[Any]:
        """Every waiting message, oldest first."""
        items = list(self._queue)
        self._queue.clear()
        return items

    def __len__(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        if self._subscriber is not None:
            with contextlib.suppress(Exception):
                self._subscriber.undeclare()
            self._subscriber = None


class LocalBus:
    """The subscriptions of one process's services, for same-process delivery.

    Matching uses Zenoh's own key-expression intersection, computed once per
    (publisher key, subscription) pair.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self._inboxes: list[Inbox] = []
        self._matches: dict[str, list[Inbox]] = {}

    def add(self, inbox: Inbox) -> None:
        self._inboxes.append(inbox)
        self._matches.clear()

    def remove(self, inbox: Inbox) -> None:
        if inbox in self._inboxes:
            self._inboxes.remove(inbox)
            self._matches.clear()

    def matching(self, key: str) -> list[Inbox]:
        found = self._matches.get(key)
        if found is None:
            import zenoh

            pub_key = zenoh.KeyExpr(key)
            found = [i for i in self._inboxes if zenoh.KeyExpr(i.key).intersects(pub_key)]
            self._matches[key] = found
        return found

    def deliver(self, key: str, message: Any) -> None:
        for inbox in self.matching(key):
            self.loop.call_soon(inbox._deliver_local, key, message)


class Publisher:
    """Puts messages on one key: to other processes through Zenoh, to this process through its bus."""

    def __init__(self, service: "Service", key: str) -> None:
        import zenoh

        self.key = key
        self._service = service
        self._bus = service.bus
        self._pub = service.session.declare_publisher(key, allowed_destination=zenoh.Locality.REMOTE)
        self.sent = 0
        self.skipped_remote = 0
        # A new publisher learns of existing remote subscribers asynchronously (a few ms):
        # until then its matching status reads False, so it publishes regardless.
        self._trust_matching_after = time.monotonic() + MATCHING_SETTLE_S

    def put(self, message: Message | bytes) -> None:
        if isinstance(message, (bytes, bytearray)):
            self._pub.put(message)
        elif self._pub.matching_status.matching or time.monotonic() < self._trust_matching_after:
            self._pub.put(message.encode())
        else:
            # No subscriber in another process (Zenoh's matching status, remote only): the
            # encoding would be thrown away. Same-process subscribers get the object below.
            self.skipped_remote += 1
        if self._bus is not None:
            self._bus.deliver(self.key, message)
        self.sent += 1

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._pub.undeclare()


# --- the service ---------------------------------------------------------------------


class Service:
    """Base class of every service. Subclasses set ``name`` and write ``main()``.

    ``team``/``unum`` place it: both set for a per-agent service, only
    ``team`` for a team-wide one, neither for a game-level one. That choice
    decides its liveliness and status keys.
    """

    name: ClassVar[str] = "service"
    #: declare the liveliness token when the service starts; a service that is only
    #: useful once something happened (a first server frame) declares it itself
    alive_at_start: ClassVar[bool] = True

    def __init__(self, team: str | None = None, unum: int | None = None) -> None:
        self.team = team
        self.unum = unum
        self.session: Any = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.counters: collections.Counter[str] = collections.Counter()
        self.gauges: dict[str, float] = {}
        self.last_error = ""
        self.log = logging.getLogger(self.instance)
        self.errors = RateLimitedLog(self.log)
        self._inboxes: list[Inbox] = []
        self._publishers: list[Publisher] = []
        self._queryables: list[Any] = []
        self.bus: LocalBus | None = None
        self._token = None
        self._started = time.monotonic()

    @property
    def instance(self) -> str:
        """A readable name of this instance: ``Apollo3D/3/localizer``."""
        parts = [p for p in (self.team, str(self.unum) if self.unum else None, self.name) if p]
        return "/".join(parts)

    # --- helpers for subclasses ---------------------------------------------------
    def count(self, counter: str, n: int = 1) -> None:
        self.counters[counter] += n

    def subscribe(
        self,
        key: str,
        schema: type | None = None,
        handler: Callable[[Any], None] | None = None,
        maxsize: int = 256,
    ) -> Inbox:
        """Subscribe to ``key``; messages are decoded as ``schema`` (None: raw bytes)."""
        inbox = Inbox(self, key, schema, handler, maxsize)
        loop = self.loop
        assert loop is not None, "subscribe() is for use inside main()"

        def on_sample(sample) -> None:  # on a Zenoh thread: never block here
            try:
                loop.call_soon_threadsafe(inbox._deliver, str(sample.key_expr), sample.payload.to_bytes())
            except RuntimeError:  # the loop is closing
                pass

        import zenoh

        inbox._subscriber = self.session.declare_subscriber(key, on_sample, allowed_origin=zenoh.Locality.REMOTE)
        self._inboxes.append(inbox)
        if self.bus is not None:
            self.bus.add(inbox)
        return inbox

    def publisher(self, key: str) -> Publisher:
        pub = Publisher(self, key)
        self._publishers.append(pub)
        return pub

    def answer(self, key: str, latest: Callable[[], Message | None]) -> None:
        """Answer every Zenoh query on ``key`` with ``latest()`` (no reply while it is None).

        ``latest`` runs on a Zenoh thread: it must only read a reference the
        event loop replaces (an immutable message), never change state.
        """

        def on_query(query) -> None:
            message = latest()
            if message is not None:
                with contextlib.suppress(Exception):  # the querier may be gone already
                    query.reply(key, message.encode())

        self._queryables.append(self.session.declare_queryable(key, on_query))

    async def ask(self, key: str, schema: type, timeout_s: float) -> Any | None:
        """The first reply to a Zenoh query on ``key`` that decodes as ``schema``; None when none came in ``timeout_s``.

        Zenoh's ``get`` hands replies over on a blocking channel, so it is read
        in a worker thread and the event loop keeps running meanwhile.
        """

        def first_reply() -> bytes | None:
            for reply in self.session.get(key, timeout=timeout_s):
                if reply.ok is not None:
                    return reply.ok.payload.to_bytes()
            return None

        payload = await asyncio.to_thread(first_reply)
        if payload is None:
            return None
        try:
            return decode(payload, schema)
        except SchemaError as exc:
            self.count("decode_errors")
            self.errors.warning(f"decode:{key}", "dropped a reply that does not decode", key=key, error=str(exc))
            return None

    def declare_alive(self) -> None:
        """Declare this service's liveliness token (once; :attr:`alive_at_start` does it at start)."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(keys.alive_key(self.team, self.unum, self.name))

    def status(self) -> ServiceStatus:
        return ServiceStatus(
            service=self.name,
            instance=self.instance,
            pid=os.getpid(),
            uptime_s=time.monotonic() - self._started,
            counters=dict(self.counters),
            gauges=dict(self.gauges),
            last_error=self.last_error,
        )

    async def main(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    # --- lifecycle (called by run_services) ---------------------------------------
    async def _run(self, session, bus: LocalBus | None = None) -> None:
        self.session = session
        self.bus = bus
        self.loop = asyncio.get_running_loop()
        status_pub = self.publisher(keys.status_key(self.team, self.unum, self.name))
        if self.alive_at_start:
            self.declare_alive()
        self.log.info("started", extra={"fields": {"pid": os.getpid()}})
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._status_loop(status_pub))
                await self.main()
                raise _MainReturned()
        except* _MainReturned:
            pass
        finally:
            with contextlib.suppress(Exception):
                status_pub.put(self.status())
            self._close()
            self.log.info("stopped", extra={"fields": {"counters": dict(self.counters)}})

    async def _status_loop(self, pub: Publisher) -> None:
        while True:
            await asyncio.sleep(STATUS_PERIOD_S)
            pub.put(self.status())

    def _close(self) -> None:
        for inbox in self._inboxes:
            if self.bus is not None:
                self.bus.remove(inbox)
            inbox.close()
        for pub in self._publishers:
            pub.close()
        for queryable in self._queryables:
            with contextlib.suppress(Exception):
                queryable.undeclare()
        self._queryables.clear()
        if self._token is not None:
            with contextlib.suppress(Exception):
                self._token.undeclare()
            self._token = None


class _MainReturned(Exception):
    """A service's main() returned: stop its helper tasks."""


class _StopRequested(Exception):
    """SIGINT/SIGTERM: stop every service of the process."""


async def run_services(
    services: Iterable[Service],
    zenoh_settings: ZenohSettings,
    stop: asyncio.Event | None = None,
    install_signal_handlers: bool = True,
) -> None:
    """Run ``services`` on one Zenoh session until they end or ``stop`` is set (or a signal)."""
    import zenoh

    services = list(services)
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    if install_signal_handlers:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
    session = zenoh.open(zenoh_config(zenoh_settings))
    # Everything imported and built so far lives as long as the process: out of the collector's
    # sight, a full collection scans only what the services make (about 40 ms less per collection,
    # two late cycles otherwise).
    gc.collect()
    gc.freeze()
    try:

        async def watch_stop() -> None:
            await stop.wait()
            raise _StopRequested()

        async def watch_parent(parent: int) -> None:
            # A supervised process whose deploy died (even by SIGKILL) is re-parented: stop.
            while os.getppid() == parent:
                await asyncio.sleep(0.5)
            logging.getLogger("service").warning("the supervising process is gone; stopping")
            stop.set()

        try:
            async with asyncio.TaskGroup() as tg:
                watcher = tg.create_task(watch_stop())
                parent = os.environ.get("APOLLO3D_PARENT_PID", "")
                parent_watch = tg.create_task(watch_parent(int(parent))) if parent.isdigit() else None
                bus = LocalBus(loop)
                runs = [tg.create_task(s._run(session, bus), name=s.instance) for s in services]
                await asyncio.gather(*runs)
                watcher.cancel()
                if parent_watch is not None:
                    parent_watch.cancel()
        except* _StopRequested:
            pass
    finally:
        if install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(Exception):
                    loop.remove_signal_handler(sig)
        gc.unfreeze()  # a host process (a test) runs on with its objects collectable again
        session.close()
