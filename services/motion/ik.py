"""Leg forward and inverse kinematics of the T1, from the chain read out of
rcsssmj's MJCF (:class:`~services.motion.t1_model.LegChain`).

Frames: the target is the foot frame ``F`` (the ``*_foot_link`` body)
given in the torso frame ``T`` as a position ``p`` (m) and rotation ``R``
(3x3, columns are F's axes in T). Joint angles are radians in the model's
signs (see :mod:`services.motion.t1_model`), hip pitch first.

The chain (left leg; the right one mirrors the y offsets)::

    p = o + Ry(q1) [ a + Rx(q2) Rz(q3) [ c + Ry(q4) [ l + Ry(q5) e ] ] ]
    R = Ry(q1) Rx(q2) Rz(q3) Ry(q4 + q5) Rx(q6)

with ``o`` the hip-pitch joint in T, ``a`` the hip-pitch → hip-roll
offset (the roll and yaw axes meet at the roll joint ``H``), ``c`` the
thigh (hip-roll → knee, with the knee 14 mm behind the hip), ``l`` the
shank (knee → ankle pitch ``A``) and ``e`` ankle pitch → foot origin.

Inverse kinematics, closed form given ``H`` and ``A``:

1. in the foot frame ``w = Rᵀ (A − H)``; the ankle roll makes the leg's
   plane contain ``w``: ``q6 = atan(w_y / w_z)``;
2. in the ankle-cross frame ``u = Rx(q6) w`` lies in its x-z plane and
   ``|u|² = |c|² + |l|² + 2 |c||l| cos(q4 − φ)`` with ``φ = atan2(−c_x, −c_z)``
   (the thigh's tilt), so ``q4 = φ + acos(...)`` (knee bent forward);
3. ``k = Ry(−q4) c + l`` is the leg in the ankle-cross frame at that knee
   angle; ``q5`` turns ``k`` onto ``u``: ``q5 = α(k) − α(u)``,
   ``α(v) = atan2(v_x, v_z)``;
4. ``M = R Rx(−q6) Ry(−(q4+q5)) = Ry(q1) Rx(q2) Rz(q3)``, a Y-X-Z Euler
   decomposition: ``q2 = −asin M₁₂``, ``q3 = atan2(M₁₀, M₁₁)``,
   ``q1 = atan2(M₀₂, M₂₂)``.

``H = o + Ry(q1) a`` depends on q1 (the pitch axis sits 20 mm above the
roll axis) and ``A = p − R Rx(−q6) e`` on q6 (the foot origin is 12 mm
below the ankle pitch axis): both are fixed-point iterated from the
previous solution; three passes agree with the exact chain to well under
0.1 mm for reachable targets (tested against MuJoCo's own FK).
"""

from __future__ import annotations

import math

import numpy as np

from services.motion.t1_model import LegChain
from shared.geometry import rot_x, rot_y, rot_z

_EXPECTED_AXES = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1], [0, 1, 0], [0, 1, 0], [1, 0, 0]], dtype=float)


def axis_rotation(axis: np.ndarray, t: float) -> np.ndarray:
    """Rodrigues: rotation by ``t`` rad about the unit ``axis``."""
    x, y, z = axis
    c, s = math.cos(t), math.sin(t)
    C = 1.0 - c
    return np.array([
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ])


