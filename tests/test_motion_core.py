"""The T1 motion core in the offline model: a kick asked once is played once the walk has stopped."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj")


def test_a_kick_asked_once_while_walking_is_played_after_the_stop():
    from services.motion.core import KICK_COMMIT_S, MotionCore
    from services.motion.offline import OfflineT1
    from shared.robots import T1
    from shared.schemas import AgentId, Percept

    sim = OfflineT1()
    core = MotionCore(T1)
    if core.kick is None:
        pytest.skip(core.kick_error)
    joint_of = dict(zip(T1.actuators, T1.joints))
    names = [joint_of[a] for a in sim.actuators]
    agent = AgentId("Offline", 2, "left")
    obs = sim.reset()
    core.restart(beamed=True)
    states = []
    for k in range(int(8.0 / 0.02)):
        p = Percept(agent, k, k * 0.02, 0.0, "PlayOn", joints_rad={n: math.radians(v) for n, v in zip(names, obs.q_deg)},
                    gyro_dps=tuple(obs.gyro_dps), acc_mps2=tuple(obs.acc))
        kick = (3.5, 0.0) if k == 100 else None  # asked in one cycle only, at 0.4 m/s
        text = core.step(p, (0.4, 0.0, 0.0), (0.0, 0.0), kick=kick, kick_foot="right")
        obs = sim.cycle(np.array([[float(v) for v in part.split()[1:]] for part in text[1:-1].split(")(")]))
        states.append(core.state)
    first = states.index("kick")
    assert 100 < first <= 100 + KICK_COMMIT_S / 0.02 and core.kicks == 1
    assert core.kick.side is None and states[-1] == "walk"  # played to its end, then walking again
