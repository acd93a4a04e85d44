"""The motion model: how the body's ground pose moves between two percepts.

Poses are ``(x, y, theta)`` (metres, radians) in the team frame; a motion is
``(dx, dy, dtheta)`` in the body frame at the start of the step (x forward, y
left, counter-clockwise positive).

With odometry (the walk engine's integrated pose, ``Percept.odometry``, in an
arbitrary frame) the motion is the difference of two readings rotated into
the earlier body frame (:func:`odometry_delta`). Each particle then moves by
the motion with independent Gaussian noise whose standard deviation is
proportional to the motion plus a floor (Thrun, Burgard, Fox 2005, 5.4)::

    sd_forward  = a_tt |dx|    + a_tr |dtheta| + floor_xy
    sd_lateral  = a_tt |dy|    + a_tr |dtheta| + floor_xy
    sd_rotation = a_rr |dtheta| + a_rt hypot(dx, dy) + floor_theta

Without odometry (a real rcssserver3d) the motion is unknown: the pose
diffuses as a random walk whose rate depends on whether the body is moving
at all, judged from the leg joints and the gyro (:func:`is_body_still`). A
still robot gets a tiny diffusion, so a standing agent can average many
frames; a moving one a large one, so the filter can follow a walk it cannot
see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "MotionNoise",
    "odometry_delta",
    "compose",
    "move_particles",
    "diffuse_particles",
    "motion_covariance",
    "is_body_still",
    "motion_sd",
    "STILL_JOINT_RAD",
    "STILL_GYRO_DPS",
]


@dataclass(frozen=True)
class MotionNoise:
    """Noise of the motion model (dimensionless ratios; floors per cycle in m and rad).

    ``still_*`` and ``moving_*`` are random-walk rates (per sqrt(second)) used
    when there is no odometry, for a still and a moving body. ``quiet_floor_*``
    replace the floors when the odometry shows no motion, the body is still
    and no other robot is near enough to push it (the caller decides): then
    nothing can move the body, and a standing agent averages its frames over
    seconds instead of a fraction of one.
    """

    #: per cycle: a walk's slip is correlated over ~0.5 s (25 cycles), so a per-cycle white
    #: noise needs about sqrt(2 tau / dt) = 7 times the 5 % relative slip to accumulate as much
    #: error over a walk (0.05 * 7 = 0.35); with 0.10 a 1 m side-step's covariance was 2-3 times
    #: too small
    trans_per_trans: float = 0.30
    trans_per_rot: float = 0.02
    rot_per_rot: float = 0.30
    rot_per_trans: float = 0.05
    floor_xy: float = 0.0005
    floor_theta: float = math.radians(0.02)
    quiet_floor_xy: float = 0.0001
    quiet_floor_theta: float = math.radians(0.004)
    still_xy: float = 0.002
    still_theta: float = math.radians(0.05)
    moving_xy: float = 0.30
    moving_theta: float = math.radians(30.0)
    #: the heading's random-walk rate of a moving body whose turn the gyroscope measures
    gyro_theta: float = math.radians(3.0)

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"MotionNoise.{name} must be a finite number >= 0, got {value}")


def odometry_delta(
    previous: tuple[float, float, float], current: tuple[float, float, float]
) -> tuple[float, float, float]:
    """The motion (dx, dy, dtheta) in the earlier body frame between two odometry readings."""
    x0, y0, t0 = previous
    x1, y1, t1 = current
    c, s = math.cos(t0), math.sin(t0)
    gx, gy = x1 - x0, y1 - y0
    dtheta = (t1 - t0 + math.pi) % (2.0 * math.pi) - math.pi
    return c * gx + s * gy, -s * gx + c * gy, dtheta


def compose(poses: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Poses (N, 3) moved by body-frame motions (N, 3) or (3,): ``pose (+) delta``, theta wrapped."""
    out = np.empty_like(poses)
    c = np.cos(poses[:, 2])
    s = np.sin(poses[:, 2])
    dx = delta[..., 0]
    dy = delta[..., 1]
    out[:, 0] = poses[:, 0] + c * dx - s * dy
    out[:, 1] = poses[:, 1] + s * dx + c * dy
    out[:, 2] = (poses[:, 2] + delta[..., 2] + np.pi) % (2.0 * np.pi) - np.pi
    return out


def motion_sd(delta: tuple[float, float, float], noise: MotionNoise, quiet: bool = False) -> np.ndarray:
    """Standard deviations (3,) of the body-frame motion noise for one step's motion.

    ``quiet``: the step is known to be motionless (see :class:`MotionNoise`), use the quiet floors.
    """
    dx, dy, dth = delta
    rot = abs(dth)
    trans = math.hypot(dx, dy)
    floor_xy = noise.quiet_floor_xy if quiet else noise.floor_xy
    floor_theta = noise.quiet_floor_theta if quiet else noise.floor_theta
    return np.array(
        [
            noise.trans_per_trans * abs(dx) + noise.trans_per_rot * rot + floor_xy,
            noise.trans_per_trans * abs(dy) + noise.trans_per_rot * rot + floor_xy,
            noise.rot_per_rot * rot + noise.rot_per_trans * trans + floor_theta,
        ]
    )


def move_particles(
    particles: np.ndarray,
    delta: tuple[float, float, float],
    noise: MotionNoise,
    rng: np.random.Generator,
    quiet: bool = False,
) -> np.ndarray:
    """Particles (N, 3) after a body-frame motion ``delta`` with per-particle noise (new array)."""
    sd = motion_sd(delta, noise, quiet)
    noisy = np.asarray(delta, dtype=float) + rng.standard_normal((len(particles), 3)) * sd
    return compose(particles, noisy)


def diffuse_particles(
    particles: np.ndarray, sd_xy: float, sd_theta: float, rng: np.random.Generator
) -> np.ndarray:
    """Particles (N, 3) after a random walk step: field-frame xy sd ``sd_xy`` (m), heading sd (rad)."""
    out = particles + rng.standard_normal(particles.shape) * np.array([sd_xy, sd_xy, sd_theta])
    out[:, 2] = (out[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
    return out


def motion_covariance(delta: tuple[float, float, float], noise: MotionNoise, quiet: bool = False) -> np.ndarray:
    """The 3x3 body-frame covariance of one step's motion noise (for the Gaussian refinement)."""
    return np.diag(motion_sd(delta, noise, quiet) ** 2)


#: Leg joint change per percept (rad) and gyro rate (deg/s) below which the body counts as still.
STILL_JOINT_RAD = 0.002
STILL_GYRO_DPS = 3.0


def is_body_still(
    joints_before: dict[str, float],
    joints_now: dict[str, float],
    gyro_dps: tuple[float, float, float],
    leg_joints: tuple[str, ...],
) -> bool:
    """Whether nothing moves the body: legs unchanged and torso not rotating.

    The head joints are deliberately not in ``leg_joints``: panning the head
    does not move the body.
    """
    if max(abs(g) for g in gyro_dps) > STILL_GYRO_DPS:
        return False
    for name in leg_joints:
        if name in joints_now and abs(joints_now[name] - joints_before.get(name, joints_now[name])) > STILL_JOINT_RAD:
            return False
    return True

