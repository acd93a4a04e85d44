"""The Booster T1's kinematics and dynamics constants, read at start-up from
the MJCF that ships inside the installed ``rcsssmj`` package.

Nothing here is typed in by hand: every link offset, joint axis, joint
limit, torque limit and mass comes from ``mujoco.MjModel`` compiled from
``rcsssmj/resources/robots/T1/robot.xml`` through rcsssmj's own
``ModelSpecProvider`` (the loader the server uses).

Frames (all right-handed, metres, radians):

* torso frame ``T``: the model's ``torso`` body (x forward, y left, z up);
  the server reports its pose as ``torso_pos`` / ``torso_quat``.
* a leg chain runs torso → Waist (yaw joint, held at 0 by the walk) →
  hip pitch (y) → hip roll (x) → hip yaw (z) → knee pitch (y) →
  ankle pitch (y) → ankle roll (x) → the foot frame ``F`` (the
  ``*_foot_link`` body). A positive angle turns the child about the joint
  axis by the right-hand rule: a positive hip pitch swings the leg
  backward, a positive knee bends it, a positive ankle pitch turns the toes
  down, a positive roll turns the foot about +x (its left edge up).
* the sole is the bottom face of the foot's collision box, in ``F``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

INSTALL_HINT = "pip install -e '.[mujoco]'"

#: Server actuator names of one leg, hip pitch first; the letter is the side.
LEG_ACTUATORS = ("le1", "le2", "le3", "le4", "le5", "le6")


def _require_mujoco():
    """Import mujoco and rcsssmj or raise an error naming the install command."""
    try:
        import mujoco  # noqa: F401
        from rcsssmj.resources.spec_provider import ModelSpecProvider  # noqa: F401
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            f"the T1 motion core reads the robot from rcsssmj's MJCF and needs "
            f"mujoco and rcsssmj: run {INSTALL_HINT} ({exc})"
        ) from exc
    return mujoco, ModelSpecProvider


@dataclass(frozen=True)
class LegChain:
    """One leg's serial chain from the torso frame to the foot frame.

    ``offsets[i]`` and ``rotations[i]`` place joint ``i``'s body in its
    parent body (metres; 3x3 rotation); joint 0's parent is the torso with
    the Waist joint at 0, so ``offsets[0]`` already contains the Waist
    body's offset. ``axes[i]`` is the joint axis in its own body frame.
    """

    side: str                   # "left" or "right"
    joint_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    offsets: np.ndarray         # (6, 3) m
    rotations: np.ndarray       # (6, 3, 3)
    axes: np.ndarray            # (6, 3) unit vectors
    lower: np.ndarray           # (6,) rad
    upper: np.ndarray           # (6,) rad
    torque_limit: np.ndarray    # (6,) N m
    masses: np.ndarray          # (6,) kg, the body each joint moves
    sole_offset: np.ndarray     # (3,) centre of the sole in the foot frame, m
    sole_half_size: np.ndarray  # (2,) half length (x) and width (y) of the sole, m


@dataclass(frozen=True)
class T1Model:
    """The T1 constants the motion core uses, all read from the MJCF."""

    actuators: tuple[str, ...]      # every server actuator name, model order
    joints: tuple[str, ...]         # the joint each actuator drives
    lower: np.ndarray               # (n,) rad
    upper: np.ndarray               # (n,) rad
    torque_limit: np.ndarray        # (n,) N m
    left: LegChain
    right: LegChain
    total_mass: float               # kg
    torso_height: float             # torso origin above the floor with all joints at 0, m

    def leg(self, side: str) -> LegChain:
        if side == "left":
            return self.left
        if side == "right":
            return self.right
        raise ValueError(f"leg side must be 'left' or 'right', not {side!r}")

    def limits_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) joint ranges in degrees, actuator order."""
        return np.degrees(self.lower), np.degrees(self.upper)

    def index(self, actuator: str) -> int:
        """Position of a server actuator name in :attr:`actuators`."""
        try:
            return self.actuators.index(actuator)
        except ValueError:
            raise ValueError(f"{actuator!r} is not a T1 actuator; known: {', '.join(self.actuators)}") from None


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@lru_cache(maxsize=1)
def robot_mjmodel():
    """The T1 alone (``mujoco.MjModel``), compiled by rcsssmj's loader."""
    mujoco, ModelSpecProvider = _require_mujoco()
    spec = ModelSpecProvider().load_robot_spec("T1")
    if spec is None:
        raise FileNotFoundError(f"rcsssmj has no T1 robot model; reinstall it: {INSTALL_HINT}")
    return spec.compile()


