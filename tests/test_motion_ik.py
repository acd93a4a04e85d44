"""The T1 leg kinematics against MuJoCo's own: the chain read from
rcsssmj's MJCF gives the same foot pose as ``mj_kinematics``, and the
closed-form IK inverts it."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj")

from services.motion.ik import LegIK, leg_fk  # noqa: E402
from services.motion.t1_model import load_t1, robot_mjmodel  # noqa: E402

SIDES = ("left", "right")


def _random_leg(rng: np.random.Generator, side: str) -> np.ndarray:
    """Joint angles (rad) inside the limits, in the walking range."""
    sign = 1.0 if side == "left" else -1.0
    return np.array([
        rng.uniform(-1.0, 0.5),
        sign * rng.uniform(-0.05, 0.3),
        rng.uniform(-0.5, 0.5),
        rng.uniform(0.2, 1.8),
        rng.uniform(-0.8, 0.3),
        rng.uniform(-0.35, 0.35),
    ])


def _mujoco_foot(side: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = robot_mjmodel()
    d = mujoco.MjData(m)
    chain = load_t1().leg(side)
    for name, angle in zip(chain.joint_names, q):
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = angle
    # Turn and move the torso so that a torso-frame bug cannot hide.
    d.qpos[0:3] = (0.3, -0.2, 0.7)
    d.qpos[3:7] = (np.cos(0.2), 0.1, 0.05, np.sin(0.2))
    d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
    mujoco.mj_kinematics(m, d)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{side}_foot_link")
    Rt = d.xmat[torso].reshape(3, 3)
    return Rt.T @ (d.xpos[foot] - d.xpos[torso]), Rt.T @ d.xmat[foot].reshape(3, 3)


@pytest.mark.parametrize("side", SIDES)
def test_fk_matches_mujoco(side):
    rng = np.random.default_rng(1)
    chain = load_t1().leg(side)
    for _ in range(100):
        q = _random_leg(rng, side)
        p, R = leg_fk(chain, q)
        pm, Rm = _mujoco_foot(side, q)
        assert np.abs(p - pm).max() < 1e-9
        assert np.abs(R - Rm).max() < 1e-9


@pytest.mark.parametrize("side", SIDES)
def test_ik_inverts_mujoco_fk(side):
    """IK of MuJoCo's foot pose gives back the joint angles (cold start, 6 passes)
    and, warm-started from a nearby solution as in the walk, 2 passes suffice."""
    rng = np.random.default_rng(2)
    ik = LegIK(load_t1().leg(side))
    for _ in range(100):
        q = _random_leg(rng, side)
        p, R = _mujoco_foot(side, q)
        ik.q[:] = 0.0
        q_ik = ik.solve(p, R, passes=6)
        assert ik.reachable
        assert np.abs(q_ik - q).max() < 1e-4, (q, q_ik)
        ik.q[:] = q + rng.uniform(-0.02, 0.02, 6)
        q_ik = ik.solve(p, R, passes=2)
        p2, _ = leg_fk(ik.chain, q_ik)
        assert np.abs(p2 - p).max() < 1e-4


def test_ik_reports_an_unreachable_foot():
    ik = LegIK(load_t1().left)
    p, R = leg_fk(ik.chain, np.zeros(6))
    ik.solve(p + np.array([0.0, 0.0, -0.1]), R)
    assert not ik.reachable
    assert ik.q[3] < 0.1  # the knee straightens toward the target


def test_model_constants_come_from_the_mjcf():
    t1 = load_t1()
    m = robot_mjmodel()
    assert t1.total_mass == pytest.approx(float(m.body_subtreemass[1]))
    assert t1.left.offsets[0][1] == pytest.approx(-t1.right.offsets[0][1])
    assert t1.left.upper[3] > 2.0 and t1.left.lower[3] == 0.0  # the knee bends one way
    assert len(t1.actuators) == 23 and t1.actuators[11:17] == t1.left.actuator_names
