"""The refinement's Gauss-Newton solve compiled with numba: :meth:`PoseTrack.update` in plain loops.

The numpy path of :mod:`services.localizer.refine` spends most of its time
in the overhead of small array operations (a frame has a few landmarks and
a few tens of line points; a solve takes three or four iterations). This
module is the same computation, term by term, as one compiled function:
the same gates at the prior, the same association (at the prior and once
more after the first step), the same Huber weights, the same step
tolerance. Results agree with the numpy path to rounding (1e-12), which
``tests/test_localizer_refine.py`` checks on recorded frames.

numba is optional (``pip install -e '.[fast]'``): without it :data:`solve`
is None and the numpy path runs. ``APOLLO3D_NUMPY_REFINE=1`` turns the
kernel off. Compiled code is cached next to this file, so only the first
process after an install compiles it (a few seconds).
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["solve", "available", "warm_up"]

try:  # numba is an optional extra
    if os.environ.get("APOLLO3D_NUMPY_REFINE", "") not in ("", "0"):
        raise ImportError("the numba refinement is turned off (APOLLO3D_NUMPY_REFINE)")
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


if njit is not None:
    _wrap = njit(cache=True)(_wrap)
    _huber = njit(cache=True)(_huber)
    _landmark_rows = njit(cache=True)(_landmark_rows)
    _line_rows = njit(cache=True)(_line_rows)
    _associate = njit(cache=True)(_associate)
    _innovation = njit(cache=True)(_innovation)
    _accumulate = njit(cache=True)(_accumulate)
    _normal_equations = njit(cache=True)(_normal_equations)
    solve = njit(cache=True)(_solve)
else:  # pragma: no cover - depends on the install
    solve = None

#: whether the compiled refinement is in use
available = solve is not None


def warm_up() -> None:
    """Load (or compile) the kernel now, not at the first vision frame: one tiny solve."""
    if solve is None:
        return
    none3, none33 = np.zeros((0, 3)), np.zeros((0, 3, 3))
    for n in (4, 6):
        solve(np.zeros(n), np.eye(n), none3, none3, none33, none33, none3, none33, np.array([[0.0, 0.0, 1.0, 0.0]]),
              1, 1e-5, 3.0, 25.0, 16.0, 0.5)
