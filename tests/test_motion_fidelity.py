"""Integration: the offline T1 (:mod:`services.motion.offline`) is faithful
to the live rcssservermj.

One T1 walks on the real server (``python -m rcsssmj --no-render
--no-realtime``, sync mode) with the tuned walk, closed-loop on the
server's gyro and accelerometer; every joint command it sent is recorded
exactly as the server parses it (the text's numbers, degrees → radians).
The same commands are then replayed open-loop on the offline model from the
same beam, and the two torso paths (the server's ground-truth ``pos``
against the offline model's torso site) must stay within
:data:`PATH_BOUND_M` of each other, the heading within
:data:`YAW_BOUND_DEG`. The server is started and the agent joins after its
first monitor frame exactly as ``tests/test_mujoco_server.py`` does (an
rcsssmj 0.2.1 bug crashes an agent that joins before the first physics
step).

Alignment: the beam and the first joint command travel in one message;
the server performs both before the physics step that follows, so the
offline replay starts from the beam with that command already pending, and
offline row ``j`` is the server's ``j``-th perception after the beam's.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import re

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj", reason="rcssservermj is not installed (pip install -e '.[mujoco]')")
pytest.importorskip("scipy")

from services.motion.evaluate import yaw_of  # noqa: E402
from services.motion.offline import OfflineT1  # noqa: E402
from services.motion.walk import Walk, load_params  # noqa: E402
from shared.framing import read_frame, write_frame  # noqa: E402
from test_mujoco_server import connect_monitor, start_server, stop_server  # noqa: E402

pytestmark = pytest.mark.integration

MAX_FRAME = 1 << 24
BEAM = (-5.0, 1.0, 0.0)           # team frame of the left team: x, y, theta (rad)
STAND_S, WALK_S, CYCLES = 1.0, 4.0, 300
COMMAND = (0.5, 0.0, 0.3)         # m/s, m/s, rad/s: a forward arc
PATH_BOUND_M = 0.05
YAW_BOUND_DEG = 5.0

_NUM = r"(-?[0-9.eE+-]+)"
_GYR = re.compile(rf"\(GYR \(n torso_gyro\) ?\(rt {_NUM} {_NUM} {_NUM}\)\)")
_ACC = re.compile(rf"\(ACC \(n torso_acc\) ?\(a {_NUM} {_NUM} {_NUM}\)\)")
_POS = re.compile(rf"\(pos \(n torso_pos\) ?\(p {_NUM} {_NUM} {_NUM}\)\)")
_QUAT = re.compile(rf"\(quat \(n torso_quat\) ?\(q {_NUM} {_NUM} {_NUM} {_NUM}\)\)")


def _vec(pattern: re.Pattern, text: str) -> np.ndarray:
    m = pattern.search(text)
    assert m is not None, f"no {pattern.pattern[:12]} in the perception"
    return np.array([float(v) for v in m.groups()])


def _encode(names, cmd: np.ndarray) -> tuple[str, np.ndarray]:
    """The joint commands as text, and the numbers exactly as the server reads them."""
    parts = []
    sent = np.zeros_like(cmd)
    for i, name in enumerate(names):
        fields = ["%.4f" % cmd[i, 0], "%.4f" % cmd[i, 1], "%.3f" % cmd[i, 2], "%.3f" % cmd[i, 3], "%.3f" % cmd[i, 4]]
        sent[i] = [float(f) for f in fields]
        parts.append(f"({name} {' '.join(fields)})")
    return "".join(parts), sent


async def _session(server, walk: Walk, names) -> dict:
    monitor = await connect_monitor(server)
    reader, writer = await asyncio.open_connection("127.0.0.1", server.agent_port)
    sent, pos, quat = [], [], []
    beamed = False
    try:
        write_frame(writer, b"(init T1 Fidelity 1)")
        await writer.drain()
        k = 0
        while len(pos) < CYCLES + 1:
            data = await asyncio.wait_for(read_frame(reader, MAX_FRAME), 30.0)
            assert data is not None, "the server closed the agent's connection"
            text = data.decode("ascii")
            if beamed:
                pos.append(_vec(_POS, text))
                quat.append(_vec(_QUAT, text))
            t = k * 0.02
            walk.command(*(COMMAND if STAND_S <= t < STAND_S + WALK_S else (0.0, 0.0, 0.0)))
            gyro = np.radians(_vec(_GYR, text))
            cmd = walk.step(gyro if beamed else None, _vec(_ACC, text) if beamed else None)
            message, numbers = _encode(names, cmd)
            if not beamed:
                message += "(beam %.3f %.3f %.3f)" % (BEAM[0], BEAM[1], math.degrees(BEAM[2]))
                beamed = True
            else:
                k += 1
            sent.append(numbers)
            write_frame(writer, message.encode("ascii"))
            await writer.drain()
    finally:
        writer.close()
        monitor.writer.close()
        monitor.task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await monitor.task
    return {"sent": sent, "pos": np.array(pos), "quat": np.array(quat)}


@pytest.fixture(scope="module")
def live_and_offline(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("rcssservermj-fidelity")
    walk = Walk(load_params())
    walk.reset(np.zeros(len(walk.t1.actuators)))
    server = start_server(workdir)
    try:
        live = asyncio.run(_session(server, walk, walk.t1.actuators))
    finally:
        stop_server(server)
    sim = OfflineT1()
    sim.reset(BEAM[0], BEAM[1], BEAM[2])
    sim._pending = np.asarray(live["sent"][0])  # beam and first command act in the same step
    pos, quat = [], []
    for cmd in live["sent"][1:]:
        sim.cycle(cmd)
        p, q = sim.torso_pose()
        pos.append(p)
        quat.append(q)
    return live, {"pos": np.array(pos), "quat": np.array(quat)}


def test_offline_replay_follows_the_live_server(live_and_offline):
    live, off = live_and_offline
    n = min(len(live["pos"]), len(off["pos"]))
    assert n >= CYCLES - 1
    lp, op = live["pos"][1:n], off["pos"][: n - 1]
    # the live robot really walked, upright (so the bound says something)
    assert np.linalg.norm(lp[-1, :2] - lp[0, :2]) > 0.8
    assert lp[:, 2].min() > 0.45
    err = np.linalg.norm(lp[:, :2] - op[:, :2], axis=1)
    dyaw = np.array([math.degrees(math.remainder(yaw_of(a) - yaw_of(b), 2 * math.pi))
                     for a, b in zip(live["quat"][1:n], off["quat"][: n - 1])])
    print(json.dumps({"fidelity": {"cycles": int(n - 1), "max_path_m": round(float(err.max()), 4),
                                   "final_path_m": round(float(err[-1]), 4),
                                   "max_height_m": round(float(np.abs(lp[:, 2] - op[:, 2]).max()), 4),
                                   "max_yaw_deg": round(float(np.abs(dyaw).max()), 2),
                                   "walked_m": round(float(np.linalg.norm(lp[-1, :2] - lp[0, :2])), 3)}}))
    assert err.max() < PATH_BOUND_M
    assert np.abs(dyaw).max() < YAW_BOUND_DEG
