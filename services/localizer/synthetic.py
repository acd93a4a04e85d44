"""A SimSpark-like vision frame generated from a known pose, for tests and benchmarks.

The forward direction of :mod:`services.localizer.observation`: what the
restricted vision perceptor reports for a body at ground pose
``(x, y, theta)`` of the team frame with the neck at ``pan``/``tilt``
(radians), its camera ``dz`` metres above the robot model's height. Every
landmark in the 120 x 120 degree cone farther than 0.1 m, every painted line
clipped to the cone (the clip is found on a dense sampling of the line, 2 cm
apart). With a generator, each observation gets the server's noise: distance
``* (1 + N(0, 0.0965 %))``, azimuth ``+ N(0, 0.1480 deg)``, elevation
``+ N(0, 0.1225 deg)``, a fixed calibration offset ``U(-5 mm, 5 mm)`` per axis
added to the relative position (``calibration`` (3,), drawn by the caller
once per agent), then rounding to 2 decimals (of metres and degrees).
"""

from __future__ import annotations

import math

import numpy as np

from shared.field import FieldModel
from shared.geometry import camera_in_body, xyz_to_polar
from shared.robots import NAO, RobotModel
from shared.schemas import LandmarkSeen, LineSeen, Vision

__all__ = ["simulate_vision"]

_HALF_CONE = math.radians(60.0)


def _visible(polar: np.ndarray) -> np.ndarray:
    return (np.abs(polar[..., 1]) <= _HALF_CONE) & (np.abs(polar[..., 2]) <= _HALF_CONE) & (polar[..., 0] > 0.1)


def _noisy(polar: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    if rng is None:
        return polar
    out = polar.copy()
    out[..., 0] *= 1.0 + rng.normal(0.0, 0.0965 / 100.0, out.shape[:-1])
    out[..., 1] += np.radians(rng.normal(0.0, 0.1480, out.shape[:-1]))
    out[..., 2] += np.radians(rng.normal(0.0, 0.1225, out.shape[:-1]))
    # printed with 2 decimals (metres, degrees)
    out[..., 0] = np.round(out[..., 0], 2)
    out[..., 1:] = np.radians(np.round(np.degrees(out[..., 1:]), 2))
    return out


def simulate_vision(
    field_team: FieldModel,
    pose: tuple[float, float, float],
    rng: np.random.Generator | None = None,
    robot: RobotModel = NAO,
    pan: float = 0.0,
    tilt: float = 0.0,
    dz: float = 0.0,
    calibration: np.ndarray | None = None,
    with_lines: bool = True,
    with_landmarks: bool = True,
) -> Vision:
    """The vision frame seen from ``pose`` (noise-free when ``rng`` is None).

    ``calibration`` (3,) is the per-agent offset in metres, in the team
    frame, added to every relative position (zero when None), as
    rcssserver3d does it: the angles of every object and the distances of
    line points move with it, the distances of landmarks do not (the server
    computes those before adding the offset).
    """
    x, y, th = pose
    position, rotation = camera_in_body(robot, pan, tilt, torso_height=robot.torso_height + dz)
    c, s = math.cos(th), math.sin(th)
    offset = np.zeros(3) if calibration is None else np.asarray(calibration, dtype=float)

    def to_camera(points: np.ndarray, offset_distance: bool = True) -> np.ndarray:
        # team frame -> body frame (the calibration offset shifts the relative position) -> camera polar
        d = points[..., :2] - (x, y)
        body = np.stack(
            (c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], points[..., 2]), axis=-1
        )
        body_offset = np.array([c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1], offset[2]])
        polar = xyz_to_polar((body + body_offset - position) @ rotation)
        if not offset_distance:
            polar[..., 0] = np.linalg.norm(body - position, axis=-1)
        return polar

    landmarks = []
    if with_landmarks:
        polar = to_camera(field_team.landmark_xyz, offset_distance=False)
        seen = _visible(polar)
        noisy = _noisy(polar[seen], rng)
        names = [n for n, v in zip(field_team.landmark_names, seen) if v]
        landmarks = [LandmarkSeen(n, tuple(map(float, p))) for n, p in zip(names, noisy)]
    lines = []
    if with_lines:
        t = np.linspace(0.0, 1.0, 1501)
        for x1, y1, x2, y2 in field_team.lines_array:
            n = max(2, int(math.hypot(x2 - x1, y2 - y1) / 0.02))
            tt = t if n >= len(t) else np.linspace(0.0, 1.0, n + 1)
            pts = np.column_stack((x1 + tt * (x2 - x1), y1 + tt * (y2 - y1), np.zeros_like(tt)))
            polar = to_camera(pts)
            idx = np.flatnonzero(_visible(polar))
            if len(idx) >= 2:
                ends = _noisy(polar[[idx[0], idx[-1]]], rng)
                lines.append(LineSeen(tuple(map(float, ends[0])), tuple(map(float, ends[1]))))
    return Vision(landmarks=landmarks, lines=lines)
