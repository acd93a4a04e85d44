"""The servers' vision perceptors as sensor models: one place for their numbers.

The embedded server draws its noise from these figures, and the localizer
and the tracker use the same figures as their measurement model, so a
change of server settings is made once. Angles in the camera frame
(azimuth positive left, elevation positive up), distances in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["VisionModel", "SIMSPARK_VISION", "MUJOCO_VISION", "MUJOCO_MEASUREMENT_MODEL"]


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
