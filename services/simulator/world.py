"""The embedded server's kinematic world: Nao stand-ins walking, kicking, falling, and a rolling ball.

Pure core, no networking: the server calls the ``command_*`` methods with the
agents' actions and then :meth:`World.step` once per 0.02 s cycle.

Frames and units
----------------
Everything is kept in the GLOBAL frame, which is the left team's frame of
:mod:`shared.field` (x towards the right team's goal, y to the left, z up,
origin at the centre spot). Metres, seconds, radians; headings
counter-clockwise from +x, wrapped to [-pi, pi). A right-team agent's own
frame is the global one mirrored (x and y negated, heading + pi); only
:meth:`World.beam` takes team-frame coordinates, as the ``beam`` effector does.

The walk
--------
An agent's walk engine turns a commanded body-frame velocity (vx forward, vy
left, omega counter-clockwise) into motion:

1. the command is clipped to the walk's limits (:class:`WorldParams`): the
   linear part to the ellipse ``(vx/vx_max)^2 + (vy/vy_max)^2 <= 1`` (vx_max
   is the forward or the backward limit by the sign of vx) by scaling it down,
   keeping its direction; omega to ``+-max_turn_rps``;
2. the engine's velocity moves towards the clipped command at most
   ``linear_accel_mps2`` (norm of the (vx, vy) change) and
   ``turn_accel_rps2`` per second;
3. the body really moves with that velocity times slip: per body axis
   ``v_true = v_engine * (1 + slip_sd_rel * s_i) + floor_i * s'_i`` where
   ``s_i``, ``s'_i`` are unit-variance Gauss-Markov (AR(1)) processes with
   correlation time ``slip_correlation_s`` and the floor term acts only while
   the engine moves. A standing robot does not drift.

The odometry (``AgentState.odometry``) integrates step 2's engine velocity
without slip, in a frame that is (0, 0, 0) when the agent is added: what a
real walk engine believes. Beams, trainer moves, pushes and collisions are
not in it. The difference between odometry and truth is therefore exactly the
slip (plus those external moves), an honest motion-model noise for a
localizer.

Poses are integrated with the mid-step heading:
``x += (vx cos(theta + omega dt/2) - vy sin(theta + omega dt/2)) dt``.

Ball
----
On the ground the ball decelerates as ``dv/dt = -ball_drag_per_s * v -
ball_rolling_friction_mps2 * v/|v|`` and stops when the friction would turn it
around, so a ball rolling at v0 stops after
``t* = ln(1 + k v0 / c) / k`` having travelled ``(v0 - c t*) / k``
(k = drag, c = friction). k = 1.05 /s is the decay fitted to the real
server's rolling-ball recordings (2.1 % of the speed per cycle, see
tests/fixtures/simspark/rolling_ball.jsonl; the fit leaves c ~ 0, the small
default c only makes the ball stop in finite time). In the air the ball
falls with gravity, slowed only by the spec's linear air drag, and bounces on
the ground. It bounces off the goal posts (vertical cylinders at
``(+-half_length, +-goal_width/2)``), off the goals' back and side nets
(segments, below the crossbar), and off the players' feet: a player walking
into the ball pushes it (dribbling) like an infinitely heavy disc of radius
``ball_contact_radius_m`` with restitution ``dribble_restitution``. Fast
balls are integrated in sub-steps of at most half a ball radius so they do
not tunnel through posts or nets.

Players, collisions, falls
--------------------------
Bodies are discs of radius ``player_radius_m``; overlapping discs are pushed
apart, each by half the overlap. When two players come into contact with a
closing speed above ``fall_speed_threshold_mps``, with probability
``collision_fall_prob`` someone falls: both with probability
``both_fall_prob``, else one of the two at random (seeded). A fallen agent
lies (torso pitch or roll +-pi/2, tipped in the direction it was pushed)
until it sends ``get_up``, which takes ``get_up_s`` during which the torso
rights itself linearly; only then can it walk again. ``acc_body()`` reads
gravity in torso axes, so an agent detects its fall from ``ACC`` as on the
real server.

Everything random draws from the one ``np.random.Generator`` given to the
world, in a fixed order, so a seed and a sequence of calls give one history.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from shared.field import FieldModel, wrap_angle
from shared.robots import NAO
from shared.schemas import AgentTruth, GroundTruth

__all__ = [
    "SIDES",
    "UnknownAgentError",
    "WorldParams",
    "AgentState",
    "BallState",
    "WorldEvent",
    "World",
]

SIDES = ("left", "right")
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi
#: timers (s) count down by dt; this absorbs the rounding of repeated subtraction
_TIME_EPS_S = 1e-9


class UnknownAgentError(KeyError):
    """An agent (side, unum) that is not in the world."""

    def __init__(self, side: str, unum: int) -> None:
        self.side = side
        self.unum = unum
        super().__init__(f"no agent {side} #{unum} in the world")

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return self.args[0]


def _check_side(side: str) -> None:
    if side not in SIDES:
        raise ValueError(f"side must be 'left' or 'right', not {side!r}")


def _check_finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite numbers, got {values!r}")


@dataclass(frozen=True)
class WorldParams:
    """The stand-in Nao's walk, kick, falls and the ball physics.

    Defaults sit near UT Austin Villa's optimized omnidirectional walk (0.64 m/s
    forward, 0.71 m/s sprint, measured over 10 s from a stop) and the real
    server's ball. All robot types behave alike in this world.
    """

    # --- walk limits, body frame -------------------------------------------
    #: forward speed limit (m/s)
    max_forward_mps: float = 0.7
    #: backward speed limit (m/s, positive)
    max_backward_mps: float = 0.4
    #: sideways speed limit (m/s)
    max_sideways_mps: float = 0.4
    #: turn rate limit (rad/s)
    max_turn_rps: float = 2.0
    #: largest change of the (vx, vy) walk velocity per second (m/s^2)
    linear_accel_mps2: float = 1.5
    #: largest change of the turn rate per second (rad/s^2)
    turn_accel_rps2: float = 4.0
    # --- slip: true motion = engine motion * (1 + 5 % noise) + floor -------
    #: standard deviation of the relative slip per body axis (fraction)
    slip_sd_rel: float = 0.05
    #: standard deviation of the additive linear slip while walking (m/s)
    slip_floor_mps: float = 0.01
    #: standard deviation of the additive turn slip while walking (rad/s)
    slip_floor_rps: float = 0.02
    #: correlation time of the slip processes (s)
    slip_correlation_s: float = 0.5
    # --- a walking torso, as a real walk moves it ------------------------------
    # Measured on the real rcssserver3d walking recording (tests/fixtures/simspark/walking.jsonl.gz,
    # a public team's Nao walk at 0.64 m/s, the torso's attitude from the gyroscope and each frame's
    # ground plane): roll sd 2.0 deg, pitch 2.9 deg forward with sd 3.1 deg, and an accelerometer
    # whose magnitude strays by 7.8 m/s^2 (sd) from gravity.
    # The games keep an upright torso and the odometry (their measured figures were made so);
    # WorldParams.real_walk() turns on what the recording shows.
    #: amplitude of the torso's sideways sway while walking (rad), at the gait frequency
    walk_sway_roll_rad: float = 0.0
    #: amplitude of the torso's pitch oscillation while walking (rad), at twice the gait frequency
    walk_sway_pitch_rad: float = 0.0
    #: forward lean of the torso at the top forward speed (rad), in proportion to the walk's speed
    walk_lean_rad: float = 0.0
    #: gait frequency (Hz): one left and one right step
    walk_gait_hz: float = 1.6
    #: standard deviation of the accelerometer's noise per axis while walking (m/s^2): the steps' impacts
    walk_acc_noise_mps2: float = 0.0
    #: whether perceptions carry the walk engine's odometry (ODO); the real servers send none
    send_odometry: bool = True
    # --- head ----------------------------------------------------------------
    #: neck pan / tilt speed towards their targets (rad/s)
    head_speed_rps: float = 3.5
    # --- bodies and collisions -----------------------------------------------
    #: radius of the disc a player occupies against other players (m)
    player_radius_m: float = 0.15
    #: radius of the disc (legs and feet) the ball bounces off (m)
    ball_contact_radius_m: float = 0.10
    #: a ball higher than this (centre, m) passes over a standing player
    player_height_m: float = 0.55
    #: restitution of the ball off a player's feet (0 = carried, 1 = elastic)
    dribble_restitution: float = 0.3
    #: closing speed above which a new player-player contact may cause a fall (m/s)
    fall_speed_threshold_mps: float = 0.4
    #: probability that such a contact knocks someone down
    collision_fall_prob: float = 0.5
    #: given a fall, probability that both players fall (else one at random)
    both_fall_prob: float = 0.3
    #: duration of the get-up motion (s)
    get_up_s: float = 2.0
    #: torso centre above the ground while lying (m)
    fallen_torso_height_m: float = 0.08
    # --- kick ------------------------------------------------------------------
    #: nearest and farthest ball centre in front of the body centre for a kick (m)
    kick_reach_min_m: float = 0.12
    kick_reach_max_m: float = 0.30
    #: largest sideways offset of the ball centre from the body axis for a kick (m)
    kick_reach_lateral_m: float = 0.18
    #: largest kick direction relative to the body heading (rad, 60 deg)
    kick_max_angle_rad: float = math.radians(60.0)
    #: largest ball speed a kick gives (m/s)
    kick_max_speed_mps: float = 6.0
    #: relative standard deviation of the kicked ball's speed
    kick_speed_sd_rel: float = 0.08
    #: standard deviation of the kicked ball's direction (rad, 4 deg)
    kick_direction_sd_rad: float = math.radians(4.0)
    #: time from the kick command to the foot meeting the ball (s)
    kick_windup_s: float = 0.2
    #: time from the kick command until the agent can walk again (s)
    kick_duration_s: float = 0.6
    #: highest ball centre above its resting height that can be kicked (m)
    kick_max_ball_lift_m: float = 0.05
    # --- ball ------------------------------------------------------------------
    #: linear decay of a rolling ball's speed (1/s); fitted to the real server
    ball_drag_per_s: float = 1.05
    #: constant rolling friction deceleration (m/s^2)
    ball_rolling_friction_mps2: float = 0.02
    #: linear air drag of a flying ball (1/s): the spec's 0.01 N s/m over 0.026 kg
    ball_air_drag_per_s: float = 0.01 / 0.026
    #: vertical restitution of the ball on the ground
    ball_ground_restitution: float = 0.5
    #: a ball hitting the ground slower than this stops bouncing (m/s)
    ball_bounce_min_mps: float = 0.3
    #: radius of a goal post (m)
    post_radius_m: float = 0.05
    #: restitution of the ball off a goal post
    post_restitution: float = 0.6
    #: restitution of the ball off a goal net
    net_restitution: float = 0.2
    gravity_mps2: float = 9.81
    # --- beam noise (the real server's: uniform +-0.05 m, +-10 deg) ------------
    beam_noise_xy_m: float = 0.05
    beam_noise_theta_rad: float = math.radians(10.0)

    @classmethod
    def real_walk(cls, **overrides) -> "WorldParams":
        """A walking torso as on the real rcssserver3d recording (see the figures above), and no odometry.

        Roll sd 2.0 deg, pitch sd 3.1 deg (as sinusoids: amplitude sd * sqrt 2), a forward lean
        of 2.9 deg at 0.64 m/s, an accelerometer 5 m/s^2 (sd per axis) off while walking.
        """
        base = dict(
            walk_sway_roll_rad=math.radians(2.0) * math.sqrt(2.0),
            walk_sway_pitch_rad=math.radians(3.1) * math.sqrt(2.0),
            walk_lean_rad=math.radians(2.9) * cls.max_forward_mps / 0.64,
            walk_acc_noise_mps2=5.0,
            send_odometry=False,
        )
        base.update(overrides)
        return cls(**base)

    def __post_init__(self) -> None:
        for name in (
            "max_forward_mps", "max_backward_mps", "max_sideways_mps", "max_turn_rps",
            "linear_accel_mps2", "turn_accel_rps2", "slip_correlation_s", "head_speed_rps",
            "player_radius_m", "ball_contact_radius_m", "player_height_m", "get_up_s",
            "fallen_torso_height_m", "kick_reach_max_m", "kick_reach_lateral_m",
            "kick_max_angle_rad", "kick_max_speed_mps", "kick_duration_s", "gravity_mps2",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"WorldParams.{name} must be a positive number, got {value!r}")
        for name in (
            "slip_sd_rel", "slip_floor_mps", "slip_floor_rps", "kick_reach_min_m",
            "kick_speed_sd_rel", "kick_direction_sd_rad", "kick_windup_s", "kick_max_ball_lift_m",
            "ball_drag_per_s", "ball_rolling_friction_mps2", "ball_air_drag_per_s",
            "ball_bounce_min_mps", "post_radius_m", "fall_speed_threshold_mps",
            "beam_noise_xy_m", "beam_noise_theta_rad",
            "walk_sway_roll_rad", "walk_sway_pitch_rad", "walk_lean_rad", "walk_gait_hz", "walk_acc_noise_mps2",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"WorldParams.{name} must be >= 0, got {value!r}")
        for name in (
            "dribble_restitution", "collision_fall_prob", "both_fall_prob",
            "ball_ground_restitution", "post_restitution", "net_restitution",
        ):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"WorldParams.{name} must be in [0, 1], got {value!r}")
        if self.kick_reach_min_m >= self.kick_reach_max_m:
            raise ValueError("WorldParams.kick_reach_min_m must be below kick_reach_max_m")
        if self.kick_windup_s > self.kick_duration_s:
            raise ValueError("WorldParams.kick_windup_s must not exceed kick_duration_s")


@dataclass(slots=True)
class BallState:
    """The ball's centre (m) and velocity (m/s), global frame."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0

    @property
    def speed(self) -> float:
        """Speed over the ground (m/s)."""
        return math.hypot(self.vx, self.vy)


