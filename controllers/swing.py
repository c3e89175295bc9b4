"""Swing-leg control (paper Sec. III-E, eq. 6–9).

* Footholds, eq. (6): p_step,i = p_h,i + (T_c / 2) ṗ_c,d + √(z0 / ‖g‖) (ṗ_c − ṗ_c,d),
  projected onto the assumed ground plane (the robot is blind). A yaw-rate term rotates
  the hip location by the yaw expected over half the stance, as turning requires.
* Swing trajectory: cubic blend 3φ² − 2φ³ in x–y from lift-off to the foothold; z rises
  to ``apex`` over the first half of the swing and descends over the second, with matched
  velocity and acceleration (analytic derivatives, so eq. 7 gets a true reference
  acceleration).
* Feedforward, eq. (7): τ_ff = Jᵀ Λ (a_ref − J̇ q̇) + C q̇ + G, from Pinocchio's leg
  dynamics (the trunk held fixed, gravity rotated into the body frame).
* Gains, eq. (9): K_p,j = ω_des² Λ_jj(q), K_d,j = 2 ζ ω_des Λ_jj(q), so every direction of
  every leg keeps the same natural frequency whatever its apparent mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from cheetah3_gym.controllers.gait import gait_views, swing_inputs
from cheetah3_gym.plant.kinematics import all_legs_fk_jacobian, all_legs_jdot_qdot
from cheetah3_gym.plant.params import GRAVITY, LEG_NAMES, Cheetah3Params


@dataclass(frozen=True)
class SwingConfig:
    apex: float = 0.10
    """Swing apex above the lift-off/touch-down line, m. The MIT code uses 0.06 m for Mini
    Cheetah; Cheetah 3 climbs 17.8 cm stairs blind, so 0.10 m by default."""
    omega_des: float = 2 * math.pi * 6.0
    """Desired natural frequency of the swing PD, eq. (9), rad/s. 6 Hz gives, for a
    ~0.5 kg apparent mass, about the MIT code's K_p ≈ 700 N/m."""
    zeta: float = 0.7
    """Damping ratio of the swing PD (K_d = 2 ζ ω Λ_jj)."""
    kp_max: float = 3000.0
    """Cap on the eq. (9) stiffness, N/m: near singular postures Λ_jj grows without bound."""
    capture_gain: float = 1.0
    """Scale on the capture-point term of eq. (6) (1 = the paper)."""
    max_step: float = 0.30
    """Foothold offset from the hip is clipped to this radius in x–y, m (kinematic reach)."""
    rough_apex: float = 0.20
    """Apex over stairs and obstacles (after a step is detected), m: above a 17.8 cm rise
    plus margin (paper Sec. IV-C). Not higher: with forward-pointing knees a foot drawn
    up towards the hip swings the knee forward (0.33 m ahead of the hip at a 0.15 m
    hip-foot distance) into the next riser; on ``Cheetah3/Stairs-v0`` 0.26 m climbed
    in 1–2 of 8 seeds at 0.25 m/s, 0.20 m in 7–8 of 8 (0.17 m: 1 of 8, the toe catches
    the tread edge)."""
    rough_lift_delay: float = 0.10
    """Over obstacles the foot rises for this fraction of the swing before it moves.
    Short: a long vertical lift folds the leg (knee forward, see ``rough_apex``) while
    the foot is still in front of the riser; 0.10 climbed in 15 of 16 seeds, 0.05 and
    0.15 in 6 of 8, 0.25 in 5 of 8 (Stairs-v0 at 0.25 m/s)."""
    rough_up: float = 0.4
    """Over obstacles the apex is reached at this fraction of the swing."""
    search_speed: float = 0.4
    """Late touchdown (missed contact): the foot keeps descending at this speed, m/s."""
    search_depth: float = 0.15
    """... down to this depth below the planned foothold, m."""

    def __post_init__(self) -> None:
        for name in ("apex", "omega_des", "zeta", "kp_max", "max_step", "search_speed", "search_depth"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SwingConfig.{name} = {v!r}: expected a positive finite number")


def raibert_foothold(
    hip_world: np.ndarray,
    v_world: np.ndarray,
    v_des_world: np.ndarray,
    stance_time: float,
    z0: float,
    yaw_rate_des: float = 0.0,
    hip_from_com_world: np.ndarray | None = None,
    capture_gain: float = 1.0,
    max_step: float = 0.3,
) -> np.ndarray:
    """Eq. (6) in x–y for one foot: the hip location plus the Raibert and capture-point
    terms. Returns an (x, y) foothold in the world frame.

    ``hip_world`` is the hip's predicted x–y at touchdown. With a turning command the hip
    rotates about the CoM by yaw_rate · T_c / 2 over half of the stance (added to the
    Raibert term, as the MIT code does).
    """
    step = 0.5 * stance_time * v_des_world[:2] + capture_gain * math.sqrt(z0 / GRAVITY) * (
        v_world[:2] - v_des_world[:2]
    )
    if hip_from_com_world is not None and yaw_rate_des != 0.0:
        ang = 0.5 * stance_time * yaw_rate_des
        c, s = math.cos(ang), math.sin(ang)
        r = hip_from_com_world[:2]
        step = step + np.array([c * r[0] - s * r[1], s * r[0] + c * r[1]]) - r
    norm = math.hypot(step[0], step[1])
    if norm > max_step:
        step = step * (max_step / norm)
    return hip_world[:2] + step


class SwingTrajectory:
    """Foot swing from ``start`` to ``end`` (world frame) over ``duration`` seconds."""

    __slots__ = ("start", "end", "duration", "apex")

    def __init__(self) -> None:
        self.start = np.zeros(3)
        self.end = np.zeros(3)
        self.duration = 0.2
        self.apex = 0.1

    def set(self, start: np.ndarray, end: np.ndarray, duration: float, apex: float) -> None:
        self.start[:] = start
        self.end[:] = end
        self.duration = max(float(duration), 1e-3)
        self.apex = apex

    def evaluate(
        self,
        phase: float,
        p_out: np.ndarray,
        v_out: np.ndarray,
        a_out: np.ndarray,
        lift_delay: float = 0.0,
        up: float = 0.5,
    ) -> None:
        """Position, velocity, acceleration at swing phase ∈ [0, 1] (world frame): cubic
        blend 3φ² − 2φ³ in x–y; z up to ``apex`` above the higher end point, then down
        (``lift_delay``/``up``: the obstacle swing, see ``_swing_reference``)."""
        _swing_reference(
            self.start, self.end, self.duration, self.apex, float(phase), p_out, v_out, a_out, lift_delay, up
        )


@njit(cache=True)
def _inv3(a, out):
    """Inverse of a 3×3 matrix by cofactors; returns False when (near) singular."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    scale = np.abs(a).max() ** 3
    if abs(det) <= 1e-12 * max(scale, 1e-300):
        return False
    inv = 1.0 / det
    out[0, 0] = c00 * inv
    out[1, 0] = c01 * inv
    out[2, 0] = c02 * inv
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * inv
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * inv
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * inv
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * inv
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * inv
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * inv
    return True


@njit(cache=True)
def operational_space_inertia(mass, jac, lam_out):
    """Λ_i = (J_i M_i⁻¹ J_iᵀ)⁻¹ per leg from the 12×12 (block-diagonal, upper-filled)
    joint-space inertia and the (4, 3, 3) foot Jacobians. Near a singularity Λ is
    regularised (a 1e-6 floor on J M⁻¹ Jᵀ) instead of blowing up."""
    m_leg = np.empty((3, 3))
    m_inv = np.empty((3, 3))
    op = np.empty((3, 3))
    for leg in range(4):
        b = 3 * leg
        for r in range(3):
            for c in range(3):
                if r <= c:
                    m_leg[r, c] = mass[b + r, b + c]
                else:
                    m_leg[r, c] = mass[b + c, b + r]
        _inv3(m_leg, m_inv)
        j = jac[leg]
        for r in range(3):
            for c in range(3):
                acc = 0.0
                for k in range(3):
                    for q in range(3):
                        acc += j[r, k] * m_inv[k, q] * j[c, q]
                op[r, c] = acc
            op[r, r] += 1e-6
        if not _inv3(op, lam_out[leg]):
            for r in range(3):
                for c in range(3):
                    lam_out[leg, r, c] = 0.0
                lam_out[leg, r, r] = 1.0 / op[r, r]


@njit(cache=True)
def _rot_axis(axis, q, R):
    """Rotation by q about body axis 0 (x) or 1 (y)."""
    c, s = math.cos(q), math.sin(q)
    for r in range(3):
        for k in range(3):
            R[r, k] = 0.0
    if axis == 0:
        R[0, 0] = 1.0
        R[1, 1] = c
        R[1, 2] = -s
        R[2, 1] = s
        R[2, 2] = c
    else:
        R[1, 1] = 1.0
        R[0, 0] = c
        R[0, 2] = s
        R[2, 0] = -s
        R[2, 2] = c


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


class LegLinks(NamedTuple):
    """One leg's links as :func:`_leg_rnea` reads them (views of a
    :class:`LegDynamicsState`'s model)."""

    offsets: np.ndarray
    """(3, 3) joint i's position in its parent link's frame."""
    axes: np.ndarray
    """(3,) int64 joint axes (0: x, 1: y)."""
    masses: np.ndarray
    """(3,) link masses, kg."""
    coms: np.ndarray
    """(3, 3) link i's centre of mass in its own frame."""
    inertias: np.ndarray
    """(3, 3) link i's diagonal inertia about its centre of mass."""


class RneaWork(NamedTuple):
    """:func:`_leg_rnea`'s work space (views of a :class:`LegDynamicsState`'s scratch)."""

    R: np.ndarray
    """(3, 3, 3) joint rotations, child to parent."""
    w: np.ndarray
    """(3, 3) link angular velocities, own frame."""
    dw: np.ndarray
    """(3, 3) link angular accelerations, own frame."""
    acc: np.ndarray
    """(3, 3) link-frame origin accelerations, own frame."""
    f: np.ndarray
    """(3, 3) forces on the links, own frame."""
    n: np.ndarray
    """(3, 3) moments on the links, own frame."""
    tmp: np.ndarray
    """(8, 3) scratch."""


@njit(cache=True)
def _leg_rnea(q, qd, qdd, base_acc, links, work, tau, rotate=True):
    """Recursive Newton–Euler for one 3-joint leg on a fixed trunk (eq. 7's C q̇ + G and
    M q̈), over the :class:`LegLinks` ``links``: joint i turns about ``axes[i]`` (0: x,
    1: y) at ``offsets[i]`` in its parent's frame; link i has mass ``masses[i]``, centre
    of mass ``coms[i]`` and diagonal inertia ``inertias[i]`` about it, in its own frame.
    ``base_acc`` is the trunk frame's linear acceleration (minus gravity, body frame);
    ``work`` an :class:`RneaWork`. Writes ``tau`` (3,). ``rotate`` False: ``work.R``
    already holds the joint rotations of ``q`` (the last call's, for the same ``q``: the
    mass matrix's columns reuse those of C q̇ + G, the same numbers)."""
    offsets, axes, masses = links.offsets, links.axes, links.masses
    coms, inertias = links.coms, links.inertias
    R, w, dw, acc, f, n, tmp = work.R, work.w, work.dw, work.acc, work.f, work.n, work.tmp
    t1 = tmp[0]
    t2 = tmp[1]
    w_p = tmp[2]
    dw_p = tmp[3]
    a_p = tmp[4]
    ap = tmp[5]
    fc = tmp[6]
    nc = tmp[7]
    for k in range(3):
        w_p[k] = 0.0
        dw_p[k] = 0.0
        a_p[k] = base_acc[k]
    for i in range(3):
        if rotate:
            _rot_axis(axes[i], q[i], R[i])
        t = offsets[i]
        # parent-frame acceleration of the joint origin
        _cross(w_p, t, t1)
        _cross(w_p, t1, t2)
        _cross(dw_p, t, t1)
        for k in range(3):
            ap[k] = a_p[k] + t1[k] + t2[k]
        Ri = R[i]
        for k in range(3):  # child frame: x_i = Rᵢᵀ x_parent
            w[i, k] = Ri[0, k] * w_p[0] + Ri[1, k] * w_p[1] + Ri[2, k] * w_p[2]
            dw[i, k] = Ri[0, k] * dw_p[0] + Ri[1, k] * dw_p[1] + Ri[2, k] * dw_p[2]
            acc[i, k] = Ri[0, k] * ap[0] + Ri[1, k] * ap[1] + Ri[2, k] * ap[2]
        ax = axes[i]
        # ω_parent × (axis q̇), the axis a body axis of the child frame
        for k in range(3):
            t2[k] = 0.0
        t2[ax] = qd[i]
        _cross(w[i], t2, t1)
        w[i, ax] += qd[i]
        for k in range(3):
            dw[i, k] += t1[k]
        dw[i, ax] += qdd[i]
        for k in range(3):
            w_p[k] = w[i, k]
            dw_p[k] = dw[i, k]
            a_p[k] = acc[i, k]
    for i in range(3):
        c = coms[i]
        m = masses[i]
        _cross(w[i], c, t1)
        _cross(w[i], t1, t2)
        _cross(dw[i], c, t1)
        for k in range(3):
            f[i, k] = m * (acc[i, k] + t1[k] + t2[k])
        inertia = inertias[i]
        for k in range(3):
            t1[k] = inertia[k] * w[i, k]
        _cross(w[i], t1, t2)
        _cross(c, f[i], t1)
        for k in range(3):
            n[i, k] = inertia[k] * dw[i, k] + t2[k] + t1[k]
    for i in range(2, -1, -1):
        if i < 2:
            Rc = R[i + 1]
            for k in range(3):
                fc[k] = Rc[k, 0] * f[i + 1, 0] + Rc[k, 1] * f[i + 1, 1] + Rc[k, 2] * f[i + 1, 2]
                nc[k] = Rc[k, 0] * n[i + 1, 0] + Rc[k, 1] * n[i + 1, 1] + Rc[k, 2] * n[i + 1, 2]
            _cross(offsets[i + 1], fc, t1)
            for k in range(3):
                f[i, k] += fc[k]
                n[i, k] += nc[k] + t1[k]
        tau[i] = n[i, axes[i]]


@njit(cache=True)
def leg_dynamics_kernel(
    q, qd, gravity_body, offsets, axes, masses, coms, inertias, armature, mass_out, nle_out, scratch
):
    """Joint-space inertia (12×12, block-diagonal) and C q̇ + G (12,) of the four legs on
    a fixed trunk, in closed form (Pinocchio's CRBA and RNEA are the tested reference).
    ``scratch``: (36, 3) work space."""
    work = RneaWork(
        scratch[0:9].reshape(3, 3, 3),
        scratch[9:12],
        scratch[12:15],
        scratch[15:18],
        scratch[18:21],
        scratch[21:24],
        scratch[24:32],
    )
    v = scratch[32:36]
    zero = v[0]
    base = v[1]
    unit = v[2]
    tau = v[3]
    for k in range(3):
        zero[k] = 0.0
        base[k] = -gravity_body[k]
    for leg in range(4):
        b = 3 * leg
        ql = q[b : b + 3]
        links = LegLinks(offsets[leg], axes, masses, coms[leg], inertias)
        _leg_rnea(ql, qd[b : b + 3], zero, base, links, work, tau)
        for i in range(3):
            nle_out[b + i] = tau[i]
        for j in range(3):
            for k in range(3):
                unit[k] = 0.0
            unit[j] = 1.0
            _leg_rnea(ql, zero, unit, zero, links, work, tau, False)  # R of ql, just computed
            for i in range(3):
                mass_out[b + i, b + j] = tau[i]
            mass_out[b + j, b + j] += armature[j]


class PinocchioLegDynamics:
    """The leg dynamics of eq. (7) and (9) from Pinocchio (CRBA and RNEA), the trunk held
    fixed: the reference that :class:`LegDynamics`' closed form is tested against."""

    def __init__(self, params: Cheetah3Params | None = None):
        import pinocchio as pin

        from cheetah3_gym.plant.pin_model import pinocchio_model

        self._pin = pin
        self.model = pinocchio_model(params, fixed_base=True)
        self.data = self.model.createData()
        self.frame_ids = [self.model.getFrameId(f"{leg}_foot") for leg in LEG_NAMES]
        self._gravity = self.model.gravity

    def mass_and_nle(self, q: np.ndarray, qd: np.ndarray, gravity_body: np.ndarray):
        """(M (12, 12) upper triangle filled, C q̇ + G (12,))."""
        pin = self._pin
        m, d = self.model, self.data
        self._gravity.linear = gravity_body
        m.gravity = self._gravity
        mass = pin.crba(m, d, q).copy()
        return mass, pin.nonLinearEffects(m, d, q, qd).copy()


class LegDynamics:
    """Leg dynamics for eq. (7) and (9), the trunk held fixed, in closed form.

    ``update(q, qd, gravity_body)`` computes, for every leg, J (3×3, body frame), J̇ q̇,
    the joint-space inertia M (rotor inertia included), the operational-space inertia
    Λ = (J M⁻¹ Jᵀ)⁻¹, and C q̇ + G (``leg_dynamics_kernel``: recursive Newton–Euler over
    the links of ``cheetah3_gym.plant.params.leg_link_frames``; a test holds it equal to
    Pinocchio's CRBA and RNEA, :class:`PinocchioLegDynamics`).
    """

    def __init__(self, params: Cheetah3Params | None = None):
        from cheetah3_gym.plant.kinematics import LegKinematics
        from cheetah3_gym.plant.params import leg_link_frames

        p = params or Cheetah3Params()
        # The outputs and work arrays in one flat array (LEG_WORK_LAYOUT), views into it.
        self._work = work = np.zeros(_LEG_WORK_SIZE)
        self.mass, self.nle, self._scratch, self._p, self.jacobian, self.jdot_qdot, self.lambda_ = (
            work[a:b].reshape(shape) for a, b, shape in _LEG_WORK_SPANS
        )
        self._kin = LegKinematics(p)
        # The constant model in one flat array (LEG_MODEL_LAYOUT), its parts views into it.
        self._model = model = np.zeros(_LEG_MODEL_SIZE)
        self._offsets, self._masses, self._coms, self._inertias, self._armature, hips, sides = (
            model[a:b].reshape(shape) for a, b, shape in _LEG_MODEL_ARRAYS
        )
        for leg in range(4):
            fr = leg_link_frames(p, leg)
            self._offsets[leg] = [fr["abad_pos"], fr["thigh_pos"], fr["shank_pos"]]
            self._coms[leg] = [fr["abad_com"], fr["thigh_com"], fr["shank_com"]]
        self._axes = np.array([0, 1, 1], dtype=np.int64)  # ab/ad about x, hip and knee about y
        self._masses[:] = [p.abad_link_mass, p.thigh_mass, p.shank_mass]
        self._inertias[:] = np.array([p.abad_link_inertia, p.thigh_inertia, p.shank_inertia], dtype=float)
        self._armature[:] = np.asarray(p.joint_armature, dtype=float)
        k = self._kin
        hips[:] = k.hips
        sides[:] = k.sides
        model[_LEG_MODEL_SIZE - 3 :] = (k.d, k.l1, k.l2)
        self.kernel_state = (model, self._axes, work)
        """The plain tuple :func:`_leg_dynamics_update` and :func:`tick_commands_kernel`
        take: the flat model (:data:`LEG_MODEL_LAYOUT`), the joint axes and the flat
        outputs and work arrays (:data:`LEG_WORK_LAYOUT`) of a :class:`LegDynamicsState`
        (:func:`_dynamics_views` restores it; three arrays cross into the compiled call)."""

    def update(self, q: np.ndarray, qd: np.ndarray, gravity_body: np.ndarray) -> None:
        """M, C q̇ + G (eq. 7, closed-form RNEA), the foot Jacobians, J̇ q̇ and Λ of every
        leg for joint state (q, q̇) and body-frame gravity, in one compiled call."""
        _leg_dynamics_update(q, qd, gravity_body, self.kernel_state)

    def feedforward(self, leg: int, qd_leg: np.ndarray, acc_ref_body: np.ndarray) -> np.ndarray:
        """Eq. (7): τ_ff = Jᵀ Λ (a_ref − J̇ q̇) + C q̇ + G for one leg (after ``update``)."""
        del qd_leg  # J̇ q̇ was computed in ``update`` with the same q̇
        jac = self.jacobian[leg]
        return (
            jac.T @ (self.lambda_[leg] @ (acc_ref_body - self.jdot_qdot[leg]))
            + self.nle[3 * leg : 3 * leg + 3]
        )

    def gains(self, leg: int, config: SwingConfig) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (9): diagonal K_p = ω² Λ_jj and K_d = 2 ζ ω Λ_jj (capped)."""
        lam = np.clip(np.diag(self.lambda_[leg]), 0.05, None)
        kp = np.minimum(config.omega_des**2 * lam, config.kp_max)
        kd = 2.0 * config.zeta * np.sqrt(kp * lam)
        return kp, kd


LEG_MODEL_LAYOUT = (
    ("offsets", (4, 3, 3)),
    ("masses", (3,)),
    ("coms", (4, 3, 3)),
    ("inertias", (3, 3)),
    ("armature", (3,)),
    ("hips", (4, 3)),
    ("sides", (4,)),
    ("d", ()),
    ("l1", ()),
    ("l2", ()),
)
"""The constant part of a :class:`LegDynamicsState` as :class:`LegDynamics` keeps it:
one flat float64 array of these fields (row-major, in this order; the last three are
scalars), so that it crosses into the compiled tick as one array."""


LEG_WORK_LAYOUT = (
    ("mass", (12, 12)),
    ("nle", (12,)),
    ("scratch", (36, 3)),
    ("p", (4, 3)),
    ("jacobian", (4, 3, 3)),
    ("jdot_qdot", (4, 3)),
    ("lambda_", (4, 3, 3)),
)
"""The outputs and work arrays of a :class:`LegDynamicsState` as :class:`LegDynamics`
keeps them: one flat float64 array of these fields (row-major, in this order)."""


def _layout(layout):
    spans, at = [], 0
    for _, shape in layout:
        n = int(np.prod(shape))
        spans.append((at, at + n, shape))
        at += n
    return spans, at


_LEG_MODEL_SPANS, _LEG_MODEL_SIZE = _layout(LEG_MODEL_LAYOUT)
_LEG_MODEL_ARRAYS = _LEG_MODEL_SPANS[:7]
_LEG_WORK_SPANS, _LEG_WORK_SIZE = _layout(LEG_WORK_LAYOUT)


@njit(cache=True)
def _dynamics_views(dynamics):
    """The :class:`LegDynamicsState` of a :class:`LegDynamics`' ``kernel_state``: the flat
    model's parts as views (:data:`LEG_MODEL_LAYOUT`), then the axes, and the outputs and
    work as views of the flat work array (:data:`LEG_WORK_LAYOUT`)."""
    model, axes, work = dynamics
    return LegDynamicsState(
        model[0:36].reshape(4, 3, 3),
        axes,
        model[36:39],
        model[39:75].reshape(4, 3, 3),
        model[75:84].reshape(3, 3),
        model[84:87],
        model[87:99].reshape(4, 3),
        model[99:103],
        model[103],
        model[104],
        model[105],
        work[0:144].reshape(12, 12),
        work[144:156],
        work[156:264].reshape(36, 3),
        work[264:276].reshape(4, 3),
        work[276:312].reshape(4, 3, 3),
        work[312:324].reshape(4, 3),
        work[324:360].reshape(4, 3, 3),
    )


@njit(cache=True)
def _leg_dynamics_update(q, qd, g_body, dynamics):
    """:meth:`LegDynamics.update` as one kernel: the RNEA of eq. (7) (mass matrices and
    bias torques), then the foot Jacobian and J̇ q̇ in closed form (``cheetah3_gym.
    kinematics``; a test holds them equal to Pinocchio's) and Λ = (J M⁻¹ Jᵀ)⁻¹, for
    joint state (q, q̇) and body-frame gravity ``g_body``. ``dynamics``: a
    :class:`LegDynamics`' ``kernel_state``, whose outputs are written."""
    m = _dynamics_views(dynamics)
    leg_dynamics_kernel(
        q, qd, g_body, m.offsets, m.axes, m.masses, m.coms, m.inertias, m.armature, m.mass, m.nle, m.scratch
    )
    all_legs_fk_jacobian(q, m.hips, m.sides, m.d, m.l1, m.l2, m.p, m.jacobian)
    all_legs_jdot_qdot(q, qd, m.hips, m.sides, m.d, m.l1, m.l2, m.jdot_qdot)
    operational_space_inertia(m.mass, m.jacobian, m.lambda_)


@njit(cache=True)
def _swing_reference(start, end, T, apex, phase, p_out, v_out, a_out, lift_delay=0.0, up=0.5):
    """``SwingTrajectory.evaluate`` as a kernel (same formulas).

    ``lift_delay`` holds the horizontal motion back for that fraction of the swing and
    ``up`` is the fraction spent rising to the apex: (0, 0.5) is the flat-ground swing;
    over obstacles (stairs) the foot lifts first, then moves (0.25, 0.4)."""
    t = min(max(phase, 0.0), 1.0)
    T = max(T, 1e-3)
    span = 1.0 - lift_delay
    th = min(max((t - lift_delay) / span, 0.0), 1.0)
    Th = T * span
    s = th * th * (3.0 - 2.0 * th)
    ds = 6.0 * th * (1.0 - th) / Th
    dds = (6.0 - 12.0 * th) / (Th * Th) if 0.0 < th < 1.0 else 0.0
    for k in range(2):
        delta = end[k] - start[k]
        p_out[k] = start[k] + s * delta
        v_out[k] = ds * delta
        a_out[k] = dds * delta
    top = max(start[2], end[2]) + apex
    if t < up:
        u = t / up
        Tz = T * up
        lo = start[2]
        hi = top
    else:
        u = (t - up) / (1.0 - up)
        Tz = T * (1.0 - up)
        lo = top
        hi = end[2]
    p_out[2] = lo + u * u * (3.0 - 2.0 * u) * (hi - lo)
    v_out[2] = 6.0 * u * (1.0 - u) / Tz * (hi - lo)
    a_out[2] = (6.0 - 12.0 * u) / (Tz * Tz) * (hi - lo)


LEG_COMMAND_PARAMS = np.dtype(
    [
        ("z0", np.float64),
        ("foot_radius", np.float64),
        ("capture_gain", np.float64),
        ("max_step", np.float64),
        ("search_speed", np.float64),
        ("search_depth", np.float64),
        ("omega_des", np.float64),
        ("zeta", np.float64),
        ("kp_max", np.float64),
        ("stance_kd", np.float64),
    ],
    align=True,
)
"""The leg stage's constants as the compiled step reads them (a record with named fields,
built once per controller by :func:`leg_command_params`): nominal height z0 (m), foot
radius (m), the :class:`SwingConfig` gains and limits of the same names, and the stance
legs' Cartesian damping (N·s/m)."""


def leg_command_params(config: SwingConfig, z0: float, foot_radius: float, stance_kd: float) -> np.ndarray:
    """The (1,) :data:`LEG_COMMAND_PARAMS` record of the controller's constants."""
    c = config
    prm = np.zeros(1, dtype=LEG_COMMAND_PARAMS)
    r = prm[0]
    r["z0"] = z0
    r["foot_radius"] = foot_radius
    for name in ("capture_gain", "max_step", "search_speed", "search_depth", "omega_des", "zeta", "kp_max"):
        r[name] = getattr(c, name)
    r["stance_kd"] = stance_kd
    return prm


class LegDynamicsState(NamedTuple):
    """:class:`LegDynamics`' model (constant) and outputs (updated in place each tick), as
    the kernels read them (:func:`_dynamics_views` of its ``kernel_state``)."""

    offsets: np.ndarray
    """(4, 3, 3) joint positions in their parent link, per leg."""
    axes: np.ndarray
    """(3,) int64 joint axes (0: x, 1: y)."""
    masses: np.ndarray
    """(3,) link masses, kg."""
    coms: np.ndarray
    """(4, 3, 3) link centres of mass."""
    inertias: np.ndarray
    """(3, 3, 3) link inertias."""
    armature: np.ndarray
    """(12,) rotor inertias reflected at the joints."""
    hips: np.ndarray
    """(4, 3) hip positions, body frame (leg kinematics)."""
    sides: np.ndarray
    """(4,) +1 left, −1 right."""
    d: float
    """ab/ad offset, m."""
    l1: float
    """thigh length, m."""
    l2: float
    """shank length, m."""
    mass: np.ndarray
    """(12, 12) joint-space inertia M (eq. 7)."""
    nle: np.ndarray
    """(12,) C q̇ + G."""
    scratch: np.ndarray
    """(36, 3) work."""
    p: np.ndarray
    """(4, 3) work: foot positions, body frame."""
    jacobian: np.ndarray
    """(4, 3, 3) foot Jacobians J, body frame."""
    jdot_qdot: np.ndarray
    """(4, 3) J̇ q̇."""
    lambda_: np.ndarray
    """(4, 3, 3) operational-space inertia Λ = (J M⁻¹ Jᵀ)⁻¹."""


class SwingState(NamedTuple):
    """The leg stage's per-episode arrays (the controller's), updated in place by
    :func:`tick_commands_kernel`."""

    g_body: np.ndarray
    """(3,) gravity in the body frame, m/s²."""
    late: np.ndarray
    """(4,) bool: scheduled in stance, not in control stance (searching for the ground)."""
    late_time: np.ndarray
    """(4,) s since the scheduled touchdown of a late leg."""
    apex: np.ndarray
    """(4,) swing apex heights, m (residual included)."""
    prev_swing: np.ndarray
    """(4,) bool: in swing at the last tick."""
    traj_start: np.ndarray
    """(4, 3) where each swing started (the foot at lift-off), world frame."""
    footholds: np.ndarray
    """(4, 3) planned footholds, world frame (eq. 6)."""
    nominal_feet: np.ndarray
    """(4, 3) the feet under the hips, body frame (constant)."""


SWING_LAYOUT = (
    (
        ("g_body", (3,)),
        ("late_time", (4,)),
        ("apex", (4,)),
        ("traj_start", (4, 3)),
        ("footholds", (4, 3)),
        ("nominal_feet", (4, 3)),
    ),
    (("late", (4,)), ("prev_swing", (4,))),
)
"""How the controller keeps its :class:`SwingState`: the float64 fields in one flat
array and the bool ones in another (row-major, in these orders), so that the state
crosses into the compiled tick as two arrays (:func:`swing_views`)."""


def swing_state(nominal_feet: np.ndarray) -> tuple[SwingState, tuple[np.ndarray, np.ndarray]]:
    """A zero :class:`SwingState` with ``nominal_feet`` (4, 3) copied in, and the arrays it
    is views of (:data:`SWING_LAYOUT`): the plain tuple a compiled tick takes."""
    floats, bools = (
        np.zeros(sum(int(np.prod(shape)) for _, shape in fields), dtype=dtype)
        for fields, dtype in zip(SWING_LAYOUT, (np.float64, np.bool_), strict=True)
    )
    raw = (floats, bools)
    state = swing_views(raw)
    state.nominal_feet[:] = nominal_feet
    return state, raw


@njit(cache=True)
def swing_views(raw):
    """The :class:`SwingState` of :func:`swing_state`'s flat arrays (:data:`SWING_LAYOUT`),
    as views."""
    floats, bools = raw
    return SwingState(
        floats[0:3],
        bools[0:4],
        floats[3:7],
        floats[7:11],
        bools[4:8],
        floats[11:23].reshape(4, 3),
        floats[23:35].reshape(4, 3),
        floats[35:47].reshape(4, 3),
    )


@njit(cache=True)
def leg_commands_kernel(
    feet, gait_times, trunk, reference, plane, res_footholds, swing, forces, dyn, shape, prm, cmd
):
    """All four legs' commands for one tick (Fig. 3: forces for stance legs, Cartesian
    swing tracking with feedforward for swing legs), written into the packed ``cmd``
    (11, 4, 3) of a ``LegCommand`` (which must be zero on entry). ``feet``: (control
    stance, lift-off, p_rel body, foot centres world); ``gait_times``: (swing phase, swing
    duration, stance duration) (4,) each; ``trunk``: the estimate's (R, p_b, v_b, ω_b,
    yaw); ``reference``: (v_ref, yaw rate); ``swing``: a :class:`SwingState`; ``dyn``: a
    :class:`LegDynamicsState`; ``shape``: the swing's (lift delay, rise fraction);
    ``prm``: a (1,) :data:`LEG_COMMAND_PARAMS` record.

    Swing legs: foothold by eq. (6) (hip at touchdown rotated by the expected yaw, Raibert
    term T_c/2 · v_d, capture-point term √(z0/g)(v − v_d)), projected onto the ground plane
    a of eq. (16); swing reference from lift-off to the foothold; world → body frame;
    gains of eq. (9); feedforward of eq. (7). Legs late to touch down search downwards.
    Stance legs: f_ff = −Rᵀ F and damping about the planted-foot velocity −v_b − ω × p.
    """
    p = prm[0]
    z0, foot_radius, capture_gain, max_step = p.z0, p.foot_radius, p.capture_gain, p.max_step
    search_speed, search_depth, omega_des, zeta = p.search_speed, p.search_depth, p.omega_des, p.zeta
    kp_max, stance_kd = p.kp_max, p.stance_kd
    swing_phase, swing_T, stance_T = gait_times
    R, p_b, v_b, w_body, yaw = trunk
    stance, liftoff, p_rel, foot_world = feet
    v_ref, yaw_rate_ref = reference
    late, late_time, apex = swing.late, swing.late_time, swing.apex
    traj_start, footholds, nominal_feet = swing.traj_start, swing.footholds, swing.nominal_feet
    lam, jac, jdot_qdot, nle = dyn.lambda_, dyn.jacobian, dyn.jdot_qdot, dyn.nle
    lift_delay, up = shape
    pw = np.empty(3)
    vw = np.empty(3)
    aw = np.empty(3)
    tmp = np.empty(3)
    acc = np.empty(3)
    vbody = np.empty(3)
    for a in range(3):
        vbody[a] = R[0, a] * v_b[0] + R[1, a] * v_b[1] + R[2, a] * v_b[2]
    sq = math.sqrt(z0 / GRAVITY)
    for leg in range(4):
        pr = p_rel[leg]
        if stance[leg]:
            for a in range(3):
                cmd[4, leg, a] = -(
                    R[0, a] * forces[leg, 0] + R[1, a] * forces[leg, 1] + R[2, a] * forces[leg, 2]
                )
                cmd[0, leg, a] = pr[a]
                cmd[3, leg, a] = stance_kd
            # −v_b − ω × p_rel
            cmd[1, leg, 0] = -vbody[0] - (w_body[1] * pr[2] - w_body[2] * pr[1])
            cmd[1, leg, 1] = -vbody[1] - (w_body[2] * pr[0] - w_body[0] * pr[2])
            cmd[1, leg, 2] = -vbody[2] - (w_body[0] * pr[1] - w_body[1] * pr[0])
            continue
        # --- foothold, eq. (6) ---------------------------------------------------------
        remaining = max(0.0, (1.0 - swing_phase[leg]) * swing_T[leg])
        if late[leg]:
            remaining = 0.0
        ang = yaw + yaw_rate_ref * remaining
        c = math.cos(ang)
        s = math.sin(ang)
        nf = nominal_feet[leg]
        hx = c * nf[0] - s * nf[1]
        hy = s * nf[0] + c * nf[1]
        ang2 = 0.5 * stance_T[leg] * yaw_rate_ref
        c2 = math.cos(ang2)
        s2 = math.sin(ang2)
        stepx = 0.5 * stance_T[leg] * v_ref[0] + capture_gain * sq * (v_b[0] - v_ref[0])
        stepy = 0.5 * stance_T[leg] * v_ref[1] + capture_gain * sq * (v_b[1] - v_ref[1])
        stepx += c2 * hx - s2 * hy - hx
        stepy += s2 * hx + c2 * hy - hy
        norm = math.sqrt(stepx * stepx + stepy * stepy)
        if norm > max_step:
            stepx *= max_step / norm
            stepy *= max_step / norm
        fx = p_b[0] + v_ref[0] * remaining + hx + stepx + res_footholds[leg, 0]
        fy = p_b[1] + v_ref[1] * remaining + hy + stepy + res_footholds[leg, 1]
        fz = plane[0] + plane[1] * fx + plane[2] * fy + foot_radius
        footholds[leg, 0] = fx
        footholds[leg, 1] = fy
        footholds[leg, 2] = fz
        if liftoff[leg]:
            for a in range(3):
                traj_start[leg, a] = foot_world[leg, a]
        # --- swing reference (world) ----------------------------------------------------
        if late[leg]:
            depth = min(search_depth, search_speed * late_time[leg])
            pw[0] = fx
            pw[1] = fy
            pw[2] = fz - depth
            vw[0] = 0.0
            vw[1] = 0.0
            vw[2] = -search_speed if depth < search_depth else 0.0
            aw[0] = 0.0
            aw[1] = 0.0
            aw[2] = 0.0
        else:
            _swing_reference(
                traj_start[leg],
                footholds[leg],
                swing_T[leg],
                apex[leg],
                swing_phase[leg],
                pw,
                vw,
                aw,
                lift_delay,
                up,
            )
        # --- world → body ------------------------------------------------------------
        for a in range(3):
            tmp[a] = pw[a] - p_b[a]
        for a in range(3):
            cmd[0, leg, a] = R[0, a] * tmp[0] + R[1, a] * tmp[1] + R[2, a] * tmp[2]
        for a in range(3):
            tmp[a] = vw[a] - v_b[a]
        pb = cmd[0, leg]
        for a in range(3):
            cmd[1, leg, a] = R[0, a] * tmp[0] + R[1, a] * tmp[1] + R[2, a] * tmp[2]
        cmd[1, leg, 0] -= w_body[1] * pb[2] - w_body[2] * pb[1]
        cmd[1, leg, 1] -= w_body[2] * pb[0] - w_body[0] * pb[2]
        cmd[1, leg, 2] -= w_body[0] * pb[1] - w_body[1] * pb[0]
        for a in range(3):
            acc[a] = R[0, a] * aw[0] + R[1, a] * aw[1] + R[2, a] * aw[2] - jdot_qdot[leg, a]
        # --- gains, eq. (9) ----------------------------------------------------------
        L = lam[leg]
        for a in range(3):
            lj = max(L[a, a], 0.05)
            kp = min(omega_des * omega_des * lj, kp_max)
            cmd[2, leg, a] = kp
            cmd[3, leg, a] = 2.0 * zeta * math.sqrt(kp * lj)
        # --- feedforward, eq. (7): Jᵀ Λ (a_ref − J̇ q̇) + C q̇ + G --------------------------
        for a in range(3):
            tmp[a] = L[a, 0] * acc[0] + L[a, 1] * acc[1] + L[a, 2] * acc[2]
        J = jac[leg]
        for k in range(3):
            cmd[9, leg, k] = J[0, k] * tmp[0] + J[1, k] * tmp[1] + J[2, k] * tmp[2] + nle[3 * leg + k]


@njit(cache=True)
def tick_commands_kernel(forces, joints, feet, plane, trunk, reference, residual, states, modes, prm, cmd):
    """The controller tick after the force plan, in one call: planned forces (the MPC
    plan's row times the stance flags when ``masked``, the QP's as they are) plus the
    residual's on stance feet, the leg dynamics of eq. (7) for body-frame gravity
    Rᵀ(0, 0, −g) (:func:`_leg_dynamics_update`), late-contact legs (scheduled in stance,
    not in control stance) and their time since the scheduled touchdown, the swing apex
    plus the residual's, :func:`leg_commands_kernel` (eq. 6–9) into the zeroed ``cmd``,
    the residual joint torques, and the swing flags for the next tick.

    ``forces``: (plan (4, 3), planned out (4, 3)); ``joints``: (q, q̇); ``feet``: (control
    stance, lift-off, p_rel body, foot centres world); ``trunk``: (R, p_b, v_b, ω_b, yaw);
    ``reference``: (v_ref, yaw rate); ``residual``: a ``Residual``'s forces (4, 3), apex
    (4,), torques (12,) and footholds (4, 2) in one flat (36,) array, in this order;
    ``states``: (gait, swing, dynamics): a ``GaitScheduler``'s ``kernel_state``, the
    flat arrays of a :class:`SwingState` (:func:`swing_state`) and a :class:`LegDynamics`'
    ``kernel_state`` (few arrays cross into the compiled call; the names are restored
    here), built once per episode; ``modes``: (plan masked, base apex, lift delay, rise
    fraction); ``prm``: a (1,) :data:`LEG_COMMAND_PARAMS` record."""
    plan_forces, forces_out = forces
    q, qd = joints
    stance, _, _, _ = feet
    R = trunk[0]
    res_forces = residual[0:12].reshape(4, 3)
    res_apex = residual[12:16]
    res_torques = residual[16:28]
    res_footholds = residual[28:36].reshape(4, 2)
    gait, swing, dynamics = states
    gs = gait_views(gait)
    sw = swing_views(swing)
    dyn = _dynamics_views(dynamics)
    masked, apex_base, lift_delay, up = modes
    scheduled, stance_phase, swing_phase, swing_T, stance_T = swing_inputs(gs)
    late, late_time, apex, prev_swing, g_body = sw.late, sw.late_time, sw.apex, sw.prev_swing, sw.g_body
    for i in range(4):
        s = 1.0 if stance[i] else 0.0
        for k in range(3):
            f = plan_forces[i, k] * s if masked else plan_forces[i, k]
            forces_out[i, k] = f + res_forces[i, k] * s
    for k in range(3):
        g_body[k] = -GRAVITY * R[2, k]  # Rᵀ (0, 0, −g)
    _leg_dynamics_update(q, qd, g_body, dynamics)
    for i in range(4):
        late[i] = (not stance[i]) and scheduled[i]
        late_time[i] = stance_phase[i] * stance_T[i]
        apex[i] = apex_base + res_apex[i]
    flat = cmd.reshape(-1)
    for j in range(flat.shape[0]):
        flat[j] = 0.0
    leg_commands_kernel(
        feet,
        (swing_phase, swing_T, stance_T),
        trunk,
        reference,
        plane,
        res_footholds,
        sw,
        forces_out,
        dyn,
        (lift_delay, up),
        prm,
        cmd,
    )
    for i in range(4):
        for k in range(3):
            cmd[10, i, k] = res_torques[3 * i + k]
        prev_swing[i] = not stance[i]
