"""The motion model: odometry differences, noisy particle motion, diffusion, the still-body test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localizer.motion import (
    MotionNoise,
    compose,
    diffuse_particles,
    is_body_still,
    motion_covariance,
    motion_sd,
    move_particles,
    odometry_delta,
)
from services.localizer.refine import PoseTrack


def test_odometry_delta_is_in_the_earlier_body_frame():
    # facing +y, moving 1 m along +y of the odometry frame is 1 m forward
    dx, dy, dth = odometry_delta((2.0, 3.0, math.pi / 2), (2.0, 4.0, math.pi / 2 + 0.1))
    assert (dx, dy, dth) == pytest.approx((1.0, 0.0, 0.1))
    # the angle difference wraps
    assert odometry_delta((0, 0, math.radians(179)), (0, 0, math.radians(-179)))[2] == pytest.approx(math.radians(2))


def test_compose_applies_the_odometry_delta_to_any_start_pose():
    """Odometry in one frame, applied to the same body elsewhere, gives the same relative motion."""
    a, b = (1.0, -2.0, 0.3), (1.5, -1.2, 0.9)
    delta = np.array(odometry_delta(a, b))
    start = np.array([[-7.0, 4.0, -2.0]])
    moved = compose(start, delta)[0]
    # moving back by the inverse motion returns to the start
    back = np.array(odometry_delta(tuple(moved), tuple(start[0])))
    assert compose(moved[None, :], back)[0] == pytest.approx(start[0])


def test_particle_motion_statistics_follow_the_noise_model():
    rng = np.random.default_rng(0)
    noise = MotionNoise()
    delta = (0.05, 0.01, math.radians(3.0))
    particles = np.zeros((40_000, 3))
    moved = move_particles(particles, delta, noise, rng)
    expected_sd = motion_sd(delta, noise)
    # from the origin facing +x, the body frame is the field frame
    assert np.all(np.abs(moved.mean(axis=0) - delta) < 4 * expected_sd / math.sqrt(len(moved)) + 1e-6)
    # the translation is applied in the noisy heading frame: sd of x, y within 3 % of the model
    assert moved[:, 2].std() == pytest.approx(expected_sd[2], rel=0.03)
    assert moved[:, 0].std() == pytest.approx(expected_sd[0], rel=0.03)
    assert moved[:, 1].std() == pytest.approx(expected_sd[1], rel=0.03)


def test_noise_grows_with_the_motion_and_has_a_floor():
    noise = MotionNoise()
    still = motion_sd((0.0, 0.0, 0.0), noise)
    assert still == pytest.approx([noise.floor_xy, noise.floor_xy, noise.floor_theta])
    walking = motion_sd((0.1, 0.0, 0.0), noise)
    assert walking[0] == pytest.approx(noise.floor_xy + noise.trans_per_trans * 0.1)
    assert walking[2] > still[2]


def test_track_prediction_covariance_matches_the_particles():
    """The refinement's linearized prediction and the particles' spread agree."""
    rng = np.random.default_rng(1)
    # moderate noise: the linearization is what is tested (at 30 % per step the heading noise
    # makes the particles' cloud visibly banana-shaped)
    noise = MotionNoise(trans_per_trans=0.10, rot_per_rot=0.10)
    delta = (0.06, -0.02, math.radians(4.0))
    start = np.array([2.0, 1.0, math.radians(60.0)])
    cov0 = np.diag([0.01**2, 0.01**2, math.radians(1.0) ** 2])
    particles = rng.multivariate_normal(start, cov0, 100_000)
    moved = move_particles(particles, delta, noise, rng)
    track = PoseTrack(np.append(start, 0.0), np.pad(cov0, ((0, 1), (0, 1))) + np.diag([0, 0, 0, 1e-4]))
    track.predict(delta, motion_covariance(delta, noise))
    np.testing.assert_allclose(moved.mean(axis=0), track.mean[:3], atol=2e-4)
    np.testing.assert_allclose(np.cov(moved.T), track.cov[:3, :3], rtol=0.05, atol=1e-8)


def test_diffusion_is_isotropic_and_wraps():
    rng = np.random.default_rng(2)
    particles = np.tile([0.0, 0.0, math.pi - 1e-3], (20_000, 1))
    out = diffuse_particles(particles, 0.01, 0.01, rng)
    assert out[:, 0].std() == pytest.approx(0.01, rel=0.03)
    assert np.all(np.abs(out[:, 2]) <= math.pi)


def test_a_still_body_is_one_whose_legs_and_torso_do_not_move():
    legs = ("llj1", "rlj1")
    joints = {"llj1": 0.1, "rlj1": -0.1, "hj1": 0.0}
    panning = dict(joints, hj1=1.2)
    assert is_body_still(joints, panning, (0.0, 0.0, 0.0), legs)  # only the head moved
    assert not is_body_still(joints, dict(joints, llj1=0.2), (0.0, 0.0, 0.0), legs)
    assert not is_body_still(joints, joints, (0.0, 0.0, 40.0), legs)


def test_the_quiet_floor_replaces_the_floor_only_when_asked():
    noise = MotionNoise()
    quiet = motion_sd((0.0, 0.0, 0.0), noise, quiet=True)
    assert quiet == pytest.approx([noise.quiet_floor_xy, noise.quiet_floor_xy, noise.quiet_floor_theta])
    assert noise.quiet_floor_xy < noise.floor_xy and noise.quiet_floor_theta < noise.floor_theta
    assert motion_sd((0.1, 0.0, 0.0), noise)[0] == pytest.approx(noise.floor_xy + 0.1 * noise.trans_per_trans)


def test_bad_motion_noise_is_refused():
    with pytest.raises(ValueError, match="quiet_floor_xy"):
        MotionNoise(quiet_floor_xy=-0.001)
    with pytest.raises(ValueError, match="trans_per_trans"):
        MotionNoise(trans_per_trans=float("inf"))