@dataclass(slots=True)
class AgentState:
    """One robot's state.

    ``x, y, theta``: the body's ground pose (torso centre projected on the
    ground, torso heading), global frame. ``vx, vy``: its true velocity over
    the ground, GLOBAL frame (m/s); ``omega`` its true turn rate (rad/s).
    ``walk_vx, walk_vy, walk_omega``: the walk engine's velocity, BODY frame,
    without slip. ``odometry``: the engine's integrated pose (x, y, theta) in
    its own odometry frame (see the module docstring). ``head_pan`` /
    ``head_tilt``: neck angles (rad; pan + left, tilt + up).
    ``torso_roll`` / ``torso_pitch``: the torso's tilt (rad, see
    :func:`shared.geometry.torso_rotation`; pitch + tips forward), 0 upright.
    ``torso_height``: the torso centre above the ground now (m);
    ``standing_torso_height`` when upright (the real server's trainer-placed
    robots stand 0.03 m low, which a test can reproduce here).
    ``beam_pose``: the team-frame pose last asked for with ``beam`` (before
    noise), the agent's kick-off position; ``beam_count`` how many beams so far.
    """

    side: str
    unum: int
    robot_type: int = 0
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    omega: float = 0.0
    walk_vx: float = 0.0
    walk_vy: float = 0.0
    walk_omega: float = 0.0
    last_walk_command: tuple[float, float, float] = (0.0, 0.0, 0.0)
    odometry: tuple[float, float, float] = (0.0, 0.0, 0.0)
    head_pan: float = 0.0
    head_tilt: float = 0.0
    head_pan_target: float = 0.0
    head_tilt_target: float = 0.0
    fallen: bool = False
    getting_up_s_left: float = 0.0
    kick_s_left: float = 0.0
    torso_roll: float = 0.0
    torso_pitch: float = 0.0
    #: how fast the torso tilted during the last step (rad/s): what the gyroscope reads about x and y
    torso_roll_rate: float = 0.0
    torso_pitch_rate: float = 0.0
    standing_torso_height: float = NAO.torso_height
    torso_height: float = NAO.torso_height
    beam_pose: Optional[tuple[float, float, float]] = None
    #: how many times the agent has beamed
    beam_count: int = 0
    # private: slip processes (3 relative + 3 floor, unit variance), the
    # pending kick (speed, direction, windup left) and the lying orientation
    _slip: list = field(default_factory=lambda: [0.0] * 6, repr=False)
    #: the walk's phase (rad) and this step's accelerometer noise (m/s^2, torso axes)
    _gait_phase: float = field(default=0.0, repr=False)
    _last_tilt: tuple = field(default=(0.0, 0.0), repr=False)
    _acc_noise: tuple = field(default=(0.0, 0.0, 0.0), repr=False)
    _kick: Optional[list] = field(default=None, repr=False)
    _lying: tuple[float, float] = field(default=(0.0, 0.0), repr=False)

    @property
    def key(self) -> tuple[str, int]:
        return (self.side, self.unum)

    @property
    def kicking(self) -> bool:
        """True while a kick motion runs (the agent cannot walk)."""
        return self.kick_s_left > 0.0

    @property
    def can_walk(self) -> bool:
        return not self.fallen and self.kick_s_left <= 0.0

    def team_pose(self) -> tuple[float, float, float]:
        """The body's pose (x, y, theta) in its own team's frame."""
        if self.side == "left":
            return (self.x, self.y, self.theta)
        return (-self.x, -self.y, wrap_angle(self.theta + math.pi))

    def acc_body(self, gravity_mps2: float = 9.81) -> tuple[float, float, float]:
        """The accelerometer reading (m/s^2): gravity in torso axes, (0, 0, g) upright.

        ``R_torso^T @ (0, 0, g)`` with ``R_torso = Ry(pitch) Rx(roll)``, which
        :func:`shared.geometry.torso_tilt_from_acc` inverts, plus the steps'
        impacts while walking (``WorldParams.walk_acc_noise_mps2``).
        """
        cr, sr = math.cos(self.torso_roll), math.sin(self.torso_roll)
        cp, sp = math.cos(self.torso_pitch), math.sin(self.torso_pitch)
        g = gravity_mps2
        nx, ny, nz = self._acc_noise
        return (-sp * g + nx, sr * cp * g + ny, cr * cp * g + nz)

    def gyro_body_dps(self) -> tuple[float, float, float]:
        """The gyroscope reading (deg/s) about the torso axes: the tilt rates (a fall, getting up) and the turn rate.

        Consistent with :meth:`acc_body_mps2`, so that an attitude filter fusing
        both (shared/attitude.py) sees one motion, as on a real server.
        """
        return (math.degrees(self.torso_roll_rate), math.degrees(self.torso_pitch_rate), math.degrees(self.omega))


