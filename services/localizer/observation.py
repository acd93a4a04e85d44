"""The observation model: what one vision frame says about the body's ground pose.

Noise model (rcssserver3d 0.7.x restricted vision, ``shared/spec/simspark.md``):

* distance ``d' = d + N(0, 0.0965 %) * d``,
* azimuth ``az' = az + N(0, 0.1480 deg)``, elevation ``el' = el + N(0, 0.1225 deg)``,
* a per-agent calibration offset ``U(-5 mm, +5 mm)`` on each axis, drawn once
  per agent; the server adds it to the relative position in the world frame,
  so it shifts the apparent camera position by a constant that no view can
  tell from the pose. It is treated as noise here (variance ``a^2 / 3`` per
  axis) and kept as a floor of the estimate's covariance,
* values printed with 2 decimals: uniform rounding with variance ``step^2 / 12``.

Frames: camera (x along the optical axis, y left, z up), body (origin on the
ground below the torso centre, x along the torso's heading, z up), field (the
agent's team frame, :meth:`shared.field.FieldModel.in_team_frame`). A pose is
``(x, y, theta)``: body origin in the field, heading counter-clockwise from +x.

Each observation is brought into the body frame once per frame through the
camera chain (``p_b = R_c p_c + t_c``), and its polar noise becomes a 3x3
body-frame covariance by first-order propagation::

    Sigma_b = R_c (J diag(var_d, var_az, var_el) J^T + var_cal I) R_c^T

with ``J = d(x, y, z)/d(d, az, el)`` at the observed polar point. The
linearisation error is second order in ``sigma / d`` (about 1e-3 here), so
this Cartesian Gaussian is, to that order, the server's polar likelihood.

For a pose ``(x, y, theta)`` a landmark at field position ``L`` is predicted
at ``b(x, y, theta) = Rz(-theta) (L - (x, y, 0))`` in the body frame and the
residual is ``e = b - (p_b + (0, 0, dz))``, where ``dz`` is how much higher
the camera stands than the robot model says (a Nao placed low sinks by a few
centimetres): elevations carry the camera height. A field-line point ``p_b``
maps to the field at ``(x, y) + Rz(theta) p_b[:2]``; its residual is the
distance to the nearest painted line, and its height ``p_b[2] + dz`` must
be 0.

Robustness: each observation's likelihood is the mixture
``(1 - eps) N(e; 0, Sigma) + eps u`` of the model and a flat outlier density.
In log space ``log(a + b) <= max(log a, log b) + log 2``, so the filter uses
the max-mixture ``-0.5 * min(m, gate)`` with ``m = e^T Sigma^-1 e``: beyond the
gate (in Mahalanobis units) an observation costs a constant, so one outlier
cannot drive a correct particle's weight to zero.

Negative evidence: the server reports every object and line in the view
cone (no occlusion), so a pose that puts a landmark, or a piece of painted
line, well inside the cone where the frame shows none is penalized
(:class:`FrameLikelihood`, :func:`missing_line_length`). This is what tells a
T of the halfway and touch lines from the T of a penalty-area line and the
goal line once the agent has been moved from one to the other.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache
from typing import Sequence

import numpy as np

from services.localizer import kernels
from shared.vision_model import SIMSPARK_VISION_NOISE, VisionNoiseModel
from shared.field import FieldModel
from shared.geometry import polar_to_xyz, torso_rotation
from shared.schemas import Vision

__all__ = [
    "ObservationError",
    "VisionNoiseModel",
    "SIMSPARK_VISION_NOISE",
    "FLAT_VISION_NOISE",
    "FrameObservations",
    "build_frame",
    "polar_covariance_cartesian",
    "camera_height_offset",
    "LineDistanceMap",
    "line_distance_map",
    "point_segment_distance",
    "pose_features",
    "FrameLikelihood",
    "frame_log_likelihood",
    "LikelihoodSettings",
    "FrameScore",
    "FieldGeometry",
    "field_geometry",
    "missing_line_length",
    "select_line_points",
]


class ObservationError(ValueError):
    """A vision frame that cannot be a real observation (negative or non-finite values)."""


#: The "flat" baseline likelihood: sigma 0.2 m in distance, 0.2 rad in both angles.
FLAT_VISION_NOISE = VisionNoiseModel(
    distance_rel_sd=0.0,
    distance_abs_sd=0.2,
    azimuth_sd=0.2,
    elevation_sd=0.2,
    calibration_half_range=0.0,
    distance_step=0.0,
    angle_step=0.0,
)


def polar_covariance_cartesian(polar: np.ndarray, noise: VisionNoiseModel) -> np.ndarray:
    """(n, 3) polar observations -> (n, 3, 3) covariances of their Cartesian points (camera frame).

    First-order propagation ``J diag(var) J^T`` plus the isotropic calibration
    variance; ``J`` is the Jacobian of :func:`shared.geometry.polar_to_xyz`.
    """
    d, az, el = polar[:, 0], polar[:, 1], polar[:, 2]
    ca, sa, ce, se = np.cos(az), np.sin(az), np.cos(el), np.sin(el)
    jac = np.empty((len(polar), 3, 3))
    jac[:, :, 0] = np.stack((ce * ca, ce * sa, se), axis=-1)
    jac[:, :, 1] = (d[:, None] * np.stack((-ce * sa, ce * ca, np.zeros_like(d)), axis=-1))
    jac[:, :, 2] = (d[:, None] * np.stack((-se * ca, -se * sa, ce), axis=-1))
    var = noise.polar_variances(polar)
    cov = np.einsum("nij,nj,nkj->nik", jac, var, jac)
    cov += noise.calibration_variance * np.eye(3)
    return cov


@dataclass(frozen=True)
class FrameObservations:
    """One vision frame in the body frame, ready for the likelihood.

    Landmarks (``K`` of them): ``landmark_names``, their field positions
    ``landmark_field`` (K, 3) in the team frame, the observed body-frame
    points ``landmark_body`` (K, 3) for ``dz = 0`` and covariances
    ``landmark_cov`` (K, 3, 3). Line points (``P``, two per seen segment,
    in order): ``line_body`` (P, 3), ``line_cov`` (P, 3, 3), ``line_segment``
    (P,) the index of the seen segment a point belongs to, ``line_at_border``
    (P,) whether the point lies on the view cone's border (a clipped end,
    not a real end of the painted line). ``landmark_range`` (K,) /
    ``line_range`` (P,) are the observed distances (m); ``camera_position``
    (3,) / ``camera_rotation`` (3, 3) the camera pose in the body frame the
    frame was built with. ``ignored_landmarks`` lists seen names the field
    model does not know.
    """

    landmark_names: tuple[str, ...]
    landmark_field: np.ndarray
    landmark_body: np.ndarray
    landmark_cov: np.ndarray
    landmark_range: np.ndarray
    line_body: np.ndarray
    line_cov: np.ndarray
    line_segment: np.ndarray
    line_at_border: np.ndarray
    line_range: np.ndarray
    camera_position: np.ndarray
    camera_rotation: np.ndarray
    ignored_landmarks: tuple[str, ...] = ()
    #: the calibration offset's variance per axis (m^2) that ``landmark_cov`` and ``line_cov``
    #: include as if it were independent noise; an estimator of the offset takes it out
    calibration_variance: float = 0.0

    @property
    def n_landmarks(self) -> int:
        return len(self.landmark_names)

    # Frame-only quantities for an estimator of the calibration offset (refine.py), computed
    # once per frame however many hypotheses and iterations use them.
    @cached_property
    def landmark_sight_perp(self) -> np.ndarray:
        """(K, 3, 3) projections ``I - u u^T`` off each landmark's line of sight ``u`` (from the camera)."""
        sight = self.landmark_body - self.camera_position
        sight = sight / np.linalg.norm(sight, axis=1, keepdims=True)
        return np.eye(3)[None, :, :] - sight[:, :, None] * sight[:, None, :]

    @cached_property
    def landmark_cov_without_calibration(self) -> np.ndarray:
        """``landmark_cov`` less the calibration offset's variance (K, 3, 3)."""
        return self.landmark_cov - self.calibration_variance * np.eye(3)

    @cached_property
    def line_cov_without_calibration(self) -> np.ndarray:
        """``line_cov`` less the calibration offset's variance (P, 3, 3)."""
        return self.line_cov - self.calibration_variance * np.eye(3)

    @property
    def n_line_points(self) -> int:
        return len(self.line_body)

    @property
    def n_lines(self) -> int:
        return len(self.line_body) // 2

    @property
    def is_empty(self) -> bool:
        return self.n_landmarks == 0 and self.n_line_points == 0


