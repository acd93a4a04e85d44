"""One agent's world model: its percepts and pose in, the tracked ball and players out.

Pipeline per server cycle (0.02 s), all in the agent's team frame (metres,
radians, own goal at negative x):

1. predict the ball and every player track to the percept's cycle;
2. if the percept carries vision and a pose is known, project each seen
   object's polar observation ``(d, az, el)`` (camera frame) to the field
   (:func:`project_polar`), with a covariance from the vision noise and the
   pose covariance, and update the ball and the player tracks.

Teammates' decoded reports come in through :meth:`WorldTracker.on_report`.
:meth:`WorldTracker.world` gives the :class:`~shared.schemas.WorldModel` and
:meth:`WorldTracker.prediction` the goalie's
:class:`~services.tracker.prediction.BallPrediction`.

Projection (``c``, ``R``: camera position and rotation in the body frame,
from the neck joints and the torso tilt; ``(x, y, theta)`` the body's pose)::

    s = d (cos el cos az, cos el sin az, sin el)          camera frame
    b = c + R s                                           body frame
    p = (x, y) + Rz(theta) b_xy                           field frame

Measurement covariance of ``p`` (2x2)::

    J_obs Sigma_obs J_obs^T + J_pose P_pose J_pose^T + sigma_cal^2 I

``Sigma_obs = diag(sd_d^2, sd_az^2, sd_el^2)`` is the server's vision
noise (:class:`shared.vision_model.VisionNoiseModel`), ``J_obs = Rz(theta)_2x2 (R ds/d(d, az, el))_xy``,
``J_pose = [[1, 0, -(p_y - y)], [0, 1, p_x - x]]``: an error in the
heading moves a far object sideways by its distance times the error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.field import FieldModel
from shared.attitude import LYING_TILT_RAD, AttitudeFilter
from shared.geometry import body_to_field, camera_from_joints, camera_to_body
from shared.vision_model import VisionNoiseModel
from shared.robots import NAO, RobotModel
from shared.schemas import AgentId, BallEstimate, Percept, Pose, WorldModel
from services.tracker.ball import BallFilter, BallTracker, BallTrackerParams, TrackerInputError
from services.tracker.players import PlayerTrackerParams, PlayerTracks, player_ground_position
from services.tracker.prediction import BallPrediction, predict_ball

__all__ = [
    "TrackerParams",
    "WorldTracker",
    "project_polar",
    "pose_arrays",
    "TrackerInputError",
]


_LYING_COS = math.cos(LYING_TILT_RAD)


def pose_tilt(pose: Pose | tuple | list | np.ndarray) -> tuple[float, float] | None:
    """The torso's (roll, pitch) rad the localizer gave with ``pose`` (a Pose's ``tilt``, or the
    fifth item of a tuple), or None: finite, or it is not used."""
    tilt = pose.tilt if isinstance(pose, Pose) else (pose[4] if isinstance(pose, (tuple, list)) and len(pose) == 5 else None)
    if tilt is None:
        return None
    try:
        roll, pitch = (float(v) for v in tilt)
    except (TypeError, ValueError):
        raise TrackerInputError(f"pose tilt must be (roll, pitch), got {tilt!r}") from None
    return (roll, pitch) if math.isfinite(roll) and math.isfinite(pitch) else None


def pose_arrays(pose: Pose | tuple | list | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The body pose (x, y, theta) and its 3x3 covariance from what the localizer gives.

    Accepts a :class:`~shared.schemas.Pose`, ``(x, y, theta)`` (covariance
    zero: an exact pose), ``(x, y, theta, cov)`` with ``cov`` 3x3 or 9
    row-major values, or ``(x, y, theta, cov, tilt)`` (:func:`pose_tilt`).
    Raises :class:`TrackerInputError` otherwise.
    """
    if isinstance(pose, Pose):
        mean, cov = (pose.x, pose.y, pose.theta), pose.cov
    elif isinstance(pose, (tuple, list, np.ndarray)) and len(pose) in (3, 4, 5):
        mean = tuple(pose[:3])
        cov = pose[3] if len(pose) >= 4 else np.zeros((3, 3))
    else:
        raise TrackerInputError(f"pose must be a Pose, (x, y, theta) or (x, y, theta, cov); got {pose!r}")
    try:
        mean_arr = np.array(mean, dtype=float).reshape(3)
        cov_arr = np.array(cov, dtype=float).reshape(3, 3)
    except (TypeError, ValueError) as exc:
        raise TrackerInputError(f"pose has the wrong shape: {exc}") from None
    if not (np.all(np.isfinite(mean_arr)) and np.all(np.isfinite(cov_arr))):
        raise TrackerInputError(f"pose must be finite, got {mean_arr.tolist()} with cov {cov_arr.tolist()}")
    if np.any(np.diag(cov_arr) < 0.0):
        raise TrackerInputError(f"pose covariance has a negative variance: {np.diag(cov_arr).tolist()}")
    return mean_arr, cov_arr


