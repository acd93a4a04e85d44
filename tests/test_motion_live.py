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



def _standing_t1(play):
    """Run ``await play(bench, ball)`` for one field player (unum 2: the goalie may lie 30 s) that a fresh
    sync-mode server beamed to (-5, 0) and that stood 2 s; ``ball`` holds the monitor's ball position."""
    import asyncio

    from bench.walk import TEAM, Bench
    from services.motion.core import MotionCore
    from services.motion.live import open_monitor, sync_server
    from shared.framing import write_frame
    from shared.schemas import AgentId

    async def session(aport, mport):
        ball: dict = {}
        monitor, mtask = await open_monitor(mport, ball=ball)
        reader, writer = await asyncio.open_connection("127.0.0.1", aport)
        try:
            agent = AgentId(TEAM, 2, "left")
            write_frame(writer, f"(init T1 {TEAM} {agent.unum})".encode())
            await writer.drain()
            b = Bench(reader, writer, monitor, MotionCore(), agent)
            await b.read()
            await b.beam(-5.0, 0.0, 0.0, settle_s=2.0)
            return await play(b, ball)
        finally:
            writer.close()
            monitor.close()
            mtask.cancel()

    with sync_server() as (aport, mport):
        return asyncio.run(session(aport, mport))

def test_t1_laid_down_is_noticed_and_walks_again_once_the_referee_stands_it_up():
    """In PlayOn the monitor lays the robot on its front (move3d, a scene set-up); the motion core notices
    the fall from its IMU and, its get-up being below the gate, lies flat and still, so that the
    referee's 15 s ground rule stands it up at the touchline; the core then walks from the reset joints.
    (A get-up good enough to play is measured by apollo3d bench walk, in BeforeKickOff.)"""
    from shared.framing import write_frame

    async def play(b, ball):
        core = b.motion
        write_frame(b.monitor, b"(dropBall)")  # play on (rcsssmj 0.2.1 ignores playMode)
        await b.monitor.drain()
        c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
        await b.place(-5.0, 0.0, 0.25, (c, 0.0, s, 0.0))  # on its front
        states, lowest, upright_after = set(), 1.0, None
        for k in range(int(20.0 / 0.02)):
            await b.cycle((0.2, 0.0, 0.0))
            states.add(core.state)
            if core.drops:
                if upright_after is None:
                    upright_after = k
                if k - upright_after > 100:
                    break
            else:
                lowest = min(lowest, float(b.pos[2])) if k > 100 else lowest
        return core, states, lowest, b

    core, states, lowest, b = _standing_t1(play)
    assert core.falls >= 1 and "fallen" in states
    if core.getup.enabled("front"):
        assert core.getups >= 1
    else:
        assert core.getups == 0 and lowest < 0.15  # flat: within the referee's ground rule
        assert core.drops == 1, "the referee did not stand the robot up within 20 s"
        assert not b.fallen and core.state == "walk"  # 2 s after the drop, walking on


def test_t1_kicks_a_still_ball_at_its_kick_spot_at_least_2_m_on_the_server():
    """The robot stands; the monitor places a still ball at the left foot's kick spot (a scene set-up);
    the motion core's kick, moved only by the robot's joints, rolls it at least 2 m within 20 deg."""
    from services.motion import kick as K
    from shared.field import wrap_angle
    from shared.framing import write_frame

    async def play(b, ball):
        core = b.motion
        sx, sy = K.kick_spot(0.0, K.LEFT, core.kick.p, core.walk)
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        bx, by = b.pos[0] + c * sx - s * sy, b.pos[1] + s * sx + c * sy
        write_frame(b.monitor, ("(ball (pos %.3f %.3f %.3f) (vel 0 0 0))" % (bx, by, K.ball_radius())).encode())
        await b.monitor.drain()
        for _ in range(10):
            await b.cycle()
        start = ball["pos"][:2]
        for _ in range(int(1.0 / 0.02)):
            await b.cycle(kick=(3.5, 0.0), kick_foot=K.LEFT)
            if core.state == "kick":
                break
        for _ in range(int(8.0 / 0.02)):
            await b.cycle()
        return core, b, start, ball["pos"][:2]

    core, b, start, end = _standing_t1(play)
    assert core.kicks == 1
    dx, dy = end[0] - start[0], end[1] - start[1]
    assert math.hypot(dx, dy) >= 2.0, f"the ball rolled {math.hypot(dx, dy):.2f} m"
    assert abs(math.degrees(wrap_angle(math.atan2(dy, dx) - b.yaw))) <= 20.0
    assert not b.fallen
