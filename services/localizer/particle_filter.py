"""Self-localization of one agent: a particle filter with a local refinement (the localizer's pure core).

State: the body's ground pose ``(x, y, theta)`` in the agent's team frame
(metres, radians; own goal at negative x; theta counter-clockwise from +x, the
torso's heading, not the head's: the camera chain removes the neck's pan).

Per percept (one server cycle, :meth:`Localizer.update`):

1. Motion: every particle moves by the odometry difference with noise
   proportional to the motion (:mod:`~services.localizer.motion`), or
   diffuses when the server sends no odometry (tiny while the body is still).
   The quiet floors apply when the odometry shows no motion, the legs are
   still and no other robot was seen within ``contact_distance_m`` for
   ``contact_memory_s``: nothing can move the body then. With a robot that
   near, the refinement may fade its prior instead (a push the odometry does
   not see, :meth:`~services.localizer.refine.PoseTrack.update`).
2. Observation (when the percept carries vision): each particle's weight is
   multiplied by the frame's robust likelihood, compiled once per frame and
   evaluated for all particles at once
   (:class:`~services.localizer.observation.FrameLikelihood`: landmarks in
   3-D with the server's noise model, line points against the painted
   lines, landmarks that should be in view but are not).
3. Resampling, systematic, only when the effective sample size falls below
   ``resample_threshold * N`` (optionally KLD-sampling for an adaptive N).
   Steps 1-3 idle while one confident hypothesis explains every frame
   (``LocalizerParams.pf_idle``): a thousand particles then only repeat
   what the refinement knows; the best hypothesis is still scored against
   every frame, and the first frame it does not explain wakes the filter
   with its particles drawn from the best's Gaussian.
4. Estimate: a few refined hypotheses
   (:mod:`~services.localizer.hypotheses`), each a Gauss-Newton optimum of
   the same likelihood carried from frame to frame
   (:mod:`~services.localizer.refine`), born from the particle filter's
   modes and from sensor resetting; the estimate is the one with the most
   evidence. On SimSpark the hypotheses also estimate the server's fixed
   calibration offset of the camera, which the Localizer carries from one
   hypothesis to the next (``estimate_calibration``).
5. Recovery: when the best hypothesis explains less than ``lost_explained``
   of the frame (what is seen, and what it expects to see but is not
   there), poses computed from the frame alone are injected as particles
   and hypotheses (:mod:`~services.localizer.sensor_reset`); two such frames
   in a row count as a kidnap and reset the filter from the view. A reset
   pose near the best moves the best there (it was pushed); the others start
   ``reset_birth_penalty`` nats behind it, so the mirror pose a lines-only
   view fits just as well cannot take over. Below
   ``doubt_explained``, a search for a pose ``doubt_gap`` nats better does
   the same. Play-mode changes (the referee may have moved the agent) count
   as a bad frame; a fall widens the estimate by ``fall_xy_sd`` /
   ``fall_theta_sd`` instead, since it moves the body but is no kidnap.

The confidence is the probability that the estimate is within ``vouch_xy``
(0.05 m) and ``vouch_theta`` (1 deg) of the truth: the probability of the
best hypothesis among the live ones (the field is point-symmetric and lines
alone often fit several places; only landmark identities and what is missing
from the view tell them apart), times the Gaussian probability of its
covariance within those bounds, times the share of the view it explains.

Baselines (for the benchmark): :meth:`LocalizerParams.paper_algorithm1`
(the Apollo3D paper's Algorithm 1: resample every frame, weighted mean, no
refinement, no recovery) and :meth:`LocalizerParams.flat_likelihood`
(sigma 0.2 m / 0.2 rad, the mean of the heaviest cluster).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from shared.field import SIMSPARK_FIELD, FieldModel
from shared.attitude import LYING_TILT_RAD, AttitudeFilter
from shared.platform import Platform
from shared.geometry import camera_from_joints, camera_in_body, torso_rotation, torso_tilt_from_acc
from shared.robots import NAO, JointReset, RobotModel
from shared.schemas import Percept
from services.localizer.motion import (
    MotionNoise,
    diffuse_particles,
    is_body_still,
    motion_covariance,
    move_particles,
    odometry_delta,
)
from services.localizer.hypotheses import HypothesisSet, HypothesisSettings
from services.localizer.observation import (
    FLAT_VISION_NOISE,
    SIMSPARK_VISION_NOISE,
    FrameLikelihood,
    FrameObservations,
    LikelihoodSettings,
    VisionNoiseModel,
    build_frame,
    camera_height_offset,
    level_frame,
    field_geometry,
)
from services.localizer.refine import RefineSettings
from services.localizer.resampling import (
    KldSettings,
    effective_sample_size,
    kld_resample,
    systematic_resample,
)
from services.localizer.sensor_reset import ResetSettings, pose_hypotheses
from services.localizer.synthetic import simulate_vision

__all__ = [
    "LocalizerError",
    "LocalizerParams",
    "PoseEstimate",
    "Localizer",
    "mirror_pose",
    "bench_update_ms",
]


class LocalizerError(ValueError):
    """A call the localizer cannot honour (bad parameters, a pose that is not finite)."""


#: the server resets the joints in the physics step of a beam, shown one or two percepts after it: a
#: joint reset this soon after our own beam is the beam's, not a kidnap
BEAM_RESET_PERCEPTS = 5


def _wrap(a):
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def mirror_pose(pose: np.ndarray) -> np.ndarray:
    """The pose(s) (..., 3) seen identically on the point-symmetric field: ``(-x, -y, theta + pi)``."""
    out = np.array(pose, dtype=float)
    out[..., :2] *= -1.0
    out[..., 2] = _wrap(out[..., 2] + np.pi)
    return out


@dataclass(frozen=True)
class LocalizerParams:
    """Everything tunable in the localizer (metres, radians, seconds; fractions in [0, 1])."""

    n_particles: int = 1000
    vision_noise: VisionNoiseModel = SIMSPARK_VISION_NOISE
    likelihood: LikelihoodSettings = LikelihoodSettings()
    motion: MotionNoise = MotionNoise()
    #: resample when ESS < resample_threshold * N
    resample_threshold: float = 0.5
    #: the paper's Algorithm 1: resample (multinomially) before every weighting
    resample_every_frame: bool = False
    #: KLD-sampling for an adaptive particle count (None: fixed n_particles)
    kld: Optional[KldSettings] = None
    #: roughening after resampling, so that duplicated particles spread again
    resample_jitter_xy: float = 0.003
    resample_jitter_theta: float = math.radians(0.1)
    #: "refined" (mode + Gauss-Newton), "mode" (mean of the heaviest cluster) or "mean" (all particles)
    estimator: str = "refined"
    refine: RefineSettings = RefineSettings()
    #: sensor resetting (recovery); off for the paper's algorithm
    sensor_reset: bool = True
    reset: ResetSettings = ResetSettings()
    #: a frame whose view the estimate explains less than this counts as a bad frame
    lost_explained: float = 0.5
    #: below this share, look for a pose that explains the frame ``doubt_gap`` nats better
    doubt_explained: float = 0.8
    doubt_gap: float = 3.0
    kidnap_frames: int = 2
    injection_fraction: float = 0.3
    #: nats a hypothesis born from sensor resetting starts behind the best (unless the agent
    #: was kidnapped or may have been moved by the referee): a body does not jump in play, and a
    #: lines-only view fits the mirror pose exactly as well as the true one, so a newborn must
    #: earn its lead over the best's history instead of inheriting it
    reset_birth_penalty: float = 8.0
    reset_uniform_fraction: float = 0.1
    reset_jitter_xy: float = 0.08
    reset_jitter_theta: float = math.radians(1.0)
    #: the server's beam noise: uniform +-0.05 m, +-10 degrees
    beam_xy_half_range: float = 0.05
    beam_theta_half_range: float = math.radians(10.0)
    #: the cluster around the mode
    mode_radius_xy: float = 0.5
    mode_radius_theta: float = math.radians(15.0)
    #: camera height above the robot model: prior sd, random walk (m / sqrt(s)) still and moving
    dz_prior_sd: float = 0.05
    dz_walk_still: float = 0.001
    dz_walk_moving: float = 0.02
    #: torso tilt from vertical beyond which the robot counts as fallen (no vision update)
    fallen_tilt: float = LYING_TILT_RAD
    #: torso tilt beyond which a frame that the estimate does not explain starts no recovery
    reset_max_tilt: float = math.radians(20.0)
    #: another robot seen this near (m) in the last ``contact_memory_s`` (s) may push the body
    #: unseen by the odometry: the quiet motion floors (MotionNoise) need nobody that near
    contact_distance_m: float = 1.5
    contact_memory_s: float = 1.0
    #: what a fall moves the body by, unseen by the odometry (sd, m and rad): the estimate's
    #: uncertainty grows by it when a fall is detected, so confidence drops while the robot is down
    fall_xy_sd: float = 0.15
    fall_theta_sd: float = math.radians(10.0)
    #: estimate the server's fixed calibration offset of the camera (refine.py); its prior is
    #: the vision noise model's uniform offset, so a model without one estimates nothing
    estimate_calibration: bool = True
    hypotheses: HypothesisSettings = HypothesisSettings()
    #: a particle mode this heavy that no hypothesis covers becomes one
    pf_birth_mass: float = 0.3
    #: below this particle mass near the best hypothesis, particles are drawn from it
    pf_support_mass: float = 0.2
    #: let the particle filter idle while the refined estimate needs no help from it: the best
    #: hypothesis is the only plausible one (probability >= ``pf_idle_probability``), explains at
    #: least ``doubt_explained`` of every frame and holds the particles' mass. Idle, the particles
    #: are neither moved nor weighted; the first frame the best does not explain (a push, a
    #: kidnap: it is scored every frame), a referee's play-mode change or a fall wakes the
    #: filter, its particles drawn from the best's Gaussian, and that frame is handled as usual
    pf_idle: bool = True
    pf_idle_probability: float = 0.99
    #: the confidence is the probability of an error within these bounds
    vouch_xy: float = 0.05
    vouch_theta: float = math.radians(1.0)
    cycle_s: float = 0.02
    #: correct the attitude filter's torso roll and pitch with every vision frame, from the
    #: heights of what it sees (observation.level_frame); off trusts the filter alone
    level_frames: bool = True
    #: without odometry, turn the pose by the gyroscope's rate about the vertical
    #: (AttitudeFilter.turn_rate) and leave only MotionNoise.gyro_theta to the random walk
    gyro_heading: bool = True

    def __post_init__(self) -> None:
        if self.n_particles < 10:
            raise LocalizerError(f"n_particles must be at least 10, got {self.n_particles}")
        if self.estimator not in ("refined", "mode", "mean"):
            raise LocalizerError(f"estimator must be 'refined', 'mode' or 'mean', got {self.estimator!r}")
        if not 0.0 < self.resample_threshold <= 1.0:
            raise LocalizerError(f"resample_threshold must be in (0, 1], got {self.resample_threshold}")
        for name in ("reset_birth_penalty", "contact_distance_m", "contact_memory_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise LocalizerError(f"{name} must be a finite number >= 0, got {value}")

    @classmethod
    def for_platform(cls, platform: Platform, **overrides) -> "LocalizerParams":
        """The parameters for a simulator: its vision noise, and line evidence only where lines are reported."""
        base = dict(
            vision_noise=VisionNoiseModel.of(platform.measurement_model),
            likelihood=LikelihoodSettings(line_perceptor=platform.sees_lines),
            # only a server that adds a calibration offset has one to estimate (the measurement
            # model may widen its noise for robustness without the server adding any offset)
            estimate_calibration=platform.vision.calibration_half_range_m > 0.0,
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def paper_algorithm1(cls, **overrides) -> "LocalizerParams":
        """The Apollo3D paper's Algorithm 1 as written: resample every frame, mean estimate, no refinement.

        No recovery either (the paper has none): start it with :meth:`Localizer.beam`.
        The mean of the heading is circular (a plain average of angles breaks at 180 degrees).
        """
        base = dict(
            resample_every_frame=True,
            estimator="mean",
            sensor_reset=False,
            resample_jitter_xy=0.0,
            resample_jitter_theta=0.0,
        )
        base.update(overrides)
        return cls(**base)

    @classmethod
    def flat_likelihood(cls, **overrides) -> "LocalizerParams":
        """The same filter with a flat likelihood (sigma 0.2 m, 0.2 rad) and no refinement."""
        base = dict(
            vision_noise=FLAT_VISION_NOISE,
            likelihood=LikelihoodSettings(floor_sd=0.0, line_floor_sd=0.2),
            estimator="mode",
        )
        base.update(overrides)
        return cls(**base)


@dataclass
class PoseEstimate:
    """The body's ground pose in the team frame with its uncertainty.

    ``cov`` is the 3x3 covariance of (x m, y m, theta rad). ``confidence`` in
    [0, 1]: the probability that the pose is within 0.05 m and 1 deg of the
    truth (>= 0.5 vouches for it). ``lost`` when the filter has no
    trustworthy hypothesis. ``vision_frames``: vision frames used since the
    current hypothesis started (a reset, a kidnap, a beam).
    ``camera_height`` (m) is the estimated camera height above the ground;
    ``tilt`` the torso's (roll, pitch) in radians.
    """

    x: float
    y: float
    theta: float
    cov: np.ndarray
    confidence: float
    n_particles: int
    lost: bool
    vision_frames: int
    camera_height: float = float("nan")
    #: the torso's (roll, pitch) rad at this percept (shared.attitude conventions), levelled by
    #: the frame when it had vision
    tilt: Optional[tuple[float, float]] = None


@dataclass
class _Mode:
    mean: np.ndarray  # (3,)
    cov: np.ndarray  # (3, 3)
    mass: float


def _circular_mean(theta: np.ndarray, weights: np.ndarray) -> float:
    return float(math.atan2(np.dot(weights, np.sin(theta)), np.dot(weights, np.cos(theta))))


def _weighted_pose(particles: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (3,) with a circular mean for theta, and covariance (3, 3), of particles (N, 3)."""
    total = float(np.sum(weights))
    w = weights / total
    mean = np.array([np.dot(w, particles[:, 0]), np.dot(w, particles[:, 1]), _circular_mean(particles[:, 2], w)])
    diff = particles - mean
    diff[:, 2] = _wrap(diff[:, 2])
    cov = (diff * w[:, None]).T @ diff
    return mean, cov