def project_polar(
    polar: np.ndarray,
    camera_position: np.ndarray,
    camera_rotation: np.ndarray,
    pose: np.ndarray,
    pose_cov: np.ndarray,
    noise: VisionNoiseModel,
) -> tuple[np.ndarray, np.ndarray]:
    """Polar camera observations (N, 3) -> field points (N, 3) and 2x2 covariances (N, 2, 2) of their x, y.

    ``camera_position``/``camera_rotation``: the camera in the body frame
    (:func:`shared.geometry.camera_from_joints`); ``pose``: the body's
    (x, y, theta) in the team frame with 3x3 covariance ``pose_cov``.
    """
    polar = np.asarray(polar, dtype=float).reshape(-1, 3)
    x, y, theta = (float(v) for v in pose)
    points = body_to_field(camera_to_body(polar, camera_position, camera_rotation), x, y, theta)

    d, az, el = polar[:, 0], polar[:, 1], polar[:, 2]
    ce, se, ca, sa = np.cos(el), np.sin(el), np.cos(az), np.sin(az)
    ds = np.empty((len(polar), 3, 3))  # d s / d (d, az, el), camera frame, columns per variable
    ds[:, :, 0] = np.stack((ce * ca, ce * sa, se), axis=-1)
    ds[:, :, 1] = np.stack((-d * ce * sa, d * ce * ca, np.zeros_like(d)), axis=-1)
    ds[:, :, 2] = np.stack((-d * se * ca, -d * se * sa, d * ce), axis=-1)
    c, s = math.cos(theta), math.sin(theta)
    rot_field = np.array([[c, -s], [s, c]])
    j_obs = np.einsum("ij,jk,nkl->nil", rot_field, np.asarray(camera_rotation)[:2, :], ds)
    var = noise.variances_at(d)
    cov = np.einsum("nik,nk,njk->nij", j_obs, var, j_obs)
    j_pose = np.zeros((len(polar), 2, 3))
    j_pose[:, 0, 0] = j_pose[:, 1, 1] = 1.0
    j_pose[:, 0, 2] = -(points[:, 1] - y)
    j_pose[:, 1, 2] = points[:, 0] - x
    cov += np.einsum("nik,kl,njl->nij", j_pose, np.asarray(pose_cov, dtype=float), j_pose)
    cov += np.eye(2) * noise.calibration_variance
    return points, cov


@dataclass(frozen=True)
class TrackerParams:
    """Every parameter of one agent's tracker: the ball filter, the player tracks, the vision noise."""

    ball: BallTrackerParams = field(default_factory=BallTrackerParams)
    players: PlayerTrackerParams = field(default_factory=PlayerTrackerParams)
    vision: VisionNoiseModel = field(default_factory=VisionNoiseModel)


