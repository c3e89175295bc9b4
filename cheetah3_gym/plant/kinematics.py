"""Closed-form leg kinematics of the Cheetah 3 (ab/ad – hip – knee), in the body frame.

Leg ``i`` (FR, FL, HR, HL) has its ab/ad axis (body x) at ``hip_i``; the hip axis is
offset laterally by ``side_i · d`` (d = ab/ad offset); thigh and shank of lengths l1, l2
rotate about the ab/ad link's y axis. With ``R_x`` the ab/ad rotation,

    p_foot = hip_i + R_x(q0) · [ -l1 s1 - l2 s12,  side_i d,  -l1 c1 - l2 c12 ]ᵀ

where s1 = sin q1, s12 = sin(q1 + q2), etc. The Jacobian J = ∂p/∂q is written out in
closed form. These are the kinematic maps ``p_rel(q_i)`` and ``ṗ_rel = J q̇`` used by the
state estimator (paper Sec. III-H) and the leg controllers (eq. 7–8). A test holds them
equal to Pinocchio's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cheetah3_gym.plant.params import SIDE_SIGN, Cheetah3Params


@njit(cache=True, fastmath=False)
def leg_fk_jacobian(q0, q1, q2, hip_x, hip_y, side, d, l1, l2, p_out, j_out):
    """Foot position (body frame) and its 3×3 Jacobian for one leg, written in place."""
    s0 = math.sin(q0)
    c0 = math.cos(q0)
    s1 = math.sin(q1)
    c1 = math.cos(q1)
    s12 = math.sin(q1 + q2)
    c12 = math.cos(q1 + q2)
    a = -l1 * s1 - l2 * s12
    b = side * d
    c = -l1 * c1 - l2 * c12
    p_out[0] = hip_x + a
    p_out[1] = hip_y + c0 * b - s0 * c
    p_out[2] = s0 * b + c0 * c
    # d/dq0
    j_out[0, 0] = 0.0
    j_out[1, 0] = -s0 * b - c0 * c
    j_out[2, 0] = c0 * b - s0 * c
    # d/dq1: da/dq1 = c, dc/dq1 = -a
    j_out[0, 1] = c
    j_out[1, 1] = s0 * a
    j_out[2, 1] = -c0 * a
    # d/dq2
    ds = l2 * s12
    j_out[0, 2] = -l2 * c12
    j_out[1, 2] = -s0 * ds
    j_out[2, 2] = c0 * ds


@njit(cache=True)
def all_legs_fk_jacobian(q, hips, sides, d, l1, l2, p_out, j_out):
    """All four legs: ``q`` (12,), ``hips`` (4, 3) → ``p_out`` (4, 3), ``j_out`` (4, 3, 3)."""
    for i in range(4):
        leg_fk_jacobian(
            q[3 * i],
            q[3 * i + 1],
            q[3 * i + 2],
            hips[i, 0],
            hips[i, 1],
            sides[i],
            d,
            l1,
            l2,
            p_out[i],
            j_out[i],
        )


class LegKinematics:
    """Closed-form kinematics of the four legs for one parameter set.

    ``forward(q)`` returns foot positions in the body frame (4, 3) and Jacobians (4, 3, 3),
    reusing internal buffers (copy them if you keep them across calls).
    """

    def __init__(self, params: Cheetah3Params | None = None):
        p = params or Cheetah3Params()
        self.params = p
        self.hips = np.ascontiguousarray(p.hip_positions)
        self.sides = np.ascontiguousarray(SIDE_SIGN, dtype=float)
        self.d = float(p.abad_offset)
        self.l1 = float(p.thigh_length)
        self.l2 = float(p.shank_length)
        self._p = np.zeros((4, 3))
        self._j = np.zeros((4, 3, 3))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        all_legs_fk_jacobian(
            np.ascontiguousarray(q, dtype=float),
            self.hips,
            self.sides,
            self.d,
            self.l1,
            self.l2,
            self._p,
            self._j,
        )
        return self._p, self._j

    def foot_positions(self, q: np.ndarray) -> np.ndarray:
        return self.forward(q)[0].copy()

    def inverse(self, leg: int, p_foot_body: np.ndarray, knees: str = "forward") -> np.ndarray:
        """Joint angles (3,) that put foot ``leg`` at ``p_foot_body`` (body frame).

        Closed-form inverse of the map above; points out of reach are clamped to the
        workspace boundary.
        """
        rel = np.asarray(p_foot_body, dtype=float) - self.hips[leg]
        y, z = rel[1], rel[2]
        b = self.sides[leg] * self.d
        r_yz = math.hypot(y, z)
        c_len = -math.sqrt(max(r_yz**2 - b**2, 1e-12))  # leg-plane z (negative: below)
        q0 = math.atan2(z, y) - math.atan2(c_len, b)
        q0 = (q0 + math.pi) % (2 * math.pi) - math.pi
        a = rel[0]
        l1, l2 = self.l1, self.l2
        r2 = a * a + c_len * c_len
        cos_k = (r2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        cos_k = min(1.0, max(-1.0, cos_k))
        q2 = math.acos(cos_k) * (1.0 if knees == "forward" else -1.0)
        # a = -l1 s1 - l2 s12, c = -l1 c1 - l2 c12  →  angle of the foot vector
        q1 = math.atan2(-a, -c_len) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
        return np.array([q0, q1, q2])


@njit(cache=True)
def all_legs_jdot_qdot(q, qd, hips, sides, d, l1, l2, out):
    """J̇ q̇ per leg (4, 3), body frame: the foot acceleration at zero joint acceleration,
    by a central difference of J along q̇ (error O(h²) with h·|q̇| = 1e-5 rad)."""
    p = np.empty(3)
    jp = np.empty((3, 3))
    jm = np.empty((3, 3))
    for i in range(4):
        b = 3 * i
        w0, w1, w2 = qd[b], qd[b + 1], qd[b + 2]
        n = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if n < 1e-12:
            out[i, 0] = 0.0
            out[i, 1] = 0.0
            out[i, 2] = 0.0
            continue
        h = 1e-5 / n
        leg_fk_jacobian(
            q[b] + h * w0,
            q[b + 1] + h * w1,
            q[b + 2] + h * w2,
            hips[i, 0],
            hips[i, 1],
            sides[i],
            d,
            l1,
            l2,
            p,
            jp,
        )
        leg_fk_jacobian(
            q[b] - h * w0,
            q[b + 1] - h * w1,
            q[b + 2] - h * w2,
            hips[i, 0],
            hips[i, 1],
            sides[i],
            d,
            l1,
            l2,
            p,
            jm,
        )
        for a in range(3):
            out[i, a] = (
                (jp[a, 0] - jm[a, 0]) * w0 + (jp[a, 1] - jm[a, 1]) * w1 + (jp[a, 2] - jm[a, 2]) * w2
            ) / (2.0 * h)


@njit(cache=True)
def contact_point_measurements(q, qd, p_rel, jac, r_world_z_in_body, radius, p_c, v_rel, v_c):
    """Leg-kinematic measurements of the state estimator (paper Sec. III-H), per leg:
    ṗ_rel = J q̇, and the material contact point of the foot sphere, p_c = p + d,
    ṗ_c = ṗ + ω_shank × d, d = −r · (Rᵀ e_z): at rest in rolling contact, unlike the
    sphere centre."""
    dx = -radius * r_world_z_in_body[0]
    dy = -radius * r_world_z_in_body[1]
    dz = -radius * r_world_z_in_body[2]
    for i in range(4):
        b = 3 * i
        for a in range(3):
            v_rel[i, a] = jac[i, a, 0] * qd[b] + jac[i, a, 1] * qd[b + 1] + jac[i, a, 2] * qd[b + 2]
        wk = qd[b + 1] + qd[b + 2]
        wx = qd[b]
        wy = wk * math.cos(q[b])
        wz = wk * math.sin(q[b])
        p_c[i, 0] = p_rel[i, 0] + dx
        p_c[i, 1] = p_rel[i, 1] + dy
        p_c[i, 2] = p_rel[i, 2] + dz
        v_c[i, 0] = v_rel[i, 0] + wy * dz - wz * dy
        v_c[i, 1] = v_rel[i, 1] + wz * dx - wx * dz
        v_c[i, 2] = v_rel[i, 2] + wx * dy - wy * dx
