"""Refinement: the likelihood optimized locally around the posterior's mode (an iterated EKF).

A particle filter's weighted mean is only as fine as its particle spacing
(centimetres with 1000 particles over a pose space of metres and degrees).
The refinement keeps one Gaussian hypothesis ``s = (x, y, theta, dz)`` with
covariance ``P`` near the filter's mode and, for every vision frame, solves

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.field import FieldModel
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


@dataclass(frozen=True)
class RefineResult:
    """What one refinement did: observations used and the share within the gate, final cost, iterations."""

    n_observations: int
    inlier_fraction: float
    chi2: float
    iterations: int


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _huber_weights(m: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights for squared Mahalanobis distances ``m``: Huber with threshold ``k`` sd."""
    r = np.sqrt(m)
    return np.where(r <= k, 1.0, k / np.maximum(r, 1e-12))


class PoseTrack:
    """One Gaussian pose hypothesis ``(x, y, theta, dz)`` refined frame by frame.

    ``mean`` (4,) and ``cov`` (4, 4): metres and radians, team frame.
    """

    def __init__(self, mean: np.ndarray, cov: np.ndarray) -> None:
        self.mean = np.asarray(mean, dtype=float).copy()
        self.cov = np.asarray(cov, dtype=float).copy()
        if self.mean.shape != (4,) or self.cov.shape != (4, 4):
            raise ValueError(
                f"a pose track needs a (4,) mean and a (4, 4) covariance, got {self.mean.shape}, {self.cov.shape}"
            )

    # --- prediction -----------------------------------------------------------------
    def predict(self, delta: tuple[float, float, float], body_cov: np.ndarray, dz_var: float = 0.0) -> None:
        """Move by the body-frame motion ``delta`` with body-frame noise covariance ``body_cov`` (3, 3)."""
        x, y, th, _ = self.mean
        c, s = math.cos(th), math.sin(th)
        dx, dy, dth = delta
        self.mean[0] = x + c * dx - s * dy
        self.mean[1] = y + s * dx + c * dy
        self.mean[2] = _wrap(th + dth)
        f = np.eye(4)
        f[0, 2] = -s * dx - c * dy
        f[1, 2] = c * dx - s * dy
        g = np.zeros((4, 3))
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
        """Whitened residuals (K, 3), Jacobians (K, 3, 4) and squared Mahalanobis distances (K,)."""
        x, y, th, dz = state
        c, s = math.cos(th), math.sin(th)
        vx = frame.landmark_field[:, 0] - x
        vy = frame.landmark_field[:, 1] - y
        bx = c * vx + s * vy
        by = -s * vx + c * vy
        e = np.column_stack(
            (
                bx - frame.landmark_body[:, 0],
                by - frame.landmark_body[:, 1],
                frame.landmark_field[:, 2] - frame.landmark_body[:, 2] - dz,
            )
        )
        k = len(e)
        jac = np.zeros((k, 3, 4))
        jac[:, 0, 0] = -c
        jac[:, 1, 0] = s
        jac[:, 0, 1] = -s
        jac[:, 1, 1] = -c
        jac[:, 0, 2] = by
        jac[:, 1, 2] = -bx
        jac[:, 2, 3] = -1.0
        r = np.einsum("kij,kj->ki", chol_inv, e)
        jw = np.einsum("kij,kjl->kil", chol_inv, jac)
        return r, jw, np.sum(r * r, axis=1)

    @staticmethod
    def _associate(state: np.ndarray, frame: FrameObservations, segments: np.ndarray, max_distance: float):
        """The painted line (index (P,)) nearest to each line point at ``state``; whether within ``max_distance``."""
        x, y, th, _ = state
        c, s = math.cos(th), math.sin(th)
        p = frame.line_body
        f = np.column_stack((x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]))
        dist, _ = point_segment_distance(f, segments)
        nearest = np.argmin(dist, axis=1)
        return nearest, dist[np.arange(len(f)), nearest] <= max_distance

    @staticmethod
    def _line_terms(state: np.ndarray, frame: FrameObservations, seg: np.ndarray):
        """Whitened residuals (P, 2), Jacobians (P, 2, 4) and squared distances (P,) against segments ``seg`` (P, 4).

        The residual of a point is 2-D: its signed distance along the ground
        to the line through its segment (unit normal ``u``; smooth and linear
        in the position, unlike the distance to the segment, which switches
        to the distance to an end past it) and its height above the ground;
        whitened with the Cholesky factor of their covariance, which the
        range error couples. The association chooses the segment, so a point
        is never matched to a painted line beyond its ends.
        """
        x, y, th, dz = state
        c, s = math.cos(th), math.sin(th)
        p = frame.line_body
        fx = x + c * p[:, 0] - s * p[:, 1]
        fy = y + s * p[:, 0] + c * p[:, 1]
        f = np.column_stack((fx, fy))
        a = seg[:, :2]
        ab = seg[:, 2:] - a
        u = np.column_stack((-ab[:, 1], ab[:, 0]))
        u /= np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-12)[:, None]
        r_ground = np.sum(u * (f - a), axis=1)
        r_height = p[:, 2] + dz
        # covariance of (u . f, z): rotate the body-frame covariance into the field frame
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        cov = rot @ frame.line_cov @ rot.T
        va = np.einsum("pi,pij,pj->p", u, cov[:, :2, :2], u)
        vb = np.einsum("pi,pi->p", u, cov[:, :2, 2])
        vz = cov[:, 2, 2]
        sa = np.sqrt(va)
        cond = np.sqrt(np.maximum(vz - vb * vb / va, 1e-12))
        # whitening by the inverse Cholesky factor of [[va, vb], [vb, vz]]
        w1 = r_ground / sa
        w2 = (r_height - (vb / va) * r_ground) / cond
        j_ground = np.column_stack((u[:, 0], u[:, 1], u[:, 0] * -(fy - y) + u[:, 1] * (fx - x), np.zeros(len(f))))
        j_height = np.zeros((len(f), 4))
        j_height[:, 3] = 1.0
        jw1 = j_ground / sa[:, None]
        jw2 = (j_height - (vb / va)[:, None] * j_ground) / cond[:, None]
        r = np.column_stack((w1, w2))
        jw = np.stack((jw1, jw2), axis=1)
        return r, jw, np.sum(r * r, axis=1)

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
        prior_info = np.linalg.inv(self.cov)
        lm_chol_inv = np.linalg.inv(np.linalg.cholesky(frame.landmark_cov)) if frame.n_landmarks else None
        segments = field_team.lines_array
        admit_lm = None
        if frame.n_landmarks:
            r, jw, _ = self._landmark_terms(prior_mean, frame, lm_chol_inv)
            admit_lm = _innovation_mahalanobis(r, jw, self.cov) <= settings.landmark_gate
        lines = None
        if frame.n_line_points:
            nearest, usable = self._associate(prior_mean, frame, segments, settings.line_max_distance)
            r, jw, _ = self._line_terms(prior_mean, frame, segments[nearest])
            lines = (segments[nearest], usable & (_innovation_mahalanobis(r, jw, self.cov) <= settings.line_gate))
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

    def _normal_equations(self, state, prior_mean, prior_info, frame, lm_chol_inv, lines, admit_lm, settings):
        """Gauss-Newton Hessian (4, 4), gradient (4,) and (observations, inliers, chi2) at ``state``.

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
        if frame.n_landmarks:
            r, jw, m = self._landmark_terms(state, frame, lm_chol_inv)
            w = _huber_weights(m, settings.huber_k) * admit_lm
            hessian += np.einsum("k,kil,kim->lm", w, jw, jw)
            gradient += np.einsum("k,kil,ki->l", w, jw, r)
            n_obs += len(m)
            n_in += int(np.count_nonzero(admit_lm & (m <= settings.landmark_gate)))
            chi2 += float(np.sum(w * m))
        if lines is not None:
            seg, admitted = lines
            r, jw, m = self._line_terms(state, frame, seg)
            w = _huber_weights(m, settings.huber_k) * admitted
            hessian += np.einsum("p,pil,pim->lm", w, jw, jw)
            gradient += np.einsum("p,pil,pi->l", w, jw, r)
            n_obs += len(m)
            n_in += int(np.count_nonzero(admitted & (m <= settings.line_gate)))
            chi2 += float(np.sum(w * m))
        return hessian, gradient, (n_obs, n_in, chi2)


def _innovation_mahalanobis(r: np.ndarray, jw: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``r^T (I + J P J^T)^-1 r`` for whitened residuals (n, d) and Jacobians (n, d, 4)."""
    s = np.eye(r.shape[1]) + np.einsum("nil,lm,njm->nij", jw, cov, jw)
    return np.einsum("ni,ni->n", r, np.linalg.solve(s, r[..., None])[..., 0])
