"""The restricted vision perceptor of rcssserver3d 0.7.x for the embedded server's world.

What an agent sees, every ``period_cycles`` server cycles, as the real
server's ``(See ...)`` expression. Follows the server's
``RestrictedVisionPerceptor`` (dynamic sense axis, as the Nao uses it):

1. For every point object (flags, goal post tops, the ball, each robot's
   head, lower arms and feet) the offset from the camera in the global frame
   ``r = p - c`` and its length ``d`` (the reported distance) are taken.
2. With noise on, the agent's fixed calibration error ``e`` (uniform
   +-``calibration_max_m`` per axis, drawn once per agent) is added:
   ``r' = r + e``, in the global frame as the server does it
   (``od.mRelPos += mError`` before rotating into the camera frame). The
   distance reported for an object keeps the error-free ``d``; a line's end
   points use ``|r'|``, also like the server.
3. Objects with ``|r'| <= min_distance_m`` are dropped; ``r'`` is rotated into
   the camera frame (x forward, y left, z up); azimuth ``h = atan2(y, x)``,
   elevation ``v = atan2(z, hypot(x, y))``; objects outside ``|h| <= fov_h/2``,
   ``|v| <= fov_v/2`` are dropped. No occlusion.
4. Noise after the cone check: ``d += N(0, 0.0965) * d / 100``,
   ``h += N(0, 0.1480 deg)``, ``v += N(0, 0.1225 deg)`` -- so a reported angle
   can slightly exceed the cone.
5. Lines: both end points of each of the field's segments go through
   steps 2-3; a segment with an end point out of view is clipped to the view
   pyramid (the near plane x = ``near_plane_m`` and the four planes
   ``|y| = x tan(fov_h/2)``, ``|z| = x tan(fov_v/2)`` through the camera) and
   its invisible end points are replaced by the clipped ones; a segment with
   nothing in view is dropped. Each end point then gets its own noise (4).

Camera-frame polar coordinates do not depend on which team's frame the field
is described in, so a right-team agent's view is automatically its mirrored
team frame's view (the same landmark names at mirrored positions): nothing is
negated here. The camera pose comes from :func:`shared.geometry.camera_in_body`
(neck pan/tilt, torso roll/pitch and height) and the body's ground pose.

The order of the entries follows the recordings of the real server: goal
posts, flags, ball, robots (left team, then right, by number; parts head,
lower arms, feet), lines (halfway, goal lines, touch lines, penalty areas,
centre circle). A robot sees its own lower arms when they are in the cone, as
on the real server; its own head is nearer than 0.1 m and never reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Optional

import numpy as np

from services.simulator.world import SIDES, AgentState, BallState, UnknownAgentError, World
from shared.field import FieldModel
from shared.geometry import camera_in_body, rot_z, torso_rotation
from shared.vision_model import SIMSPARK_VISION
from shared.robots import NAO, RobotModel
from shared.schemas import LandmarkSeen, LineSeen, PlayerSeen, Vision

__all__ = ["VisionParams", "VisionSensor", "camera_pose", "format_see"]

#: the server's name for a robot's head (camera) in a ``P`` entry
HEAD_PART = "head"
# The real server's listing order (by scene graph), as recorded.
_LANDMARK_ORDER = ("G1L", "G2L", "G2R", "G1R", "F1L", "F2L", "F1R", "F2R")
_LINE_ORDER = (
    "halfway", "goal_line_R", "goal_line_L", "touch_left", "touch_right",
    "penalty_front_R", "penalty_side_R1", "penalty_side_R2",
    "penalty_front_L", "penalty_side_L1", "penalty_side_L2",
)


@dataclass(frozen=True)
class VisionParams:
    """The perceptor's settings (rcssserver3d 0.7.x defaults for the Nao)."""

    #: cycles between two vision frames (0.06 s at 0.02 s a cycle)
    period_cycles: int = SIMSPARK_VISION.period_cycles
    #: full horizontal and vertical view angles (degrees)
    fov_h_deg: float = SIMSPARK_VISION.fov_h_deg
    fov_v_deg: float = SIMSPARK_VISION.fov_v_deg
    #: distance noise standard deviation, relative to the distance
    distance_sigma_rel: float = SIMSPARK_VISION.distance_sd_fraction
    #: horizontal / vertical angle noise standard deviations (degrees)
    h_sigma_deg: float = SIMSPARK_VISION.azimuth_sd_deg
    v_sigma_deg: float = SIMSPARK_VISION.elevation_sd_deg
    #: calibration error bound per axis (m)
    calibration_max_m: float = SIMSPARK_VISION.calibration_half_range_m
    #: objects this near (m) or nearer are not reported
    min_distance_m: float = SIMSPARK_VISION.min_distance_m
    #: decimals printed in the See expression
    decimals: int = 2
    #: noise and calibration error on (as the server's default)
    noise: bool = True
    #: report field lines
    sense_lines: bool = True
    #: line clipping's near plane in front of the camera (the server's focal length, m)
    near_plane_m: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.period_cycles, int) or self.period_cycles < 1:
            raise ValueError(f"period_cycles must be a positive integer, got {self.period_cycles!r}")
        for name in ("fov_h_deg", "fov_v_deg"):
            value = getattr(self, name)
            if not 0.0 < value < 180.0:
                raise ValueError(f"VisionParams.{name} must be in (0, 180) degrees, got {value!r}")
        for name in ("distance_sigma_rel", "h_sigma_deg", "v_sigma_deg", "calibration_max_m", "min_distance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"VisionParams.{name} must be >= 0, got {value!r}")
        if not (math.isfinite(self.near_plane_m) and self.near_plane_m > 0.0):
            raise ValueError(f"VisionParams.near_plane_m must be positive, got {self.near_plane_m!r}")
        if not isinstance(self.decimals, int) or not 0 <= self.decimals <= 6:
            raise ValueError(f"decimals must be an integer in 0..6, got {self.decimals!r}")


def camera_pose(agent: AgentState, robot: RobotModel = NAO) -> tuple[np.ndarray, np.ndarray]:
    """The agent's camera in the global frame: position (3,) and rotation (3, 3), ``v_world = R @ v_cam``."""
    position_body, rotation_body = camera_in_body(
        robot, agent.head_pan, agent.head_tilt, agent.torso_roll, agent.torso_pitch, agent.torso_height
    )
    heading = rot_z(agent.theta)
    position = np.array([agent.x, agent.y, 0.0]) + heading @ position_body
    return position, heading @ rotation_body


@dataclass
class _Scene:
    """Every point object's global position at one instant, and each agent's camera."""

    points: np.ndarray  # (N, 3)
    n_landmarks: int
    part_owner: list  # per robot part: (side, unum)
    part_name: list  # per robot part: server name
    cameras: dict  # (side, unum) -> (position, rotation)


class VisionSensor:
    """The See perceptor for every agent of one :class:`World` (see the module docstring)."""

    def __init__(
        self,
        field: FieldModel,
        params: VisionParams,
        rng: np.random.Generator,
        team_names: Optional[dict[str, str]] = None,
        robot: RobotModel = NAO,
    ) -> None:
        if field.frame != "left":
            raise ValueError("the vision sensor needs the field in the global (left team's) frame")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self.field = field
        self.params = params
        self.rng = rng
        self.robot = robot
        self.team_names: dict[str, str] = dict(team_names or {})
        # Calibration errors come from their own seed, so an agent's error does
        # not depend on the order agents are first observed in.
        self._calibration_seed = int(rng.integers(0, 2**62))
        self._calibration: dict[tuple[str, int], np.ndarray] = {}
        self._cached_scene: Optional[tuple[tuple, _Scene]] = None
        order = {name: i for i, name in enumerate(_LANDMARK_ORDER)}
        landmarks = sorted(field.landmarks, key=lambda lm: (order.get(lm.name, len(order)),))
        self._landmark_names = [lm.name for lm in landmarks]
        self._landmark_xyz = np.array([[lm.x, lm.y, lm.z] for lm in landmarks], dtype=float).reshape(-1, 3)
        line_rank = {name: i for i, name in enumerate(_LINE_ORDER)}
        lines = sorted(field.lines, key=lambda s: line_rank.get(s.name, len(line_rank)))
        self._line_a = np.array([[s.x1, s.y1, 0.0] for s in lines], dtype=float).reshape(-1, 3)
        self._line_b = np.array([[s.x2, s.y2, 0.0] for s in lines], dtype=float).reshape(-1, 3)
        self._part_offsets = np.array([xyz for _, xyz in robot.seen_parts], dtype=float).reshape(-1, 3)
        self._part_names = [HEAD_PART] + [name for name, _ in robot.seen_parts]
        half_h = math.radians(params.fov_h_deg / 2.0)
        half_v = math.radians(params.fov_v_deg / 2.0)
        self._half_h, self._half_v = half_h, half_v
        # view pyramid half-spaces n . p + c >= 0 in the camera frame
        th, tv = math.tan(half_h), math.tan(half_v)
        self._planes_n = np.array(
            [[1.0, 0.0, 0.0], [th, -1.0, 0.0], [th, 1.0, 0.0], [tv, 0.0, -1.0], [tv, 0.0, 1.0]]
        )
        self._planes_c = np.array([-params.near_plane_m, 0.0, 0.0, 0.0, 0.0])

    # --- public API -------------------------------------------------------------
    def is_due(self, cycle: int) -> bool:
        """True on the cycles that carry a vision frame (every ``period_cycles``)."""
        return cycle % self.params.period_cycles == 0

    def calibration(self, side: str, unum: int) -> np.ndarray:
        """The agent's fixed calibration error (3,), metres, global-frame axes (see step 2)."""
        if side not in SIDES:
            raise ValueError(f"side must be 'left' or 'right', not {side!r}")
        key = (side, unum)
        error = self._calibration.get(key)
        if error is None:
            rng = np.random.default_rng([self._calibration_seed, SIDES.index(side), unum])
            c = self.params.calibration_max_m
            error = rng.uniform(-c, c, 3)
            self._calibration[key] = error
        return error.copy()

    def observe(self, world: World, side: str, unum: int, team_names: Optional[dict[str, str]] = None) -> str:
        """The agent's ``(See ...)`` text for the world as it is now (noise as configured)."""
        vision = self.observe_polar(world, side, unum, team_names=team_names)
        return format_see(vision, self.params.decimals)

    def observe_all(
        self,
        world: World,
        keys: Optional[Iterable[tuple[str, int]]] = None,
        team_names: Optional[dict[str, str]] = None,
    ) -> dict[tuple[str, int], str]:
        """See texts for several agents (default all, in the world's order), sharing one scene."""
        scene = self._scene(world)
        names = self._names(team_names)
        keys = list(world.agents) if keys is None else list(keys)
        out = {}
        for key in keys:
            vision = self._observe(scene, key, self.params.noise, names)
            out[key] = format_see(vision, self.params.decimals)
        return out

    def observe_polar(
        self,
        world: World,
        side: str,
        unum: int,
        *,
        noise: Optional[bool] = None,
        team_names: Optional[dict[str, str]] = None,
    ) -> Vision:
        """The agent's view as a :class:`shared.schemas.Vision` (radians, not rounded).

        ``noise=False`` gives the exact geometry (no calibration error either);
        None uses ``params.noise``.
        """
        if (side, unum) not in world.agents:
            if side not in SIDES:
                raise ValueError(f"side must be 'left' or 'right', not {side!r}")
            raise UnknownAgentError(side, unum)
        noise = self.params.noise if noise is None else noise
        return self._observe(self._scene(world), (side, unum), noise, self._names(team_names))

    # --- internals ------------------------------------------------------------------
    def _names(self, team_names: Optional[dict[str, str]]) -> dict[str, str]:
        names = dict(self.team_names)
        if team_names:
            names.update(team_names)
        return names

    def _scene(self, world: World) -> _Scene:
        """The scene of the world as it is now, cached on everything it depends on.

        The key holds every value the scene is computed from, so the server's
        per-agent ``observe`` calls in one cycle share one scene and any change
        (a step, a trainer move, an edited attribute) builds a new one.
        """
        agents = sorted(world.agents.values(), key=lambda a: (SIDES.index(a.side), a.unum))
        b = world.ball
        key = (b.x, b.y, b.z) + tuple(
            (a.side, a.unum, a.x, a.y, a.theta, a.head_pan, a.head_tilt, a.torso_roll, a.torso_pitch, a.torso_height)
            for a in agents
        )
        if self._cached_scene is not None and self._cached_scene[0] == key:
            return self._cached_scene[1]
        scene = self._build_scene(agents, b)
        self._cached_scene = (key, scene)
        return scene

    def _build_scene(self, agents: list[AgentState], b: BallState) -> _Scene:
        n_parts = len(self._part_names)
        points = np.empty((len(self._landmark_xyz) + 1 + n_parts * len(agents), 3))
        nl = len(self._landmark_xyz)
        points[:nl] = self._landmark_xyz
        points[nl] = (b.x, b.y, b.z)
        owners, names, cameras = [], [], {}
        row = nl + 1
        for a in agents:
            position, rotation = camera_pose(a, self.robot)
            cameras[a.key] = (position, rotation)
            torso = rot_z(a.theta) @ torso_rotation(a.torso_roll, a.torso_pitch)
            points[row] = position
            points[row + 1 : row + n_parts] = np.array([a.x, a.y, a.torso_height]) + self._part_offsets @ torso.T
            owners.extend([a.key] * n_parts)
            names.extend(self._part_names)
            row += n_parts
        return _Scene(points, nl, owners, names, cameras)

    def _observe(self, scene: _Scene, key: tuple[str, int], noise: bool, team_names: dict[str, str]) -> Vision:
        p = self.params
        position, rotation = scene.cameras[key]
        offset = self.calibration(*key) if noise else np.zeros(3)

        # point objects
        rel = scene.points - position
        distance = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        rel_cal = rel + offset
        local = rel_cal @ rotation  # rows: R^T r
        azimuth, elevation = self._angles(local)
        visible = (np.sqrt(np.einsum("ij,ij->i", rel_cal, rel_cal)) > p.min_distance_m)
        visible &= (np.abs(azimuth) <= self._half_h) & (np.abs(elevation) <= self._half_v)
        index = np.flatnonzero(visible)
        polar = np.stack((distance[index], azimuth[index], elevation[index]), axis=1)
        if noise:
            polar = self._noisy(polar)

        # lines
        lines_polar = np.empty((0, 2, 3))
        if p.sense_lines and len(self._line_a):
            lines_polar = self._see_lines(position, rotation, offset)
            if noise and len(lines_polar):
                lines_polar = self._noisy(lines_polar.reshape(-1, 3)).reshape(-1, 2, 3)

        return self._assemble(scene, index, polar, lines_polar, team_names)

    @staticmethod
    def _angles(local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y, z = local[..., 0], local[..., 1], local[..., 2]
        return np.arctan2(y, x), np.arctan2(z, np.hypot(x, y))

    def _noisy(self, polar: np.ndarray) -> np.ndarray:
        """Polar rows (d, az, el) with the server's noise (one draw per value, in row order)."""
        p = self.params
        draws = self.rng.standard_normal(polar.shape)
        out = polar.copy()
        out[:, 0] += draws[:, 0] * p.distance_sigma_rel * polar[:, 0]
        out[:, 1] += draws[:, 1] * math.radians(p.h_sigma_deg)
        out[:, 2] += draws[:, 2] * math.radians(p.v_sigma_deg)
        return out

    def _see_lines(self, position: np.ndarray, rotation: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """(K, 2, 3) polar end points of the visible (clipped) line segments, noise-free."""
        a = (self._line_a - position + offset) @ rotation
        b = (self._line_b - position + offset) @ rotation
        vis_a = self._in_view(a)
        vis_b = self._in_view(b)
        # Liang-Barsky against the view pyramid: f(t) = fa + t (fb - fa) >= 0 per plane
        fa = a @ self._planes_n.T + self._planes_c
        fb = b @ self._planes_n.T + self._planes_c
        with np.errstate(divide="ignore", invalid="ignore"):
            t_cross = fa / (fa - fb)
        enters = (fa < 0.0) & (fb >= 0.0)
        leaves = (fa >= 0.0) & (fb < 0.0)
        outside = (fa < 0.0) & (fb < 0.0)
        t0 = np.max(np.where(enters, t_cross, 0.0), axis=1)
        t1 = np.min(np.where(leaves, t_cross, 1.0), axis=1)
        clipped_ok = ~outside.any(axis=1) & (t1 > t0)
        keep = (vis_a & vis_b) | clipped_ok
        direction = b - a
        new_a = np.where((~vis_a)[:, None], a + t0[:, None] * direction, a)
        new_b = np.where((~vis_b)[:, None], a + t1[:, None] * direction, b)
        ends = np.stack((new_a[keep], new_b[keep]), axis=1)  # (K, 2, 3)
        distance = np.linalg.norm(ends, axis=2)
        azimuth, elevation = self._angles(ends)
        return np.stack((distance, azimuth, elevation), axis=2)

    def _in_view(self, local: np.ndarray) -> np.ndarray:
        azimuth, elevation = self._angles(local)
        distance = np.linalg.norm(local, axis=1)
        return (distance > self.params.min_distance_m) & (np.abs(azimuth) <= self._half_h) & (
            np.abs(elevation) <= self._half_v
        )

    def _assemble(
        self,
        scene: _Scene,
        index: np.ndarray,
        polar: np.ndarray,
        lines_polar: np.ndarray,
        team_names: dict[str, str],
    ) -> Vision:
        nl = scene.n_landmarks
        landmarks, ball = [], None
        parts: dict[tuple[str, int], dict[str, tuple[float, float, float]]] = {}
        for i, row in zip(index.tolist(), polar.tolist()):
            seen = (row[0], row[1], row[2])
            if i < nl:
                landmarks.append(LandmarkSeen(self._landmark_names[i], seen))
            elif i == nl:
                ball = seen
            else:
                j = i - nl - 1
                parts.setdefault(scene.part_owner[j], {})[scene.part_name[j]] = seen
        players = []
        for (side, unum), seen_parts in parts.items():
            try:
                team = team_names[side]
            except KeyError:
                raise ValueError(f"no team name for the {side} team (a {side} robot is in view)") from None
            players.append(PlayerSeen(team, unum, seen_parts))
        lines = [
            LineSeen(tuple(a), tuple(b))  # type: ignore[arg-type]
            for a, b in lines_polar.tolist()
        ]
        return Vision(landmarks=landmarks, ball=ball, players=players, lines=lines)


_DEG_PER_RAD = 180.0 / math.pi


def format_see(vision: Vision, decimals: int = 2) -> str:
    """A :class:`Vision` (radians) as the server's ``(See ...)`` text (degrees, ``decimals`` places)."""
    # one %-template per call: this runs ~100 times per agent and frame
    template = f"(pol %.{decimals}f %.{decimals}f %.{decimals}f)"
    k = _DEG_PER_RAD

    def pol(polar: tuple[float, float, float]) -> str:
        return template % (polar[0], polar[1] * k, polar[2] * k)

    items = [f"({lm.name} {pol(lm.polar)})" for lm in vision.landmarks]
    if vision.ball is not None:
        items.append(f"(B {pol(vision.ball)})")
    for player in vision.players:
        parts = " ".join(f"({name} {pol(polar)})" for name, polar in player.parts.items())
        items.append(f"(P (team {player.team}) (id {player.unum}) {parts})")
    for line in vision.lines:
        items.append(f"(L {pol(line.a)} {pol(line.b)})")
    return "(See " + " ".join(items) + ")" if items else "(See)"
