"""Integration: on the live rcssservermj (sync mode) one T1 walks 1.5 m
forward and then turns 90 deg without falling, moved only by its joints
(the beam before the start is the only placement), with the tuned walk
closed-loop on the server's gyro and accelerometer. Speeds are measured by
``python -m services.motion.live``, not asserted here."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj", reason="rcssservermj is not installed (pip install -e '.[mujoco]')")
pytest.importorskip("scipy")

from shared.geometry import yaw_of_quaternion  # noqa: E402
from services.motion.live import walk_live  # noqa: E402
from services.motion.walk import Walk, load_params  # noqa: E402

pytestmark = pytest.mark.integration

FORWARD = (0.5, 4.5)   # s: walking forward at the walk's top speed
TURN = (5.0, 8.0)      # s: turning left at the walk's top rate


def test_t1_walks_1_5_m_and_turns_90_degrees_on_the_server(tmp_path):
    walk = Walk(load_params())
    vx, w = walk.p.vx_max, walk.p.omega_max

    def schedule(t):
        if FORWARD[0] <= t < FORWARD[1]:
            return (vx, 0.0, 0.0)
        if TURN[0] <= t < TURN[1]:
            return (0.0, 0.0, w)
        return (0.0, 0.0, 0.0)

    live = walk_live(schedule, 9.0, walk, beam=(-8.0, 0.0, 0.0), workdir=tmp_path)
    pos, quat = live["pos"][1:], live["quat"][1:]
    up = 1.0 - 2.0 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)
    assert up.min() > 0.8 and pos[:, 2].min() > 0.45, "the T1 fell"
    at_turn = int(TURN[0] / 0.02)
    forward = pos[at_turn, 0] - pos[0, 0]
    assert forward >= 1.5, f"walked {forward:.2f} m"
    yaw = np.unwrap([yaw_of_quaternion(q) for q in quat])
    turned = math.degrees(yaw[-1] - yaw[at_turn])
    assert turned >= 90.0, f"turned {turned:.0f} deg"


def test_t1_laid_on_its_front_and_on_its_back_gets_up_on_the_server():
    """The monitor lays the robot down (move3d, a scene set-up); the motion core notices the fall from its
    IMU and gets up with its own joints within the rules' 15 s on the ground."""
    import asyncio

    from bench.walk import AGENT, TEAM, Bench, getup
    from services.motion.core import MotionCore
    from services.motion.live import open_monitor, sync_server
    from shared.framing import write_frame

    async def session(aport, mport):
        monitor, mtask = await open_monitor(mport)
        reader, writer = await asyncio.open_connection("127.0.0.1", aport)
        try:
            write_frame(writer, f"(init T1 {TEAM} {AGENT.unum})".encode())
            await writer.drain()
            b = Bench(reader, writer, monitor, MotionCore())
            await b.read()
            await b.beam(-5.0, 0.0, 0.0, settle_s=2.0)
            stand_z = float(b.pos[2])
            rng = np.random.default_rng(3)
            return {side: await getup(b, rng, side, 1, stand_z) for side in ("front", "back")}
        finally:
            writer.close()
            monitor.close()
            mtask.cancel()

    with sync_server() as (aport, mport):
        result = asyncio.run(session(aport, mport))
    assert result["front"]["success_fraction"] == 1.0, result
    assert result["back"]["success_fraction"] == 1.0, result