def _leg_chain(m, side: str) -> LegChain:
    mujoco, _ = _require_mujoco()
    letter = side[0]
    actuators = tuple(f"{letter}{a}" for a in LEG_ACTUATORS)
    joint_ids = [int(m.actuator_trnid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a + "_pos"), 0]) for a in actuators]
    bodies = [int(m.jnt_bodyid[j]) for j in joint_ids]
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    # The chain must be serial: each joint's body the child of the previous one.
    for i in range(1, 6):
        if int(m.body_parentid[bodies[i]]) != bodies[i - 1]:
            raise ValueError(f"T1 {side} leg is not a serial chain at {m.joint(joint_ids[i]).name}")
    offsets = np.zeros((6, 3))
    rotations = np.zeros((6, 3, 3))
    for i, b in enumerate(bodies):
        offsets[i] = m.body_pos[b]
        rotations[i] = _quat_to_mat(m.body_quat[b])
    # Fold the bodies between the torso and hip pitch (the Waist) into joint 0's offset.
    b = int(m.body_parentid[bodies[0]])
    while b != torso:
        r = _quat_to_mat(m.body_quat[b])
        offsets[0] = m.body_pos[b] + r @ offsets[0]
        rotations[0] = r @ rotations[0]
        b = int(m.body_parentid[b])
    for i, j in enumerate(joint_ids):
        if np.any(np.abs(m.jnt_pos[j]) > 1e-12):
            raise ValueError(f"T1 joint {m.joint(j).name} is not at its body origin; the leg chain assumes it is")
    foot = bodies[5]
    geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == foot and int(m.geom_type[g]) == mujoco.mjtGeom.mjGEOM_BOX]
    if not geoms:
        raise ValueError(f"T1 {side} foot has no collision box to take the sole from")
    g = geoms[0]
    size = m.geom_size[g]
    sole = m.geom_pos[g] + _quat_to_mat(m.geom_quat[g]) @ np.array([0.0, 0.0, -size[2]])
    return LegChain(
        side=side,
        joint_names=tuple(m.joint(j).name for j in joint_ids),
        actuator_names=actuators,
        offsets=offsets,
        rotations=rotations,
        axes=np.array([m.jnt_axis[j] for j in joint_ids], dtype=float),
        lower=np.array([m.jnt_range[j, 0] for j in joint_ids]),
        upper=np.array([m.jnt_range[j, 1] for j in joint_ids]),
        torque_limit=np.array([m.jnt_actfrcrange[j, 1] for j in joint_ids]),
        masses=np.array([m.body_mass[b] for b in bodies]),
        sole_offset=sole,
        sole_half_size=np.array(size[:2]),
    )


@lru_cache(maxsize=1)
def load_t1() -> T1Model:
    """Read the T1's constants from rcsssmj's MJCF (cached per process)."""
    mujoco, _ = _require_mujoco()
    m = robot_mjmodel()
    names, joints, lo, hi, tl = [], [], [], [], []
    for a in range(m.nu):
        name = m.actuator(a).name
        if not name.endswith("_pos"):
            continue
        j = int(m.actuator_trnid[a, 0])
        names.append(name[:-4])
        joints.append(m.joint(j).name)
        lo.append(m.jnt_range[j, 0])
        hi.append(m.jnt_range[j, 1])
        tl.append(m.jnt_actfrcrange[j, 1])
    left = _leg_chain(m, "left")
    right = _leg_chain(m, "right")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "left_foot_link")
    sole_z = d.xpos[foot][2] + (d.xmat[foot].reshape(3, 3) @ left.sole_offset)[2]
    return T1Model(
        actuators=tuple(names),
        joints=tuple(joints),
        lower=np.array(lo),
        upper=np.array(hi),
        torque_limit=np.array(tl),
        left=left,
        right=right,
        total_mass=float(m.body_subtreemass[torso]),
        torso_height=float(d.xpos[torso][2] - sole_z),
    )


def com_in_torso(q: dict[str, float]) -> np.ndarray:
    """The whole robot's centre of mass in the torso frame (m) with the joints
    of the named actuators at ``q`` (rad), the others at 0 (start-up only:
    it runs MuJoCo's kinematics once)."""
    mujoco, _ = _require_mujoco()
    m = robot_mjmodel()
    d = mujoco.MjData(m)
    for name, angle in q.items():
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name + "_pos")
        if a < 0:
            raise ValueError(f"{name!r} is not a T1 actuator")
        d.qpos[m.jnt_qposadr[int(m.actuator_trnid[a, 0])]] = angle
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    R = d.xmat[torso].reshape(3, 3)
    return R.T @ (d.subtree_com[torso] - d.xpos[torso])
