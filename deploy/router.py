"""A Zenoh router as a Python process (there is no standalone zenohd on PyPI).

One router per host; every service of the host is a client of it; routers of
different hosts connect to each other (``--connect``). Multicast scouting is
off so it never finds unrelated Zenoh processes on the network.

With ``access`` (an access file written by :func:`deploy.access.ensure_access`)
the router requires Zenoh ``usrpwd`` authentication of every client and
every other router, and enforces the game's ``access_control`` rules
(default deny). It authenticates itself to the routers it connects to as
the ``router`` principal.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal

from shared.config import ZenohSettings, zenoh_config

from deploy.access import load_access, router_auth

log = logging.getLogger("router")

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def router_config(listen: list[str] | None, connect: list[str] | None = None, access: str | None = None):
    """The ``zenoh.Config`` of a router: its endpoints and, with an access file, authentication and rules."""
    import json

    settings = ZenohSettings(mode="router", listen=list(listen or [DEFAULT_LISTEN]), connect=list(connect or []))
    conf = zenoh_config(settings)
    if access:
        for path, value in router_auth(load_access(access), settings.listen).items():
            conf.insert_json5(path, json.dumps(value))
    return conf


async def run_router(listen: list[str] | None, connect: list[str] | None = None, access: str | None = None) -> None:
    import zenoh

    listen = list(listen or [DEFAULT_LISTEN])
    connect = list(connect or [])
    conf = router_config(listen, connect, access)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    session = zenoh.open(conf)
    parent = os.environ.get("APOLLO3D_PARENT_PID", "")
    try:
        log.info(
            "router up",
            extra={"fields": {"listen": listen, "connect": connect, "access_control": bool(access)}},
        )
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.5)
            if parent.isdigit() and os.getppid() != int(parent):
                log.warning("the supervising process is gone; stopping")
                break
    finally:
        session.close()
        log.info("router stopped")