@dataclass(frozen=True, slots=True)
class WorldEvent:
    """Something that happened during one :meth:`World.step`.

    ``kind``:

    * ``"kick"``: the agent's foot met the ball (it also counts as a touch);
    * ``"kick_missed"``: the ball had left the reach when the kick came;
    * ``"touch"``: the agent is in contact with the ball (once per step);
    * ``"collision"``: a new contact with ``other``, ``speed_mps`` the closing speed;
    * ``"fall"``: the agent fell;
    * ``"got_up"``: the agent finished getting up.

    ``time_s`` is the world time at the end of the step.
    """

    kind: str
    side: str
    unum: int
    time_s: float
    other: Optional[tuple[str, int]] = None
    speed_mps: float = 0.0


class World:
    """Agents and ball on one field, advanced by :meth:`step` (see the module docstring)."""

    def __init__(self, field: FieldModel, params: WorldParams, rng: np.random.Generator) -> None:
        if field.frame != "left":
            raise ValueError("the world needs the field in the global (left team's) frame")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.field = field
        self.params = params
        self.rng = rng
        # the accelerometer's noise draws from a stream of its own, spawned without drawing from
        # ``rng``, so that the world's other random events stay those of the same seed
        seed_seq = getattr(rng.bit_generator, "seed_seq", None)
        self._imu_rng = np.random.default_rng(seed_seq.spawn(1)[0] if seed_seq is not None else 0)
        self.agents: dict[tuple[str, int], AgentState] = {}
        self.ball = BallState(0.0, 0.0, field.ball_radius)
        #: ball centre at the start of the last step (global, m): with ``ball``
        #: it gives the segment the ball travelled, for line-crossing tests.
        self.ball_previous: tuple[float, float, float] = (0.0, 0.0, field.ball_radius)
        #: the agent that touched the ball last and when (world time, s)
        self.last_touch: Optional[tuple[str, int]] = None
        self.last_touch_time_s: float = -math.inf
        #: simulated time (s), advanced by step()
        self.time_s: float = 0.0
        self._contacts: set[tuple[tuple[str, int], tuple[str, int]]] = set()
        self._build_goal_obstacles()

    # --- agents ---------------------------------------------------------------
    def add_agent(self, side: str, unum: int, robot_type: int = 0) -> AgentState:
        """Add a robot; it starts outside its own half's touch line, facing the field.

        Position in its team frame: ``(-1.2 * unum, -(half_width + 1.0))``,
        heading +pi/2, like a player waiting at the side line before its beam.
        """
        _check_side(side)
        if not isinstance(unum, int) or not 1 <= unum <= 99:
            raise ValueError(f"unum must be an integer in 1..99, got {unum!r}")
        if not isinstance(robot_type, int) or not 0 <= robot_type <= 4:
            raise ValueError(f"robot_type must be an integer in 0..4, got {robot_type!r}")
        if (side, unum) in self.agents:
            raise ValueError(f"agent {side} #{unum} is already in the world")
        agent = AgentState(side=side, unum=unum, robot_type=robot_type)
        # start the slip processes in their stationary distribution
        agent._slip = self.rng.standard_normal(6).tolist()
        tx, ty, tth = -1.2 * unum, -(self.field.half_width + 1.0), _HALF_PI
        agent.x, agent.y, agent.theta = self._to_global(side, tx, ty, tth)
        self.agents[(side, unum)] = agent
        return agent

    def remove_agent(self, side: str, unum: int) -> None:
        self._agent(side, unum)
        del self.agents[(side, unum)]
        self._contacts = {c for c in self._contacts if (side, unum) not in c}
        if self.last_touch == (side, unum):
            self.last_touch = None

    def _agent(self, side: str, unum: int) -> AgentState:
        try:
            return self.agents[(side, unum)]
        except KeyError:
            _check_side(side)
            raise UnknownAgentError(side, unum) from None

    # --- commands ---------------------------------------------------------------
    def clip_walk(self, vx: float, vy: float, omega: float) -> tuple[float, float, float]:
        """A body-frame walk command clipped to the walk's limits (see the module docstring)."""
        p = self.params
        vx_max = p.max_forward_mps if vx >= 0.0 else p.max_backward_mps
        r2 = (vx / vx_max) ** 2 + (vy / p.max_sideways_mps) ** 2
        if r2 > 1.0:
            scale = 1.0 / math.sqrt(r2)
            vx, vy = vx * scale, vy * scale
        omega = min(max(omega, -p.max_turn_rps), p.max_turn_rps)
        return (float(vx), float(vy), float(omega))

    def command_walk(self, side: str, unum: int, vx: float, vy: float, omega: float) -> None:
        """Walk at (vx m/s forward, vy m/s left, omega rad/s), body frame, clipped to the limits.

        The command stays in force until the next one; a fallen or kicking
        agent keeps it and walks off with it once it can.
        """
        agent = self._agent(side, unum)
        _check_finite("walk command", vx, vy, omega)
        agent.last_walk_command = self.clip_walk(vx, vy, omega)

    def command_kick(self, side: str, unum: int, speed: float, direction: float) -> bool:
        """Start a kick of ``speed`` m/s (clipped to the maximum) towards ``direction`` rad
        relative to the body heading.

        False (and nothing happens) when the agent is down, already kicking,
        the direction is beyond ``kick_max_angle_rad`` or the ball is out of
        reach. The foot meets the ball ``kick_windup_s`` later (a ``kick``
        event, or ``kick_missed`` if the ball left the reach meanwhile); the
        agent stands still for ``kick_duration_s``.
        """
        agent = self._agent(side, unum)
        _check_finite("kick", speed, direction)
        if speed < 0.0:
            raise ValueError(f"kick speed must be >= 0, got {speed}")
        direction = wrap_angle(direction)
        if not agent.can_walk or abs(direction) > self.params.kick_max_angle_rad:
            return False
        if not self.ball_in_reach(agent):
            return False
        agent.kick_s_left = self.params.kick_duration_s
        agent._kick = [min(speed, self.params.kick_max_speed_mps), direction, self.params.kick_windup_s]
        agent.walk_vx = agent.walk_vy = agent.walk_omega = 0.0
        return True

    def command_head(self, side: str, unum: int, pan: float, tilt: float) -> None:
        """Turn the neck towards (pan, tilt) rad, clipped to the Nao's joint limits."""
        agent = self._agent(side, unum)
        _check_finite("head target", pan, tilt)
        agent.head_pan_target = min(max(pan, NAO.pan_limits[0]), NAO.pan_limits[1])
        agent.head_tilt_target = min(max(tilt, NAO.tilt_limits[0]), NAO.tilt_limits[1])

    def command_get_up(self, side: str, unum: int) -> None:
        """Start getting up (``get_up_s``); ignored unless the agent lies and is not already rising."""
        agent = self._agent(side, unum)
        if agent.fallen and agent.getting_up_s_left <= 0.0:
            agent.getting_up_s_left = self.params.get_up_s
            agent._lying = (agent.torso_roll, agent.torso_pitch)

    def knock_down(self, side: str, unum: int, push_direction: float | None = None) -> None:
        """Make an agent fall, tipped towards ``push_direction`` (global rad; None: forward)."""
        agent = self._agent(side, unum)
        self._fall(agent, agent.theta if push_direction is None else push_direction)

    # --- placement -----------------------------------------------------------------
    def beam(self, side: str, unum: int, x: float, y: float, theta: float) -> None:
        """Place an agent at (x, y, theta) of ITS TEAM's frame, with the real server's beam noise.

        Noise: uniform +-``beam_noise_xy_m`` on x and y, +-``beam_noise_theta_rad``
        on the heading. The agent stands upright and still. Whether a beam is
        allowed now is the referee's call (``Referee.beam_allowed``).
        """
        agent = self._agent(side, unum)
        _check_finite("beam pose", x, y, theta)
        p = self.params
        dx, dy = self.rng.uniform(-p.beam_noise_xy_m, p.beam_noise_xy_m, 2)
        dth = self.rng.uniform(-p.beam_noise_theta_rad, p.beam_noise_theta_rad)
        agent.beam_pose = (float(x), float(y), float(wrap_angle(theta)))
        agent.beam_count += 1
        gx, gy, gth = self._to_global(side, x + dx, y + dy, theta + dth)
        self._place(agent, gx, gy, gth)

    def move_agent(self, side: str, unum: int, x: float, y: float, theta: float) -> None:
        """Trainer: place an agent at (x, y, theta), GLOBAL frame, without noise, upright and still."""
        agent = self._agent(side, unum)
        _check_finite("agent pose", x, y, theta)
        self._place(agent, float(x), float(y), float(theta))

    def set_ball(
        self,
        x: float,
        y: float,
        z: float | None = None,
        vx: float = 0.0,
        vy: float = 0.0,
        vz: float = 0.0,
    ) -> None:
        """Trainer: put the ball's centre at (x, y, z) (z None: resting on the ground), velocity (m/s)."""
        r = self.field.ball_radius
        z = r if z is None else z
        _check_finite("ball state", x, y, z, vx, vy, vz)
        b = self.ball
        b.x, b.y, b.z = float(x), float(y), max(float(z), r)
        b.vx, b.vy, b.vz = float(vx), float(vy), float(vz)
        self.ball_previous = (b.x, b.y, b.z)

    def _place(self, agent: AgentState, x: float, y: float, theta: float) -> None:
        agent.x, agent.y, agent.theta = x, y, wrap_angle(theta)
        agent.vx = agent.vy = agent.omega = 0.0
        agent.walk_vx = agent.walk_vy = agent.walk_omega = 0.0
        agent.fallen = False
        agent.getting_up_s_left = agent.kick_s_left = 0.0
        agent._kick = None
        agent.torso_roll = agent.torso_pitch = 0.0
        agent._last_tilt = (0.0, 0.0)  # a beam is no motion the gyroscope sees
        agent.torso_height = agent.standing_torso_height

    @staticmethod
    def _to_global(side: str, x: float, y: float, theta: float) -> tuple[float, float, float]:
        if side == "left":
            return (x, y, wrap_angle(theta))
        return (-x, -y, wrap_angle(theta + math.pi))

    # --- queries ------------------------------------------------------------------
    def ball_in_body(self, agent: AgentState) -> tuple[float, float]:
        """The ball centre in the agent's body frame (forward, left), metres."""
        dx, dy = self.ball.x - agent.x, self.ball.y - agent.y
        c, s = math.cos(agent.theta), math.sin(agent.theta)
        return (c * dx + s * dy, -s * dx + c * dy)

    def ball_in_reach(self, agent: AgentState) -> bool:
        """True when the ball lies in the agent's kick window and near the ground."""
        p = self.params
        fx, fy = self.ball_in_body(agent)
        low = self.ball.z <= self.field.ball_radius + p.kick_max_ball_lift_m
        return low and p.kick_reach_min_m <= fx <= p.kick_reach_max_m and abs(fy) <= p.kick_reach_lateral_m

    # --- the step -------------------------------------------------------------------
    def ground_truth(self, cycle: int, sim_time_s: float, game_time_s: float, play_mode: str,
                     team_names: dict[str, str]) -> GroundTruth:
        """The world's state for the evaluation (global frame): the ball and every agent, by (side, unum).

        ``team_names`` per side (a side without a name is named by the side).
        """
        b = self.ball
        agents = [AgentTruth(team=team_names.get(side, side), side=side, unum=unum, x=a.x, y=a.y, theta=a.theta,
                             head_pan=a.head_pan, head_tilt=a.head_tilt, fallen=a.fallen, vx=a.vx, vy=a.vy)
                  for (side, unum), a in sorted(self.agents.items())]
        return GroundTruth(cycle=cycle, sim_time_s=sim_time_s, game_time_s=game_time_s, play_mode=play_mode,
                           ball=(b.x, b.y, b.z), ball_velocity=(b.vx, b.vy, b.vz), agents=agents)

    def step(self, dt: float = 0.02) -> list[WorldEvent]:
        """Advance the world by ``dt`` seconds; the events of this step, in order."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.time_s += dt
        events: list[WorldEvent] = []
        agents = list(self.agents.values())
        b = self.ball
        self.ball_previous = (b.x, b.y, b.z)
        # the tilt at the end of the last step, so that a fall between steps (knock_down) is in this
        # step's rate, as a real gyroscope sees every fall
        tilts = [a._last_tilt for a in agents]
        if agents and self.params.walk_acc_noise_mps2 > 0.0:
            acc_noise = (self._imu_rng.standard_normal((len(agents), 3)) * self.params.walk_acc_noise_mps2).tolist()
            for agent, eps in zip(agents, acc_noise):
                agent._acc_noise = tuple(eps) if agent.vx or agent.vy or agent.omega else (0.0, 0.0, 0.0)
        if agents:
            noise = self.rng.standard_normal((len(agents), 6)).tolist()
            for agent, eps in zip(agents, noise):
                self._step_agent(agent, dt, eps, events)
            self._resolve_player_contacts(agents, dt, events)
        for a, (roll, pitch) in zip(agents, tilts):
            a.torso_roll_rate = (a.torso_roll - roll) / dt
            a.torso_pitch_rate = (a.torso_pitch - pitch) / dt
            a._last_tilt = (a.torso_roll, a.torso_pitch)
        self._step_ball(agents, dt, events)
        return events

    def _step_agent(self, a: AgentState, dt: float, eps: list, events: list) -> None:
        p = self.params
        # head: move towards the target at a bounded speed
        max_turn = p.head_speed_rps * dt
        a.head_pan += min(max(a.head_pan_target - a.head_pan, -max_turn), max_turn)
        a.head_tilt += min(max(a.head_tilt_target - a.head_tilt, -max_turn), max_turn)

        # kick in progress: the foot meets the ball at the end of the wind-up
        if a.kick_s_left > 0.0:
            a.kick_s_left -= dt
            if a.kick_s_left <= _TIME_EPS_S:
                a.kick_s_left = 0.0
            if a._kick is not None:
                a._kick[2] -= dt
                if a._kick[2] <= _TIME_EPS_S:
                    speed, direction, _ = a._kick
                    a._kick = None
                    self._kick_ball(a, speed, direction, events)

        # getting up: the torso rights itself linearly
        if a.getting_up_s_left > 0.0:
            a.getting_up_s_left -= dt
            if a.getting_up_s_left <= _TIME_EPS_S:
                a.getting_up_s_left = 0.0
            left = a.getting_up_s_left / p.get_up_s
            a.torso_roll, a.torso_pitch = a._lying[0] * left, a._lying[1] * left
            a.torso_height = p.fallen_torso_height_m + (a.standing_torso_height - p.fallen_torso_height_m) * (1.0 - left)
            if a.getting_up_s_left <= 0.0:
                a.fallen = False
                a.torso_roll = a.torso_pitch = 0.0
                a.torso_height = a.standing_torso_height
                events.append(WorldEvent("got_up", a.side, a.unum, self.time_s))

        # walk engine: ramp towards the (already clipped) command
        if a.can_walk:
            tx, ty, tw = a.last_walk_command
            dvx, dvy = tx - a.walk_vx, ty - a.walk_vy
            dv = math.hypot(dvx, dvy)
            max_dv = p.linear_accel_mps2 * dt
            if dv > max_dv:
                dvx, dvy = dvx * max_dv / dv, dvy * max_dv / dv
            a.walk_vx += dvx
            a.walk_vy += dvy
            max_dw = p.turn_accel_rps2 * dt
            a.walk_omega += min(max(tw - a.walk_omega, -max_dw), max_dw)
        else:
            a.walk_vx = a.walk_vy = a.walk_omega = 0.0

        # slip: AR(1) processes of unit variance, always advanced so that the
        # random stream does not depend on who walks
        rho = math.exp(-dt / p.slip_correlation_s)
        gain = math.sqrt(1.0 - rho * rho)
        slip = a._slip
        for i in range(6):
            slip[i] = rho * slip[i] + gain * eps[i]
        wvx, wvy, wom = a.walk_vx, a.walk_vy, a.walk_omega
        walking = 1.0 if (wvx != 0.0 or wvy != 0.0 or wom != 0.0) else 0.0
        sd = p.slip_sd_rel
        fwd = wvx * (1.0 + sd * slip[0]) + walking * p.slip_floor_mps * slip[3]
        left_v = wvy * (1.0 + sd * slip[1]) + walking * p.slip_floor_mps * slip[4]
        turn = wom * (1.0 + sd * slip[2]) + walking * p.slip_floor_rps * slip[5]

        if a.can_walk and a.getting_up_s_left <= 0.0:
            # the torso sways and leans while walking and stands straight when still
            if walking:
                a._gait_phase = (a._gait_phase + 2.0 * math.pi * p.walk_gait_hz * dt) % (2.0 * math.pi)
                speed = min(1.0, math.hypot(wvx, wvy) / p.max_forward_mps)
                a.torso_roll = p.walk_sway_roll_rad * math.sin(a._gait_phase)
                a.torso_pitch = p.walk_lean_rad * speed + p.walk_sway_pitch_rad * math.sin(2.0 * a._gait_phase)
            else:
                a._gait_phase = 0.0
                a.torso_roll = a.torso_pitch = 0.0
        if not walking:
            a.vx = a.vy = a.omega = 0.0
            return
        # truth: integrate with the mid-step heading
        mid = a.theta + 0.5 * turn * dt
        c, s = math.cos(mid), math.sin(mid)
        a.vx, a.vy, a.omega = c * fwd - s * left_v, s * fwd + c * left_v, turn
        a.x += a.vx * dt
        a.y += a.vy * dt
        a.theta = wrap_angle(a.theta + turn * dt)

        # odometry: the engine's velocity without slip, same integration
        ox, oy, oth = a.odometry
        mid = oth + 0.5 * wom * dt
        c, s = math.cos(mid), math.sin(mid)
        a.odometry = (ox + (c * wvx - s * wvy) * dt, oy + (s * wvx + c * wvy) * dt, wrap_angle(oth + wom * dt))

    def _fall(self, a: AgentState, push_direction: float) -> None:
        """Lay an agent down, tipped towards the global direction ``push_direction``."""
        if a.fallen and a.getting_up_s_left <= 0.0:
            return
        rel = wrap_angle(push_direction - a.theta)
        forward, leftward = math.cos(rel), math.sin(rel)
        if abs(forward) >= abs(leftward):
            # pushed forward -> falls on its face (pitch +pi/2)
            roll, pitch = 0.0, math.copysign(_HALF_PI, forward)
        else:
            # pushed to its right (negative leftward) -> roll + (see torso_rotation)
            roll, pitch = -math.copysign(_HALF_PI, leftward), 0.0
        a.fallen = True
        a.getting_up_s_left = 0.0
        a.kick_s_left = 0.0
        a._kick = None
        a.walk_vx = a.walk_vy = a.walk_omega = 0.0
        a.torso_roll, a.torso_pitch = roll, pitch
        a.torso_height = self.params.fallen_torso_height_m

    def _resolve_player_contacts(self, agents: list[AgentState], dt: float, events: list) -> None:
        """Separate overlapping players; roll for falls on new, fast contacts."""
        p = self.params
        n = len(agents)
        contacts: set = set()
        if n >= 2:
            pos = np.array([(a.x, a.y) for a in agents])
            diff = pos[None, :, :] - pos[:, None, :]
            dist2 = np.einsum("ijk,ijk->ij", diff, diff)
            limit = (2.0 * p.player_radius_m) ** 2
            ii, jj = np.nonzero(np.triu(dist2 < limit, k=1))
            for i, j in zip(ii.tolist(), jj.tolist()):
                a, b = agents[i], agents[j]
                dx, dy = b.x - a.x, b.y - a.y
                d = math.hypot(dx, dy)
                if d < 1e-9:  # exactly on top of each other: separate along x
                    nx, ny = 1.0, 0.0
                else:
                    nx, ny = dx / d, dy / d
                closing = (a.vx - b.vx) * nx + (a.vy - b.vy) * ny
                half = 0.5 * (2.0 * p.player_radius_m - d)
                a.x -= nx * half
                a.y -= ny * half
                b.x += nx * half
                b.y += ny * half
                pair = (a.key, b.key) if a.key < b.key else (b.key, a.key)
                contacts.add(pair)
                if pair in self._contacts:
                    continue
                events.append(WorldEvent("collision", a.side, a.unum, self.time_s, b.key, max(closing, 0.0)))
                if closing > p.fall_speed_threshold_mps:
                    u_fall, u_both, u_which = self.rng.random(3).tolist()
                    if u_fall < p.collision_fall_prob:
                        push_a = math.atan2(-ny, -nx)  # a is pushed away from b
                        push_b = math.atan2(ny, nx)
                        victims = [(a, push_a), (b, push_b)]
                        if u_both >= p.both_fall_prob:
                            victims = [victims[0] if u_which < 0.5 else victims[1]]
                        for victim, push in victims:
                            if not victim.fallen:
                                self._fall(victim, push)
                                events.append(WorldEvent("fall", victim.side, victim.unum, self.time_s))
        self._contacts = contacts
        # players do not walk through the goal posts
        reach = p.player_radius_m + p.post_radius_m
        for a in agents:
            if abs(a.x) > self.field.half_length - 1.0:
                for px, py in self._posts:
                    dx, dy = a.x - px, a.y - py
                    d = math.hypot(dx, dy)
                    if 1e-9 < d < reach:
                        a.x, a.y = px + dx * reach / d, py + dy * reach / d

    # --- kicks and the ball ----------------------------------------------------------
    def _kick_ball(self, a: AgentState, speed: float, direction: float, events: list) -> None:
        p = self.params
        if not self.ball_in_reach(a):
            events.append(WorldEvent("kick_missed", a.side, a.unum, self.time_s))
            return
        e_speed, e_dir = self.rng.standard_normal(2).tolist()
        v = max(0.0, speed * (1.0 + p.kick_speed_sd_rel * e_speed))
        heading = a.theta + direction + p.kick_direction_sd_rad * e_dir
        b = self.ball
        b.vx, b.vy, b.vz = v * math.cos(heading), v * math.sin(heading), 0.0
        self.last_touch = a.key
        self.last_touch_time_s = self.time_s
        events.append(WorldEvent("kick", a.side, a.unum, self.time_s, speed_mps=v))
        events.append(WorldEvent("touch", a.side, a.unum, self.time_s))

    def _build_goal_obstacles(self) -> None:
        f = self.field
        hl, gw, depth = f.half_length, f.goal_half_width, f.goal_depth
        self._posts = [(sx * hl, sy * gw) for sx in (1.0, -1.0) for sy in (1.0, -1.0)]
        nets = []
        for sx in (1.0, -1.0):
            back = sx * (hl + depth)
            nets.append((back, -gw, back, gw))  # back net
            nets.append((sx * hl, gw, back, gw))  # side nets
            nets.append((sx * hl, -gw, back, -gw))
        self._nets = nets

    def _step_ball(self, agents: list[AgentState], dt: float, events: list) -> None:
        p = self.params
        b = self.ball
        r = self.field.ball_radius
        speed = math.sqrt(b.vx * b.vx + b.vy * b.vy + b.vz * b.vz)
        n_sub = min(20, max(1, math.ceil(speed * dt / (0.5 * r))))
        h = dt / n_sub
        # players near enough to touch the ball during this step
        reach = p.ball_contact_radius_m + r + speed * dt + 1.0
        near = [a for a in agents if abs(a.x - b.x) < reach and abs(a.y - b.y) < reach]
        near_goal = abs(b.x) > self.field.half_length - 1.0 - speed * dt
        touched: set = set()
        for _ in range(n_sub):
            airborne = b.z > r + 1e-9 or b.vz > 0.0
            if airborne:
                b.vz -= p.gravity_mps2 * h
                damp = max(0.0, 1.0 - p.ball_air_drag_per_s * h)
                b.vx *= damp
                b.vy *= damp
            b.x += b.vx * h
            b.y += b.vy * h
            b.z += b.vz * h
            if b.z <= r:
                b.z = r
                if b.vz < -p.ball_bounce_min_mps:
                    b.vz = -p.ball_ground_restitution * b.vz
                else:
                    b.vz = 0.0
            if b.z <= r + 1e-9 and b.vz == 0.0:
                s = math.hypot(b.vx, b.vy)
                if s > 0.0:
                    s_new = s - (p.ball_drag_per_s * s + p.ball_rolling_friction_mps2) * h
                    if s_new <= 0.0:
                        b.vx = b.vy = 0.0
                    else:
                        b.vx *= s_new / s
                        b.vy *= s_new / s
            if near_goal and b.z < self.field.goal_height + r:
                self._ball_vs_goal(r)
            for a in near:
                if self._ball_vs_player(a, r):
                    touched.add(a.key)
        for a in near:  # in agent order, for a deterministic event list
            if a.key in touched:
                self.last_touch = a.key
                self.last_touch_time_s = self.time_s
                events.append(WorldEvent("touch", a.side, a.unum, self.time_s))

    def _ball_vs_player(self, a: AgentState, r: float) -> bool:
        """Push the ball out of a player's feet disc; True on contact."""
        p = self.params
        b = self.ball
        if b.z - r > p.player_height_m:
            return False
        reach = p.ball_contact_radius_m + r
        dx, dy = b.x - a.x, b.y - a.y
        d2 = dx * dx + dy * dy
        if d2 >= reach * reach:
            return False
        d = math.sqrt(d2)
        if d < 1e-9:
            nx, ny = math.cos(a.theta), math.sin(a.theta)
        else:
            nx, ny = dx / d, dy / d
        b.x, b.y = a.x + nx * reach, a.y + ny * reach
        v_rel = (b.vx - a.vx) * nx + (b.vy - a.vy) * ny
        if v_rel < 0.0:
            impulse = (1.0 + p.dribble_restitution) * v_rel
            b.vx -= impulse * nx
            b.vy -= impulse * ny
        return True

    def _ball_vs_goal(self, r: float) -> None:
        """Bounce the ball off the goal posts (discs) and nets (segments)."""
        p = self.params
        b = self.ball
        reach = p.post_radius_m + r
        for px, py in self._posts:
            dx, dy = b.x - px, b.y - py
            d2 = dx * dx + dy * dy
            if d2 < reach * reach:
                self._bounce(dx, dy, math.sqrt(d2), reach, px, py, p.post_restitution)
        for x1, y1, x2, y2 in self._nets:
            ex, ey = x2 - x1, y2 - y1
            t = ((b.x - x1) * ex + (b.y - y1) * ey) / (ex * ex + ey * ey)
            t = min(max(t, 0.0), 1.0)
            qx, qy = x1 + t * ex, y1 + t * ey
            dx, dy = b.x - qx, b.y - qy
            d2 = dx * dx + dy * dy
            if d2 < r * r:
                if d2 < 1e-18:  # centre on the net: push back the way it came
                    dx, dy = -b.vx, -b.vy
                self._bounce(dx, dy, math.sqrt(d2), r, qx, qy, p.net_restitution)

    def _bounce(self, dx: float, dy: float, d: float, reach: float, qx: float, qy: float, restitution: float) -> None:
        """Put the ball at ``reach`` from (qx, qy) along (dx, dy) and reflect its normal velocity."""
        b = self.ball
        norm = math.hypot(dx, dy)
        if norm < 1e-12:
            return
        nx, ny = dx / norm, dy / norm
        b.x, b.y = qx + nx * reach, qy + ny * reach
        vn = b.vx * nx + b.vy * ny
        if vn < 0.0:
            b.vx -= (1.0 + restitution) * vn * nx
            b.vy -= (1.0 + restitution) * vn * ny
