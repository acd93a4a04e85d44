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

Joint commands (rcssservermj): a robot lists the actuators the server
accepts, in the order of the joints they drive (``actuators[i]`` drives
``joints[i]``), and a standing posture as PD targets with gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["JointTarget", "RobotModel", "NAO", "T1", "robot_by_name", "JointReset"]


@dataclass(frozen=True, slots=True)
class JointTarget:
    """A PD target of one actuator, in the server's joint sign.

    The server applies ``kp * (q - q_now) + kd * (dq - dq_now) + tau``:
    ``q_rad`` in radians, ``kp`` in N m/rad, ``kd`` in N m s/rad (target
    velocity and feed-forward torque are 0 for a posture).
    """

    actuator: str
    q_rad: float
    kp: float
    kd: float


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
    #: the robot model name of the server's ``init`` ("T1" on rcssservermj; "" where
    #: the server chooses the body by a scene file instead)
    server_model: str = ""
    #: joint actuators the server accepts, ``actuators[i]`` driving ``joints[i]``
    #: (empty where no joint-target effectors are modelled)
    actuators: tuple[str, ...] = ()
    #: the actuators of the pan and tilt joints
    pan_actuator: str = ""
    tilt_actuator: str = ""
    #: the name of the speaker effector (``(SPK <speaker> ...)`` on rcssservermj)
    speaker: str = ""
    #: one target per actuator that holds the robot standing (server joint signs)
    standing_posture: tuple[JointTarget, ...] = ()

    def __post_init__(self) -> None:
        if self.actuators and len(self.actuators) != len(self.joints):
            raise ValueError(
                f"{self.name}: {len(self.actuators)} actuators for {len(self.joints)} joints;"
                " actuators[i] must drive joints[i]"
            )
        known = set(self.actuators)
        for name in (self.pan_actuator, self.tilt_actuator):
            if name and name not in known:
                raise ValueError(f"{self.name}: head actuator {name!r} is not in actuators")
        posture = [t.actuator for t in self.standing_posture]
        if posture and sorted(posture) != sorted(known):
            raise ValueError(f"{self.name}: the standing posture must set every actuator exactly once")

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
    pan_to_tilt=(0.0, 0.0, 0.06),
    tilt_to_camera=(0.0, 0.0, 0.005),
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


def _t1_posture() -> tuple[JointTarget, ...]:
    """The T1's standing posture: a slight crouch, arms hanging, legs stiff.

    Hip pitch -12 deg, knee +24 deg, ankle pitch -12 deg keep the foot flat
    under an upright torso; shoulder roll -75 / +75 deg lowers the arms
    (the zero pose holds them out sideways). Legs and waist kp 150 / kd 3,
    arms and head kp 30 / kd 1: this stands indefinitely on rcssservermj
    0.2.1, kp <= 100 on the legs falls (spec/rcssservermj.md).
    """
    legs = {"1": -12.0, "2": 0.0, "3": 0.0, "4": 24.0, "5": -12.0, "6": 0.0}
    targets = [JointTarget("he1", 0.0, 30.0, 1.0), JointTarget("he2", 0.0, 30.0, 1.0)]
    for side, roll in (("l", -75.0), ("r", 75.0)):
        for i in "1234":
            q = roll if i == "2" else 0.0
            targets.append(JointTarget(f"{side}ae{i}", math.radians(q), 30.0, 1.0))
    targets.append(JointTarget("te1", 0.0, 150.0, 3.0))
    for side in "lr":
        for i, q in legs.items():
            targets.append(JointTarget(f"{side}le{i}", math.radians(q), 150.0, 3.0))
    return tuple(targets)


