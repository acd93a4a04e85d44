"""Torso roll and pitch from the gyroscope and the accelerometer: a complementary filter on the up vector.

The camera's elevation angles are only as good as the torso attitude used to
turn them into the ground frame: 1 deg of pitch error moves a landmark seen
20 m away by 35 cm in height. The accelerometer alone measures gravity *plus*
the body's own accelerations: on rcssservermj a standing T1 that scans with
the head reads pitch oscillations of +-3 deg around a true pitch that moves
by a fraction of a degree (tests/fixtures/mujoco/head_scan.jsonl); on
rcssserver3d, whose accelerometer differentiates the torso's velocity over one
physics step, a walking Nao reads tilts 10-20 deg off in single samples. The
gyroscope is smooth but may be biased (about 1.2 deg/s on a T1 at rest), so
integrating it alone drifts.

The state is the world's up direction ``g`` as a unit vector in the torso
frame (x forward, y left, z up): upright reads (0, 0, 1). It turns against
the body's rotation, ``dg/dt = -w x g`` with ``w`` the gyro rate (rad/s) in the
torso frame -- exact for any attitude, so a turn of the body about its
tilted vertical does not leak into roll and pitch, as the small-angle rule
``roll rate = w_x`` would. Mahony's complementary filter pulls it towards
the accelerometer's direction ``a``::

    e    = a/|a| x g                      (zero when they agree)
    w'   = w - bias + k_p e
    g    = g - (w' x g) dt,  normalized
    bias = bias - k_i e dt

``k_p`` (1/s) sets how fast the accelerometer pulls the estimate (its time
constant is 1 / k_p), ``k_i`` (1/s^2) how fast the bias is learnt. Roll and
pitch (radians; roll positive = left side up, pitch positive = nose down,
right-hand rotations about the torso's x and y axes) are those of ``g`` read as
an accelerometer at rest (:func:`shared.geometry.torso_tilt_from_acc`).

An absolute measurement of the tilt -- a vision frame's ground plane
(:func:`services.localizer.observation.level_frame`) -- is fused by
:meth:`AttitudeFilter.adopt`: the filter carries a variance ``var``
(rad^2 per tilt axis), the prior such a measurement is fused with, and the
fused tilt and its variance become the filter's state. ``var`` grows by
``drift_rad2_per_s`` per second and is blended with the accelerometer's
own variance by each pull (``var' = (1 - K)^2 var + K^2 acc_var``, ``K =
k_p dt``), ``acc_var`` the running mean over ``acc_noise_time_s`` of ``|e|^2``:
a still body's accelerometer soon vouches for the tilt, a walking Nao's on
rcssserver3d (10-20 deg off in single samples) hardly at all.

The accelerometer measures the tilt only while the body does not
accelerate: a sample whose magnitude is more than ``quiet_mps2`` away from
gravity (a jolt: a beam, a push, a step) does not correct the estimate,
which then follows the gyroscope alone. What is not a sway is not smoothed:
after a gap of more than ``max_step_s`` (a reconnection, a replay's jump),
or when quiet accelerometer samples disagree by more than ``reset_rad`` for
``reset_samples`` in a row (a beam, a fall or a get-up the gyroscope did not
follow), the estimate restarts from the accelerometer and forgets the bias.
The samples in a row must agree with each other (within ``reset_rad / 2``): a
new attitude reads alike in every sample, a walk's impacts do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.geometry import torso_tilt_from_acc

__all__ = ["AttitudeFilter", "AttitudeParams", "GRAVITY_MPS2", "LYING_TILT_RAD", "up_vector"]

GRAVITY_MPS2 = 9.81
#: a torso tilted more than this from the vertical (rad) is lying: its heading is no heading, and
#: what it sees is not brought to the ground (the localizer, the tracker and the evaluation agree)
LYING_TILT_RAD = math.radians(45.0)
_DEG = math.pi / 180.0


def up_vector(roll: float, pitch: float) -> tuple[float, float, float]:
    """The world's up direction in the torso frame of a torso at (roll, pitch) rad: ``(Ry(pitch) Rx(roll))^T e_z``."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return (-sp, cp * sr, cp * cr)


