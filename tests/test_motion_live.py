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
