"""The localizer's hot loops compiled with numba: the refinement's Gauss-Newton solve, the missing-line test.

The numpy paths (:meth:`services.localizer.refine.PoseTrack.update`,
:func:`services.localizer.observation.missing_line_length`) spend most of
their time in the overhead of small array operations: a frame has a few
landmarks and a few tens of line points, a solve takes three or four
iterations, and the missing-line test scores one or a few poses. This
module is the same computation, term by term, in plain loops compiled
once. :func:`refine` is :meth:`PoseTrack.update` after the fading: the
same gates at the prior, the same association (at the prior and once more
after the first step), the same Huber weights, the same step tolerance;
:func:`missing_lines` the missing-line test for a few poses. Results agree
with numpy to rounding (``tests/test_localizer_refine.py``,
``tests/test_localizer_observation.py``).

numba is optional (``pip install -e '.[fast]'``): without it the
functions are None and the numpy paths run; ``APOLLO3D_NUMPY_KERNELS=1``
turns them off. Compiled code is cached next to this file, so only the
first process after an install compiles it (seconds); :func:`warm_up`
loads it (the localizer service does so before its first percept).
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["refine", "missing_lines", "available", "warm_up"]

try:  # numba is an optional extra
    if os.environ.get("APOLLO3D_NUMPY_KERNELS", "") not in ("", "0"):
        raise ImportError("the compiled kernels are turned off (APOLLO3D_NUMPY_KERNELS)")
    from numba import njit
except ImportError:  # pragma: no cover - depends on the install
    njit = None

TWO_PI = 2.0 * math.pi


def _wrap(a):
    return (a + math.pi) % TWO_PI - math.pi


def _huber(m, k):
    r = math.sqrt(m)
    return 1.0 if r <= k else k / max(r, 1e-12)


def _landmark_rows(state, lf, lb, sight_perp, chol_inv, i, r, jw):
    """Whitened residual r (3,) and Jacobian jw (3, n) of landmark ``i`` at ``state``; returns r.r."""
    n = state.shape[0]
    x, y, th, dz = state[0], state[1], state[2], state[3]
    c, s = math.cos(th), math.sin(th)
    vx = lf[i, 0] - x
    vy = lf[i, 1] - y
    bx = c * vx + s * vy
    by = -s * vx + c * vy
    e = np.empty(3)
    e[0] = bx - lb[i, 0]
    e[1] = by - lb[i, 1]
    e[2] = lf[i, 2] - lb[i, 2] - dz
    jac = np.zeros((3, n))
    if n == 6:
        for a in range(3):
            # the offset rotated into the body frame, minus its part along the line of sight
            ja = sight_perp[i, a, 0] * c + sight_perp[i, a, 1] * -s
            jb = sight_perp[i, a, 0] * s + sight_perp[i, a, 1] * c
            jac[a, 4] = ja
            jac[a, 5] = jb
            e[a] += ja * state[4] + jb * state[5]
    jac[0, 0] = -c
    jac[1, 0] = s
    jac[0, 1] = -s
    jac[1, 1] = -c
    jac[0, 2] = by
    jac[1, 2] = -bx
    jac[2, 3] = -1.0
    m = 0.0
    for a in range(3):
        acc = 0.0
        for b in range(3):
            acc += chol_inv[i, a, b] * e[b]
        r[a] = acc
        m += acc * acc
        for col in range(n):
            acc = 0.0
            for b in range(3):
                acc += chol_inv[i, a, b] * jac[b, col]
            jw[a, col] = acc
    return m


def _line_rows(state, p, line_cov, seg, i, r, jw):
    """Whitened residual r (2,) and Jacobian jw (2, n) of line point ``i`` against segment ``seg``; returns r.r."""
    n = state.shape[0]
    x, y, th, dz = state[0], state[1], state[2], state[3]
    c, s = math.cos(th), math.sin(th)
    ox = c * p[i, 0] - s * p[i, 1]
    oy = s * p[i, 0] + c * p[i, 1]
    fx, fy = x + ox, y + oy
    if n == 6:
        fx -= state[4]
        fy -= state[5]
    ux, uy = -(seg[3] - seg[1]), seg[2] - seg[0]
    norm = max(math.hypot(ux, uy), 1e-12)
    ux, uy = ux / norm, uy / norm
    r_ground = ux * (fx - seg[0]) + uy * (fy - seg[1])
    r_height = p[i, 2] + dz
    bu_x = c * ux + s * uy
    bu_y = c * uy - s * ux
    va = bu_x * bu_x * line_cov[i, 0, 0] + 2.0 * bu_x * bu_y * line_cov[i, 0, 1] + bu_y * bu_y * line_cov[i, 1, 1]
    vb = bu_x * line_cov[i, 0, 2] + bu_y * line_cov[i, 1, 2]
    vz = line_cov[i, 2, 2]
    sa = math.sqrt(va)
    kb = vb / va
    cond = math.sqrt(max(vz - vb * kb, 1e-12))
    r[0] = r_ground / sa
    r[1] = (r_height - kb * r_ground) / cond
    for col in range(n):
        jw[0, col] = 0.0
        jw[1, col] = 0.0
    jg0, jg1, jg2 = ux / sa, uy / sa, (uy * ox - ux * oy) / sa
    g = -kb * sa / cond
    jw[0, 0] = jg0
    jw[0, 1] = jg1
    jw[0, 2] = jg2
    jw[1, 0] = g * jg0
    jw[1, 1] = g * jg1
    jw[1, 2] = g * jg2
    jw[1, 3] = 1.0 / cond
    if n == 6:
        jw[0, 4] = -jg0
        jw[0, 5] = -jg1
        jw[1, 4] = -g * jg0
        jw[1, 5] = -g * jg1
    return r[0] * r[0] + r[1] * r[1]


def _associate(state, p, segments, max_distance, nearest, usable):
    """The painted line nearest to each line point at ``state`` (into ``nearest``) and whether within reach."""
    x, y, th = state[0], state[1], state[2]
    c, s = math.cos(th), math.sin(th)
    for i in range(p.shape[0]):
        fx = x + c * p[i, 0] - s * p[i, 1]
        fy = y + s * p[i, 0] + c * p[i, 1]
        if state.shape[0] == 6:
            fx -= state[4]
            fy -= state[5]
        best, best_d = 0, math.inf
        for j in range(segments.shape[0]):
            ax, ay = segments[j, 0], segments[j, 1]
            abx, aby = segments[j, 2] - ax, segments[j, 3] - ay
            len2 = max(abx * abx + aby * aby, 1e-12)
            t = ((fx - ax) * abx + (fy - ay) * aby) / len2
            t = min(max(t, 0.0), 1.0)
            dx = fx - (ax + t * abx)
            dy = fy - (ay + t * aby)
            d = math.sqrt(dx * dx + dy * dy)
            if d < best_d:
                best, best_d = j, d
        nearest[i] = best
        usable[i] = best_d <= max_distance


def _innovation(r, jw, cov, d):
    """``r^T (I + J P J^T)^-1 r`` for one observation's whitened rows (d of them)."""
    n = cov.shape[0]
    jp = jw[:d] @ cov
    s = np.eye(d)
    for a in range(d):
        for b in range(d):
            acc = 0.0
            for col in range(n):
                acc += jp[a, col] * jw[b, col]
            s[a, b] += acc
    v = np.linalg.solve(s, r[:d].copy())
    out = 0.0
    for a in range(d):
        out += r[a] * v[a]
    return out