#: A reported angle this close to the 60 degree cone border marks a clipped line end.
_BORDER_MARGIN_RAD = math.radians(1.0)
_VIEW_HALF_ANGLE_RAD = math.radians(60.0)


def _polar_array(polars: Sequence[tuple[float, float, float]], what: str) -> np.ndarray:
    arr = np.asarray(polars, dtype=float).reshape(-1, 3)
    if not np.all(np.isfinite(arr)):
        raise ObservationError(f"{what}: non-finite polar value in {arr.tolist()}")
    if np.any(arr[:, 0] <= 0.0):
        raise ObservationError(f"{what}: distance must be positive, got {arr[:, 0].tolist()}")
    return arr


def build_frame(
    vision: Vision,
    field_team: FieldModel,
    camera_position: np.ndarray,
    camera_rotation: np.ndarray,
    noise: VisionNoiseModel = SIMSPARK_VISION_NOISE,
) -> FrameObservations:
    """The frame's landmarks and line points in the body frame, with covariances.

    ``field_team`` is the field in the agent's team frame; ``camera_position``
    (3,) and ``camera_rotation`` (3, 3) the camera pose in the body frame
    (:func:`shared.geometry.camera_from_joints`), ``v_body = R @ v_cam + t``.
    Raises :class:`ObservationError` for non-finite or non-positive distances.
    """
    rot = np.asarray(camera_rotation, dtype=float)
    pos = np.asarray(camera_position, dtype=float)
    known = [lm for lm in vision.landmarks if field_team.has_landmark(lm.name)]
    ignored = tuple(lm.name for lm in vision.landmarks if not field_team.has_landmark(lm.name))
    names = tuple(lm.name for lm in known)
    lm_polar = _polar_array([lm.polar for lm in known], "landmark")
    idx = [field_team.landmark_index[n] for n in names]
    lm_field = field_team.landmark_xyz[idx].reshape(-1, 3)
    lm_body = polar_to_xyz(lm_polar) @ rot.T + pos
    lm_cov = rot @ polar_covariance_cartesian(lm_polar, noise) @ rot.T

    line_polar = _polar_array([p for ln in vision.lines for p in (ln.a, ln.b)], "line")
    line_body = polar_to_xyz(line_polar) @ rot.T + pos
    line_cov = rot @ polar_covariance_cartesian(line_polar, noise) @ rot.T
    border = _VIEW_HALF_ANGLE_RAD - _BORDER_MARGIN_RAD
    at_border = (np.abs(line_polar[:, 1]) >= border) | (np.abs(line_polar[:, 2]) >= border)
    return FrameObservations(
        landmark_names=names,
        landmark_field=lm_field,
        landmark_body=lm_body,
        landmark_cov=lm_cov,
        landmark_range=lm_polar[:, 0].copy(),
        line_body=line_body,
        line_cov=line_cov,
        line_segment=np.repeat(np.arange(len(vision.lines)), 2),
        line_at_border=at_border,
        line_range=line_polar[:, 0].copy(),
        camera_position=pos,
        camera_rotation=rot,
        ignored_landmarks=ignored,
        calibration_variance=noise.calibration_variance,
    )