# rcssservermj's Booster T1 (rcsssmj 0.2.1, resources/robots/T1/robot.xml):
# the head yaw body H1 sits at (0.0625, 0, 0.243) from the torso origin, the
# pitch body H2 0.06185 above it, the camera site at (0.05, 0, 0.12) in H2;
# the camera frame is H2's (x forward). Head_pitch turns about +y, so a
# positive q_hj2 looks *down*: tilt = -q_hj2. The torso origin is the frame
# of the server's ground-truth torso_pos/torso_quat and of the IMU. In the
# standing posture below the torso origin settles 0.657 m above the ground
# (measured on the server, 0.656..0.657; the knees sag about 1.5 deg under
# the load), which puts the camera at 1.082 m. The head part a robot is
# seen by is its head-vismarker, 0.04 m behind and 0.01 m below the camera;
# the feet are the foot links (ankle roll axes), as measured on the server
# in the standing posture (spread ~0.01 m). tests/test_mujoco_server.py
# checks the chain on the live server, tests/test_mujoco_percept.py against
# the package's robot.xml.
T1 = RobotModel(
    name="t1",
    torso_height=0.657,
    neck_offset=(0.0625, 0.0, 0.243),
    pan_to_tilt=(0.0, 0.0, 0.06185),
    tilt_to_camera=(0.05, 0.0, 0.12),
    pan_joint="q_hj1",
    tilt_joint="q_hj2",
    tilt_joint_sign=-1.0,
    pan_limits=(-1.57, 1.57),
    # Head_pitch range (-0.35, 1.22) in the joint's sign (positive down)
    tilt_limits=(-1.22, 0.35),
    joints=(
        "q_hj1", "q_hj2",
        "q_laj1", "q_laj2", "q_laj3", "q_laj4", "q_raj1", "q_raj2", "q_raj3", "q_raj4",
        "q_tj1",
        "q_llj1", "q_llj2", "q_llj3", "q_llj4", "q_llj5", "q_llj6",
        "q_rlj1", "q_rlj2", "q_rlj3", "q_rlj4", "q_rlj5", "q_rlj6",
    ),
    seen_parts=(
        ("lfoot", (0.033, 0.106, -0.629)),
        ("rfoot", (0.033, -0.106, -0.629)),
    ),
    server_model="T1",
    actuators=(
        "he1", "he2",
        "lae1", "lae2", "lae3", "lae4", "rae1", "rae2", "rae3", "rae4",
        "te1",
        "lle1", "lle2", "lle3", "lle4", "lle5", "lle6",
        "rle1", "rle2", "rle3", "rle4", "rle5", "rle6",
    ),
    pan_actuator="he1",
    tilt_actuator="he2",
    speaker="say",
    standing_posture=_t1_posture(),
)

_ROBOTS = {"nao": NAO, "t1": T1}


def robot_by_name(name: str) -> RobotModel:
    try:
        return _ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r}; known: {', '.join(sorted(_ROBOTS))}") from None


#: joints within this of 0 (rad) after a percept with one beyond JOINT_MOVED_RAD: the server reset them
#: (rcssservermj's drop_at: a beam, the referee's penalty; the perception after it shows them up to 2 deg
#: off, the PD targets already pulling)
JOINT_ZERO_RAD = math.radians(5.0)
JOINT_MOVED_RAD = math.radians(10.0)


class JointReset:
    """Notices the server setting every joint to 0 from one percept to the next.

    rcssservermj's ``drop_at`` (the beam, and the referee's penalty that stands a robot up at the
    touchline after 15 s on the ground) puts the robot down upright with every joint at 0. No motion of
    ours passes through all-zero joints (the T1's stance bends the knees by 81 deg, lying flat keeps the
    arms at 75 deg), so that percept tells the motion core to end what it plays and the localizer that
    the robot may be elsewhere."""

    def __init__(self) -> None:
        self._before = 0.0

    def update(self, joints_rad) -> bool:
        """Feed one percept's joint angles (rad, any iterable); True when they were just reset."""
        now = max((abs(v) for v in joints_rad), default=0.0)
        before, self._before = self._before, now
        return now < JOINT_ZERO_RAD and before > JOINT_MOVED_RAD
