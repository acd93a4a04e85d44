"""The servers' vision perceptors as sensor models: one place for their numbers.

The embedded server draws its noise from these figures, and the localizer
and the tracker use the same figures as their measurement model, so a
change of server settings is made once. Angles in the camera frame
(azimuth positive left, elevation positive up), distances in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = [
    "VisionModel",
    "VisionNoiseModel",
    "SIMSPARK_VISION",
    "SIMSPARK_VISION_NOISE",
    "MUJOCO_VISION",
    "MUJOCO_MEASUREMENT_MODEL",
]


@dataclass(frozen=True)
class VisionModel:
    """One server's vision perceptor.

    ``distance_sd_fraction``: sd of the distance noise over the distance;
    ``azimuth_sd_deg`` / ``elevation_sd_deg``: angle noise sds;
    ``calibration_half_range_m``: the fixed per-agent offset, uniform in
    (-h, h) on each axis, drawn once per agent; ``distance_resolution_m`` /
    ``angle_resolution_deg``: the printed resolution (a uniform rounding or
    truncation error of that step).
    """

    period_cycles: int
    fov_h_deg: float
    fov_v_deg: float
    distance_sd_fraction: float
    azimuth_sd_deg: float
    elevation_sd_deg: float
    calibration_half_range_m: float
    distance_resolution_m: float
    angle_resolution_deg: float
    min_distance_m: float


#: rcssserver3d 0.7.x restricted vision (spec/simspark.md; measured on the real server)
SIMSPARK_VISION = VisionModel(
    period_cycles=3,
    fov_h_deg=120.0,
    fov_v_deg=120.0,
    distance_sd_fraction=0.0965 / 100.0,
    azimuth_sd_deg=0.1480,
    elevation_sd_deg=0.1225,
    calibration_half_range_m=0.005,
    distance_resolution_m=0.01,
    angle_resolution_deg=0.01,
    min_distance_m=0.1,
)

#: rcssservermj 0.2.x: no noise, values truncated to 0.01, every second cycle (spec/rcssservermj.md)
MUJOCO_VISION = VisionModel(
    period_cycles=2,
    fov_h_deg=120.0,
    fov_v_deg=120.0,
    distance_sd_fraction=0.0,
    azimuth_sd_deg=0.0,
    elevation_sd_deg=0.0,
    calibration_half_range_m=0.0,
    distance_resolution_m=0.01,
    angle_resolution_deg=0.01,
    min_distance_m=0.0,
)

#: What the localizer and the tracker assume of rcssservermj's vision: the server adds no
#: noise, but the camera chain we compute from the joints is right to about 1 cm and 0.1 deg
#: (measured against the server's truth, tests/test_mujoco_server.py) and the torso tilt
#: estimate (shared/attitude.py) to a few tenths of a degree. A noise-free likelihood would treat those model errors as
#: impossible and lose the pose; these sds (fitted on tests/fixtures/mujoco) keep it honest.
MUJOCO_MEASUREMENT_MODEL = replace(
    MUJOCO_VISION, distance_sd_fraction=0.002, azimuth_sd_deg=0.1, elevation_sd_deg=0.1, calibration_half_range_m=0.01
)


@dataclass(frozen=True)
class VisionNoiseModel:
    """The per-observation noise of a vision perceptor as a likelihood uses it (metres, radians).

    ``distance_rel_sd`` is the relative distance sd (0.0965 % -> 0.000965),
    ``distance_abs_sd`` an absolute one (0 for SimSpark; the localizer's flat
    baseline uses it), ``calibration_half_range`` the half width ``a`` of the
    uniform calibration offset per axis (a bias: a filter that cannot
    estimate it enters it as its variance ``a^2 / 3``), ``distance_step`` /
    ``angle_step`` the printing resolution (its uniform rounding has
    variance ``step^2 / 12``). The localizer and the tracker both use it.
    """

    distance_rel_sd: float = SIMSPARK_VISION.distance_sd_fraction
    distance_abs_sd: float = 0.0
    azimuth_sd: float = math.radians(SIMSPARK_VISION.azimuth_sd_deg)
    elevation_sd: float = math.radians(SIMSPARK_VISION.elevation_sd_deg)
    calibration_half_range: float = SIMSPARK_VISION.calibration_half_range_m
    distance_step: float = SIMSPARK_VISION.distance_resolution_m
    angle_step: float = math.radians(SIMSPARK_VISION.angle_resolution_deg)

    @classmethod
    def of(cls, vision: VisionModel) -> "VisionNoiseModel":
        """The noise model of a server's vision perceptor."""
        return cls(
            distance_rel_sd=vision.distance_sd_fraction,
            azimuth_sd=math.radians(vision.azimuth_sd_deg),
            elevation_sd=math.radians(vision.elevation_sd_deg),
            calibration_half_range=vision.calibration_half_range_m,
            distance_step=vision.distance_resolution_m,
            angle_step=math.radians(vision.angle_resolution_deg),
        )

    def variances_at(self, distance: np.ndarray) -> np.ndarray:
        """(..., 3) variances of (d, az, el) for observations at ``distance`` (...,) metres."""
        d = np.asarray(distance, dtype=float)
        var = np.empty(d.shape + (3,))
        var[..., 0] = (self.distance_rel_sd * d) ** 2 + self.distance_abs_sd**2 + self.distance_step**2 / 12.0
        var[..., 1] = self.azimuth_sd**2 + self.angle_step**2 / 12.0
        var[..., 2] = self.elevation_sd**2 + self.angle_step**2 / 12.0
        return var

    def polar_variances(self, polar: np.ndarray) -> np.ndarray:
        """(n, 3) polar observations -> (n, 3) variances of (d, az, el)."""
        return self.variances_at(np.asarray(polar, dtype=float)[..., 0])

    @property
    def calibration_variance(self) -> float:
        """Variance per axis of the uniform calibration offset, ``a^2 / 3`` (m^2)."""
        return self.calibration_half_range**2 / 3.0


#: rcssserver3d 0.7.x with its default noise, as a likelihood's noise model
SIMSPARK_VISION_NOISE = VisionNoiseModel.of(SIMSPARK_VISION)