class Localizer:
    """One agent's self-localization (see the module doc). Not thread-safe; one per agent.

    ``field`` is the field model in any frame (it is put in the team frame of
    ``side``); ``rng`` (or ``seed``) drives every random draw, so two
    localizers with the same seed and percepts give the same estimates.
    """

    def __init__(
        self,
        field: FieldModel,
        side: str,
        robot: RobotModel = NAO,
        params: LocalizerParams | None = None,
        rng: np.random.Generator | None = None,
        seed: int = 0,
    ) -> None:
        if side not in ("left", "right"):
            raise LocalizerError(f"side must be 'left' or 'right', got {side!r}")
        self.field = field
        self.side = side
        self.field_team = field.in_team_frame(side)
        self.robot = robot
        self.params = params or LocalizerParams()
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self._geometry = field_geometry(self.field_team)
        #: the torso's roll and pitch (gyro + accelerometer), for the camera's elevation angles
        self._attitude = AttitudeFilter()
        self._body_joints = tuple(j for j in robot.joints if j not in (robot.pan_joint, robot.tilt_joint))
        self._hypotheses = HypothesisSet(self.params.hypotheses)
        self._refine_alone = dataclasses.replace(self.params.refine, fade_gate=math.inf)
        #: the camera's calibration offset (ex, ey), mean (2,) and covariance (2, 2), m, team frame:
        #: the agent's, not the pose's, so it survives resets and moves from hypothesis to hypothesis
        prior = self.params.vision_noise.calibration_variance
        self._calibration: tuple[np.ndarray, np.ndarray] | None = (
            (np.zeros(2), np.eye(2) * prior)
            if self.params.estimate_calibration and self.params.estimator == "refined" and prior > 0.0
            else None
        )
        self._prev_odometry: Optional[tuple[float, float, float]] = None
        self._prev_joints: dict[str, float] = {}
        self._prev_time: Optional[float] = None
        self._play_mode: Optional[str] = None
        self._joint_reset = JointReset()
        #: percepts since our own last beam (whose joint reset is not a kidnap)
        self._since_beam = BEAM_RESET_PERCEPTS + 1
        self._fallen = False
        #: server time (s) a robot was last seen within contact_distance_m (None: never)
        self._contact_seen_s: Optional[float] = None
        self._contact = False
        self._estimate: Optional[PoseEstimate] = None
        #: statistics of the last vision update, for tests and diagnostics
        self.last_update: dict = {}
        self.last_level = None
        self.reset_global()

    # --- public API ----------------------------------------------------------------------
    @property
    def particles(self) -> np.ndarray:
        """The particles (N, 3): x m, y m, theta rad (read-only view)."""
        view = self._particles.view()
        view.flags.writeable = False
        return view

    @property
    def weights(self) -> np.ndarray:
        """Normalized weights (N,) (read-only view)."""
        view = self._weights.view()
        view.flags.writeable = False
        return view

    @property
    def particles_idle(self) -> bool:
        """Whether the particle filter idles (``LocalizerParams.pf_idle``): its particles are then stale."""
        return self._pf_idle

    @property
    def hypotheses(self) -> HypothesisSet:
        """The refined hypotheses (best first); read them, do not change them."""
        return self._hypotheses

    @property
    def estimate(self) -> Optional[PoseEstimate]:
        """The last estimate returned by :meth:`update` (None before the first)."""
        return self._estimate

    def reset_global(self) -> None:
        """Forget the pose: particles uniform over the field and its border; the next frame resets from the view."""
        self._scatter()
        self._hypotheses.clear()
        self._dz = (0.0, self.params.dz_prior_sd**2)
        self._bad_frames = 0
        self._reset_pending = True
        self._suspect = False
        self._vision_frames = 0
        self._estimate = None

    def _scatter(self) -> None:
        """All particles (the full budget) uniform over the field, its border (``FieldModel.margin``: the
        referee stands robots up out there, at its outer edge) and 1 m beyond, any heading."""
        n = self._max_particles()
        hl = self.field_team.half_length + self.field_team.margin + 1.0
        hw = self.field_team.half_width + self.field_team.margin + 1.0
        self._particles = np.column_stack(
            (self.rng.uniform(-hl, hl, n), self.rng.uniform(-hw, hw, n), self.rng.uniform(-np.pi, np.pi, n))
        )
        self._weights = np.full(n, 1.0 / n)
        self._diffusion_var = (0.0, 0.0)
        self._pending_turn = 0.0
        self._pf_idle = False

    def beam(self, x: float, y: float, theta: float) -> None:
        """The agent was beamed to (x m, y m, theta rad) of its team frame: start there, with the beam noise."""
        if not all(math.isfinite(v) for v in (x, y, theta)):
            raise LocalizerError(f"beam pose must be finite, got {(x, y, theta)}")
        p = self.params
        self._start_around(x, y, theta, p.beam_xy_half_range, p.beam_theta_half_range)
        self._since_beam = 0

    def start_near(self, x: float, y: float, theta: float, xy_half_range: float, theta_half_range: float) -> None:
        """Start from a pose known only roughly: (x m, y m, theta rad) of the team frame, +- the half ranges.

        For a restarted localizer that was told the agent's last published
        estimate: the agent moved while no localizer ran, so the caller widens
        the ranges with the time that passed. Particles are uniform in the box
        and one hypothesis sits at the pose; a pose that turns out wrong is
        caught by the usual recovery (sensor resetting when the view is not
        explained).
        """
        if not all(math.isfinite(v) for v in (x, y, theta, xy_half_range, theta_half_range)):
            raise LocalizerError(f"start pose and ranges must be finite, got {(x, y, theta, xy_half_range, theta_half_range)}")
        if xy_half_range <= 0.0 or theta_half_range <= 0.0:
            raise LocalizerError(f"start ranges must be positive, got {xy_half_range} m, {theta_half_range} rad")
        self._start_around(x, y, theta, xy_half_range, min(theta_half_range, math.pi))

    def _start_around(self, x: float, y: float, theta: float, xy_half_range: float, theta_half_range: float) -> None:
        """Particles uniform in the box (x, y, theta) +- the half ranges; one hypothesis at its centre."""
        p = self.params
        n = p.n_particles
        self._particles = np.column_stack(
            (
                x + self.rng.uniform(-xy_half_range, xy_half_range, n),
                y + self.rng.uniform(-xy_half_range, xy_half_range, n),
                _wrap(theta + self.rng.uniform(-theta_half_range, theta_half_range, n)),
            )
        )
        self._weights = np.full(n, 1.0 / n)
        self._diffusion_var = (0.0, 0.0)
        self._pending_turn = 0.0
        self._pf_idle = False
        # the pose is in the team frame, so it also tells the field's halves apart: one hypothesis
        self._hypotheses.clear()
        cov = np.diag([xy_half_range**2 / 3.0] * 2 + [theta_half_range**2 / 3.0])
        self._hypotheses.add(
            np.array([x, y, _wrap(theta)]), self._dz[0], self._dz[1], 0.0, cov, calibration=self._calibration
        )
        self._bad_frames = 0
        self._reset_pending = False
        self._suspect = False
        self._vision_frames = 0
        self._estimate = None

    def update(self, percept: Percept) -> PoseEstimate:
        """Advance by one percept: motion update always, observation update when it carries vision."""
        attitude = self._attitude.update(percept.server_time_s, percept.gyro_dps, percept.acc_mps2)
        self._motion_update(percept)
        self._watch_events(percept)
        if percept.vision is not None and not self._fallen:
            position, rotation = camera_from_joints(self.robot, percept.joints_rad, attitude=attitude)
            frame = build_frame(percept.vision, self.field_team, position, rotation, self.params.vision_noise)
            if self.params.level_frames and not frame.is_empty:
                frame = self._level(frame, attitude)
            if not frame.is_empty:
                self._observation_update(frame)
        self._estimate = self._make_estimate()
        return self._estimate

    def _level(self, frame: FrameObservations, attitude: tuple[float, float]) -> FrameObservations:
        """The frame with the torso's tilt corrected from its ground plane; the attitude filter takes the correction."""
        pivot = np.array([0.0, 0.0, self.robot.torso_height])
        leveled, fit = level_frame(
            frame, pivot, math.sqrt(self._attitude.var), self._dz[0], math.sqrt(self._dz[1]) + 0.01
        )
        self.last_level = fit
        if fit.n_used:
            tilt = torso_rotation(fit.roll, fit.pitch) @ torso_rotation(*attitude)
            roll, pitch = torso_tilt_from_acc(tuple(tilt[2]))  # the up vector in the torso frame: row 2
            self._attitude.adopt(roll, pitch, 0.5 * float(np.trace(fit.cov)))
        return leveled

    # --- motion --------------------------------------------------------------------------------
    def _motion_update(self, percept: Percept) -> None:
        p = self.params
        now = percept.server_time_s
        dt = p.cycle_s if self._prev_time is None else min(max(now - self._prev_time, 0.0), 1.0)
        self._prev_time = now
        still = is_body_still(self._prev_joints, percept.joints_rad, percept.gyro_dps, self._body_joints)
        self._prev_joints = dict(percept.joints_rad)
        self._contact = self._contact_possible(percept)
        dz_walk = p.dz_walk_still if still else p.dz_walk_moving
        dz_var = dz_walk**2 * dt
        if percept.odometry is not None and self._prev_odometry is not None:
            delta = odometry_delta(self._prev_odometry, percept.odometry)
            quiet = still and delta == (0.0, 0.0, 0.0) and not self._contact
            if not self._pf_idle:
                self._apply_diffusion()
                self._particles = move_particles(self._particles, delta, p.motion, self.rng, quiet)
            self._hypotheses.predict(delta, motion_covariance(delta, p.motion, quiet), dz_var)
        elif dt > 0.0:
            rate_xy = p.motion.still_xy if still else p.motion.moving_xy
            rate_th = p.motion.still_theta if still else p.motion.moving_theta
            turn = 0.0
            # a lying body's heading is no heading: a fall widens the estimate instead (_watch_events)
            if p.gyro_heading and not self._lying() and percept.gyro_dps != (0.0, 0.0, 0.0):
                # the gyroscope measures the turn: what is left is its error, not the walk's
                turn = self._attitude.turn_rate(percept.gyro_dps) * dt
                rate_th = p.motion.still_theta if still else p.motion.gyro_theta
            var_xy, var_th = rate_xy**2 * dt, rate_th**2 * dt
            # the particles only matter at the next vision frame: the steps of a random walk
            # add their variances (and the turns their angles), so they take one step then
            # (see _apply_diffusion)
            self._diffusion_var = (self._diffusion_var[0] + var_xy, self._diffusion_var[1] + var_th)
            self._pending_turn += turn
            if turn != 0.0:
                self._hypotheses.predict((0.0, 0.0, turn), np.diag([var_xy, var_xy, var_th]), dz_var)
            else:
                self._hypotheses.diffuse(np.diag([var_xy, var_xy, var_th]), dz_var)
        self._prev_odometry = percept.odometry
        mean, var = self._dz
        self._dz = (mean, var + dz_var)

    def _contact_possible(self, percept: Percept) -> bool:
        """Whether another robot was seen within ``contact_distance_m`` in the last ``contact_memory_s``."""
        p = self.params
        if percept.vision is not None:
            me = percept.agent
            for player in percept.vision.players:
                if player.unum == me.unum and player.team == me.team:
                    continue  # its own arms and feet
                if any(polar[0] < p.contact_distance_m for polar in player.parts.values()):
                    self._contact_seen_s = percept.server_time_s
                    break
        seen = self._contact_seen_s
        return seen is not None and percept.server_time_s - seen <= p.contact_memory_s

    def _apply_diffusion(self) -> None:
        """Move the particles by the random walk accumulated since the last vision frame."""
        var_xy, var_th = self._diffusion_var
        if self._pending_turn != 0.0:
            self._particles[:, 2] = _wrap(self._particles[:, 2] + self._pending_turn)
        if var_xy > 0.0 or var_th > 0.0:
            self._particles = diffuse_particles(self._particles, math.sqrt(var_xy), math.sqrt(var_th), self.rng)
        self._diffusion_var = (0.0, 0.0)
        self._pending_turn = 0.0

    def _lying(self) -> bool:
        """Whether the filtered torso tilts more than ``fallen_tilt`` from the vertical."""
        return self._attitude.up[2] < math.cos(self.params.fallen_tilt)

    def _watch_events(self, percept: Percept) -> None:
        """Play-mode changes may come with a repositioning (suspect a kidnap); a fall widens the estimate;
        the server resetting every joint after no beam of ours is a kidnap (the referee stood the robot up
        at the touchline): the pose is forgotten, the next frames find it."""
        if self._joint_reset.update(percept.joints_rad.values()):
            # the robot stands upright where it was put: the attitude starts again from the accelerometer
            # (the gyroscope saw no turn, and its quiet samples would take 0.9 s to say so)
            self._attitude.reset()
            self._attitude.update(percept.server_time_s, percept.gyro_dps, percept.acc_mps2)
            if self._since_beam > BEAM_RESET_PERCEPTS:
                self._suspect = True
        self._since_beam += 1
        if self._play_mode is not None and percept.play_mode != self._play_mode:
            self._suspect = True
        self._play_mode = percept.play_mode
        # the filtered attitude, not one accelerometer sample: a step's impact can point a
        # single sample of rcssserver3d's accelerometer anywhere
        fallen = self._lying()
        if fallen and not self._fallen:
            # A fall (a push, a collision) moves the body by an amount the odometry does not see.
            # It is not a kidnap: widen the estimate and let the next frames pull it back. (Treating
            # the get-up as a suspected kidnap let a reset lock onto the mirror pose in crowded games.)
            var_xy = self.params.fall_xy_sd**2
            var_th = self.params.fall_theta_sd**2
            self._diffusion_var = (self._diffusion_var[0] + var_xy, self._diffusion_var[1] + var_th)
            self._hypotheses.diffuse(np.diag([var_xy, var_xy, var_th]), 0.0)
            self._wake()
        self._fallen = fallen

    # --- observation ----------------------------------------------------------------------------
    def _frame_dz(self, frame: FrameObservations) -> tuple[float, float]:
        """Camera height offset (m) and its variance for the particle filter's likelihood."""
        best = self._hypotheses.best
        if best is not None:
            return float(best.track.mean[3]), float(best.track.cov[3, 3])
        seen = camera_height_offset(frame)
        mean, var = self._dz
        if seen is not None:  # fuse the pose-free estimate into the running one (1-D Kalman)
            gain = var / (var + seen[1])
            mean, var = mean + gain * (seen[0] - mean), (1.0 - gain) * var
            self._dz = (mean, var)
        return mean, var

    def _wake(self) -> None:
        """End the particle filter's idling: particles drawn from the best hypothesis's Gaussian."""
        if not self._pf_idle:
            return
        self._pf_idle = False
        best = self._hypotheses.best
        self._diffusion_var = (0.0, 0.0)
        self._pending_turn = 0.0
        if best is None:
            self._scatter()
            return
        n = len(self._particles)
        cov = best.track.cov[:3, :3] + np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])
        new = self.rng.multivariate_normal(best.pose, cov, n)
        new[:, 2] = _wrap(new[:, 2])
        self._particles = new
        self._weights = np.full(n, 1.0 / n)

    def _may_idle(self) -> bool:
        """Whether the particle filter may idle after this frame (``LocalizerParams.pf_idle``)."""
        p = self.params
        best = self._hypotheses.best
        return (
            p.pf_idle
            and p.estimator == "refined"
            and p.sensor_reset
            and not p.resample_every_frame
            and best is not None
            and not self._reset_pending
            and best.explained >= p.doubt_explained
            and self._hypotheses.probability_of_best() >= p.pf_idle_probability
        )

    def _observation_update(self, frame: FrameObservations) -> None:
        p = self.params
        dz, dz_var = self._frame_dz(frame)
        likelihood = FrameLikelihood(frame, self._geometry, p.likelihood, dz, dz_var)
        best = self._hypotheses.best
        if best is not None:
            # the predicted best pose against this frame, negative evidence included
            best_score = likelihood(best.pose[None, :], negative_lines=True)
            explained = float(best_score.explained[0])
            best_ll = float(best_score.log_likelihood[0])
            informative = float(best_score.n_items[0]) >= 2.0
            if self._pf_idle:
                if not self._suspect and (explained >= p.doubt_explained or not informative):
                    self._idle_frame(likelihood, explained, best_score.n_observations)
                    return
                self._wake()
        self._apply_diffusion()
        if p.resample_every_frame:
            self._resample(multinomial=True)
        score = likelihood(self._particles, explained=best is None)
        ll = score.log_likelihood
        if best is None:
            explained = float(np.dot(self._weights, score.explained))
            best_ll = -np.inf
            informative = score.n_observations >= 2
        # a torso still getting up looks at its feet: its view is no evidence of a kidnap
        informative = informative and self._attitude.up[2] >= math.cos(p.reset_max_tilt)
        injected, kidnapped = 0, False
        if p.sensor_reset:
            if self._reset_pending:
                injected = self._inject(likelihood, 1.0 - p.reset_uniform_fraction, new_evidence=0.0)
                self._reset_pending = injected == 0
            elif informative and (explained < p.lost_explained or self._suspect):
                self._bad_frames += 1
                kidnapped = self._bad_frames >= p.kidnap_frames and explained < p.lost_explained
                if kidnapped:  # start over from this view, as after reset_global
                    self._scatter()
                    self._hypotheses.clear()
                    self._bad_frames = 0
                share = 1.0 - p.reset_uniform_fraction if kidnapped else p.injection_fraction
                # new hypotheses compete on this frame's evidence from where the best stood (minus
                # the penalty for a jump, unless the referee may have moved the body)
                if best is None or kidnapped:
                    start = 0.0
                else:
                    start = best.evidence - (0.0 if self._suspect else p.reset_birth_penalty)
                injected = self._inject(likelihood, share, new_evidence=start, reseed_best=not kidnapped)
            elif informative and explained < p.doubt_explained:
                # not lost, but is there a pose that explains this view much better?
                self._bad_frames = 0
                poses, hyp_ll = pose_hypotheses(likelihood, p.reset)
                if len(poses) and hyp_ll[0] > best_ll + p.doubt_gap:
                    start = best.evidence - p.reset_birth_penalty if best is not None else 0.0
                    injected = self._inject(likelihood, p.injection_fraction, start, (poses, hyp_ll), reseed_best=True)
            else:
                self._bad_frames = 0
            self._suspect = False
            if injected:
                ll = likelihood(self._particles, explained=False).log_likelihood
        else:
            self._reset_pending = False  # no recovery: the uniform particles are all there is
        logw = np.log(np.maximum(self._weights, 1e-300)) + ll
        w = np.exp(logw - np.max(logw))
        self._weights = w / np.sum(w)
        ess = effective_sample_size(self._weights)
        resampled = False
        if not p.resample_every_frame and ess < p.resample_threshold * len(self._weights):
            self._resample()
            resampled = True
        self.last_update = {
            "explained": explained,
            "ess": ess,
            "resampled": resampled,
            "injected": injected,
            "kidnapped": kidnapped,
            "n_observations": score.n_observations,
        }
        if p.estimator == "refined":
            self._refine(likelihood)
            self._pf_idle = (
                self._may_idle()
                and not injected
                and self._mass_near(self._hypotheses.best.pose) >= 1.0 - p.pf_birth_mass
            )
        self._vision_frames += 1

    def _idle_frame(self, likelihood: FrameLikelihood, explained: float, n_observations: int) -> None:
        """A vision frame while the particle filter idles: only the hypotheses are refined."""
        self._bad_frames = 0
        n = len(self._particles)
        self.last_update = {
            "explained": explained,
            "ess": float(n),
            "resampled": False,
            "injected": 0,
            "kidnapped": False,
            "n_observations": n_observations,
            "idle": True,
        }
        self._hypotheses.update(likelihood, self.params.refine if self._contact else self._refine_alone)
        self._follow_best()
        if not self._may_idle():
            self._wake()
        self._vision_frames += 1

    def _max_particles(self) -> int:
        return self.params.kld.n_max if self.params.kld is not None else self.params.n_particles

    def _resample(self, multinomial: bool = False) -> None:
        p = self.params
        if multinomial:
            idx = self.rng.choice(len(self._weights), size=len(self._weights), p=self._weights)
        elif p.kld is not None:
            idx = kld_resample(self._particles, self._weights, self.rng, p.kld)
        else:
            idx = systematic_resample(self._weights, self.rng)
        particles = self._particles[idx]
        if p.resample_jitter_xy > 0.0 or p.resample_jitter_theta > 0.0:
            particles = diffuse_particles(particles, p.resample_jitter_xy, p.resample_jitter_theta, self.rng)
        self._particles = particles
        self._weights = np.full(len(idx), 1.0 / len(idx))

    def _replace_lightest(self, new: np.ndarray) -> None:
        """Put the poses ``new`` (M, 3) in place of the M lightest particles; all weights equal again."""
        count = min(len(new), len(self._particles))
        lightest = np.argsort(self._weights)[:count]
        self._particles[lightest] = new[:count]
        self._weights = np.full(len(self._particles), 1.0 / len(self._particles))

    def _inject(
        self,
        likelihood: FrameLikelihood,
        share: float,
        new_evidence: float,
        hypotheses: tuple[np.ndarray, np.ndarray] | None = None,
        reseed_best: bool = False,
    ) -> int:
        """Sensor resetting: replace ``share`` of the particles by poses computed from the frame.

        ``hypotheses`` are the frame's poses and log-likelihoods when already
        computed. The distinct poses also become hypotheses, starting at
        ``new_evidence``; with ``reseed_best`` a pose the best covers moves
        the best there (:meth:`HypothesisSet.reseed`). Returns how many
        particles were replaced (0 when the frame gives no pose).
        """
        p = self.params
        if hypotheses is None:
            hypotheses = pose_hypotheses(likelihood, p.reset)
        poses, ll = hypotheses
        if len(poses) == 0:
            return 0
        count = int(round(share * len(self._particles)))
        if count <= 0:
            return 0
        prob = np.exp(ll - ll[0])
        chosen = poses[systematic_resample(prob / np.sum(prob), self.rng, count)]
        jitter = self.rng.standard_normal((count, 3)) * np.array(
            [p.reset_jitter_xy, p.reset_jitter_xy, p.reset_jitter_theta]
        )
        new = chosen + jitter
        new[:, 2] = _wrap(new[:, 2])
        self._replace_lightest(new)
        if p.estimator == "refined":
            best = self._hypotheses.best
            if reseed_best and best is not None:
                # A reset pose the best covers would not be added (it "covers" it), yet the best
                # did not explain the view: the body moved unseen (a push) and the best's refinement
                # cannot reach so far. Move the best there, keeping its identity and evidence.
                self._hypotheses.reseed(best, poses)
            self._hypotheses.add_from_poses(
                poses, likelihood.dz, self._dz[1] + 0.01**2, new_evidence, calibration=self._calibration
            )
        return count

    # --- estimate ----------------------------------------------------------------------------------
    def _mode(self, seed: Optional[np.ndarray] = None) -> _Mode:
        """The heaviest cluster of particles: the weighted mean within the mode radius of a seed.

        The seed is ``seed`` when given, else the mean of the heaviest cell of
        a coarse histogram (1 m, 1 m, 30 degrees).
        """
        p = self.params
        parts, w = self._particles, self._weights
        if seed is None:
            hl = int(self.field_team.half_length) + 4
            hw = int(self.field_team.half_width) + 4
            bx = np.clip(np.floor(parts[:, 0]).astype(np.int64) + hl, 0, 2 * hl - 1)
            by = np.clip(np.floor(parts[:, 1]).astype(np.int64) + hw, 0, 2 * hw - 1)
            bt = np.minimum(((parts[:, 2] + np.pi) * (6.0 / np.pi)).astype(np.int64), 11)
            cells = (bx * (2 * hw) + by) * 12 + bt
            members = cells == np.argmax(np.bincount(cells, weights=w))
            seed, _ = _weighted_pose(parts[members], w[members])
        mean = np.asarray(seed, dtype=float)
        for _ in range(2):
            inside = self._near(mean)
            if not np.any(inside):
                return _Mode(mean, np.diag([p.mode_radius_xy**2, p.mode_radius_xy**2, p.mode_radius_theta**2]), 0.0)
            mean, cov = _weighted_pose(parts[inside], w[inside])
        return _Mode(mean, cov, float(np.sum(w[inside])))

    def _near(self, pose: np.ndarray) -> np.ndarray:
        """Mask (N,) of the particles within the mode radius of ``pose``."""
        p = self.params
        d = self._particles - pose
        return (d[:, 0] ** 2 + d[:, 1] ** 2 <= p.mode_radius_xy**2) & (np.abs(_wrap(d[:, 2])) <= p.mode_radius_theta)

    def _mass_near(self, pose: np.ndarray) -> float:
        """Particle weight within the mode radius of ``pose``."""
        return float(np.sum(self._weights[self._near(pose)]))

    def _refine(self, likelihood: FrameLikelihood) -> None:
        """Refine every hypothesis with the frame; keep the particles and the hypotheses in step."""
        p = self.params
        dz = likelihood.dz
        hyps = self._hypotheses
        # a mode of mass >= pf_birth_mass elsewhere is impossible when the best holds the rest
        held = self._mass_near(hyps.best.pose) if hyps.best is not None else 0.0
        mode = self._mode() if held <= 1.0 - p.pf_birth_mass else None
        if mode is not None and mode.mass >= p.pf_birth_mass and not hyps.covers(mode.mean):
            # a particle-filter mode nobody refines: a new hypothesis, a little behind the best
            start = hyps.best.evidence - p.hypotheses.birth_penalty if hyps.best is not None else 0.0
            cov = 2.0 * mode.cov + np.diag([0.02**2, 0.02**2, math.radians(0.5) ** 2])
            hyps.add(mode.mean, dz, self._dz[1] + 0.01**2, start, cov, calibration=self._calibration)
        # unseen motion needs someone to cause it: fade the prior only with a robot near (refine.py)
        hyps.update(likelihood, p.refine if self._contact else self._refine_alone)
        best = self._follow_best()
        if best is None:
            return
        if self._mass_near(best.pose) < p.pf_support_mass:
            # the particles lost the best hypothesis (a resampling drift, a late kidnap detection):
            # draw some from its Gaussian so that the filter keeps following it
            n = int(round(p.injection_fraction * len(self._particles)))
            cov = best.track.cov[:3, :3] + np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])
            new = self.rng.multivariate_normal(best.pose, cov, n)
            new[:, 2] = _wrap(new[:, 2])
            self._replace_lightest(new)

    def _follow_best(self):
        """The running camera height and calibration follow the best hypothesis (used when none is left)."""
        best = self._hypotheses.best
        if best is not None:
            self._dz = (float(best.track.mean[3]), float(best.track.cov[3, 3]))
            if best.track.estimates_calibration:
                self._calibration = (best.track.mean[4:6].copy(), best.track.cov[4:6, 4:6].copy())
        return best

    def _make_estimate(self) -> PoseEstimate:
        p = self.params
        n = len(self._particles)
        best = self._hypotheses.best if p.estimator == "refined" else None
        if best is not None:
            mean = best.pose.copy()
            cov = best.track.cov[:3, :3].copy()
            camera_height = self.robot.camera_height + float(best.track.mean[3])
            p_right = self._hypotheses.probability_of_best()
            explained = best.explained if best.frames else 0.0
            vision_frames = best.frames
        else:
            if p.estimator == "mean":
                mean, cov = _weighted_pose(self._particles, self._weights)
                p_right = self._mass_near(mean)
            else:
                mode = self._mode()
                mean, cov, p_right = mode.mean, mode.cov, mode.mass
            camera_height = self.robot.camera_height + self._dz[0]
            explained = self.last_update.get("explained", 0.0) if self._vision_frames else 0.0
            vision_frames = self._vision_frames
        if best is None or not best.track.estimates_calibration:
            # the calibration offset is a constant bias no number of frames averages away (an
            # estimated one is in the track's covariance already)
            cov[:2, :2] += np.eye(2) * p.vision_noise.calibration_variance
        confidence = self._confidence(cov, p_right, explained)
        lost = self._reset_pending or (p.estimator == "refined" and best is None) or confidence < 0.1
        return PoseEstimate(
            x=float(mean[0]),
            y=float(mean[1]),
            theta=float(_wrap(mean[2])),
            cov=cov,
            confidence=confidence,
            n_particles=n,
            lost=bool(lost),
            vision_frames=vision_frames,
            camera_height=camera_height,
            tilt=(float(self._attitude.roll), float(self._attitude.pitch)),
        )

    def _confidence(self, cov: np.ndarray, p_right: float, explained: float) -> float:
        """P(error within vouch_xy and vouch_theta) = P(right mode) x Gaussian within bounds x explained share."""
        p = self.params
        lam = float(np.max(np.linalg.eigvalsh(cov[:2, :2])))
        # Rayleigh bound with the largest eigenvalue: P(|e_xy| < r) >= 1 - exp(-r^2 / (2 lambda_max))
        p_xy = 1.0 - math.exp(-(p.vouch_xy**2) / (2.0 * max(lam, 1e-12)))
        p_theta = math.erf(p.vouch_theta / math.sqrt(2.0 * max(float(cov[2, 2]), 1e-12)))
        return float(min(1.0, p_right) * p_xy * p_theta * min(1.0, explained))


