"""Camera geometry: from polar observations in the camera frame to the ground, and back.

Frames (all right-handed, metres, radians):

* camera: x forward along the optical axis, y left, z up.
* body: origin on the ground below the torso centre, x along the torso's
  heading, z up. Torso roll/pitch tilt the chain above it.
* field: the team frame of :mod:`shared.field`.

A polar observation ``(d, az, el)`` is the camera-frame point
``d * (cos el cos az, cos el sin az, sin el)``.
"""

from __future__ import annotations

import math

import numpy as np

from shared.robots import RobotModel

__all__ = [
    "polar_to_xyz",
    "xyz_to_polar",
    "rot_x",
    "rot_y",
    "rot_z",
    "torso_rotation",
    "camera_in_body",
    "camera_to_body",
    "body_to_camera",
    "torso_tilt_from_acc",
]


def polar_to_xyz(polar: np.ndarray) -> np.ndarray:
    """(..., 3) polar (d, az, el) -> (..., 3) Cartesian in the same frame."""
    polar = np.asarray(polar, dtype=float)
    d, az, el = polar[..., 0], polar[..., 1], polar[..., 2]
    ce = np.cos(el)
    return np.stack((d * ce * np.cos(az), d * ce * np.sin(az), d * np.sin(el)), axis=-1)


def xyz_to_polar(xyz: np.ndarray) -> np.ndarray:
    """(..., 3) Cartesian -> (..., 3) polar (d, az, el)."""
    xyz = np.asarray(xyz, dtype=float)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    d = np.sqrt(x * x + y * y + z * z)
    az = np.arctan2(y, x)
    el = np.arctan2(z, np.hypot(x, y))
    return np.stack((d, az, el), axis=-1)


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def torso_rotation(roll: float, pitch: float) -> np.ndarray:
    """The torso's orientation relative to the upright body frame (roll about x, then pitch about y).

    ``pitch`` positive tips the torso forward (nose down); ``roll`` positive
    leans it to the right (its left side up).
    """
    return rot_y(pitch) @ rot_x(roll)


def camera_in_body(
    robot: RobotModel,
    pan: float,
    tilt: float,
    roll: float = 0.0,
    pitch: float = 0.0,
    torso_height: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The camera's position (3,) and rotation (3, 3) in the body frame.

    ``pan`` positive to the left, ``tilt`` positive up (radians), torso
    ``roll``/``pitch`` as in :func:`torso_rotation`. The rotation maps camera
    vectors to body vectors: ``v_body = R @ v_cam``.
    """
    h = robot.torso_height if torso_height is None else torso_height
    r_torso = torso_rotation(roll, pitch)
    r_pan = rot_z(pan)
    # Tilting up (positive) rotates the forward axis towards +z: rotation by -tilt about y.
    r_tilt = rot_y(-tilt)
    neck = np.asarray(robot.neck_offset)
    pan_to_tilt = np.asarray(robot.pan_to_tilt)
    tilt_to_cam = np.asarray(robot.tilt_to_camera)
    pos_torso = neck + r_pan @ (pan_to_tilt + r_tilt @ tilt_to_cam)
    position = np.array([0.0, 0.0, h]) + r_torso @ pos_torso
    rotation = r_torso @ r_pan @ r_tilt
    return position, rotation


def camera_to_body(polar: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Polar camera observations (..., 3) -> body-frame points (..., 3)."""
    return polar_to_xyz(polar) @ rotation.T + position


def body_to_camera(points: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Body-frame points (..., 3) -> polar camera observations (..., 3)."""
    return xyz_to_polar((np.asarray(points, dtype=float) - position) @ rotation)


def torso_tilt_from_acc(acc: tuple[float, float, float]) -> tuple[float, float]:
    """Torso (roll, pitch) in radians from an accelerometer at rest (gravity only).

    Upright reads (0, 0, +g). Valid while the body is not accelerating much;
    a walking robot's estimate is noisier.
    """
    ax, ay, az = acc
    roll = math.atan2(ay, az)
    pitch = math.atan2(-ax, math.hypot(ay, az))
    return roll, pitch


def camera_from_joints(
    robot: RobotModel,
    joints_rad: dict[str, float],
    acc_mps2: tuple[float, float, float] | None = None,
    torso_height: float | None = None,
    attitude: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The camera pose in the body frame from a percept's joint angles (and torso attitude).

    The neck pan/tilt come from the robot's joint names; torso (roll, pitch)
    from ``attitude`` (radians, e.g. :class:`shared.attitude.AttitudeFilter`)
    when given, else from the accelerometer alone (see
    :func:`torso_tilt_from_acc`), else upright.
    """
    pan = joints_rad.get(robot.pan_joint, 0.0)
    tilt = robot.tilt_joint_sign * joints_rad.get(robot.tilt_joint, 0.0)
    roll = pitch = 0.0
    if attitude is not None:
        roll, pitch = attitude
    elif acc_mps2 is not None:
        roll, pitch = torso_tilt_from_acc(acc_mps2)
    return camera_in_body(robot, pan, tilt, roll, pitch, torso_height)


def body_to_field(points_body: np.ndarray, x: float, y: float, theta: float) -> np.ndarray:
    """Body-frame points (..., 3) -> field frame, for a body at ground pose (x, y, theta)."""
    c, s = math.cos(theta), math.sin(theta)
    p = np.asarray(points_body, dtype=float)
    out = np.empty_like(p)
    out[..., 0] = x + c * p[..., 0] - s * p[..., 1]
    out[..., 1] = y + s * p[..., 0] + c * p[..., 1]
    out[..., 2] = p[..., 2]
    return out


def yaw_of_quaternion(q: tuple[float, float, float, float]) -> float:
    """Heading (rad, counter-clockwise from +x, in (-pi, pi]) of the body x axis of a (w, x, y, z) rotation.

    The yaw of the rotated x axis projected on the ground, so a tilted body
    still gets the heading it faces.
    """
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