def _normal_equations(state, prior_mean, prior_info, lf, lb, sight_perp, chol_inv, admit_lm, p, line_cov,
                      segments, nearest, admitted, huber_k, landmark_gate, line_gate, hessian, gradient):
    """Gauss-Newton Hessian and gradient at ``state`` (into the arrays); returns (observations, inliers, chi2)."""
    n = state.shape[0]
    diff = state - prior_mean
    diff[2] = _wrap(diff[2])
    for a in range(n):
        acc = 0.0
        for b in range(n):
            hessian[a, b] = prior_info[a, b]
            acc += prior_info[a, b] * diff[b]
        gradient[a] = acc
    chi2 = 0.0
    for a in range(n):
        chi2 += diff[a] * gradient[a]
    r = np.empty(3)
    jw = np.empty((3, n))
    n_obs = 0
    n_in = 0
    for i in range(lf.shape[0]):
        m = _landmark_rows(state, lf, lb, sight_perp, chol_inv, i, r, jw)
        w = _huber(m, huber_k) if admit_lm[i] else 0.0
        _accumulate(jw, r, 3, w, hessian, gradient)
        n_obs += 1
        if admit_lm[i] and m <= landmark_gate:
            n_in += 1
        chi2 += w * m
    for i in range(p.shape[0]):
        m = _line_rows(state, p, line_cov, segments[nearest[i]], i, r, jw)
        w = _huber(m, huber_k) if admitted[i] else 0.0
        _accumulate(jw, r, 2, w, hessian, gradient)
        n_obs += 1
        if admitted[i] and m <= line_gate:
            n_in += 1
        chi2 += w * m
    return n_obs, n_in, chi2