@dataclass(frozen=True)
class AttitudeParams:
    """Gains of :class:`AttitudeFilter`: ``k_p`` 1/s, ``k_i`` 1/s^2; the restart conditions
    ``max_step_s`` (s) and ``reset_rad`` (rad); the variance growth ``drift_rad2_per_s`` and the
    variance ``restart_var_rad2`` after a restart from the accelerometer."""

    k_p: float = 2.0
    k_i: float = 0.05
    max_step_s: float = 0.1
    reset_rad: float = 0.35
    reset_samples: int = 5
    quiet_mps2: float = 1.0
    drift_rad2_per_s: float = (2.0 * _DEG) ** 2
    restart_var_rad2: float = (1.0 * _DEG) ** 2
    acc_noise_time_s: float = 1.0

    def __post_init__(self) -> None:
        if not (self.k_p > 0 and self.k_i >= 0 and self.max_step_s > 0):
            raise ValueError(f"attitude gains must be k_p > 0, k_i >= 0, max_step_s > 0: {self}")
        if not (self.drift_rad2_per_s >= 0 and self.restart_var_rad2 > 0):
            raise ValueError(f"attitude variances must be drift >= 0 and restart > 0: {self}")


class AttitudeFilter:
    """One torso's (roll, pitch) estimate, fed with every percept's gyro (deg/s) and accelerometer (m/s^2)."""

    def __init__(self, params: AttitudeParams | None = None) -> None:
        self.params = params or AttitudeParams()
        self.roll = 0.0
        self.pitch = 0.0
        self.bias = [0.0, 0.0]
        #: the up vector in the torso frame (unit)
        self._g = (0.0, 0.0, 1.0)
        #: variance of roll and pitch (rad^2 each)
        self.var = self.params.restart_var_rad2
        #: the accelerometer direction's variance about the estimate (rad^2), learnt as it reads
        self.acc_var = (1.0 * _DEG) ** 2
        self._time_s: float | None = None
        self._disagreeing = 0
        self._first_disagreeing = (0.0, 0.0)

    def reset(self) -> None:
        """Forget everything (after a beam, a fall, a reconnection): the next update starts from the accelerometer."""
        self._time_s = None
        self.bias = [0.0, 0.0]

    def _restart(self, acc: tuple[float, float, float], roll: float, pitch: float) -> None:
        norm = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2])
        self._g = (acc[0] / norm, acc[1] / norm, acc[2] / norm) if norm > 0.0 else (0.0, 0.0, 1.0)
        self.roll, self.pitch = roll, pitch
        self.bias = [0.0, 0.0]
        self.var = self.params.restart_var_rad2
        self._disagreeing = 0

    def update(
        self, time_s: float, gyro_dps: tuple[float, float, float], acc_mps2: tuple[float, float, float]
    ) -> tuple[float, float]:
        """The estimate after the sensors read at ``time_s`` (server time, s): (roll, pitch) in radians."""
        p = self.params
        ax, ay, az = acc_mps2
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        roll_acc, pitch_acc = torso_tilt_from_acc(acc_mps2)
        quiet = abs(norm - GRAVITY_MPS2) <= p.quiet_mps2
        if self._time_s is None or not time_s > self._time_s:
            if self._time_s is None:
                self._restart(acc_mps2, roll_acc, pitch_acc)
            self._time_s = time_s
            return self.roll, self.pitch
        dt = time_s - self._time_s
        self._time_s = time_s
        gap = max(abs(roll_acc - self.roll), abs(pitch_acc - self.pitch))
        disagrees = quiet and gap > p.reset_rad
        if not disagrees:
            self._disagreeing = 0
        elif self._disagreeing and max(
            abs(roll_acc - self._first_disagreeing[0]), abs(pitch_acc - self._first_disagreeing[1])
        ) <= 0.5 * p.reset_rad:
            self._disagreeing += 1
        else:
            # a new attitude reads alike in every sample; noise does not: count consistent ones only
            self._disagreeing = 1
            self._first_disagreeing = (roll_acc, pitch_acc)
        if dt > p.max_step_s or self._disagreeing >= p.reset_samples:
            self._restart(acc_mps2, roll_acc, pitch_acc)
            return self.roll, self.pitch
        gx, gy, gz = self._g
        wx = gyro_dps[0] * _DEG - self.bias[0]
        wy = gyro_dps[1] * _DEG - self.bias[1]
        wz = gyro_dps[2] * _DEG
        self.var += p.drift_rad2_per_s * dt
        if quiet and not disagrees and norm > 0.0:
            # e = a_hat x g, |e| the sine of the angle between them
            ux, uy, uz = ax / norm, ay / norm, az / norm
            ex, ey, ez = uy * gz - uz * gy, uz * gx - ux * gz, ux * gy - uy * gx
            # the accelerometer's own variance, from how far its samples stray from the estimate
            self.acc_var += (ex * ex + ey * ey + ez * ez - self.acc_var) * min(1.0, dt / p.acc_noise_time_s)
            gain = min(1.0, p.k_p * dt)
            # the variance of a blend of the estimate and the sample by the gain
            self.var = (1.0 - gain) ** 2 * self.var + gain * gain * self.acc_var
            wx += gain / dt * ex
            wy += gain / dt * ey
            wz += gain / dt * ez
            self.bias[0] -= p.k_i * ex * dt
            self.bias[1] -= p.k_i * ey * dt
        # g turned by -|w| dt about w (Rodrigues): exact for any step, a fall's included
        rate = math.sqrt(wx * wx + wy * wy + wz * wz)
        angle = rate * dt
        if angle > 1e-12:
            kx, ky, kz = wx / rate, wy / rate, wz / rate
            c, s_ = math.cos(angle), -math.sin(angle)
            dot = (kx * gx + ky * gy + kz * gz) * (1.0 - c)
            cx, cy, cz = ky * gz - kz * gy, kz * gx - kx * gz, kx * gy - ky * gx
            nx, ny, nz = gx * c + cx * s_ + kx * dot, gy * c + cy * s_ + ky * dot, gz * c + cz * s_ + kz * dot
            n = math.sqrt(nx * nx + ny * ny + nz * nz)
            self._g = (nx / n, ny / n, nz / n)
        self.roll, self.pitch = torso_tilt_from_acc(self._g)
        return self.roll, self.pitch

    @property
    def up(self) -> tuple[float, float, float]:
        """The world's up direction in the torso frame (unit vector; (0, 0, 1) upright)."""
        return self._g

    def turn_rate(self, gyro_dps: tuple[float, float, float]) -> float:
        """The body's turn rate about the world's vertical (rad/s, counter-clockwise): ``up . w``.

        The gyro reads the rotation in the torso frame; on a tilted torso its
        z axis is not the vertical, and the heading turns by the rate's
        component along the up vector.
        """
        gx, gy, gz = self._g
        return (gx * (gyro_dps[0] * _DEG - self.bias[0]) + gy * (gyro_dps[1] * _DEG - self.bias[1]) + gz * gyro_dps[2] * _DEG)

    def adopt(self, roll: float, pitch: float, var_rad2: float) -> tuple[float, float]:
        """Take (roll, pitch) rad of variance ``var_rad2`` per axis as the estimate; the new (roll, pitch).

        For an estimate that already fused this filter's own (its variance
        :attr:`var` as the prior) with an absolute measurement of the tilt,
        such as a vision frame's ground plane. A non-finite value or a
        variance that is not positive changes nothing.
        """
        if not (math.isfinite(roll) and math.isfinite(pitch) and var_rad2 > 0.0 and math.isfinite(var_rad2)):
            return self.roll, self.pitch
        self.roll, self.pitch = roll, pitch
        self.var = var_rad2
        self._g = up_vector(roll, pitch)
        return self.roll, self.pitch
