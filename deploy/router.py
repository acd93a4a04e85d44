"""A Zenoh router as a Python process (there is no standalone zenohd on PyPI).

One router per host; every service of the host is a client of it; routers of
different hosts connect to each other (``--connect``). Multicast scouting is
off so it never finds unrelated Zenoh processes on the network.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal

from shared.config import ZenohSettings, zenoh_config

log = logging.getLogger("router")

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


async def run_router(listen: list[str] | None, connect: list[str] | None = None) -> None:
    import zenoh

    settings = ZenohSettings(mode="router", listen=list(listen or [DEFAULT_LISTEN]), connect=list(connect or []))
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    session = zenoh.open(zenoh_config(settings))
    parent = os.environ.get("APOLLO3D_PARENT_PID", "")
    try:
        log.info("router up", extra={"fields": {"listen": settings.listen, "connect": settings.connect}})
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.5)
            if parent.isdigit() and os.getppid() != int(parent):
                log.warning("the supervising process is gone; stopping")
                break
    finally:
        session.close()
        log.info("router stopped")