def _accumulate(jw, r, d, w, hessian, gradient):
    if w == 0.0:
        return
    n = hessian.shape[0]
    for a in range(n):
        for b in range(n):
            acc = 0.0
            for row in range(d):
                acc += jw[row, a] * jw[row, b]
            hessian[a, b] += w * acc
        acc = 0.0
        for row in range(d):
            acc += jw[row, a] * r[row]
        gradient[a] += w * acc


def _solve(mean, cov, lf, lb, lm_cov, sight_perp, p, line_cov, segments, max_iterations, step_tolerance,
           huber_k, landmark_gate, line_gate, line_max_distance):
    """One refinement (:meth:`PoseTrack.update` without the fading): (mean, cov, observations, inliers,
    chi2, iterations)."""
    n = mean.shape[0]
    k = lf.shape[0]
    npts = p.shape[0]
    prior_mean = mean.copy()
    prior_info = np.linalg.inv(cov)
    chol_inv = np.empty((k, 3, 3))
    for i in range(k):
        chol_inv[i] = np.linalg.inv(np.linalg.cholesky(lm_cov[i]))
    r = np.empty(3)
    jw = np.empty((3, n))
    admit_lm = np.zeros(k, dtype=np.bool_)
    for i in range(k):
        _landmark_rows(prior_mean, lf, lb, sight_perp, chol_inv, i, r, jw)
        admit_lm[i] = _innovation(r, jw, cov, 3) <= landmark_gate
    nearest = np.zeros(npts, dtype=np.int64)
    usable = np.zeros(npts, dtype=np.bool_)
    admitted = np.zeros(npts, dtype=np.bool_)
    if npts:
        _associate(prior_mean, p, segments, line_max_distance, nearest, usable)
        for i in range(npts):
            _line_rows(prior_mean, p, line_cov, segments[nearest[i]], i, r, jw)
            admitted[i] = usable[i] and _innovation(r, jw, cov, 2) <= line_gate
    state = prior_mean.copy()
    hessian = np.empty((n, n))
    gradient = np.empty(n)
    iterations = 0
    for it in range(1, max_iterations + 1):
        iterations = it
        _normal_equations(state, prior_mean, prior_info, lf, lb, sight_perp, chol_inv, admit_lm, p, line_cov,
                          segments, nearest, admitted, huber_k, landmark_gate, line_gate, hessian, gradient)
        step = -np.linalg.solve(hessian, gradient)
        state = state + step
        state[2] = _wrap(state[2])
        if it == 1 and npts:
            # the first step may have moved far lines onto their painted line: associate once more
            _associate(state, p, segments, line_max_distance, nearest, usable)
        if np.max(np.abs(step)) < step_tolerance:
            break
    n_obs, n_in, chi2 = _normal_equations(state, prior_mean, prior_info, lf, lb, sight_perp, chol_inv, admit_lm,
                                          p, line_cov, segments, nearest, admitted, huber_k, landmark_gate,
                                          line_gate, hessian, gradient)
    out = np.linalg.inv(hessian)
    return state, 0.5 * (out + out.T), n_obs, n_in, chi2, iterations


