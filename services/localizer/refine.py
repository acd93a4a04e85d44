"""Refinement: the likelihood optimized locally around the posterior's mode (an iterated EKF).

A particle filter's weighted mean is only as fine as its particle spacing
(centimetres with 1000 particles over a pose space of metres and degrees).
The refinement keeps one Gaussian hypothesis ``s = (x, y, theta, dz)`` -- or
``(x, y, theta, dz, ex, ey)`` with the camera's calibration offset, below --
with covariance ``P`` near the filter's mode and, for every vision frame, solves

    s* = argmin  (s - s_pred)^T P_pred^-1 (s - s_pred) + sum_i rho(r_i(s)^T S_i^-1 r_i(s))

by Gauss-Newton with iteratively reweighted least squares: ``r_i`` are the
body-frame residuals of :mod:`services.localizer.observation` (3-D for a
landmark; for a line point its distance along the ground to the painted
line it is associated with and its height above the ground), ``S_i`` their exact covariances
(no particle-filter floors), ``rho`` a Huber function; outliers are
rejected by a validation gate on the innovation at the prior. ``dz`` is
the camera's height above the robot model (m). The posterior covariance is
the inverse of the Gauss-Newton Hessian at ``s*``.
Between frames the state is carried by the motion (odometry, or a random
walk when there is none), so a standing agent averages all its frames: this
is the "few recent frames while static" optimization, solved recursively.
This is the maximum a posteriori estimate of an iterated extended Kalman
filter (Bell & Cathey 1993).

The calibration offset
----------------------
rcssserver3d adds a fixed per-agent offset ``e`` (uniform +-5 mm per axis)
to every object's position relative to the camera, in the field frame,
before it computes the angles; the distance it reports is the one without
``e``. A landmark at true body-frame position ``b`` with line-of-sight unit
vector ``u`` (from the camera) is therefore seen at ``b + (I - u u^T) e_b``
(``e_b`` the offset in the body frame: the angles move, the distance does
not), while a line point, whose distance the server computes with ``e``,
is seen at ``b + e_b``. The position is biased by up to 7 mm if ``e`` is
ignored; because distances and angles disagree about it, ``e`` is
observable, and a 6-state track estimates its ground components
``(ex, ey)`` (team frame, metres; the vertical one is absorbed by ``dz``).
It is a constant: no process noise, so it converges over the agent's
lifetime (:class:`~services.localizer.particle_filter.Localizer` carries it
from hypothesis to hypothesis).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

from shared.field import FieldModel
from services.localizer import kernels
from services.localizer.observation import FrameObservations, point_segment_distance

__all__ = ["RefineSettings", "RefineResult", "PoseTrack"]


@dataclass(frozen=True)
class RefineSettings:
    """Gauss-Newton iterations and robust weighting (gates in squared Mahalanobis units).

    ``huber_k`` is the Huber threshold in sd; observations whose innovation
    is beyond the gate at the prior get weight 0 (see :meth:`PoseTrack.update`).
    ``line_max_distance`` (m) drops line points farther than that from
    every painted line before any weighting. ``step_tolerance`` (m, rad):
    iterations stop below it.
    """

    max_iterations: int = 6
    step_tolerance: float = 1e-5
    huber_k: float = 3.0
    landmark_gate: float = 25.0
    line_gate: float = 16.0
    line_max_distance: float = 0.5
    #: fading memory (see :meth:`PoseTrack._fade`): when the pose the frame gives on its own is
    #: farther than ``fade_gate`` (squared Mahalanobis, 3 dof) from the prior's, the prior's
    #: pose block is widened until it is not (by at most ``fade_max`` in variance): unseen
    #: motion -- a push, a slip -- moves the body where the motion model did not expect it.
    #: Infinity turns fading off.
    fade_gate: float = 16.0
    fade_max: float = 400.0

    def __post_init__(self) -> None:
        if not self.fade_gate > 0.0:  # infinity is allowed: no fading
            raise ValueError(f"RefineSettings.fade_gate must be > 0, got {self.fade_gate}")
        if not (math.isfinite(self.fade_max) and self.fade_max >= 1.0):
            raise ValueError(f"RefineSettings.fade_max must be a finite number >= 1, got {self.fade_max}")


@dataclass(frozen=True)
class RefineResult:
    """What one refinement did: observations used and the share within the gate, final cost, iterations."""

    n_observations: int
    inlier_fraction: float
    chi2: float
    iterations: int


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


#: no lines of sight: the kernel's calibration input for a track without the offset
_NO_SIGHT = np.zeros((0, 3, 3))


def _huber_weights(m: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights for squared Mahalanobis distances ``m``: Huber with threshold ``k`` sd."""
    r = np.sqrt(m)
    return np.where(r <= k, 1.0, k / np.maximum(r, 1e-12))


