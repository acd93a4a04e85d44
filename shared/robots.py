"""Robot models: the camera's kinematic chain, joint names and standing posture.

One place per robot. The chain gives the camera (head) pose relative to the
torso from the neck joints, so that a polar observation in the camera frame
can be brought to the ground (see :mod:`shared.geometry`).

Camera frame: x forward, y left, z up (the servers' convention); a polar
observation (d, azimuth, elevation) is the point
``d * (cos el cos az, cos el sin az, sin el)``.

Neck angles: ``pan`` (yaw) positive turns the head to the left; ``tilt``
(pitch) positive turns the camera *up*. Each robot states how its joint
values map to these.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RobotModel", "NAO", "robot_by_name"]


@dataclass(frozen=True)
class RobotModel:
    """A humanoid's camera chain (metres, radians) and joint naming.

    The camera pose relative to the torso centre is
    ``neck_offset + Rz(pan) * (pan_to_tilt + Ry(-tilt) * tilt_to_camera)``:
    the pan axis stands at ``neck_offset`` above the torso centre, the tilt
    axis ``pan_to_tilt`` further, and the camera ``tilt_to_camera`` from it.
    """

    name: str
    #: torso centre above the ground when standing upright (m)
    torso_height: float
    neck_offset: tuple[float, float, float]
    pan_to_tilt: tuple[float, float, float]
    tilt_to_camera: tuple[float, float, float]
    #: the server's names of the pan and tilt joints in perceptions
    pan_joint: str
    tilt_joint: str
    #: sign that turns the server's tilt joint value into our tilt (positive up)
    tilt_joint_sign: float
    pan_limits: tuple[float, float]
    tilt_limits: tuple[float, float]
    #: joint names the robot reports and accepts
    joints: tuple[str, ...] = ()
    #: the body parts a vision perceptor reports for a seen robot besides its
    #: head (the camera): (server name, position in the torso frame), metres,
    #: torso frame = x forward, y left, z up from the torso centre, in the
    #: order the server lists them.
    seen_parts: tuple[tuple[str, tuple[float, float, float]], ...] = ()

    @property
    def camera_height(self) -> float:
        """Camera above the ground when upright with the neck at zero (m)."""
        return (
            self.torso_height
            + self.neck_offset[2]
            + self.pan_to_tilt[2]
            + self.tilt_to_camera[2]
        )


# SimSpark's Nao (rsg/agent/nao): torso centre 0.385 m above the ground when
# standing, neck joints 0.09 m above the torso centre, head (camera) centre
# 0.065 m above the neck. 0.385 + 0.09 + 0.065 = 0.54 m, the head height the
# real-server recordings show for a Nao at its natural height. The pan (hj1)
# and tilt (hj2) axes meet at the neck, so with tilt 0 the pan axis passes
# through the head centre, as the recordings show.
NAO = RobotModel(
    name="nao",
    torso_height=0.385,
    neck_offset=(0.0, 0.0, 0.09),
    pan_to_tilt=(0.0, 0.0, 0.0),
    tilt_to_camera=(0.0, 0.0, 0.065),
    pan_joint="hj1",
    tilt_joint="hj2",
    # Positive hj2 lifts the Nao's camera in SimSpark (axis -y after the pan).
    # TODO(issue 7): confirm against a live rcssserver3d with a tilted head.
    tilt_joint_sign=1.0,
    pan_limits=(-2.0857, 2.0857),
    tilt_limits=(-0.6720, 0.5149),
    joints=(
        "hj1", "hj2",
        "laj1", "laj2", "laj3", "laj4", "raj1", "raj2", "raj3", "raj4",
        "llj1", "llj2", "llj3", "llj4", "llj5", "llj6",
        "rlj1", "rlj2", "rlj3", "rlj4", "rlj5", "rlj6",
    ),
    # Measured on the real-server recordings (tests/fixtures/simspark): with
    # every joint at 0 SimSpark's Nao holds its arms straight forward, so the
    # lower arms sit 0.14 m in front of the torso centre, 0.098 m to each side
    # and 0.083 m above it (0.07 m below the camera); the feet 0.027 m forward,
    # 0.056 m to each side, 0.375 m below the torso centre (0.01 m above the
    # ground). Spread of the estimates: ~0.003 m (own arms), ~0.03 m (others).
    seen_parts=(
        ("rlowerarm", (0.14, -0.098, 0.083)),
        ("llowerarm", (0.14, 0.098, 0.083)),
        ("rfoot", (0.027, -0.056, -0.375)),
        ("lfoot", (0.027, 0.056, -0.375)),
    ),
)

_ROBOTS = {"nao": NAO}


def robot_by_name(name: str) -> RobotModel:
    try:
        return _ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r}; known: {', '.join(sorted(_ROBOTS))}") from None
