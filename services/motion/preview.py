"""ZMP preview control of the linear inverted pendulum (Kajita et al. 2003).

The centre of mass (CoM) moves at a constant height ``zc`` above the
floor; per horizontal axis the cart-table model with the CoM jerk ``u``
(m/s³) as input and state ``x = (c, ċ, c̈)`` (m, m/s, m/s²) is, for the
cycle ``dt`` (s)::

    x[k+1] = A x[k] + B u[k]
    A = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]],   B = [dt³/6, dt²/2, dt]
    p[k]   = C x[k],   C = [1, 0, -zc/g]           (the ZMP, m)

Minimising ``Σ Q (p - p_ref)² + R u²`` over an infinite horizon with the
reference known ``N`` cycles ahead gives (discrete Riccati solution ``P``)::

    u[k] = -K x[k] + Σ_{j=1..N} f_j p_ref[k+j]
    K    = (R + BᵀPB)⁻¹ BᵀPA
    f_j  = (R + BᵀPB)⁻¹ Bᵀ (Acᵀ)^(j-1) Cᵀ Q,   Ac = A - BK

The gains are computed once (scipy's Riccati solver); a cycle is one
(N,) x (N, 2) product, both axes at once, in preallocated arrays.
"""

from __future__ import annotations

import numpy as np

GRAVITY = 9.81


class PreviewController:
    """Both horizontal axes of the LIPM under ZMP preview control."""

    def __init__(self, zc: float, dt: float, horizon: int, q: float = 1.0, r: float = 1e-6) -> None:
        if zc <= 0.0:
            raise ValueError(f"the CoM height zc must be > 0 m, got {zc}")
        if dt <= 0.0 or horizon < 2:
            raise ValueError(f"preview needs dt > 0 s and a horizon of >= 2 cycles, got dt={dt}, horizon={horizon}")
        if q <= 0.0 or r <= 0.0:
            raise ValueError(f"preview weights must be > 0, got q={q}, r={r}")
        from scipy.linalg import solve_discrete_are

        A = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        B = np.array([[dt ** 3 / 6.0], [dt * dt / 2.0], [dt]])
        C = np.array([[1.0, 0.0, -zc / GRAVITY]])
        Q = q * (C.T @ C)
        P = solve_discrete_are(A, B, Q, np.array([[r]]))
        s = float(r + (B.T @ P @ B)[0, 0])
        K = (B.T @ P @ A) / s
        Ac = A - B @ K
        f = np.zeros(horizon)
        X = C.T * q
        for j in range(horizon):
            f[j] = float((B.T @ X)[0, 0]) / s
            X = Ac.T @ X
        self.A, self.B, self.C = A, B[:, 0].copy(), C[0].copy()
        self.K = K[0].copy()
        self.f = f
        self.zc, self.dt, self.horizon = zc, dt, horizon
        self.x = np.zeros((3, 2))     # columns: x axis, y axis
        self.ref = np.zeros((horizon, 2))
        self._u = np.zeros(2)

    def reset(self, cx: float, cy: float) -> None:
        """CoM at rest over (cx, cy)."""
        self.x[:] = 0.0
        self.x[0, 0], self.x[0, 1] = cx, cy

    def step(self) -> np.ndarray:
        """Advance one cycle with the reference in :attr:`ref` (row j = p_ref[k+1+j]);
        returns the new state (3, 2)."""
        u = self._u
        np.dot(self.f, self.ref, out=u)
        u -= self.K @ self.x
        self.x = self.A @ self.x + np.outer(self.B, u)
        return self.x

    def zmp(self) -> np.ndarray:
        """The current ZMP (x, y), m."""
        return self.C @ self.x