def camera_height_offset(frame: FrameObservations, gate_sd: float = 4.0) -> tuple[float, float] | None:
    """Pose-free estimate of ``dz`` (camera height above the model's, m) and its variance.

    Upright, the body-frame height of an observation does not depend on
    ``(x, y, theta)``: a landmark must appear at its known height ``L_z`` and a
    line point at 0, so each gives ``dz_i = z_known - p_b,z`` with variance
    ``Sigma_zz``. Returns the inverse-variance weighted mean after dropping
    values more than ``gate_sd`` sd from the median, or None without
    observations.
    """
    z_known = np.concatenate((frame.landmark_field[:, 2], np.zeros(frame.n_line_points)))
    z_seen = np.concatenate((frame.landmark_body[:, 2], frame.line_body[:, 2]))
    var = np.concatenate((frame.landmark_cov[:, 2, 2], frame.line_cov[:, 2, 2]))
    if len(z_seen) == 0:
        return None
    dz = z_known - z_seen
    keep = np.abs(dz - np.median(dz)) <= gate_sd * np.sqrt(var) + 0.01
    if not np.any(keep):
        return None
    w = 1.0 / var[keep]
    return float(np.sum(w * dz[keep]) / np.sum(w)), float(1.0 / np.sum(w))


# --- distance to the painted lines ----------------------------------------------


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances (..., S) from points (..., 2) to segments (S, 4) ``x1, y1, x2, y2``, and closest points.

    Returns ``(dist, closest)`` with ``closest`` (..., S, 2).
    """
    a = segments[:, :2]
    ab = segments[:, 2:] - a
    len2 = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    ap = points[..., None, :] - a
    t = np.clip(np.sum(ap * ab, axis=-1) / len2, 0.0, 1.0)
    closest = a + t[..., None] * ab
    diff = points[..., None, :] - closest
    return np.sqrt(np.sum(diff * diff, axis=-1)), closest


class LineDistanceMap:
    """Squared distance to the nearest painted line on a grid, bilinearly interpolated.

    The grid covers the field grown by ``margin`` metres at ``resolution``
    metres per cell; points beyond it are clamped to its border (still at
    least ``margin`` from every line but the outer ones). The squared
    distance is interpolated because it is smooth across a line (the
    distance has a kink there): within 5 cm of a line the error stays below
    ``resolution^2 / 2`` m^2 (3e-4 m^2 for the default 2.5 cm grid, an
    apparent 1.8 cm right on a line, 3 mm at 5 cm); it is larger, an
    underestimate, only where two lines are equally near (corners, the
    middle between lines), away from the lines. That is below the particle
    filter's line sigma floor (2 cm); the refinement uses exact distances
    (:func:`point_segment_distance`).

    The table is float32 (5 MB for the SimSpark field, small enough for one
    process per agent); its rounding, 6e-8 relative, is far below the
    interpolation error.
    """

    def __init__(
        self,
        segments: np.ndarray,
        x_range: tuple[float, float],
        y_range: tuple[float, float],
        resolution: float = 0.025,
    ) -> None:
        self.resolution = resolution
        self.x0, self.y0 = x_range[0], y_range[0]
        self.nx = int(math.ceil((x_range[1] - x_range[0]) / resolution)) + 1
        self.ny = int(math.ceil((y_range[1] - y_range[0]) / resolution)) + 1
        xs = (self.x0 + resolution * np.arange(self.nx))[None, :]
        ys = (self.y0 + resolution * np.arange(self.ny))[:, None]
        table = np.full((self.ny, self.nx), np.inf)
        for x1, y1, x2, y2 in segments:  # one pass over the grid per segment
            abx, aby = x2 - x1, y2 - y1
            apx, apy = xs - x1, ys - y1
            t = np.clip((apx * abx + apy * aby) / max(abx * abx + aby * aby, 1e-12), 0.0, 1.0)
            np.minimum(table, (apx - t * abx) ** 2 + (apy - t * aby) ** 2, out=table)
        self.table = table.astype(np.float32).ravel()
        self._inv_res = 1.0 / resolution
        # stay inside the last cell: its index must not reach nx - 1
        self._x_max = self.nx - 1.0 - 1e-9
        self._y_max = self.ny - 1.0 - 1e-9

    def squared_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Squared distance (m^2) from field points (x, y) of any shape to the nearest line."""
        gx = (np.asarray(x, dtype=float) - self.x0) * self._inv_res
        gy = (np.asarray(y, dtype=float) - self.y0) * self._inv_res
        return self.squared_grid(gx, gy)

    def squared_grid(self, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """Squared distance (m^2) at grid coordinates ``((x - x0) / res, (y - y0) / res)``, clamped to the grid.

        Overwrites ``gx`` and ``gy`` (callers pass temporaries; this saves copies).
        """
        np.clip(gx, 0.0, self._x_max, out=gx)
        np.clip(gy, 0.0, self._y_max, out=gy)
        ix = gx.astype(np.intp)
        iy = gy.astype(np.intp)
        gx -= ix  # now the fractions within the cell
        gy -= iy
        cell = iy
        cell *= self.nx
        cell += ix
        t = self.table
        v00 = t.take(cell)
        v01 = t.take(cell + 1)
        cell += self.nx
        v10 = t.take(cell)
        v11 = t.take(cell + 1)
        top = v00 + gx * (v01 - v00)
        return top + gy * (v10 + gx * (v11 - v10) - top)


@lru_cache(maxsize=4)
def _cached_map(
    key: tuple, x_range: tuple[float, float], y_range: tuple[float, float], resolution: float
) -> LineDistanceMap:
    return LineDistanceMap(np.array(key), x_range, y_range, resolution)


def line_distance_map(field_team: FieldModel, resolution: float = 0.025, margin: float = 1.5) -> LineDistanceMap:
    """The :class:`LineDistanceMap` of a field's painted lines in a team frame (cached).

    The cache key is the set of segments regardless of order and direction,
    so the two team frames of a point-symmetric field share one map.
    """
    canonical = tuple(
        sorted(tuple(np.round(sorted([(x1, y1), (x2, y2)]), 6).ravel()) for x1, y1, x2, y2 in field_team.lines_array)
    )
    hl, hw = field_team.half_length + margin, field_team.half_width + margin
    return _cached_map(canonical, (-hl, hl), (-hw, hw), resolution)


class FieldGeometry:
    """What the likelihood needs of a field in one team frame, computed once and cached.

    ``field`` (the team-frame model), ``distance_map`` (:class:`LineDistanceMap`),
    ``line_samples`` (M, 2): points every ``sample_step`` metres along every
    painted line, with the index of their line ``sample_segment`` (M,) and
    their position along it ``sample_t`` (M,) in [0, 1], for the
    expected-but-unseen test (:func:`missing_line_length`).
    """

    def __init__(self, field_team: FieldModel, sample_step: float = 0.25) -> None:
        self.field = field_team
        self.distance_map = line_distance_map(field_team)
        self.segments = field_team.lines_array
        samples, seg_ids, ts = [], [], []
        for j, (x1, y1, x2, y2) in enumerate(self.segments):
            n = max(2, int(math.ceil(math.hypot(x2 - x1, y2 - y1) / sample_step)))
            t = (np.arange(n) + 0.5) / n
            samples.append(np.column_stack((x1 + t * (x2 - x1), y1 + t * (y2 - y1))))
            seg_ids.append(np.full(n, j))
            ts.append(t)
        self.line_samples = np.concatenate(samples)
        self.sample_segment = np.concatenate(seg_ids)
        self.sample_t = np.concatenate(ts)
        #: the samples of segment j are ``sample_start[j]:sample_start[j + 1]``, ``sample_t`` ascending
        self.sample_start = np.concatenate(([0], np.cumsum([len(t) for t in ts]))).tolist()
        self.sample_t_lists = [t.tolist() for t in ts]
        self.sample_start_array = np.asarray(self.sample_start, dtype=np.int64)
        d = self.segments[:, 2:] - self.segments[:, :2]
        self.segment_length = np.hypot(d[:, 0], d[:, 1])
        #: length of painted line each sample stands for (m)
        self.sample_length = float(np.sum(self.segment_length) / len(self.line_samples))


@lru_cache(maxsize=8)
def field_geometry(field_team: FieldModel) -> FieldGeometry:
    """The (cached) :class:`FieldGeometry` of a field in a team frame."""
    return FieldGeometry(field_team)


def _in_view_cone(cam: np.ndarray, margin: float) -> np.ndarray:
    """Whether camera-frame points (..., 3) lie inside the 120 x 120 degree cone shrunk by ``margin`` rad.

    Same test as the server (|azimuth| and |elevation| within the half angle),
    written with tangents to avoid the arc tangents.
    """
    tan_half = math.tan(_VIEW_HALF_ANGLE_RAD - margin)
    x, y, z = cam[..., 0], cam[..., 1], cam[..., 2]
    return (x > 0.0) & (np.abs(y) < tan_half * x) & (z * z < tan_half**2 * (x * x + y * y))


def _field_to_camera(points: np.ndarray, poses: np.ndarray, frame: FrameObservations, dz: float) -> np.ndarray:
    """Field points (M, 3) -> camera-frame points (n, M, 3) for body poses (n, 3)."""
    c = np.cos(poses[:, 2])[:, None]
    s = np.sin(poses[:, 2])[:, None]
    dx = points[None, :, 0] - poses[:, 0][:, None]
    dy = points[None, :, 1] - poses[:, 1][:, None]
    rel = np.empty((len(poses), len(points), 3))
    rel[..., 0] = c * dx + s * dy - frame.camera_position[0]
    rel[..., 1] = c * dy - s * dx - frame.camera_position[1]
    rel[..., 2] = points[None, :, 2] - frame.camera_position[2] - dz
    return rel @ frame.camera_rotation  # v_cam = R^T v_body, row-vector form


def missing_line_length(
    poses: np.ndarray,
    frame: FrameObservations,
    geometry: FieldGeometry,
    dz: float = 0.0,
    margin: float = math.radians(4.0),
    min_range: float = 0.6,
    tolerance: float = 0.1,
    tolerance_per_m: float = 0.02,
    match_distance: float = 0.5,
) -> np.ndarray:
    """Length (n,) of painted line (m) each pose (n, 3) puts inside the view cone that no seen line covers.

    For a pose, each seen segment is matched to the painted line nearest to
    its ends and midpoint (mean distance within ``match_distance``) and covers the interval between
    its two ends' projections on it, grown by ``tolerance +
    tolerance_per_m * range`` at each end. Samples of the painted lines
    predicted well inside the cone (``margin``) and farther than
    ``min_range`` from the camera that no interval covers are missing.
    Vectorized over poses; meant for tens or hundreds of poses, not
    thousands.
    """
    if kernels.missing_lines is not None:
        tan_half = math.tan(_VIEW_HALF_ANGLE_RAD - margin)
        c = np.ascontiguousarray
        count = kernels.missing_lines(
            c(poses, dtype=float).reshape(-1, 3), geometry.line_samples, geometry.sample_start_array,
            geometry.sample_t, geometry.segments, geometry.segment_length, c(frame.line_body, dtype=float).reshape(-1, 3),
            c(frame.line_range, dtype=float), c(frame.camera_position, dtype=float), c(frame.camera_rotation, dtype=float),
            float(dz), tan_half, tan_half**2, min_range**2, tolerance, tolerance_per_m, match_distance,
        )
        return count * geometry.sample_length
    samples = np.column_stack((geometry.line_samples, np.zeros(len(geometry.line_samples))))
    cam = _field_to_camera(samples, poses, frame, dz)
    expected = _in_view_cone(cam, margin) & (np.sum(cam * cam, axis=-1) > min_range**2)
    n_lines = frame.n_lines
    if n_lines == 0 or not np.any(expected):
        return np.count_nonzero(expected, axis=1) * geometry.sample_length
    # seen segments in the field frame of every pose: ends (n, L, 2, 2), midpoints (n, L, 2)
    ends_body = frame.line_body[:, :2].reshape(n_lines, 2, 2)
    c = np.cos(poses[:, 2])[:, None, None]
    s = np.sin(poses[:, 2])[:, None, None]
    ends = np.empty((len(poses), n_lines, 2, 2))
    ends[..., 0] = poses[:, 0][:, None, None] + c * ends_body[..., 0] - s * ends_body[..., 1]
    ends[..., 1] = poses[:, 1][:, None, None] + s * ends_body[..., 0] + c * ends_body[..., 1]
    # match on both ends and the midpoint: a midpoint alone may sit on a crossing line (a T)
    probes = np.concatenate((ends, ends.mean(axis=2, keepdims=True)), axis=2)  # (n, L, 3, 2)
    dist, _ = point_segment_distance(probes, geometry.segments)  # (n, L, 3, S)
    total = np.sum(dist, axis=2)
    match = np.argmin(total, axis=-1)
    matched = np.take_along_axis(total, match[..., None], axis=-1)[..., 0] <= 3.0 * match_distance
    seg = geometry.segments[match]  # (n, L, 4)
    a = seg[..., :2]
    ab = seg[..., 2:] - a
    length = geometry.segment_length[match]
    t = np.sum((ends - a[:, :, None, :]) * ab[:, :, None, :], axis=-1) / (length**2)[..., None]  # (n, L, 2)
    rng = frame.line_range.reshape(n_lines, 2)
    grow = (tolerance + tolerance_per_m * rng) / length[..., None]
    lo = np.min(t - grow, axis=-1)
    hi = np.max(t + grow, axis=-1)
    if len(poses) <= _FEW_POSES:
        covered = _covered_by_ranges(geometry, match, matched, lo, hi)
    else:
        ts = geometry.sample_t[None, :, None]
        covered = (
            (match[:, None, :] == geometry.sample_segment[None, :, None])
            & matched[:, None, :]
            & (lo[:, None, :] <= ts)
            & (ts <= hi[:, None, :])
        ).any(axis=-1)  # (n, M)
    return np.count_nonzero(expected & ~covered, axis=1) * geometry.sample_length


#: up to this many poses the covered samples are marked range by range (a refined hypothesis or
#: a few), beyond it with one (poses, samples, seen lines) comparison
_FEW_POSES = 4


def _covered_by_ranges(geometry: FieldGeometry, match: np.ndarray, matched: np.ndarray, lo: np.ndarray,
                       hi: np.ndarray) -> np.ndarray:
    """(n, M): the samples within [lo, hi] of the segment each seen line matched, for each pose.

    The same test as the (n, M, L) comparison: a segment's samples are
    contiguous with ascending ``t``, so its covered ones are the range
    ``bisect_left(t, lo):bisect_right(t, hi)``.
    """
    covered = np.zeros((len(match), len(geometry.sample_t)), dtype=bool)
    start, t_lists = geometry.sample_start, geometry.sample_t_lists
    for i, (segs, ok, los, his) in enumerate(zip(match.tolist(), matched.tolist(), lo.tolist(), hi.tolist())):
        row = covered[i]
        for j, good, a, b in zip(segs, ok, los, his):
            if good:
                ts = t_lists[j]
                row[start[j] + bisect.bisect_left(ts, a) : start[j] + bisect.bisect_right(ts, b)] = True
    return covered


# --- likelihoods over particles ------------------------------------------------------


def _line_point_variances(frame: FrameObservations, floor_sd: float) -> np.ndarray:
    """Variance (P,) of a line point's horizontal position along an unknown direction: half the trace."""
    return 0.5 * (frame.line_cov[:, 0, 0] + frame.line_cov[:, 1, 1]) + floor_sd**2


def select_line_points(frame: FrameObservations, max_points: int) -> np.ndarray:
    """Indices of at most ``max_points`` line points spread over the seen segments.

    Round-robin over segments, real (not clipped) ends first, so that every
    seen line contributes before any contributes twice.
    """
    p = frame.n_line_points
    if p <= max_points:
        return np.arange(p)
    # order key: rank within the segment (real ends first), then segment
    rank = frame.line_at_border.astype(int) * 2 + (np.arange(p) % 2)
    order = np.lexsort((frame.line_segment, rank))
    return np.sort(order[:max_points])


@dataclass(frozen=True)
class LikelihoodSettings:
    """How a frame is weighed: noise floors (m), gates (Mahalanobis^2), point budget, negative evidence.

    ``floor_sd`` / ``line_floor_sd`` widen every observation for the particle
    filter (its particles are centimetres apart; the refinement uses none).
    ``missing_landmark_penalty`` (nats) per landmark expected well inside
    the view cone but not reported; ``missing_line_penalty`` (nats per
    metre) per length of painted line expected in view but not explained by
    a seen line (evaluated only for a few poses: hypotheses, estimates).
    ``missing_line_item`` (m): how much unexplained line counts as one
    unexplained observation in :attr:`FrameScore.explained`.
    ``line_perceptor``: the server reports field lines (SimSpark); without
    one (rcssservermj) an unseen line is no evidence at all.
    """

    floor_sd: float = 0.02
    line_floor_sd: float = 0.02
    landmark_gate: float = 16.0
    line_gate: float = 9.0
    max_line_points: int = 8
    missing_landmark_penalty: float = 4.0
    missing_line_penalty: float = 6.0
    missing_line_item: float = 0.25
    line_perceptor: bool = True


@dataclass(frozen=True)
class FrameScore:
    """A frame's score for each of n poses: log-likelihood (n,) and the share of the view explained (n,).

    ``explained`` = inliers / ``n_items``, where ``n_items`` (n,) counts the
    observations used plus the landmarks and line pieces (per
    ``missing_line_item`` metres) expected in view but missing; and at most
    the same share over landmarks alone. 1 when the pose accounts for
    everything seen and sees nothing that is not there.
    ``n_observations``: observations used (the same for every pose).
    """

    log_likelihood: np.ndarray
    explained: np.ndarray
    n_items: np.ndarray
    n_observations: int


def pose_features(poses: np.ndarray) -> np.ndarray:
    """Features (n, 7) ``[c, s, c x + s y, s x - c y, x, y, 1]`` of poses (n, 3), ``c, s = cos, sin theta``.

    Every body-frame coordinate of a field point and every field coordinate
    of a body point is linear in them: ``b_x = c L_x + s L_y - (c x + s y)``,
    ``b_y = c L_y - s L_x + (s x - c y)``, ``f_x = x + c b_x - s b_y``,
    ``f_y = y + s b_x + c b_y``.
    """
    return pose_features_t(poses).T


def pose_features_t(poses: np.ndarray) -> np.ndarray:
    """:func:`pose_features` transposed, (7, n), built row by row (contiguous)."""
    out = np.empty((7, len(poses)))
    x, y = poses[:, 0], poses[:, 1]
    c, s = np.cos(poses[:, 2], out=out[0]), np.sin(poses[:, 2], out=out[1])
    out[2] = c * x + s * y
    out[3] = s * x - c * y
    out[4] = x
    out[5] = y
    out[6] = 1.0
    return out


def _body_of_field_point(lx: np.ndarray, ly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feature coefficients (7, n) of the body-frame x and y of field points (lx, ly)."""
    bx = np.zeros((7, len(lx)))
    bx[0], bx[1], bx[2] = lx, ly, -1.0  # b_x = c L_x + s L_y - (c x + s y)
    by = np.zeros((7, len(lx)))
    by[0], by[1], by[3] = ly, -lx, 1.0  # b_y = c L_y - s L_x + (s x - c y)
    return bx, by


def _field_of_body_point(bx: np.ndarray, by: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feature coefficients (7, n) of the field x and y of body-frame points (bx, by)."""
    fx = np.zeros((7, len(bx)))
    fx[0], fx[1], fx[4] = bx, -by, 1.0  # f_x = x + c b_x - s b_y
    fy = np.zeros((7, len(bx)))
    fy[0], fy[1], fy[5] = by, bx, 1.0  # f_y = y + s b_x + c b_y
    return fx, fy


class FrameLikelihood:
    """One frame's likelihood, compiled for scoring many poses at once.

    Everything per pose is a linear map of :func:`pose_features` followed by
    a few element-wise operations, so scoring ``n`` poses is one ``(n, 7)``
    by ``(7, columns)`` matrix product plus:

    * landmarks: the residual whitened by the Cholesky factor ``U`` of
      ``W = (Sigma + floor^2 I + diag(0, 0, dz_var))^-1`` (``W = U^T U``, ``U``
      upper triangular): ``m = |U e|^2``, with ``e_z = L_z - p_z - dz`` the
      same for every pose;
    * line points: the grid coordinates of their field position, then the
      squared distance to the nearest painted line (bilinear, from
      :class:`LineDistanceMap`) over their variance;
    * landmarks not seen: their camera-frame position, tested against the
      view cone shrunk by ``margin`` (the server reports everything in the
      cone, see the module doc).

    Each observation contributes ``-0.5 min(m, gate)`` (the max-mixture of the
    module doc), each missing landmark ``-missing_landmark_penalty``.
    """

    def __init__(
        self,
        frame: FrameObservations,
        geometry: FieldGeometry,
        settings: "LikelihoodSettings",
        dz: float = 0.0,
        dz_var: float = 0.0,
        margin: float = math.radians(2.0),
    ) -> None:
        self.frame = frame
        self.geometry = geometry
        self.settings = settings
        self.dz = dz
        columns = []
        # --- landmarks seen
        k = frame.n_landmarks
        if k:
            cov = frame.landmark_cov + settings.floor_sd**2 * np.eye(3)
            cov[:, 2, 2] += dz_var
            chol = np.linalg.cholesky(np.linalg.inv(cov))  # W = L L^T, U = L^T
            lx, ly, lz = frame.landmark_field.T
            ox, oy, oz = frame.landmark_body.T
            ez = lz - oz - dz
            gx, gy = _body_of_field_point(lx, ly)
            u00, u01, u02 = chol[:, 0, 0], chol[:, 1, 0], chol[:, 2, 0]
            u11, u12, u22 = chol[:, 1, 1], chol[:, 2, 1], chol[:, 2, 2]
            w0 = u00 * gx + u01 * gy
            w0[6] += -u00 * ox - u01 * oy + u02 * ez
            w1 = u11 * gy
            w1[6] += -u11 * oy + u12 * ez
            columns += [w0, w1]
            self._lm_const = ((u22 * ez) ** 2)[:, None]
        # --- line points
        self._line_sel = select_line_points(frame, settings.max_line_points)
        p = len(self._line_sel)
        if p:
            dmap = geometry.distance_map
            bx, by = frame.line_body[self._line_sel, 0], frame.line_body[self._line_sel, 1]
            fx, fy = _field_of_body_point(bx, by)
            gx = fx * dmap._inv_res
            gx[6] -= dmap.x0 * dmap._inv_res
            gy = fy * dmap._inv_res
            gy[6] -= dmap.y0 * dmap._inv_res
            columns += [gx, gy]
            self._line_inv_var = (1.0 / _line_point_variances(frame, settings.line_floor_sd)[self._line_sel])[:, None]
        # --- landmarks not seen, that a pose may put in view
        field_team = geometry.field
        unseen = [i for i, name in enumerate(field_team.landmark_names) if name not in frame.landmark_names]
        u = len(unseen)
        if u:
            lm = field_team.landmark_xyz[unseen]
            bx, by = _body_of_field_point(lm[:, 0], lm[:, 1])
            rot, pos = frame.camera_rotation, frame.camera_position
            for j in range(3):  # camera axis j: sum_i R[i, j] (v_body - p_c)_i, grouped x, y, z
                col = rot[0, j] * bx + rot[1, j] * by
                col[6] += -rot[0, j] * pos[0] - rot[1, j] * pos[1] + rot[2, j] * (lm[:, 2] - pos[2] - dz)
                columns.append(col)
            self._tan2 = math.tan(math.radians(60.0) - margin) ** 2
        self._k, self._p, self._u = k, p, u
        self._matrix_t = np.ascontiguousarray(np.concatenate(columns, axis=1).T) if columns else np.zeros((0, 7))
        self.n_observations = k + p

    def __call__(self, poses: np.ndarray, explained: bool = True, negative_lines: bool = False) -> FrameScore:
        """Score poses (n, 3). ``explained=False`` skips the inlier bookkeeping (the particle filter's fast path)."""
        st = self.settings
        n = len(poses)
        k, p, u = self._k, self._p, self._u
        # (columns, n): every observation's values contiguous over the poses
        values = self._matrix_t @ pose_features_t(poses)
        ll = np.zeros(n)
        inliers = np.zeros(n)
        in_lm = np.zeros(n)
        if k:
            m = values[:k] ** 2 + values[k : 2 * k] ** 2 + self._lm_const
            ll -= 0.5 * np.sum(np.minimum(m, st.landmark_gate), axis=0)
            if explained:
                in_lm = np.sum(m < st.landmark_gate, axis=0, dtype=float)
                inliers += in_lm
        if p:
            g = values[2 * k : 2 * k + 2 * p]
            m = self.geometry.distance_map.squared_grid(g[:p], g[p:]) * self._line_inv_var
            ll -= 0.5 * np.sum(np.minimum(m, st.line_gate), axis=0)
            if explained:
                inliers += np.sum(m < st.line_gate, axis=0, dtype=float)
        missing = np.zeros(n)
        if u:
            cx, cy, cz = values[2 * k + 2 * p :].reshape(3, u, n)
            cx2 = cx * cx
            h2 = cx2 + cy * cy
            in_view = (cx > 0.0) & (cy * cy < self._tan2 * cx2) & (cz * cz < self._tan2 * h2)
            missing = np.sum(in_view, axis=0, dtype=float)
            ll -= st.missing_landmark_penalty * missing
        unexplained = missing
        if negative_lines and st.line_perceptor:
            length = missing_line_length(poses, self.frame, self.geometry, self.dz)
            ll = ll - st.missing_line_penalty * length
            unexplained = unexplained + length / st.missing_line_item
        total = self.n_observations + unexplained
        if not explained:
            return FrameScore(ll, np.full(n, np.nan), total, self.n_observations)
        share = np.where(total > 0, inliers / np.maximum(total, 1e-9), 0.0)
        # landmark identities are what tells places apart: a pose that gets them wrong
        # explains the view badly however well the lines fit
        lm_total = k + missing
        share = np.where(lm_total > 0, np.minimum(share, in_lm / np.maximum(lm_total, 1.0)), share)
        return FrameScore(ll, share, total, self.n_observations)


def frame_log_likelihood(
    poses: np.ndarray,
    frame: FrameObservations,
    geometry: FieldGeometry,
    settings: LikelihoodSettings,
    dz: float = 0.0,
    dz_var: float = 0.0,
    negative_lines: bool = False,
) -> FrameScore:
    """Score poses (n, 3) against one frame (compiles a :class:`FrameLikelihood` and calls it once)."""
    return FrameLikelihood(frame, geometry, settings, dz, dz_var)(poses, negative_lines=negative_lines)


# --- the torso's tilt from the ground plane ----------------------------------------


@dataclass(frozen=True)
class LevelFit:
    """What :func:`level_frame` found: the tilt correction (rad) about the torso's x (roll) and y
    (pitch) axes, its covariance (2, 2), and how many observations it used."""

    roll: float
    pitch: float
    cov: np.ndarray
    n_used: int


def level_frame(
    frame: FrameObservations,
    pivot: np.ndarray,
    prior_sd: float,
    dz: float = 0.0,
    dz_sd: float = 0.05,
    gate_sd: float = 4.0,
    iterations: int = 2,
) -> tuple[FrameObservations, LevelFit]:
    """Correct the torso's roll and pitch from the frame itself: what is seen must lie at its known height.

    The height of a body-frame point does not depend on the ground pose
    ``(x, y, theta)``: a line point lies on the ground and a landmark at its
    known height ``L_z``. A tilt error ``w = (a, b, 0)`` (rad, about the
    body's x and y axes, right-handed) of the chain, rotating about the torso
    centre ``pivot`` (3,), moves a point ``p`` to ``pivot + R(w) (p - pivot)``,
    whose height is, to first order,

        z' = z + a q_y - b q_x,        q = p - pivot,

    so each observation gives one linear equation in ``(a, b, dz)``:
    ``z + a q_y - b q_x + dz = L_z`` with variance ``Sigma_zz``. The
    weighted least squares with the priors ``a, b ~ N(0, prior_sd^2)``
    (the attitude filter's error) and ``dz ~ N(dz, dz_sd^2)`` (the camera's
    height above the model) is solved ``iterations`` times, each about the
    corrected points, dropping observations more than ``gate_sd`` sd (plus
    1 cm) from the fit. The returned frame has every point rotated by the
    correction and the camera pose with it; the covariances stay as they are
    (a correction of a few degrees turns their ellipsoids by as much, which
    changes a likelihood only to second order); ``dz`` is left to the pose
    estimate. Points spread in one direction only leave the other tilt at
    its prior.
    """
    z_known = np.concatenate((frame.landmark_field[:, 2], np.zeros(frame.n_line_points)))
    points = np.concatenate((frame.landmark_body, frame.line_body))
    var = np.concatenate((frame.landmark_cov[:, 2, 2], frame.line_cov[:, 2, 2]))
    n = len(points)
    rotation = np.eye(3)
    cov = np.eye(2) * prior_sd**2
    if n < 2 or not prior_sd > 0.0:
        return frame, LevelFit(0.0, 0.0, cov, 0)
    pivot = np.asarray(pivot, dtype=float)
    prior_info = np.diag([1.0 / prior_sd**2, 1.0 / prior_sd**2, 1.0 / dz_sd**2])
    keep = np.ones(n, dtype=bool)
    w_total = np.zeros(3)
    info = prior_info
    for _ in range(iterations):
        q = (points - pivot) @ rotation.T
        z = q[:, 2] + pivot[2]
        jac = np.column_stack((q[:, 1], -q[:, 0], np.ones(n)))
        resid = z_known - z  # what a, b, dz must add, about the current rotation
        w = keep / var
        info = prior_info + (jac * w[:, None]).T @ jac
        # the priors are on the total correction, not on this iteration's step
        rhs = (jac * w[:, None]).T @ resid - prior_info @ (w_total - np.array([0.0, 0.0, dz]))
        step = np.linalg.solve(info, rhs)
        w_total = w_total + step
        a, b = w_total[0], w_total[1]
        rotation = torso_rotation(a, b)
        predicted = z + jac @ step
        keep = np.abs(z_known - predicted) <= gate_sd * np.sqrt(var) + 0.01
    a, b = float(w_total[0]), float(w_total[1])
    cov = np.linalg.inv(info)[:2, :2]
    k = frame.n_landmarks

    def moved(p: np.ndarray) -> np.ndarray:
        return (p - pivot) @ rotation.T + pivot

    leveled = replace(
        frame,
        landmark_body=moved(frame.landmark_body),
        line_body=moved(frame.line_body),
        camera_position=moved(frame.camera_position),
        camera_rotation=rotation @ frame.camera_rotation,
    )
    return leveled, LevelFit(a, b, cov, int(np.count_nonzero(keep[:k])) + int(np.count_nonzero(keep[k:])))

