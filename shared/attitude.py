"""Torso roll and pitch from the gyroscope and the accelerometer: a complementary filter with gyro-bias estimation.

The camera's elevation angles are only as good as the torso attitude used to
turn them into the ground frame: 1 deg of pitch error moves a landmark seen
20 m away by 35 cm in height. The accelerometer alone measures gravity *plus*
the body's own accelerations: on rcssservermj a standing T1 that scans with
the head reads pitch oscillations of +-3 deg around a true pitch that moves
by a fraction of a degree (tests/fixtures/mujoco/head_scan.jsonl). The
gyroscope is smooth but biased (about 1.2 deg/s on a T1 at rest), so
integrating it alone drifts.

Mahony's complementary filter reduced to the two tilt angles of a nearly
upright torso (small angles: roll rate = gyro x, pitch rate = gyro y)::

    predicted = angle + (gyro - bias) dt
    error     = angle_from_acc - predicted
    angle     = predicted + k_p dt error
    bias      = bias - k_i dt error

``k_p`` (1/s) sets how fast the accelerometer pulls the estimate (its time
constant is 1 / k_p), ``k_i`` (1/s^2) how fast the bias is learnt. Angles in
radians; roll positive = left side up, pitch positive = nose down (right-hand
rotations about the torso's x and y axes), as :func:`shared.geometry.torso_tilt_from_acc`.
Without a gyroscope reading (all zeros) it is a first-order low-pass of the
accelerometer's attitude.

The accelerometer measures the tilt only while the body does not
accelerate: a sample whose magnitude is more than ``quiet_mps2`` away from
gravity (a jolt: a beam, a push, a step) does not correct the estimate,
which then follows the gyroscope alone. What is not a sway is not smoothed:
after a gap of more than ``max_step_s`` (a reconnection, a replay's jump),
or when quiet accelerometer samples disagree by more than ``reset_rad`` for
``reset_samples`` in a row (a fall, a beam), or by more than ``flip_rad``
in one quiet sample (lying down, standing up again), the estimate restarts
from the accelerometer and forgets the bias.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.geometry import torso_tilt_from_acc

__all__ = ["AttitudeFilter", "AttitudeParams", "GRAVITY_MPS2"]

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class AttitudeParams:
    """Gains of :class:`AttitudeFilter`: ``k_p`` 1/s, ``k_i`` 1/s^2; the restart conditions
    ``max_step_s`` (s) and ``reset_rad`` (rad)."""

    k_p: float = 2.0
    k_i: float = 0.05
    max_step_s: float = 0.1
    reset_rad: float = 0.35
    reset_samples: int = 3
    flip_rad: float = 0.8
    quiet_mps2: float = 1.0

    def __post_init__(self) -> None:
        if not (self.k_p > 0 and self.k_i >= 0 and self.max_step_s > 0):
            raise ValueError(f"attitude gains must be k_p > 0, k_i >= 0, max_step_s > 0: {self}")


class AttitudeFilter:
    """One torso's (roll, pitch) estimate, fed with every percept's gyro (deg/s) and accelerometer (m/s^2)."""

    def __init__(self, params: AttitudeParams | None = None) -> None:
        self.params = params or AttitudeParams()
        self.roll = 0.0
        self.pitch = 0.0
        self.bias = [0.0, 0.0]
        self._time_s: float | None = None
        self._disagreeing = 0

    def reset(self) -> None:
        """Forget everything (after a beam, a fall, a reconnection): the next update starts from the accelerometer."""
        self._time_s = None
        self.bias = [0.0, 0.0]

    def update(
        self, time_s: float, gyro_dps: tuple[float, float, float], acc_mps2: tuple[float, float, float]
    ) -> tuple[float, float]:
        """The estimate after the sensors read at ``time_s`` (server time, s): (roll, pitch) in radians."""
        p = self.params
        roll_acc, pitch_acc = torso_tilt_from_acc(acc_mps2)
        quiet = abs(math.sqrt(sum(a * a for a in acc_mps2)) - GRAVITY_MPS2) <= p.quiet_mps2
        if self._time_s is None or not time_s > self._time_s:
            first = self._time_s is None
            self._time_s = time_s
            if first:
                self.roll, self.pitch = roll_acc, pitch_acc
            return self.roll, self.pitch
        dt = time_s - self._time_s
        self._time_s = time_s
        gap = max(abs(roll_acc - self.roll), abs(pitch_acc - self.pitch))
        disagrees = quiet and gap > p.reset_rad
        self._disagreeing = self._disagreeing + 1 if disagrees else 0
        # a quiet sample this far off is no sway: lying down, or up again
        flipped = quiet and gap > p.flip_rad
        if dt > p.max_step_s or self._disagreeing >= p.reset_samples or flipped:
            self.roll, self.pitch = roll_acc, pitch_acc
            self.bias = [0.0, 0.0]
            self._disagreeing = 0
            return self.roll, self.pitch
        rates = (math.radians(gyro_dps[0]), math.radians(gyro_dps[1]))
        estimates = []
        for axis, (angle, measured) in enumerate(((self.roll, roll_acc), (self.pitch, pitch_acc))):
            predicted = angle + (rates[axis] - self.bias[axis]) * dt
            if quiet and not disagrees:
                error = measured - predicted
                predicted += p.k_p * dt * error
                self.bias[axis] -= p.k_i * dt * error
            estimates.append(predicted)
        self.roll, self.pitch = estimates
        return self.roll, self.pitch