def _missing_lines(poses, samples, sample_start, sample_t, segments, segment_length, line_body, line_range,
                   cam_pos, cam_rot, dz, tan_half, tan_half2, min_range2, tolerance, tolerance_per_m, match_distance):
    """Samples (n,) of painted line each pose puts in view that no seen line covers (missing_line_length).

    ``tan_half``, ``tan_half2``: the tangent of the shrunk cone's half angle and its square,
    ``min_range2`` the squared minimum range (m^2), as the numpy path computes them.
    """
    n_poses = poses.shape[0]
    m = samples.shape[0]
    n_lines = line_body.shape[0] // 2
    n_seg = segments.shape[0]
    out = np.zeros(n_poses, dtype=np.int64)
    expected = np.zeros(m, dtype=np.bool_)
    covered = np.zeros(m, dtype=np.bool_)
    ends = np.empty((3, 2))
    for k in range(n_poses):
        x, y, th = poses[k, 0], poses[k, 1], poses[k, 2]
        c, s = math.cos(th), math.sin(th)
        any_expected = False
        for i in range(m):
            dx = samples[i, 0] - x
            dy = samples[i, 1] - y
            r0 = c * dx + s * dy - cam_pos[0]
            r1 = c * dy - s * dx - cam_pos[1]
            r2 = -cam_pos[2] - dz
            v0 = r0 * cam_rot[0, 0] + r1 * cam_rot[1, 0] + r2 * cam_rot[2, 0]
            v1 = r0 * cam_rot[0, 1] + r1 * cam_rot[1, 1] + r2 * cam_rot[2, 1]
            v2 = r0 * cam_rot[0, 2] + r1 * cam_rot[1, 2] + r2 * cam_rot[2, 2]
            e = (v0 > 0.0) and (abs(v1) < tan_half * v0) and (v2 * v2 < tan_half2 * (v0 * v0 + v1 * v1))
            e = e and (v0 * v0 + v1 * v1 + v2 * v2 > min_range2)
            expected[i] = e
            covered[i] = False
            any_expected = any_expected or e
        if n_lines == 0 or not any_expected:
            count = 0
            for i in range(m):
                count += expected[i]
            out[k] = count
            continue
        for ln in range(n_lines):
            for e in range(2):
                bx, by = line_body[2 * ln + e, 0], line_body[2 * ln + e, 1]
                ends[e, 0] = x + c * bx - s * by
                ends[e, 1] = y + s * bx + c * by
            ends[2, 0] = (ends[0, 0] + ends[1, 0]) / 2.0
            ends[2, 1] = (ends[0, 1] + ends[1, 1]) / 2.0
            best, best_total = 0, math.inf
            for j in range(n_seg):
                ax, ay = segments[j, 0], segments[j, 1]
                abx, aby = segments[j, 2] - ax, segments[j, 3] - ay
                len2 = max(abx * abx + aby * aby, 1e-12)
                total = 0.0
                for q in range(3):
                    t = ((ends[q, 0] - ax) * abx + (ends[q, 1] - ay) * aby) / len2
                    t = min(max(t, 0.0), 1.0)
                    ddx = ends[q, 0] - (ax + t * abx)
                    ddy = ends[q, 1] - (ay + t * aby)
                    total += math.sqrt(ddx * ddx + ddy * ddy)
                if total < best_total:
                    best, best_total = j, total
            if not best_total <= 3.0 * match_distance:
                continue
            ax, ay = segments[best, 0], segments[best, 1]
            abx, aby = segments[best, 2] - ax, segments[best, 3] - ay
            length = segment_length[best]
            lo, hi = math.inf, -math.inf
            for e in range(2):
                t = ((ends[e, 0] - ax) * abx + (ends[e, 1] - ay) * aby) / (length * length)
                grow = (tolerance + tolerance_per_m * line_range[2 * ln + e]) / length
                lo = min(lo, t - grow)
                hi = max(hi, t + grow)
            for i in range(sample_start[best], sample_start[best + 1]):
                if lo <= sample_t[i] <= hi:
                    covered[i] = True
        count = 0
        for i in range(m):
            count += expected[i] and not covered[i]
        out[k] = count
    return out


if njit is not None:
    _wrap = njit(cache=True)(_wrap)
    _huber = njit(cache=True)(_huber)
    _landmark_rows = njit(cache=True)(_landmark_rows)
    _line_rows = njit(cache=True)(_line_rows)
    _associate = njit(cache=True)(_associate)
    _innovation = njit(cache=True)(_innovation)
    _accumulate = njit(cache=True)(_accumulate)
    _normal_equations = njit(cache=True)(_normal_equations)
    refine = njit(cache=True)(_solve)
    missing_lines = njit(cache=True)(_missing_lines)
else:  # pragma: no cover - depends on the install
    refine = missing_lines = None

#: whether the compiled kernels are in use
available = refine is not None


def warm_up() -> None:
    """Load (or compile) the kernels now, not at the first vision frame: a tiny call of each."""
    if refine is None:
        return
    none3, none33 = np.zeros((0, 3)), np.zeros((0, 3, 3))
    segment = np.array([[0.0, 0.0, 1.0, 0.0]])
    for n in (4, 6):
        refine(np.zeros(n), np.eye(n), none3, none3, none33, none33, none3, none33, segment,
               1, 1e-5, 3.0, 25.0, 16.0, 0.5)
    missing_lines(np.zeros((1, 3)), np.zeros((1, 2)), np.array([0, 1]), np.array([0.5]), segment, np.ones(1),
                  np.zeros((2, 3)), np.ones(2), np.zeros(3), np.eye(3), 0.0, 1.0, 1.0, 0.36, 0.1, 0.02, 0.5)