# --- benchmark helper ------------------------------------------------------------------------------


def bench_update_ms(
    n_particles: int = 1000, repeats: int = 300, seed: int = 0, field: FieldModel = SIMSPARK_FIELD
) -> dict:
    """Median wall time (ms) of the observation update at ``n_particles`` particles, on a synthetic frame.

    The frame: standing at (-5, 1) facing the opponent goal, the server's
    noise (4 landmarks and 17 lines in view); particles spread 3 cm / 0.5 deg
    around the truth. Returns::

        {"update_ms": the particle filter's observation update (compiling the frame's
                      likelihood, weighting every particle, normalizing, the ESS),
         "vision_update_ms": all a vision frame costs the Localizer (the above, the
                      recovery checks, resampling, refining the hypotheses),
         "update_ms_all_median", "vision_update_ms_all_median": the same over every call,
                      time taken by other processes on the core included,
         "n_particles", "n_landmarks", "n_line_points"}

    The ``repeats`` calls are timed in up to 10 blocks; the figure is the
    lowest block median (timeit's rule: interference only adds time).
    """
    fld = field.in_team_frame("left")
    loc = Localizer(fld, "left", params=LocalizerParams(n_particles=n_particles), seed=seed)
    truth = (-5.0, 1.0, 0.0)
    position, rotation = camera_in_body(loc.robot, 0.0, 0.0)
    vision = simulate_vision(fld, truth, np.random.default_rng(seed), loc.robot)
    frame = build_frame(vision, fld, position, rotation, loc.params.vision_noise)
    rng = np.random.default_rng(seed)
    base = np.asarray(truth) + rng.standard_normal((n_particles, 3)) * (0.03, 0.03, math.radians(0.5))
    loc.beam(*truth)
    weights = np.full(n_particles, 1.0 / n_particles)

    def particle_update() -> None:
        ll = FrameLikelihood(frame, loc._geometry, loc.params.likelihood, 0.0, 1e-4)(base, explained=False)
        logw = np.log(weights) + ll.log_likelihood
        w = np.exp(logw - np.max(logw))
        w /= np.sum(w)
        effective_sample_size(w)

    def vision_update() -> None:
        loc._particles = base.copy()
        loc._weights = weights.copy()
        loc._observation_update(frame)

    out = {"n_particles": n_particles, "n_landmarks": frame.n_landmarks, "n_line_points": frame.n_line_points}
    blocks = max(1, min(10, repeats // 30))
    for key, fn in (("update_ms", particle_update), ("vision_update_ms", vision_update)):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        # The lowest of the block medians, as timeit takes the lowest of its repeats: what the
        # code costs when nothing else runs on the core (other processes only ever add time);
        # the median over all calls, interference included, beside it.
        block_medians = [float(np.median(b)) for b in np.array_split(np.asarray(times), blocks)]
        out[key] = 1e3 * min(block_medians)
        out[key + "_all_median"] = 1e3 * float(np.median(times))
    return out