def leg_fk(chain: LegChain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Foot frame (position m, rotation) in the torso frame for joint angles ``q``
    (rad), by walking the chain's bodies exactly as the MJCF nests them."""
    p = np.zeros(3)
    R = np.eye(3)
    for i in range(6):
        p = p + R @ chain.offsets[i]
        R = R @ chain.rotations[i] @ axis_rotation(chain.axes[i], float(q[i]))
    return p, R


class LegIK:
    """Closed-form IK for one T1 leg (module docstring), state: the last solution."""

    def __init__(self, chain: LegChain) -> None:
        if not np.allclose(chain.axes, _EXPECTED_AXES) or not all(np.allclose(r, np.eye(3)) for r in chain.rotations):
            raise ValueError(
                f"the T1 {chain.side} leg in this rcsssmj is not hip pitch-roll-yaw, knee, ankle pitch-roll "
                "with unrotated bodies; the closed-form IK assumes that chain"
            )
        off = chain.offsets
        if abs(off[2][0]) > 1e-12 or abs(off[2][1]) > 1e-12 or abs(off[1][0]) > 1e-12 or abs(off[1][1]) > 1e-12:
            raise ValueError("the T1 hip roll and yaw axes do not meet; the closed-form IK assumes they do")
        self.chain = chain
        self.o = off[0].copy()
        self.a = off[1].copy()
        self.c = off[2] + off[3]          # roll joint → knee (yaw is about z through the roll joint)
        self.l = off[4].copy()
        self.e = off[5].copy()
        if abs(self.c[1]) > 1e-12 or abs(self.l[0]) > 1e-12 or abs(self.l[1]) > 1e-12:
            raise ValueError("the T1 thigh or shank leaves the leg's pitch plane; the closed-form IK assumes it does not")
        self.l1 = float(np.linalg.norm(self.c))
        self.l2 = float(np.linalg.norm(self.l))
        self.phi = math.atan2(-self.c[0], -self.c[2])
        self.lower = chain.lower
        self.upper = chain.upper
        self.q = np.zeros(6)
        self.reachable = True

    def solve(self, p: np.ndarray, R: np.ndarray, passes: int = 3) -> np.ndarray:
        """Joint angles (rad, clipped to the limits) that put the foot frame at
        (p, R) in the torso frame; :attr:`reachable` is False when the ankle is
        beyond the leg's length (the knee is then straight)."""
        q1, q6 = float(self.q[0]), float(self.q[5])
        o, a, e, c, l = self.o, self.a, self.e, self.c, self.l
        l1, l2 = self.l1, self.l2
        # plain floats: a handful of 3-vectors per pass is cheaper without numpy
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
        px, py, pz = float(p[0]), float(p[1]), float(p[2])
        ox, oy, oz = float(o[0]), float(o[1] + a[1]), float(o[2])
        az, ex, ey0, ez0 = float(a[2]), float(e[0]), float(e[1]), float(e[2])
        cx, cz, lx, lz = float(c[0]), float(c[2]), float(l[0]), float(l[2])
        for _ in range(passes):
            s1, c1 = math.sin(q1), math.cos(q1)
            hx, hy, hz = ox + s1 * az, oy, oz + c1 * az
            s6, c6 = math.sin(q6), math.cos(q6)
            # e expressed after Rx(-q6), then in T
            ey = c6 * ey0 + s6 * ez0
            ez = -s6 * ey0 + c6 * ez0
            dx = px - (r00 * ex + r01 * ey + r02 * ez) - hx
            dy = py - (r10 * ex + r11 * ey + r12 * ez) - hy
            dz = pz - (r20 * ex + r21 * ey + r22 * ez) - hz
            wx = r00 * dx + r10 * dy + r20 * dz
            wy = r01 * dx + r11 * dy + r21 * dz
            wz = r02 * dx + r12 * dy + r22 * dz
            q6 = math.atan(wy / wz) if wz != 0.0 else 0.0
            s6, c6 = math.sin(q6), math.cos(q6)
            uz = s6 * wy + c6 * wz
            ux = wx
            d2 = ux * ux + uz * uz
            cos_k = (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
            self.reachable = cos_k <= 1.0
            cos_k = min(1.0, max(-1.0, cos_k))
            q4 = self.phi + math.acos(cos_k)
            s4, c4 = math.sin(q4), math.cos(q4)
            kx = c4 * cx - s4 * cz + lx
            kz = s4 * cx + c4 * cz + lz
            q5 = math.atan2(-kx, -kz) - math.atan2(-ux, -uz)
            # M = R Rx(-q6) Ry(t), t = -(q4+q5); N = R Rx(-q6) has columns R0, c6 R1 - s6 R2,
            # s6 R1 + c6 R2, and M's columns are cos t N0 - sin t N2, N1, sin t N0 + cos t N2
            su, cu = math.sin(-(q4 + q5)), math.cos(-(q4 + q5))
            n10, n11, n12 = r10, c6 * r11 - s6 * r12, s6 * r11 + c6 * r12
            n02 = s6 * r01 + c6 * r02
            n22 = s6 * r21 + c6 * r22
            m10 = cu * n10 - su * n12
            m12 = su * n10 + cu * n12
            m02 = su * r00 + cu * n02
            m22 = su * r20 + cu * n22
            q2 = -math.asin(max(-1.0, min(1.0, m12)))
            q3 = math.atan2(m10, n11)
            q1 = math.atan2(m02, m22)
        q = self.q
        q[0], q[1], q[2], q[3], q[4], q[5] = q1, q2, q3, q4, q5, q6
        np.clip(q, self.lower, self.upper, out=q)
        return q
