"""The offline T1 applies rcsssmj's own control law: the same commands
through rcsssmj's ``BaseSimulation.ctrl_motor`` (the server's code path)
and through :class:`services.motion.offline.OfflineT1` give the same
trajectory, bit for bit, and the one-cycle delay holds."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj")

from rcsssmj.sim.simulation import BaseSimulation  # noqa: E402

from services.motion.offline import N_SUBSTEPS, OfflineT1, replay  # noqa: E402


def _commands(sim: OfflineT1, n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        c = np.zeros((len(sim.actuators), 5))
        c[:, 0] = 10.0 * np.sin(0.1 * k + rng.uniform(0, 1, len(sim.actuators)))
        c[:, 1] = rng.uniform(-20, 20, len(sim.actuators))
        c[:, 2] = rng.uniform(50, 200, len(sim.actuators))
        c[:, 3] = rng.uniform(0.5, 4, len(sim.actuators))
        c[:, 4] = rng.uniform(-1, 1, len(sim.actuators))
        out.append(c)
    return out


def test_the_server_world_and_timing():
    sim = OfflineT1()
    assert sim.model.opt.timestep == pytest.approx(0.005)
    assert sim.timestep == pytest.approx(0.02) and N_SUBSTEPS == 4
    assert sim.actuators[11:17] == ("lle1", "lle2", "lle3", "lle4", "lle5", "lle6")


def test_control_law_matches_rcsssmj_ctrl_motor():
    sim = OfflineT1()
    commands = _commands(sim, 60, seed=3)
    ours = replay(commands, sim=sim)
    # the same, through rcsssmj's ctrl_motor on a fresh copy of the world
    other = OfflineT1()
    other.reset()
    prefix = next(other.model.actuator(i).name for i in range(other.model.nu))[: -len("he1_tau")]
    view = SimpleNamespace(mj_model=other.model, mj_data=other.data)
    pending = None
    path = [other.torso_pose()[0]]
    for cmd in commands:
        if pending is not None:
            for name, (q, dq, kp, kd, tau) in zip(other.actuators, pending):
                BaseSimulation.ctrl_motor(view, prefix + name, math.radians(q), math.radians(dq), kp, kd, tau)
        mujoco.mj_step(other.model, other.data, N_SUBSTEPS)
        pending = cmd
        path.append(other.torso_pose()[0])
    assert np.array_equal(np.array(path), ours["pos"])


def test_a_command_acts_one_cycle_later():
    """The reply to perception k changes nothing until perception k + 2."""
    sim = OfflineT1()
    hold = np.zeros((len(sim.actuators), 5))
    hold[:, 2], hold[:, 3] = 150.0, 3.0
    kick = hold.copy()
    kick[sim.actuators.index("lae1"), 0] = -60.0
    a = replay([hold, hold, hold], sim=sim)
    b = replay([kick, hold, hold], sim=OfflineT1())
    i = sim.actuators.index("lae1")
    assert np.array_equal(a["pos"][:2], b["pos"][:2])
    sim2 = OfflineT1()
    sim2.reset()
    q1 = sim2.cycle(kick).q_deg[i]
    q2 = sim2.cycle(hold).q_deg[i]
    sim3 = OfflineT1()
    sim3.reset()
    r1 = sim3.cycle(hold).q_deg[i]
    r2 = sim3.cycle(hold).q_deg[i]
    assert q1 == r1          # perception k+1: not yet
    assert q2 < r2 - 1.0     # perception k+2: the arm moves toward -60 deg
