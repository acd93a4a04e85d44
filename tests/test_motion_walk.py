"""The T1 walk in the offline model (rcsssmj's world, control law and
one-cycle action delay): it stands, walks forward 1.5 m, turns 90 deg and
stops without the torso falling, with the tuned parameters of
``services/motion/params/t1_walk.json``. Speeds and rates are measured by
``experiments/motion-t1``, not asserted here."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("rcsssmj")
pytest.importorskip("scipy")

from services.motion.evaluate import run, speed  # noqa: E402
from services.motion.offline import OfflineT1  # noqa: E402
from services.motion.walk import Walk, WalkParams, load_params  # noqa: E402


@pytest.fixture(scope="module")
def sim():
    return OfflineT1()


@pytest.fixture(scope="module")
def walk():
    return Walk(load_params())


def _schedule(cmd, until=math.inf):
    def f(t):
        return cmd if 0.5 <= t < until else (0.0, 0.0, 0.0)
    return f


def test_stands_from_the_beam(walk, sim):
    r = run(walk, sim, _schedule((0.0, 0.0, 0.0)), 4.0)
    assert r["fell"] is None
    assert np.linalg.norm(r["pos"][-1, :2] - r["pos"][0, :2]) < 0.1


def test_walks_forward_1_5_m(walk, sim):
    r = run(walk, sim, _schedule((walk.p.vx_max, 0.0, 0.0)), 8.0)
    assert r["fell"] is None
    forward = r["pos"][-1, 0] - r["pos"][0, 0]
    assert forward >= 1.5, f"walked {forward:.2f} m"
    assert abs(r["yaw"][-1] - r["yaw"][0]) < math.radians(30)


def test_turns_90_degrees(walk, sim):
    r = run(walk, sim, _schedule((0.0, 0.0, walk.p.omega_max)), 6.0)
    assert r["fell"] is None
    assert r["yaw"][-1] - r["yaw"][0] >= math.radians(90)


def test_stops_when_the_command_returns_to_zero(walk, sim):
    r = run(walk, sim, _schedule((0.3, 0.0, 0.0), until=3.0), 6.0)
    assert r["fell"] is None
    assert r["pos"][-1, 0] - r["pos"][0, 0] > 0.3
    vx, vy, _ = speed(r, 5.0, 6.0)
    assert abs(vx) < 0.03 and abs(vy) < 0.03


def test_the_command_is_clamped_and_acceleration_limited():
    walk = Walk(WalkParams(vx_max=0.5))
    walk.command(3.0, 0.0, 0.0)
    assert walk.target[0] == 0.5
    steps = []
    for _ in range(200):
        walk.step()
        steps.append(walk.v[0])
    dv = np.diff(steps)
    assert dv.max() <= walk.p.acc_x * walk.Ts + 1e-9
    assert steps[-1] == pytest.approx(0.5)


def test_a_bad_parameter_names_the_fix():
    with pytest.raises(ValueError, match="step_s"):
        WalkParams(step_s=5.0).check()
    with pytest.raises(ValueError, match="unknown walk parameters"):
        WalkParams.from_dict({"stepp_s": 0.3})


def test_walk_output_is_server_units():
    walk = Walk(WalkParams())
    out = walk.step()
    assert out.shape == (23, 5)
    legs = [walk.t1.index(a) for a in walk.t1.left.actuator_names]
    assert np.all(out[legs, 2] == walk.p.kp_leg)
    # the knee is bent in the stance, in degrees
    assert 10.0 < out[walk.t1.index("lle4"), 0] < 120.0


def test_a_combined_command_is_scaled_into_the_diamond():
    walk = Walk(WalkParams(vx_max=0.6, vx_min=-0.4, vy_max=0.3, omega_max=1.0))
    walk.command(5.0, 5.0, 5.0)
    vx, vy, w = walk.target
    assert vx / 0.6 + vy / 0.3 + w / 1.0 == pytest.approx(1.0)
    assert walk.scaled(-0.4, -0.3, 0.0) == pytest.approx((-0.2, -0.15, 0.0))  # backward by vx_min
    walk.command(0.6, 0.0, 0.0)  # one axis at its limit: unchanged
    assert walk.target == [0.6, 0.0, 0.0]
    assert vx > 0 and vy > 0 and w > 0
    walk.command(-0.2, 0.0, 0.0)  # inside: unchanged
    assert walk.target == [-0.2, 0.0, 0.0]
