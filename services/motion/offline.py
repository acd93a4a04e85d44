"""The T1 on rcssservermj's physics, offline: the world rcsssmj builds, the
server's control law and its one-cycle action delay, without a server.

What is copied from rcsssmj 0.2.1 (read in its source):

* the world: ``SoccerSimulation._create_world`` (``soccer/world.xml``:
  ``timestep = 0.005`` s, default Euler integrator, air density 1.2 and
  viscosity 2e-5, the pitch plane, floors, goals, the ball) with one T1
  attached by ``SoccerSimulation._add_player`` (prefixed names, team colour);
  both are rcsssmj's own functions, called here, not re-typed;
* the cycle: ``mujoco.mj_step(model, data, 4)``: 4 substeps of 5 ms per
  20 ms agent cycle (``BaseSimulation.n_substeps = 4``);
* the control law: ``BaseSimulation.ctrl_motor`` sets, per actuator, a
  ``motor`` (``tau``), a ``position`` actuator with ``gainprm[0] = kp``,
  ``biasprm[1] = -kp`` and a ``velocity`` actuator with ``gainprm[0] = kd``,
  ``biasprm[2] = -kd``, so MuJoCo applies ``kp (q - q_meas) + kd (dq -
  dq_meas) + tau`` in every 5 ms substep, clamped by the joint's
  ``actuatorfrcrange``;
* the delay: the server's parallel loop sends perception ``k`` (state
  ``s_k``), collects the reply to perception ``k - 1`` and steps with it,
  so the reply to perception ``k`` drives the step ``s_(k+1) → s_(k+2)``
  and shows in perception ``k + 2``;
* the beam (``SoccerAgent.drop_at``): torso at the spec's base height,
  turned by theta about z, every joint at 0 with zero velocity;
* the perceptions the motion core reads, truncated as the server does:
  joint angles to 0.01 deg and rates to 0.01 deg/s, gyro to 0.01 deg/s,
  accelerometer to 0.01 m/s², torso position to 1 mm, quaternion to 1e-3.

Joint commands are server-native: degrees for q and dq, kp in N m/rad,
kd in N m s/rad, tau in N m, one row per actuator in
:attr:`OfflineT1.actuators` order (``he1 he2 lae1..4 rae1..4 te1 lle1..6
rle1..6``, the MJCF's order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from services.motion.t1_model import INSTALL_HINT, _require_mujoco

N_SUBSTEPS = 4
#: The ball goes here at reset so that it stays out of the robot's way.
BALL_PARK = (20.0, 15.0, 0.11)


@dataclass
class Observation:
    """One perception, as the server would report it (server units)."""

    q_deg: np.ndarray       # (n,) joint angles, deg, actuator order
    dq_deg: np.ndarray      # (n,) joint rates, deg/s
    gyro_dps: np.ndarray    # (3,) torso angular rate in the torso frame, deg/s
    acc: np.ndarray         # (3,) torso accelerometer in the torso frame, m/s²
    torso_pos: np.ndarray   # (3,) ground truth, world frame, m
    torso_quat: np.ndarray  # (4,) ground truth, w x y z


def _trunc(values: np.ndarray, digits: int) -> np.ndarray:
    scale = 10.0 ** digits
    return np.trunc(values * scale) / scale


class OfflineT1:
    """One T1 in the world rcsssmj builds, stepped as the server steps it."""

    def __init__(self, rules: str = "ssim") -> None:
        mujoco, _ = _require_mujoco()
        try:
            from rcsssmj.games.soccer.sim.soccer_referee import SoccerReferee
            from rcsssmj.games.soccer.sim.soccer_sim import SoccerSimulation
            from rcsssmj.games.soccer.soccer_fields import create_soccer_field
            from rcsssmj.games.soccer.soccer_rules import create_soccer_rule_book
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError(f"the offline T1 needs rcsssmj: run {INSTALL_HINT} ({exc})") from exc
        try:
            rule_book = create_soccer_rule_book(rules)
        except Exception as exc:
            raise ValueError(f"unknown rcsssmj rule book {rules!r}; use 'ssim' or 'fifa'") from exc
        self._mj = mujoco
        sim = SoccerSimulation(
            field=create_soccer_field(rule_book.default_field_version.value),
            rules=rule_book,
            referee=SoccerReferee(),
        )
        if not sim.init():
            raise RuntimeError("rcsssmj could not build its soccer world")
        player = sim._add_player(SimpleNamespace(model_name="T1", team_name="Offline", player_no=1))
        if player is None:
            raise RuntimeError("rcsssmj refused to add a T1 to its world")
        prefix = player.agent_id.prefix
        self.base_height = float(player.spec.body(player.root_body_name).pos[2])
        self.model = sim.mj_spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.timestep = float(m.opt.timestep) * N_SUBSTEPS
        names = [m.actuator(i).name for i in range(m.nu)]
        self.actuators = tuple(n[len(prefix):-4] for n in names if n.endswith("_pos"))

        def aid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, prefix + name)

        self._a_tau = np.array([aid(a + "_tau") for a in self.actuators])
        self._a_pos = np.array([aid(a + "_pos") for a in self.actuators])
        self._a_vel = np.array([aid(a + "_vel") for a in self.actuators])
        joints = [int(m.actuator_trnid[a, 0]) for a in self._a_pos]
        self._qadr = np.array([m.jnt_qposadr[j] for j in joints])
        self._dadr = np.array([m.jnt_dofadr[j] for j in joints])
        root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, prefix + "root")
        self._root_q = int(m.jnt_qposadr[root])
        self._root_v = int(m.jnt_dofadr[root])
        ball = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ball-root")
        self._ball_q = int(m.jnt_qposadr[ball])
        self._ball_v = int(m.jnt_dofadr[ball])

        def sensor(name: str) -> slice:
            s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, prefix + name)
            adr = int(m.sensor_adr[s])
            return slice(adr, adr + int(m.sensor_dim[s]))

        self._s_gyro = sensor("torso_gyro")
        self._s_acc = sensor("torso_acc")
        self._s_pos = sensor("torso_pos")
        self._s_quat = sensor("torso_quat")
        self._pending: np.ndarray | None = None
        # the compiled gains, which a joining agent starts with (the server recompiles on every join)
        self._gain0 = m.actuator_gainprm.copy()
        self._bias0 = m.actuator_biasprm.copy()
        self.reset()

    # -- state -------------------------------------------------------------

    def reset(self, x: float = 0.0, y: float = 0.0, theta: float = 0.0, q_deg: np.ndarray | None = None) -> Observation:
        """Beam: the torso at (x, y, base height) turned by theta (rad, about z),
        every joint at ``q_deg`` (default 0) at rest; the ball parked away; the
        gains those of a freshly joined agent, so a run does not depend on the
        one before it."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        m.actuator_gainprm[:] = self._gain0
        m.actuator_biasprm[:] = self._bias0
        d.qpos[self._root_q:self._root_q + 3] = (x, y, self.base_height)
        d.qpos[self._root_q + 3:self._root_q + 7] = (math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))
        d.qpos[self._ball_q:self._ball_q + 3] = BALL_PARK
        if q_deg is not None:
            d.qpos[self._qadr] = np.radians(np.asarray(q_deg, dtype=float))
        self._pending = None
        mj.mj_forward(m, d)
        return self.observe()

    def observe(self) -> Observation:
        d = self.data
        return Observation(
            q_deg=_trunc(np.degrees(d.qpos[self._qadr]), 2),
            dq_deg=_trunc(np.degrees(d.qvel[self._dadr]), 2),
            gyro_dps=_trunc(np.degrees(d.sensordata[self._s_gyro]), 2),
            acc=_trunc(d.sensordata[self._s_acc].copy(), 2),
            torso_pos=_trunc(d.sensordata[self._s_pos].copy(), 3),
            torso_quat=_trunc(d.sensordata[self._s_quat].copy(), 3),
        )

    def torso_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Exact torso position (m) and quaternion (w x y z), world frame."""
        d = self.data
        return d.sensordata[self._s_pos].copy(), d.sensordata[self._s_quat].copy()

    # -- stepping ----------------------------------------------------------

    def _apply(self, command: np.ndarray) -> None:
        """``ctrl_motor`` for every actuator; ``command`` is (n, 5): q_deg, dq_deg, kp, kd, tau."""
        m, d = self.model, self.data
        kp = command[:, 2]
        kd = command[:, 3]
        d.ctrl[self._a_tau] = command[:, 4]
        d.ctrl[self._a_pos] = np.radians(command[:, 0])
        d.ctrl[self._a_vel] = np.radians(command[:, 1])
        m.actuator_gainprm[self._a_pos, 0] = kp
        m.actuator_biasprm[self._a_pos, 1] = -kp
        m.actuator_gainprm[self._a_vel, 0] = kd
        m.actuator_biasprm[self._a_vel, 2] = -kd

    def cycle(self, command: np.ndarray | None) -> Observation:
        """One server cycle. ``command`` answers the perception returned by the
        previous call (or by :meth:`reset`); it drives the *next* cycle's
        physics, as on the server, while this cycle runs the one before it."""
        if self._pending is not None:
            self._apply(self._pending)
        self._mj.mj_step(self.model, self.data, N_SUBSTEPS)
        if command is not None:
            command = np.asarray(command, dtype=float)
            if command.shape != (len(self.actuators), 5):
                raise ValueError(f"a joint command is ({len(self.actuators)}, 5): q_deg dq_deg kp kd tau per actuator, got {command.shape}")
            self._pending = command.copy()
        return self.observe()


def torso_up(quat: np.ndarray) -> float:
    """z component of the torso's z axis in the world (1 upright, 0 lying)."""
    w, x, y, z = quat
    return 1.0 - 2.0 * (x * x + y * y)


def replay(commands, x: float = 0.0, y: float = 0.0, theta: float = 0.0,
           q0_deg: np.ndarray | None = None, sim: OfflineT1 | None = None) -> dict:
    """Replay per-cycle joint commands from a beam at (x, y, theta).

    ``commands[k]`` answers perception ``k`` (perception 0 is the beam's);
    returns the torso's exact path: ``pos`` (K+1, 3) m and ``quat`` (K+1, 4),
    row ``k`` after ``k`` cycles, and ``fell`` (the first cycle whose torso
    z axis tilts more than 60 deg from vertical, or None)."""
    sim = sim or OfflineT1()
    sim.reset(x, y, theta, q0_deg)
    n = len(commands)
    pos = np.zeros((n + 1, 3))
    quat = np.zeros((n + 1, 4))
    pos[0], quat[0] = sim.torso_pose()
    fell = None
    for k, cmd in enumerate(commands):
        sim.cycle(cmd)
        pos[k + 1], quat[k + 1] = sim.torso_pose()
        if fell is None and torso_up(quat[k + 1]) < 0.5:
            fell = k + 1
    return {"pos": pos, "quat": quat, "fell": fell}