class WorldTracker:
    """The ball and player tracks of one agent, fed with its percepts, pose and teammates' reports.

    ``field``: the field model (converted to the agent's team frame here);
    ``ball_filter``: a ball tracker with the :class:`~services.tracker.ball.BallFilter`
    interface, by default the Kalman :class:`~services.tracker.ball.BallTracker`
    (the benchmark passes the finite-difference baseline).
    ``counters`` counts percepts, vision frames, frames that could not be
    used for lack of a pose and the agent's own body parts ignored; the ball
    and player trackers keep their own (``ball.counters``, ``players.counters``).
    """

    def __init__(
        self,
        field: FieldModel,
        agent: AgentId,
        robot: RobotModel = NAO,
        params: TrackerParams | None = None,
        ball_filter: BallFilter | None = None,
    ) -> None:
        self.field = field.in_team_frame(agent.side)
        self.agent = agent
        self.robot = robot
        self.params = params or TrackerParams()
        self.ball: BallFilter = ball_filter if ball_filter is not None else BallTracker(self.params.ball)
        self.players = PlayerTracks(self.params.players)
        #: the torso's roll and pitch (gyro + accelerometer), for the camera's elevation angles
        self._attitude = AttitudeFilter()
        self._cycle: int | None = None
        self._ball_seen = False
        self.counters = {
            "percepts": 0,
            "vision_frames": 0,
            "vision_without_pose": 0,
            "own_body_ignored": 0,
            "players_without_parts": 0,
            "own_reports_ignored": 0,
            "vision_while_fallen": 0,
        }

    @property
    def cycle(self) -> int | None:
        """The cycle of the last percept (None before the first)."""
        return self._cycle

    # -- inputs ----------------------------------------------------------------------
    def _advance(self, cycle: int) -> None:
        if self._cycle is None:
            self._cycle = cycle
            return
        if cycle < self._cycle:
            raise TrackerInputError(f"percept cycle {cycle} is older than the last one ({self._cycle})")
        steps = cycle - self._cycle
        self.ball.predict(steps)
        self.players.predict(steps)
        self._cycle = cycle

    def on_percept(self, percept: Percept, pose: Pose | tuple | None) -> None:
        """Advance to the percept's cycle and fuse its vision (if any) seen from ``pose``.

        ``pose``: the body's pose in the team frame for this cycle (see
        :func:`pose_arrays`); None before the localizer has one, in which
        case the vision frame is counted and skipped.
        """
        if (percept.agent.team, percept.agent.unum) != (self.agent.team, self.agent.unum):
            raise TrackerInputError(f"percept of {percept.agent} given to the tracker of {self.agent}")
        self._advance(percept.cycle)
        self.counters["percepts"] += 1
        attitude = self._attitude.update(percept.server_time_s, percept.gyro_dps, percept.acc_mps2)
        vision = percept.vision
        if vision is None:
            return
        self.counters["vision_frames"] += 1
        self._ball_seen = vision.ball is not None
        if pose is None:
            self.counters["vision_without_pose"] += 1
            return
        mean, cov = pose_arrays(pose)
        # the localizer's tilt has this frame's ground plane in it; the tracker's own filter is the fallback
        tilt = pose_tilt(pose)
        roll, pitch = tilt if tilt is not None else attitude
        if math.cos(roll) * math.cos(pitch) < _LYING_COS:
            # a lying torso's pose has no heading (the localizer waits for it to stand): what it sees
            # would be put in the wrong place, and reported to the teammates so
            self.counters["vision_while_fallen"] += 1
            return
        cam_pos, cam_rot = camera_from_joints(self.robot, percept.joints_rad, attitude=(roll, pitch))

        # One projection for the ball and every body part of every robot seen.
        polars: list[tuple[float, float, float]] = []
        owners: list[tuple[tuple[str, int], str] | None] = []
        if vision.ball is not None:
            polars.append(vision.ball)
            owners.append(None)
        for seen in vision.players:
            if (seen.team, seen.unum) == (self.agent.team, self.agent.unum):
                self.counters["own_body_ignored"] += 1
                continue
            for part, polar in seen.parts.items():
                polars.append(polar)
                owners.append(((seen.team, seen.unum), part))
        if not polars:
            return
        points, covs = project_polar(np.array(polars), cam_pos, cam_rot, mean, cov, self.params.vision)

        parts_by_player: dict[tuple[str, int], dict[str, tuple[np.ndarray, np.ndarray]]] = {}
        for i, owner in enumerate(owners):
            if owner is None:
                self.ball.update_vision(points[i, :2], covs[i])
            else:
                parts_by_player.setdefault(owner[0], {})[owner[1]] = (points[i, :2], covs[i])
        keys, zs, rs = [], [], []
        for key, parts in parts_by_player.items():
            measured = player_ground_position(parts, self.params.players)
            if measured is None:
                self.counters["players_without_parts"] += 1
                continue
            keys.append(key)
            zs.append(measured[0])
            rs.append(measured[1])
        if keys:
            self.players.update_vision(keys, np.array(zs), np.array(rs))

    def on_report(
        self,
        unum: int,
        age_s: float,
        *,
        self_xy: tuple[float, float] | None = None,
        self_sd_m: float = 0.1,
        ball_xy: tuple[float, float] | None = None,
        ball_sd_m: float = 0.2,
    ) -> dict[str, bool]:
        """Fuse a teammate's decoded report (positions in our team frame, metres).

        ``age_s``: how old the report's content is at this tracker's current
        cycle (the last percept's); call it after that cycle's
        :meth:`on_percept`. ``self_xy``/``self_sd_m``: where teammate
        ``unum`` said it stood; ``ball_xy``/``ball_sd_m``: where it saw the
        ball. Returns which parts were used (``{"self": ..., "ball": ...}``).
        A report from this agent itself is ignored (counted).
        """
        used = {"self": False, "ball": False}
        if unum == self.agent.unum:
            self.counters["own_reports_ignored"] += 1
            return used
        if self_xy is not None:
            used["self"] = self.players.update_from_report(
                self.agent.team, unum, float(self_xy[0]), float(self_xy[1]), age_s, self_sd_m
            )
        if ball_xy is not None:
            used["ball"] = self.ball.update_report(float(ball_xy[0]), float(ball_xy[1]), age_s, ball_sd_m)
        return used

    # -- outputs ---------------------------------------------------------------------
    def _cycles_ahead(self, cycle: int) -> int:
        if self._cycle is None:
            return 0
        if cycle < self._cycle:
            raise TrackerInputError(f"world asked for cycle {cycle}, before the last percept ({self._cycle})")
        return cycle - self._cycle

    def ball_estimate(self, cycle: int | None = None) -> BallEstimate | None:
        """The ball at ``cycle`` (default: the last percept's), None before it was ever seen or heard."""
        if not self.ball.initialized:
            return None
        ahead = 0 if cycle is None else self._cycles_ahead(cycle)
        x, p = self.ball.extrapolate(ahead)
        return BallEstimate(
            x=float(x[0]),
            y=float(x[1]),
            vx=float(x[2]),
            vy=float(x[3]),
            cov=tuple(float(c) for c in p.ravel()),
            age_s=self.ball.age_s + ahead * self.params.ball.model.cycle_s,
            seen=self._ball_seen,
        )

    def world(self, cycle: int) -> WorldModel:
        """The world model at ``cycle`` (>= the last percept's; later cycles are extrapolated).

        ``ball.seen``: the latest vision frame showed the ball; ``age_s``
        (ball and players): seconds since the track's last accepted
        measurement; ``lost``: not updated for the players' timeout.
        """
        ahead = self._cycles_ahead(cycle)
        return WorldModel(
            agent=self.agent,
            cycle=cycle,
            ball=self.ball_estimate(cycle),
            players=self.players.estimates(self.agent.team, ahead),
        )

    def prediction(self) -> BallPrediction | None:
        """Where the ball stops and whether it crosses our goal line, from the current track."""
        if not self.ball.initialized:
            return None
        return predict_ball(self.ball.state, self.ball.cov, self.params.ball.model, self.field)

    def stats(self) -> dict[str, Any]:
        """All counters, for the service's status message."""
        out: dict[str, Any] = dict(self.counters)
        out.update({f"ball_{k}": v for k, v in self.ball.counters.items()})
        out.update({f"players_{k}": v for k, v in self.players.counters.items()})
        return out