class PoseTrack:
    """One Gaussian pose hypothesis ``(x, y, theta, dz[, ex, ey])`` refined frame by frame.

    ``mean`` (4,) and ``cov`` (4, 4), or (6,) and (6, 6) to estimate the
    calibration offset ``(ex, ey)`` too (module docstring): metres and
    radians, team frame.
    """

    def __init__(self, mean: np.ndarray, cov: np.ndarray) -> None:
        self.mean = np.asarray(mean, dtype=float).copy()
        self.cov = np.asarray(cov, dtype=float).copy()
        n = len(self.mean)
        if n not in (4, 6) or self.mean.shape != (n,) or self.cov.shape != (n, n):
            raise ValueError(
                "a pose track needs a (4,) mean and a (4, 4) covariance, or (6,) and (6, 6), "
                f"got {self.mean.shape}, {self.cov.shape}"
            )

    @property
    def estimates_calibration(self) -> bool:
        """Whether the state carries the calibration offset ``(ex, ey)``."""
        return len(self.mean) == 6

    # --- prediction -----------------------------------------------------------------
    def predict(self, delta: tuple[float, float, float], body_cov: np.ndarray, dz_var: float = 0.0) -> None:
        """Move by the body-frame motion ``delta`` with body-frame noise covariance ``body_cov`` (3, 3)."""
        x, y, th = self.mean[:3]
        c, s = math.cos(th), math.sin(th)
        dx, dy, dth = delta
        self.mean[0] = x + c * dx - s * dy
        self.mean[1] = y + s * dx + c * dy
        self.mean[2] = _wrap(th + dth)
        n = len(self.mean)
        f = np.eye(n)
        f[0, 2] = -s * dx - c * dy
        f[1, 2] = c * dx - s * dy
        g = np.zeros((n, 3))
        g[:2, :2] = [[c, -s], [s, c]]
        g[2, 2] = 1.0
        self.cov = f @ self.cov @ f.T + g @ body_cov @ g.T
        self.cov[3, 3] += dz_var

    def diffuse(self, field_cov: np.ndarray, dz_var: float = 0.0) -> None:
        """A random-walk step: add a field-frame covariance (3, 3) to ``(x, y, theta)`` and ``dz_var`` to dz."""
        self.cov[:3, :3] += field_cov
        self.cov[3, 3] += dz_var

    # --- residuals ----------------------------------------------------------------------
    @staticmethod
    def _landmark_terms(state: np.ndarray, frame: FrameObservations, chol_inv: np.ndarray):
        """Whitened residuals (K, 3), Jacobians (K, 3, n) and squared Mahalanobis distances (K,).

        With the calibration offset in the state the predicted point moves
        by ``(I - u u^T) e_b`` (module docstring); its small dependence on
        theta through ``e_b`` is left out of the Jacobian.
        """
        x, y, th, dz = state[:4]
        c, s = math.cos(th), math.sin(th)
        lf, lb = frame.landmark_field, frame.landmark_body
        vx = lf[:, 0] - x
        vy = lf[:, 1] - y
        bx = c * vx + s * vy
        by = -s * vx + c * vy
        k = len(lf)
        n = len(state)
        e = np.empty((k, 3))
        e[:, 0] = bx - lb[:, 0]
        e[:, 1] = by - lb[:, 1]
        e[:, 2] = lf[:, 2] - lb[:, 2] - dz
        jac = np.zeros((k, 3, n))
        if n == 6:
            # d(predicted point)/d(ex, ey): the offset rotated into the body frame, minus its part
            # along the line of sight
            to_body = np.array([[c, s], [-s, c], [0.0, 0.0]])
            jac[:, :, 4:6] = frame.landmark_sight_perp @ to_body
            e += jac[:, :, 4:6] @ state[4:6]
        jac[:, 0, 0] = -c
        jac[:, 1, 0] = s
        jac[:, 0, 1] = -s
        jac[:, 1, 1] = -c
        jac[:, 0, 2] = by
        jac[:, 1, 2] = -bx
        jac[:, 2, 3] = -1.0
        r = (chol_inv @ e[:, :, None])[:, :, 0]
        jw = chol_inv @ jac
        return r, jw, np.einsum("ki,ki->k", r, r)

    @staticmethod
    def _associate(state: np.ndarray, frame: FrameObservations, segments: np.ndarray, max_distance: float):
        """The painted line (index (P,)) nearest to each line point at ``state``; whether within ``max_distance``."""
        x, y, th = state[:3]
        c, s = math.cos(th), math.sin(th)
        p = frame.line_body
        f = np.column_stack((x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]))
        if len(state) == 6:
            f -= state[4:6]  # the server shifted the seen point by the calibration offset
        dist, _ = point_segment_distance(f, segments)
        nearest = np.argmin(dist, axis=1)
        return nearest, dist[np.arange(len(f)), nearest] <= max_distance

    def _line_terms(self, state: np.ndarray, frame: FrameObservations, seg: np.ndarray):
        """Whitened residuals (P, 2), Jacobians (P, 2, n) and squared distances (P,) against segments ``seg`` (P, 4).

        The residual of a point is 2-D: its signed distance along the ground
        to the line through its segment (unit normal ``u``; smooth and linear
        in the position, unlike the distance to the segment, which switches
        to the distance to an end past it) and its height above the ground;
        whitened with the Cholesky factor of their covariance, which the
        range error couples. The association chooses the segment, so a point
        is never matched to a painted line beyond its ends. With the
        calibration offset in the state the seen point is moved back by it
        (the server computed the point's distance with it too).
        """
        x, y, th, dz = state[:4]
        n = len(state)
        c, s = math.cos(th), math.sin(th)
        p = frame.line_body
        px, py = p[:, 0], p[:, 1]
        ox = c * px - s * py  # the point relative to the body, in the field frame
        oy = s * px + c * py
        fx, fy = x + ox, y + oy
        if n == 6:
            fx, fy = fx - state[4], fy - state[5]
        ux, uy = -(seg[:, 3] - seg[:, 1]), seg[:, 2] - seg[:, 0]
        norm = np.maximum(np.hypot(ux, uy), 1e-12)
        ux, uy = ux / norm, uy / norm
        r_ground = ux * (fx - seg[:, 0]) + uy * (fy - seg[:, 1])
        r_height = p[:, 2] + dz
        # covariance of (u . f, z): the body-frame covariance seen along the normal turned into the
        # body frame (R^T u), so that no (P, 3, 3) rotation is needed
        line_cov = frame.line_cov_without_calibration if self.estimates_calibration else frame.line_cov
        bu_x = c * ux + s * uy
        bu_y = c * uy - s * ux
        va = bu_x * bu_x * line_cov[:, 0, 0] + 2.0 * bu_x * bu_y * line_cov[:, 0, 1] + bu_y * bu_y * line_cov[:, 1, 1]
        vb = bu_x * line_cov[:, 0, 2] + bu_y * line_cov[:, 1, 2]
        vz = line_cov[:, 2, 2]
        sa = np.sqrt(va)
        kb = vb / va
        cond = np.sqrt(np.maximum(vz - vb * kb, 1e-12))
        # whitening by the inverse Cholesky factor of [[va, vb], [vb, vz]]
        count = len(fx)
        jw = np.zeros((count, 2, n))
        r = np.empty((count, 2))
        r[:, 0] = r_ground / sa
        r[:, 1] = (r_height - kb * r_ground) / cond
        jg0, jg1, jg2 = ux / sa, uy / sa, (uy * ox - ux * oy) / sa
        jw[:, 0, 0] = jg0
        jw[:, 0, 1] = jg1
        jw[:, 0, 2] = jg2
        g = -kb * sa / cond  # the ground row's share in the height row
        jw[:, 1, 0] = g * jg0
        jw[:, 1, 1] = g * jg1
        jw[:, 1, 2] = g * jg2
        jw[:, 1, 3] = 1.0 / cond
        if n == 6:
            jw[:, 0, 4] = -jg0
            jw[:, 0, 5] = -jg1
            jw[:, 1, 4] = -g * jg0
            jw[:, 1, 5] = -g * jg1
        return r, jw, r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1]

    # --- update --------------------------------------------------------------------------
    def update(self, frame: FrameObservations, field_team: FieldModel, settings: RefineSettings) -> RefineResult:
        """Refine the state with one frame (Gauss-Newton on the MAP cost); returns what it used.

        Which observations may count is decided once, at the prior: an
        observation is admitted when its innovation ``r`` is within the gate
        of ``S + H P H^T`` (its own covariance plus the state's uncertainty
        seen through it), the validation gate of a Kalman filter. Gating on
        ``S`` alone would reject the most informative observations whenever
        the prior is a few centimetres off, and keep rejecting them. Line
        points are associated with their nearest painted line at the prior
        and once more after the first step, then kept.
        """
        prior_mean = self.mean.copy()
        lm_cov = frame.landmark_cov_without_calibration if self.estimates_calibration else frame.landmark_cov
        segments = field_team.lines_array
        if math.isfinite(settings.fade_gate):
            self._fade(frame, field_team, settings)
        if kernels.refine is not None:
            return self._update_compiled(frame, lm_cov, segments, settings)
        prior_info = np.linalg.inv(self.cov)
        lm_chol_inv = np.linalg.inv(np.linalg.cholesky(lm_cov)) if frame.n_landmarks else None
        lm_terms = line_terms = None
        if frame.n_landmarks:
            lm_terms = self._landmark_terms(prior_mean, frame, lm_chol_inv)[:2]
        if frame.n_line_points:
            nearest, usable = self._associate(prior_mean, frame, segments, settings.line_max_distance)
            line_terms = self._line_terms(prior_mean, frame, segments[nearest])[:2]
        admit_lm = None
        if lm_terms is not None:
            admit_lm = _innovation_mahalanobis(*lm_terms, self.cov) <= settings.landmark_gate
        lines = None
        if line_terms is not None:
            lines = (segments[nearest], usable & (_innovation_mahalanobis(*line_terms, self.cov) <= settings.line_gate))
        state = prior_mean.copy()
        iterations = 0
        for iterations in range(1, settings.max_iterations + 1):
            hessian, gradient, _ = self._normal_equations(
                state, prior_mean, prior_info, frame, lm_chol_inv, lines, admit_lm, settings
            )
            step = -np.linalg.solve(hessian, gradient)
            state = state + step
            state[2] = _wrap(state[2])
            if iterations == 1 and lines is not None:
                # the first step may have moved far lines onto their painted line: associate once more
                nearest, _ = self._associate(state, frame, segments, settings.line_max_distance)
                lines = (segments[nearest], lines[1])
            if np.max(np.abs(step)) < settings.step_tolerance:
                break
        hessian, _, stats = self._normal_equations(
            state, prior_mean, prior_info, frame, lm_chol_inv, lines, admit_lm, settings
        )
        self.mean = state
        cov = np.linalg.inv(hessian)
        self.cov = 0.5 * (cov + cov.T)
        n_obs, n_in, chi2 = stats
        return RefineResult(n_obs, n_in / n_obs if n_obs else 0.0, chi2, iterations)

    def _update_compiled(self, frame: FrameObservations, lm_cov: np.ndarray, segments: np.ndarray,
                         settings: RefineSettings) -> RefineResult:
        """:meth:`update` after the fading, by the compiled kernel (:mod:`~services.localizer.kernels`)."""
        c = np.ascontiguousarray
        line_cov = frame.line_cov_without_calibration if self.estimates_calibration else frame.line_cov
        sight_perp = frame.landmark_sight_perp if self.estimates_calibration else _NO_SIGHT
        if len(sight_perp) != frame.n_landmarks:
            sight_perp = np.zeros((frame.n_landmarks, 3, 3))
        mean, cov, n_obs, n_in, chi2, iterations = kernels.refine(
            c(self.mean, dtype=float), c(self.cov, dtype=float),
            c(frame.landmark_field, dtype=float).reshape(-1, 3), c(frame.landmark_body, dtype=float).reshape(-1, 3),
            c(lm_cov, dtype=float).reshape(-1, 3, 3), c(sight_perp, dtype=float),
            c(frame.line_body, dtype=float).reshape(-1, 3), c(line_cov, dtype=float).reshape(-1, 3, 3),
            c(segments, dtype=float), settings.max_iterations, settings.step_tolerance, settings.huber_k,
            settings.landmark_gate, settings.line_gate, settings.line_max_distance,
        )
        self.mean, self.cov = mean, cov
        return RefineResult(n_obs, n_in / n_obs if n_obs else 0.0, chi2, iterations)

    def _fade(self, frame: FrameObservations, field_team: FieldModel, settings: RefineSettings) -> bool:
        """Widen the prior's pose block when the frame alone puts the body far from it; whether it did.

        The test is a generalized likelihood ratio for an unmodelled move:
        the frame is solved with the prior's pose variances ``fade_max``
        times wider (the frame's own pose ``s_f``, covariance ``P_f``), and
        ``d2 = (s_f - s)^T (lam P + P_f)^-1 (s_f - s)`` over the pose
        components. Above ``fade_gate`` at ``lam = 1`` the pose rows and
        columns of ``P`` are scaled by ``sqrt(lam)`` (variances by ``lam``,
        correlations kept), ``lam`` growing fourfold until ``d2`` is within
        the gate or ``lam`` reaches ``fade_max``. A still prior that the
        frame agrees with costs one extra solve and changes nothing.
        """
        scale = np.ones(len(self.mean))
        scale[:3] = math.sqrt(settings.fade_max)
        alone = PoseTrack(self.mean, self.cov * np.outer(scale, scale))
        result = alone.update(frame, field_team, _without_fading(settings))
        if result.n_observations < 3:
            return False
        d = alone.mean[:3] - self.mean[:3]
        d[2] = _wrap(float(d[2]))
        prior_pose, frame_pose = self.cov[:3, :3], alone.cov[:3, :3]

        def d2(lam: float) -> float:
            return float(d @ np.linalg.solve(lam * prior_pose + frame_pose, d))

        lam = 1.0
        while d2(lam) > settings.fade_gate and lam < settings.fade_max:
            lam = min(4.0 * lam, settings.fade_max)
        if lam == 1.0:
            return False
        scale[:3] = math.sqrt(lam)
        self.cov = self.cov * np.outer(scale, scale)
        return True

    def _normal_equations(self, state, prior_mean, prior_info, frame, lm_chol_inv, lines, admit_lm, settings):
        """Gauss-Newton Hessian (n, n), gradient (n,) and (observations, inliers, chi2) at ``state``.

        ``lines`` is (segments (P, 4), admitted (P,)) of the line points,
        ``admit_lm`` (K,) the admitted landmarks. Admitted observations get
        Huber weights on their own whitened residual; ``inliers`` counts the
        admitted ones still within the gate of their own covariance.
        """
        diff = state - prior_mean
        diff[2] = _wrap(diff[2])
        hessian = prior_info.copy()
        gradient = prior_info @ diff
        n_obs = n_in = 0
        chi2 = float(diff @ prior_info @ diff)
        rows_j, rows_r, rows_w = [], [], []
        if frame.n_landmarks:
            r, jw, m = self._landmark_terms(state, frame, lm_chol_inv)
            w = _huber_weights(m, settings.huber_k) * admit_lm
            rows_j.append(jw.reshape(-1, len(state)))
            rows_r.append(r.ravel())
            rows_w.append(np.repeat(w, 3))
            n_obs += len(m)
            n_in += int(np.count_nonzero(admit_lm & (m <= settings.landmark_gate)))
            chi2 += float(np.dot(w, m))
        if lines is not None:
            seg, admitted = lines
            r, jw, m = self._line_terms(state, frame, seg)
            w = _huber_weights(m, settings.huber_k) * admitted
            rows_j.append(jw.reshape(-1, len(state)))
            rows_r.append(r.ravel())
            rows_w.append(np.repeat(w, 2))
            n_obs += len(m)
            n_in += int(np.count_nonzero(admitted & (m <= settings.line_gate)))
            chi2 += float(np.dot(w, m))
        if rows_j:
            # every whitened residual row at once: H += J^T W J, g += J^T W r
            j = rows_j[0] if len(rows_j) == 1 else np.concatenate(rows_j)
            wj = j * (rows_w[0] if len(rows_w) == 1 else np.concatenate(rows_w))[:, None]
            hessian += wj.T @ j
            gradient += wj.T @ (rows_r[0] if len(rows_r) == 1 else np.concatenate(rows_r))
        return hessian, gradient, (n_obs, n_in, chi2)


@functools.lru_cache(maxsize=8)
def _without_fading(settings: RefineSettings) -> RefineSettings:
    """``settings`` with fading off (the frame solved alone), made once per settings."""
    return replace(settings, fade_gate=math.inf)


def _innovation_mahalanobis(r: np.ndarray, jw: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``r^T (I + J P J^T)^-1 r`` for whitened residuals (n, d) and Jacobians (n, d, state size)."""
    s = np.eye(r.shape[1]) + np.einsum("nil,lm,njm->nij", jw, cov, jw)
    return np.einsum("ni,ni->n", r, np.linalg.solve(s, r[..., None])[..., 0])
