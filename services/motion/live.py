"""The walk against the live rcssservermj: one T1 agent in sync mode.

Starts ``python -m rcsssmj --no-render --no-realtime`` (sync: the figures
do not depend on CPU speed) on free ports in a scratch directory, connects
a monitor first (the agent joins only after its first frame: rcsssmj
0.2.1's audio state crashes an agent that joins before the first physics
step; the monitor is read continuously, as a monitor that stops reading
stalls the server), then one agent that beams and answers every perception
with the walk's joint commands, closed-loop on the server's gyro and
accelerometer. Records the server's ground-truth torso pose per perception
(for evaluation only) and every command exactly as the server parses it.

    python -m services.motion.live --vx 0.7 --seconds 12 --json

Alignment with :mod:`.offline`: the beam and the first joint command travel
in one message and act in the same physics step, so replaying ``sent``
offline starts from the beam with ``sent[0]`` pending; ``pos[j]`` is the
``j``-th perception after the beam's reply (``pos[0]`` still shows the
robot before the beam).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from services.agent_io.mujoco_percept import parse_mujoco_perception
from services.motion.core import encode
from services.motion.walk import Walk, load_params
from shared.framing import read_frame, write_frame
from shared.schemas import AgentId

MAX_FRAME = 1 << 24
_AGENT = AgentId("Motion", 1, "left")


def _read(data: bytes):
    """The perception's gyro (deg/s), accelerometer (m/s^2) and the server's torso truth (position, quaternion)."""
    parsed = parse_mujoco_perception(data, _AGENT)
    truth = parsed.truth or {}
    if "torso_xyz" not in truth or "torso_quat" not in truth:
        raise ValueError("perception without the torso's truth (pos, quat)")
    p = parsed.percept
    return np.array(p.gyro_dps), np.array(p.acc_mps2), np.array(truth["torso_xyz"]), np.array(truth["torso_quat"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _monitor(reader: asyncio.StreamReader, first: asyncio.Event, ball: dict | None = None) -> None:
    from services.mujoco_monitor.rsmp import RSMPError, ball_position

    while True:
        data = await read_frame(reader, MAX_FRAME)
        if data is None:
            return
        first.set()
        if ball is not None:
            try:
                pos = ball_position(data)
            except RSMPError:
                pos = None
            if pos is not None:
                ball["pos"] = pos


async def _session(aport: int, mport: int, walk: Walk, schedule, cycles: int, beam) -> dict:
    mwriter, mtask = await open_monitor(mport)
    reader, writer = await asyncio.open_connection("127.0.0.1", aport)
    sent, pos, quat = [], [], []
    beamed = False
    try:
        write_frame(writer, b"(init T1 Motion 1)")
        await writer.drain()
        k = 0
        while len(pos) < cycles + 1:
            data = await asyncio.wait_for(read_frame(reader, MAX_FRAME), 30.0)
            if data is None:
                raise RuntimeError("the server closed the agent's connection")
            gyro, acc, xyz, q = _read(data)
            if beamed:
                pos.append(xyz)
                quat.append(q)
            walk.command(*schedule(k * 0.02))
            if beamed:
                cmd = walk.step(np.radians(gyro), acc)
            else:
                cmd = walk.step(None)
            message, numbers = encode(walk.t1.actuators, cmd, parsed=True)
            if not beamed:
                message += "(beam %.3f %.3f %.3f)" % (beam[0], beam[1], math.degrees(beam[2]))
                beamed = True
            else:
                k += 1
            sent.append(numbers)
            write_frame(writer, message.encode("ascii"))
            await writer.drain()
    finally:
        writer.close()
        mwriter.close()
        mtask.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await mtask
    return {"sent": sent, "pos": np.array(pos), "quat": np.array(quat)}


@contextlib.contextmanager
def sync_server(workdir: Path | None = None):
    """A fresh ``rcsssmj --no-render --no-realtime`` (sync mode) on free ports; yields (agent port, monitor
    port) and stops the server (SIGINT, then SIGKILL after 10 s) on the way out. Its output goes to
    ``server.out`` in ``workdir`` (default a scratch directory)."""
    with tempfile.TemporaryDirectory(prefix="rcssservermj-") as tmp:
        wd = Path(workdir or tmp)
        aport, mport = _free_port(), _free_port()
        with open(wd / "server.out", "ab") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "rcsssmj", "--no-render", "--no-realtime", "--aport", str(aport), "--mport", str(mport)],
                cwd=wd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
            try:
                yield aport, mport
            finally:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
                    try:
                        proc.wait(10.0)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()


async def open_monitor(mport: int, timeout_s: float = 30.0, ball: dict | None = None):
    """Connect a monitor and read it continuously (a monitor that stops reading stalls the server);
    returns (writer, reader task) once the first frame came (agents may join from then on). With
    ``ball`` the reader keeps the ball's position (global frame, m) under ``ball["pos"]``."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            mreader, mwriter = await asyncio.open_connection("127.0.0.1", mport)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError("rcssservermj's monitor port never opened") from None
            await asyncio.sleep(0.05)
    first = asyncio.Event()
    mtask = asyncio.create_task(_monitor(mreader, first, ball))
    await asyncio.wait_for(first.wait(), timeout_s)
    return mwriter, mtask


def walk_live(schedule, seconds: float, walk: Walk | None = None, beam=(-5.0, 1.0, 0.0),
              workdir: Path | None = None) -> dict:
    """Walk ``schedule(t) -> (vx, vy, ω)`` for ``seconds`` on a fresh live server."""
    walk = walk or Walk(load_params())
    walk.reset(np.zeros(len(walk.t1.actuators)))  # the server's beam leaves every joint at 0
    cycles = int(round(seconds / 0.02))
    with sync_server(workdir) as (aport, mport):
        return asyncio.run(_session(aport, mport, walk, schedule, cycles, beam))


def main(argv=None) -> int:
    import argparse
    import json

    from services.motion.evaluate import speed
    from shared.geometry import yaw_of_quaternion

    ap = argparse.ArgumentParser(description="the walk on the live rcssservermj (sync mode), measured from the server's truth")
    ap.add_argument("--vx", type=float, default=0.0)
    ap.add_argument("--vy", type=float, default=0.0)
    ap.add_argument("--omega", type=float, default=0.0)
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--params", default=None)
    a = ap.parse_args(argv)
    cmd = (a.vx, a.vy, a.omega)
    live = walk_live(lambda t: cmd if t >= 0.5 else (0.0, 0.0, 0.0), a.seconds, Walk(load_params(a.params)))
    pos, quat = live["pos"][1:], live["quat"][1:]
    yaw = np.unwrap([yaw_of_quaternion(q) for q in quat])
    up = 1.0 - 2.0 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)
    fallen = np.nonzero((up < 0.5) | (pos[:, 2] < 0.35))[0]
    r = {"pos": pos, "yaw": yaw}
    v = speed(r, min(4.0, a.seconds / 3), a.seconds)
    print(json.dumps({"server": "rcssservermj (sync)", "command": cmd, "seconds": a.seconds,
                      "fell_s": None if len(fallen) == 0 else round(float(fallen[0]) * 0.02, 2),
                      "vx_mps": round(v[0], 3), "vy_mps": round(v[1], 3), "turn_dps": round(math.degrees(v[2]), 1),
                      "window_s": [round(min(4.0, a.seconds / 3), 2), a.seconds]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
