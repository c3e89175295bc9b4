"""Balance controller: PD on the body and a force-distribution QP, paper Sec. III-B/C, eq. (1)–(4).

The controller model (paper eq. 1) relates the ground reaction forces on the four feet,
``F = (F_1, F_2, F_3, F_4)`` (world frame, N), to the centroidal dynamics:

    A F = b,   A = [ I_3        …  I_3          ]     b = [ m (p̈_c + g) ]
                   [ [r_1]×     …  [r_4]×       ],        [ I_G ω̇_b     ]

with ``r_i = p_i − p_c`` the foot positions relative to the centre of mass in the world
frame and ``g = (0, 0, 9.81)`` m/s² (the paper's "gravity vector", entering with a plus
sign: standing still needs ``ΣF_z = m·9.81``).

Eq. (2), PD control of the body (all quantities in the world frame)::

    p̈_c,d = K_p,p (p_c,d − p_c) + K_d,p (ṗ_c,d − ṗ_c)
    ω̇_b,d = K_p,ω log(R_d Rᵀ) + K_d,ω (ω_d − ω)

``log`` is the SO(3) logarithm (``so3_log``): ``e = log(R_d Rᵀ)`` is the rotation vector,
in the world frame, that takes ``R`` to ``R_d`` (``R_d = exp([e]×) R``). The orientation
gains of REFERENCE.md are roll / pitch / yaw gains, i.e. body-frame gains. They are applied
in the body frame: the world-frame error is rotated into the body frame, scaled per axis and
rotated back, ``K_p,ω e = R diag(kp_base) Rᵀ e`` (and the same for the damping term). Since
``Rᵀ log(R_d Rᵀ) = log(Rᵀ R_d)`` this is PD on the body-frame error. For a level robot and
diagonal gains it coincides with the world-frame law of the MIT code.

Eq. (3): ``b_d = [m (p̈_c,d + g); I_G ω̇_b,d]`` with the world-frame inertia
``I_G = R I_body Rᵀ``.

Eq. (4), the QP over ``F ∈ R¹²``::

    min  (A F − b_d)ᵀ S (A F − b_d) + α ‖F‖² + β ‖F − F*_prev‖²
    s.t. |f_x|, |f_y| ≤ μ f_z,  f_min ≤ f_z ≤ f_max    (scheduled-contact feet)
         f = 0                                         (swing feet)

In the form ``½ Fᵀ P F + qᵀ F`` this is ``P = 2 (Aᵀ S A + (α + β) I)`` and
``q = −2 (Aᵀ S b_d + β F*_prev)``. This module is the formulation (eq. 1–4 and the
projection below); a backend of ``controllers.qp`` (``BalanceConfig.solver``) solves it:
by default ``qp.active_set_balance``, the project's Goldfarb–Idnani dual active-set method
(the MPC's) over the stance feet's forces only, whose constraints are exactly the per-foot
pyramid and bounds above: the exact optimum, no state between solves; or
``qp.osqp_balance``, OSQP with the problem built once (12 bound rows and 16
friction-pyramid rows), ``Px`` and ``q`` updated in place every call, ``l``/``u`` only when
the contact pattern changes, warm-started from the last solution.

Choice of β (the paper requires β > 0 and gives no value; the MIT code leaves the term out):
the tracked wrench channels have weights ``S_k σ²`` (σ a singular value of ``A``) of about
2 or more for this robot (the smallest is roll from the vertical forces, 20 · 4 · 0.17² ≈ 2.4),
so β = 0.1 delays them by at most β / (S_k σ² + α + β) ≈ 4 % of one 1 ms tick: no visible
lag. In the null space of ``A`` (internal forces that squeeze the ground), which only α
otherwise fixes, β / (α + β) = 0.91 per tick low-passes the distribution with a ≈ 10 ms time
constant, which removes tick-to-tick chatter of the internal forces (from state-estimate
noise and the solver's tolerance) without affecting the body motion. At steady state the
term vanishes.

Check of the REFERENCE.md weights on a 45 kg robot: with four feet and α = 0.01, the α-term
shortens the vertical force by α / (S_z σ²) = 0.01 / (10 · 4) = 0.025 % (0.11 N of 441 N),
which the height loop (m·kp_com = 2250 N/m) turns into a 0.05 mm sag; the other channels are
affected even less. So S and α are kept as they are. The PD gains give damping ratios of
0.71 (CoM, ω_n = 7.1 rad/s), 0.58 (roll), 0.35 (pitch) and 0.5 (yaw).

Returned forces are projected onto the constraint set (swing feet exactly zero, normal force
clipped to the bounds, tangential forces to the pyramid): the backends meet the constraints
only to their tolerance (the active set: 5e-7 N; OSQP: ``eps_abs``), and the projection
moves the solution by that tolerance at most.

If the backend finds no optimum (iteration cap, non-finite data or iterate, an exception
inside OSQP), ``solve`` returns ``success=False`` with the status, and the fallback forces
"desired net force split evenly over the stance feet", projected onto the constraints
(OSQP is warm-started from them next time). Bad input (wrong shape, NaN/inf) raises
``ValueError``.

Implementation: the assembly of ``A``, ``Px``, ``q`` and the projection are small numba
kernels. With the active set, assembly, solve and projection are one compiled call
(``_solve_active_set``), and the controller's tick runs the support polygon's CoM target
(eq. 10-15), the targets and eq. 2-4 as one compiled call on one flat array
(``tick_forces``, ``_balance_tick_kernel``, :data:`BALANCE_TICK_LAYOUT`: numba's dispatch
costs per argument, and the stage's inputs cross as about 20 arrays and numbers instead of
45 in three calls). OSQP's backend calls its extension object directly and adapts ρ on a
fixed iteration interval; either way equal inputs give bitwise-equal forces. Per tick of
the QP trot, ``compute_trusted`` takes 18 µs with the active set against 100 µs with
OSQP, whose own calls (the matrix update, which re-runs its scaling and refactors, and the
solve) are most of it (benchmarks/bench_balance_qp.py, loaded 2-core machine).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from cheetah3_gym.controllers.linalg import all_finite
from cheetah3_gym.controllers.qp.active_set_balance import STATUS_TEXT as _AS_STATUS
from cheetah3_gym.controllers.qp.active_set_balance import ActiveSetBalance, solve_stance
from cheetah3_gym.controllers.qp.osqp_balance import OSQPBalance
from cheetah3_gym.controllers.support_polygon import polygon_tick
from cheetah3_gym.plant.params import GRAVITY, Cheetah3Params
from cheetah3_gym.plant.rotations import skew_unchecked

__all__ = [
    "BalanceConfig",
    "BalanceSolution",
    "BalanceController",
    "so3_log",
    "so3_exp",
    "skew",
    "wrench_matrix",
]


# --------------------------------------------------------------------------------------------
# SO(3) helpers
# --------------------------------------------------------------------------------------------


def skew(v) -> np.ndarray:
    """The 3×3 skew-symmetric matrix ``[v]×`` with ``[v]× w = v × w``."""
    return skew_unchecked(_as_finite_array(v, (3,), "v"))


def so3_exp(w) -> np.ndarray:
    """Rotation matrix ``exp([w]×)`` (3, 3) of a rotation vector ``w`` (3,) in rad.

    Rodrigues' formula, with Taylor series of ``sin θ / θ`` and ``(1 − cos θ) / θ²`` below
    θ = 1e-4 rad.
    """
    w = _as_finite_array(w, (3,), "w")
    out = np.empty((3, 3))
    _so3_exp_kernel(w[0], w[1], w[2], out)
    return out


def so3_log(R) -> np.ndarray:
    """Rotation vector ``w`` (3,) with ``exp([w]×) = R``: the vee of the matrix logarithm.

    The angle is ``θ = atan2(‖v‖, (tr R − 1) / 2)`` with ``v = vee(R − Rᵀ) / 2 = sin θ · k``,
    accurate over the whole range [0, π]. Near θ = π, where ``v`` vanishes and its direction
    is lost, the axis is read from the symmetric part ``(R + Rᵀ)/2 − cos θ I = (1 − cos θ) k kᵀ``
    instead, its sign taken from ``v``. At exactly θ = π both ``±π k`` are logarithms; one of
    them is returned. ``R`` should be a rotation matrix; a slightly non-orthonormal one (as
    from an integrator) gives a nearby answer, never NaN.
    """
    R = _as_finite_array(R, (3, 3), "R")
    out = np.empty(3)
    _so3_log_kernel(R, out)
    return out


@njit(cache=True)
def _so3_exp_kernel(x, y, z, out):
    t2 = x * x + y * y + z * z
    if t2 < 1e-8:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        t = math.sqrt(t2)
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
    out[0, 0] = 1.0 - b * (y * y + z * z)
    out[0, 1] = b * x * y - a * z
    out[0, 2] = b * x * z + a * y
    out[1, 0] = b * x * y + a * z
    out[1, 1] = 1.0 - b * (x * x + z * z)
    out[1, 2] = b * y * z - a * x
    out[2, 0] = b * x * z - a * y
    out[2, 1] = b * y * z + a * x
    out[2, 2] = 1.0 - b * (x * x + y * y)


@njit(cache=True)
def _rotation_from_rpy_kernel(roll, pitch, yaw, out):
    """``out`` ← R = Rz(yaw) Ry(pitch) Rx(roll) (3, 3): ``plant.rotations.rotation_from_rpy``
    compiled, the same operations in the same order (the same matrix to the bit)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out[0, 0] = cy * cp
    out[0, 1] = cy * sp * sr - sy * cr
    out[0, 2] = cy * sp * cr + sy * sr
    out[1, 0] = sy * cp
    out[1, 1] = sy * sp * sr + cy * cr
    out[1, 2] = sy * sp * cr - cy * sr
    out[2, 0] = -sp
    out[2, 1] = cp * sr
    out[2, 2] = cp * cr


@njit(cache=True)
def _so3_log_kernel(R, out):
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    vx = 0.5 * (r21 - r12)
    vy = 0.5 * (r02 - r20)
    vz = 0.5 * (r10 - r01)
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = math.atan2(s, c)
    if c > 0.0 or s > 1e-3:
        # Away from π: w = θ k = (θ / sin θ) v, with θ / sin θ → 1 as θ → 0.
        scale = theta / s if s > 1e-300 else 1.0
        out[0] = scale * vx
        out[1] = scale * vy
        out[2] = scale * vz
        return
    # Near π: k kᵀ = (sym(R) − c I) / (1 − c); use the column with the largest diagonal.
    d = 1.0 - c
    kxx = (r00 - c) / d
    kyy = (r11 - c) / d
    kzz = (r22 - c) / d
    if kxx >= kyy and kxx >= kzz:
        kx = math.sqrt(max(kxx, 1e-300))
        ky = 0.5 * (r01 + r10) / d / kx
        kz = 0.5 * (r02 + r20) / d / kx
    elif kyy >= kzz:
        ky = math.sqrt(max(kyy, 1e-300))
        kx = 0.5 * (r01 + r10) / d / ky
        kz = 0.5 * (r12 + r21) / d / ky
    else:
        kz = math.sqrt(max(kzz, 1e-300))
        kx = 0.5 * (r02 + r20) / d / kz
        ky = 0.5 * (r12 + r21) / d / kz
    n = math.sqrt(kx * kx + ky * ky + kz * kz)
    if kx * vx + ky * vy + kz * vz < 0.0:
        n = -n
    scale = theta / n
    out[0] = scale * kx
    out[1] = scale * ky
    out[2] = scale * kz


# --------------------------------------------------------------------------------------------
# Configuration and result records
# --------------------------------------------------------------------------------------------

SOLVERS = ("active_set", "osqp")
"""The QP backends of ``BalanceConfig.solver``."""


@dataclass(frozen=True)
class BalanceConfig:
    """Parameters of the balance controller (paper eq. 2–4). SI units.

    Defaults: REFERENCE.md ("Balance controller QP", the MIT code's values), except the mass
    (the project's 45 kg robot, paper Table I; the MIT code says 46 kg) and β (our choice,
    see the module docstring). The solver settings are our choices for a 1 kHz loop.
    """

    mass: float | None = None
    """Total mass m, kg; ``None``: the robot's (``Cheetah3Params.total_mass``, 45 kg, paper
    Table I)."""
    inertia: tuple[float, float, float] | None = None
    """Body-frame centroidal inertia diag(Ixx, Iyy, Izz), kg·m²; ``None``: the robot's
    (``Cheetah3Params.body_inertia``, diag(0.35, 2.1, 2.1), paper Table I)."""
    S: tuple[float, float, float, float, float, float] = (1.0, 1.0, 10.0, 20.0, 10.0, 10.0)
    """Diagonal weights of the wrench residual (fx, fy, fz, τx, τy, τz), world frame (MIT code)."""
    alpha: float = 0.01
    """Force-norm weight α (MIT code), relative to ``S``."""
    beta: float = 0.1
    """Solution-filtering weight β (paper: β > 0; our choice, see the module docstring)."""
    mu: float = 0.5
    """Friction coefficient of the pyramid (MIT code; below the plant's floor friction 0.8)."""
    f_min: float = 25.0
    """Minimum normal force of a stance foot, N (MIT code)."""
    f_max: float = 500.0
    """Maximum normal force of a stance foot, N (MIT code)."""
    kp_com: tuple[float, float, float] = (50.0, 50.0, 50.0)
    """K_p,p, 1/s² (MIT code kp_COM 50), world x, y, z."""
    kd_com: tuple[float, float, float] = (10.0, 10.0, 10.0)
    """K_d,p, 1/s (MIT code kd_COM 10), world x, y, z."""
    kp_base: tuple[float, float, float] = (300.0, 200.0, 100.0)
    """K_p,ω roll / pitch / yaw, body frame, 1/s² (MIT code)."""
    kd_base: tuple[float, float, float] = (20.0, 10.0, 10.0)
    """K_d,ω roll / pitch / yaw, body frame, 1/s (MIT code)."""
    gravity: float = GRAVITY
    """|g|, m/s²."""
    solver: str = "active_set"
    """The QP backend (``controllers.qp``): ``"active_set"``, the dense Goldfarb–Idnani dual
    active-set method in numba over the stance feet's forces
    (``controllers.qp.active_set_balance``; the exact optimum, and with eq. 4's assembly and
    the projection one compiled call per tick: the fastest here, see
    benchmarks/bench_balance_qp.py), or ``"osqp"``, OSQP 1.x warm-started every tick
    (``controllers.qp.osqp_balance``; optimum within ``eps_abs`` / ``eps_rel``)."""
    eps_abs: float = 1e-4
    """OSQP absolute tolerance (our choice: OSQP's 1e-3 default leaves ≈ 0.1 N errors)."""
    eps_rel: float = 1e-4
    """OSQP relative tolerance (our choice)."""
    max_iter: int = 500
    """Iteration cap, bounding the time per tick: OSQP ADMM iterations (our choice;
    warm-started solves take 10–100), or active-set changes (the QP trot's ticks take 0,
    problems whose constraints bind up to about 10; the cap only stops runaways)."""
    check_termination: int = 10
    """OSQP: test convergence every this many iterations (OSQP default 25; our choice, since
    warm-started solves often converge in about 10)."""

    def __post_init__(self) -> None:
        shapes = {"inertia": 3, "S": 6, "kp_com": 3, "kd_com": 3, "kp_base": 3, "kd_base": 3}
        for name, n in shapes.items():
            value = getattr(self, name)
            if value is None and name == "inertia":
                continue
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                arr = np.full(n + 1, np.nan)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(
                    f"BalanceConfig.{name} = {value!r}: expected {n} finite, non-negative numbers"
                )
            object.__setattr__(self, name, tuple(float(v) for v in arr))
        for name in ("mass", "alpha", "beta", "mu", "f_min", "f_max", "gravity", "eps_abs", "eps_rel"):
            v = getattr(self, name)
            if v is None and name == "mass":
                continue
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float, np.floating, np.integer))
                or not math.isfinite(v)
            ):
                raise ValueError(f"BalanceConfig.{name} = {v!r}: expected a finite number")
        if self.mass is not None and self.mass <= 0:
            raise ValueError(f"BalanceConfig.mass = {self.mass!r}: expected > 0")
        if self.inertia is not None and min(self.inertia) <= 0:
            raise ValueError(f"BalanceConfig.inertia = {self.inertia!r}: expected positive values")
        if self.alpha <= 0:
            raise ValueError(f"BalanceConfig.alpha = {self.alpha!r}: expected > 0 (paper eq. 4)")
        if self.beta < 0:
            raise ValueError(f"BalanceConfig.beta = {self.beta!r}: expected >= 0")
        if self.mu <= 0:
            raise ValueError(f"BalanceConfig.mu = {self.mu!r}: expected > 0")
        if not 0 <= self.f_min <= self.f_max:
            raise ValueError(
                f"BalanceConfig.f_min = {self.f_min!r}, f_max = {self.f_max!r}: expected 0 <= f_min <= f_max"
            )
        if self.eps_abs <= 0 or self.eps_rel < 0:
            raise ValueError(
                f"BalanceConfig.eps_abs = {self.eps_abs!r}, eps_rel = {self.eps_rel!r}: "
                "expected eps_abs > 0 and eps_rel >= 0"
            )
        if self.solver not in SOLVERS:
            raise ValueError(f"BalanceConfig.solver = {self.solver!r}: expected one of {SOLVERS}")
        for name in ("max_iter", "check_termination"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"BalanceConfig.{name} = {v!r}: expected an integer >= 1")

    def for_robot(self, params: Cheetah3Params) -> BalanceConfig:
        """This config with the robot's mass and inertia where they are ``None``."""
        from dataclasses import replace

        return replace(
            self,
            mass=float(params.total_mass) if self.mass is None else self.mass,
            inertia=tuple(params.body_inertia) if self.inertia is None else self.inertia,
        )


@dataclass
class BalanceSolution:
    """Result of one balance-QP solve (paper eq. 4)."""

    forces: np.ndarray
    """(4, 3) ground reaction forces on the feet FR, FL, HR, HL, world frame, N."""
    success: bool
    """True when the backend found the optimum (the active set: exactly; OSQP: status
    ``solved`` or ``solved inaccurate``)."""
    status: str
    """The backend's status string, or why no solution was found."""
    solve_time_s: float
    """Wall time of the QP assembly, solve and projection, s."""
    wrench_residual: np.ndarray
    """(6,) ``A F − b_d`` of the returned forces: force (N) and torque (N·m) error, world."""
    wrench_des: np.ndarray = field(default_factory=lambda: np.zeros(6))
    """(6,) the desired wrench b_d of eq. (3)."""
    iterations: int = 0
    """OSQP iterations, or active-set changes, used."""


# --------------------------------------------------------------------------------------------
# Kernels (numba): assembly of eq. (1)/(4) and projection of the solution
# --------------------------------------------------------------------------------------------


def wrench_matrix(r_feet) -> np.ndarray:
    """The 6×12 matrix ``A`` of paper eq. (1) for foot positions ``r_feet`` (4, 3) relative to
    the CoM, world frame: columns ``3i:3i+3`` are ``[I_3; [r_i]×]``."""
    r = _as_finite_array(r_feet, (4, 3), "r_feet")
    A = np.zeros((6, 12))
    for i in range(4):
        A[0:3, 3 * i : 3 * i + 3] = np.eye(3)
    _fill_torque_rows(r, A)
    return A


@njit(cache=True)
def _fill_torque_rows(r, A):
    for i in range(4):
        rx, ry, rz = r[i, 0], r[i, 1], r[i, 2]
        j = 3 * i
        A[3, j + 1] = -rz
        A[3, j + 2] = ry
        A[4, j] = rz
        A[4, j + 2] = -rx
        A[5, j] = -ry
        A[5, j + 1] = rx


@njit(cache=True)
def _assemble_qp(r, b, S, reg2, beta, f_prev, A, Px, q):
    """A ← eq. (1); Px ← upper triangle (CSC order) of P = 2 AᵀSA + reg2·I; q = −2(AᵀS b + β F_prev).

    Returns 0, or 1 when ``r`` and 2 when ``b`` holds a non-finite value.
    """
    if not all_finite(r):
        return 1
    if not all_finite(b):
        return 2
    _fill_torque_rows(r, A)
    k = 0
    for j in range(12):
        for i in range(j + 1):
            acc = 0.0
            for m in range(6):
                acc += S[m] * A[m, i] * A[m, j]
            acc *= 2.0
            if i == j:
                acc += reg2
            Px[k] = acc
            k += 1
        acc = 0.0
        for m in range(6):
            acc += S[m] * A[m, j] * b[m]
        q[j] = -2.0 * (acc + beta * f_prev[j])
    return 0


@njit(cache=True)
def _solve_active_set(r, b, weights, bounds, stance, f_prev, A, Px, q, x, forces, residual):
    """One tick of eq. (4) with the active-set backend, in one compiled call: the assembly
    (``_assemble_qp``), the solve over the stance feet (``qp.active_set_balance.solve_stance``)
    and ``_finish`` (the fallback forces when it fails). ``weights`` = (S, 2 (α + β), β),
    ``bounds`` = (μ, f_min, f_max, max_iter). Returns (code, status, changes): code as
    ``_assemble_qp``'s (nothing else done when not 0), status and changes as
    ``solve_stance``'s."""
    S, reg2, beta = weights
    mu, f_min, f_max, max_iter = bounds
    code = _assemble_qp(r, b, S, reg2, beta, f_prev, A, Px, q)
    if code:
        return code, 0, 0
    status, changes = solve_stance(Px, q, stance, mu, f_min, f_max, max_iter, x)
    _finish(x, status == 0, stance, mu, f_min, f_max, A, b, forces, f_prev, residual)
    return 0, status, changes


@njit(cache=True)
def _finish(x, use_x, stance, mu, f_min, f_max, A, b, forces, f_prev, residual):
    """Copy (or, without a solution, build the fallback) forces, project them onto the
    constraints, store them as F_prev and compute the wrench residual A F − b."""
    n = 0
    for i in range(4):
        if stance[i]:
            n += 1
    for i in range(4):
        for k in range(3):
            if not stance[i]:
                forces[i, k] = 0.0
            elif use_x:
                forces[i, k] = x[3 * i + k]
            else:
                forces[i, k] = b[k] / n
        if stance[i]:
            fz = min(max(forces[i, 2], f_min), f_max)
            lim = mu * fz
            forces[i, 0] = min(max(forces[i, 0], -lim), lim)
            forces[i, 1] = min(max(forces[i, 1], -lim), lim)
            forces[i, 2] = fz
    for i in range(4):
        for k in range(3):
            f_prev[3 * i + k] = forces[i, k]
    for m in range(6):
        acc = -b[m]
        for j in range(12):
            acc += A[m, j] * f_prev[j]
        residual[m] = acc


class PDGains(NamedTuple):
    """The diagonal gains of eq. (2), (3,) each, built once per controller."""

    kp_com: np.ndarray
    """K_p,p, CoM position, 1/s², world frame."""
    kd_com: np.ndarray
    """K_d,p, CoM velocity, 1/s, world frame."""
    kp_base: np.ndarray
    """K_p,ω, orientation, 1/s², body frame."""
    kd_base: np.ndarray
    """K_d,ω, angular velocity, 1/s, body frame."""


@njit(cache=True)
def _pd_kernel(p_c, v_c, R, w, p_d, v_d, R_d, w_d, gains, out):
    """Eq. (2) into ``out`` (6,) with the :class:`PDGains` ``gains``. Returns 0, or the
    1-based index of a non-finite input."""
    kp_com, kd_com, kp_base, kd_base = gains.kp_com, gains.kd_com, gains.kp_base, gains.kd_base
    if not all_finite(p_c):
        return 1
    if not all_finite(v_c):
        return 2
    if not all_finite(R):
        return 3
    if not all_finite(w):
        return 4
    if not all_finite(p_d):
        return 5
    if not all_finite(v_d):
        return 6
    if not all_finite(R_d):
        return 7
    if not all_finite(w_d):
        return 8
    for k in range(3):
        out[k] = kp_com[k] * (p_d[k] - p_c[k]) + kd_com[k] * (v_d[k] - v_c[k])
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += R_d[i, k] * R[j, k]
            E[i, j] = acc
    e = np.empty(3)
    _so3_log_kernel(E, e)
    # Body-frame gains: a_body = kp ⊙ (Rᵀ e) + kd ⊙ (Rᵀ (w_d − w)); out = R a_body.
    a_body = np.empty(3)
    for k in range(3):
        eb = 0.0
        wb = 0.0
        for m in range(3):
            eb += R[m, k] * e[m]
            wb += R[m, k] * (w_d[m] - w[m])
        a_body[k] = kp_base[k] * eb + kd_base[k] * wb
    for k in range(3):
        acc = 0.0
        for m in range(3):
            acc += R[k, m] * a_body[m]
        out[3 + k] = acc
    return 0


@njit(cache=True)
def _wrench_kernel(acc, R, mass, g, I_body, out):
    """Eq. (3): out = [m (p̈ + g e_z); R I Rᵀ ω̇]. Returns False on non-finite input."""
    if not all_finite(acc) or not all_finite(R):
        return False
    out[0] = mass * acc[0]
    out[1] = mass * acc[1]
    out[2] = mass * (acc[2] + g)
    for m in range(3):
        out[3 + m] = 0.0
    for k in range(3):
        ab = 0.0
        for m in range(3):
            ab += R[m, k] * acc[3 + m]
        ab *= I_body[k]
        for m in range(3):
            out[3 + m] += R[m, k] * ab
    return True


@njit(cache=True)
def _desired_wrench_kernel(p_c, v_c, R, w, p_d, v_d, R_d, w_d, gains, prm, acc, b):
    """Eq. (2) into ``acc`` (6,), then eq. (3) into ``b`` (6,), in one call (the tick's path).
    ``gains``: the plain tuple of a :class:`PDGains` (numba unboxes a plain tuple of
    arrays faster than a NamedTuple; the names are restored here); ``prm`` = (m, |g|, Ixx,
    Iyy, Izz). Returns 0, the 1-based index of a non-finite input of eq. (2), or 9 (eq. 3)."""
    code = _pd_kernel(p_c, v_c, R, w, p_d, v_d, R_d, w_d, PDGains(*gains), acc)
    if code:
        return code
    if not _wrench_kernel(acc, R, prm[0], prm[1], prm[2:5], b):
        return 9
    return 0


BALANCE_TICK_LAYOUT = (
    ("kp_com", (3,)),
    ("kd_com", (3,)),
    ("kp_base", (3,)),
    ("kd_base", (3,)),
    ("prm", (5,)),
    ("S", (6,)),
    ("qp_scalars", (6,)),
    ("f_prev", (12,)),
    ("A", (6, 12)),
    ("Px", (78,)),
    ("q", (12,)),
    ("x", (12,)),
    ("acc", (6,)),
    ("b", (6,)),
    ("forces", (4, 3)),
    ("residual", (6,)),
    ("r_feet", (4, 3)),
    ("p_d", (3,)),
    ("R_d", (3, 3)),
    ("w_d", (3,)),
)
"""How a :class:`BalanceController` keeps its tick's arrays: one flat float64 array,
row-major, in this order (:func:`_tick_views`): the constants (the PD gains of eq. 2; ``prm``
= (m, |g|, Ixx, Iyy, Izz); the weights S; ``qp_scalars`` = (2 (α + β), β, μ, f_min, f_max,
the iteration cap)), the QP's work arrays (F_prev, A, Px, q, the solution x, shared with the
other entry points), and the compiled tick's outputs and scratch (the accelerations of
eq. 2, b_d, the forces, the wrench residual, the lever arms and the targets p_c,d, R_d,
ω_d), so that they cross into the compiled tick as one array."""

BALANCE_TICK_SIZE = sum(math.prod(shape) for _, shape in BALANCE_TICK_LAYOUT)


def _layout_views(flat: np.ndarray) -> list[np.ndarray]:
    """The arrays of :data:`BALANCE_TICK_LAYOUT` in ``flat``, as views, in its order (for
    Python: the controller's own views, without a compiled call at construction)."""
    views, start = [], 0
    for _, shape in BALANCE_TICK_LAYOUT:
        n = math.prod(shape)
        views.append(flat[start : start + n].reshape(shape))
        start += n
    return views


@njit(cache=True)
def _tick_views(flat):
    """The arrays of :data:`BALANCE_TICK_LAYOUT` in ``flat``, as views, in its order (inside
    the compiled tick; the same as :func:`_layout_views`)."""
    return (
        flat[0:3],
        flat[3:6],
        flat[6:9],
        flat[9:12],
        flat[12:17],
        flat[17:23],
        flat[23:29],
        flat[29:41],
        flat[41:113].reshape(6, 12),
        flat[113:191],
        flat[191:203],
        flat[203:215],
        flat[215:221],
        flat[221:227],
        flat[227:239].reshape(4, 3),
        flat[239:245],
        flat[245:257].reshape(4, 3),
        flat[257:260],
        flat[260:269].reshape(3, 3),
        flat[269:272],
    )


@njit(cache=True)
def _balance_tick_kernel(feet, schedule, state, target, polygon, flat):
    """The balance-QP stage of the controller's tick with the active-set backend, in one
    compiled call: the support polygon's CoM target (eq. 10-15, ``_polygon_kernel``), the
    desired position, orientation and angular velocity, eq. (2)-(3) (``_desired_wrench_kernel``)
    and eq. (4) assembled, solved and projected (``_solve_active_set``), in the order and with
    the operations of the Python stage it replaces (the same forces to the bit).

    ``feet`` = (the feet the polygon sees, the feet whose lever arms ``r_i = p_i − p_c``
    enter eq. 1), (4, 3) each, world frame (the same array on the QP tick); ``schedule`` =
    (phase, scheduled contact, stance), (4,) each; ``state`` = (p_c, v_c, R, ω_world) of the
    estimate; ``target`` = (reference position_xy, velocity_world, ψ_d, ψ̇_d, roll_d,
    pitch_d, z_des, moving): with ``moving`` (a velocity command) the desired CoM xy is the
    mean of the reference's and the polygon's, else the polygon's (paper Sec. III-F);
    ``polygon`` = ``SupportPolygon.kernel_args``; ``flat``: the :class:`BalanceController`'s
    arrays (:data:`BALANCE_TICK_LAYOUT`).

    Returns (code, status, changes): code 0, 1-9 as ``_desired_wrench_kernel``'s (nothing
    solved), or 10 + ``_assemble_qp``'s; status and changes as ``_solve_active_set``'s."""
    polygon_feet, foot_world = feet
    phase, scheduled, stance = schedule
    p_c, v_c, R, w = state
    position_xy, v_d, yaw, yaw_rate, roll_d, pitch_d, z_des, moving = target
    (
        kp_com,
        kd_com,
        kp_base,
        kd_base,
        prm,
        S,
        sc,
        f_prev,
        A,
        Px,
        q,
        x,
        acc,
        b,
        forces,
        residual,
        r_feet,
        p_d,
        R_d,
        w_d,
    ) = _tick_views(flat)
    com_xy = polygon_tick(polygon_feet, phase, scheduled, polygon)
    p_d[0] = position_xy[0]
    p_d[1] = position_xy[1]
    p_d[2] = z_des
    for i in range(2):
        p_d[i] = 0.5 * (p_d[i] + com_xy[i]) if moving else com_xy[i]
    _rotation_from_rpy_kernel(roll_d, pitch_d, yaw, R_d)
    w_d[0] = 0.0
    w_d[1] = 0.0
    w_d[2] = yaw_rate
    gains = (kp_com, kd_com, kp_base, kd_base)
    code = _desired_wrench_kernel(p_c, v_c, R, w, p_d, v_d, R_d, w_d, gains, prm, acc, b)
    if code:
        return code, 0, 0
    for i in range(4):
        for j in range(3):
            r_feet[i, j] = foot_world[i, j] - p_c[j]
    weights = (S, sc[0], sc[1])
    bounds = (sc[2], sc[3], sc[4], int(sc[5]))
    code, status, changes = _solve_active_set(
        r_feet, b, weights, bounds, stance, f_prev, A, Px, q, x, forces, residual
    )
    if code:
        return 10 + code, 0, 0
    return 0, status, changes


# --------------------------------------------------------------------------------------------
# Controller
# --------------------------------------------------------------------------------------------

_PD_NAMES = ("p_c", "v_c", "R", "omega_world", "p_c_des", "v_c_des", "R_des", "omega_des")


class BalanceController:
    """Balance controller of paper Sec. III-C: PD on the body (eq. 2) and the QP (eq. 3–4).

    One instance holds one QP backend of ``config.solver``: ``ActiveSetBalance`` (no state
    between solves) or ``OSQPBalance`` (one OSQP problem of 12 variables and 28 constraints,
    updated in place and warm-started every ``solve``). Not thread-safe.
    """

    def __init__(self, config: BalanceConfig = BalanceConfig(), params: Cheetah3Params | None = None):
        if not isinstance(config, BalanceConfig):
            raise ValueError(f"config = {config!r}: expected a BalanceConfig")
        self.config = c = config.for_robot(params or Cheetah3Params())
        self._mass = float(c.mass)
        self._g = float(c.gravity)
        self._I_body = np.array(c.inertia, dtype=float)
        self._S = np.array(c.S, dtype=float)
        self._gains = PDGains(*(np.array(g, dtype=float) for g in (c.kp_com, c.kd_com, c.kp_base, c.kd_base)))
        self._gains_raw = tuple(self._gains)  # the plain tuple ``_desired_wrench_kernel`` takes
        self._prm = np.array([self._mass, self._g, *self._I_body])
        self._acc = np.zeros(6)
        self._reg2 = 2.0 * float(c.alpha + c.beta)
        self._beta = float(c.beta)
        self._mu, self._f_min, self._f_max = float(c.mu), float(c.f_min), float(c.f_max)

        # Work buffers (no allocation in the hot path beyond the returned arrays): views
        # into one flat array of BALANCE_TICK_LAYOUT, which also holds the constants and
        # outputs of the compiled tick (``tick_forces``), so that it crosses as one array.
        self._tick_flat = np.zeros(BALANCE_TICK_SIZE)
        views = _layout_views(self._tick_flat)
        (
            kp_com,
            kd_com,
            kp_base,
            kd_base,
            prm,
            S,
            scalars,
            self._f_prev,
            self._A,
            self._Px,
            self._q,
            self._x,
        ) = views[:12]
        for view, value in (
            (kp_com, c.kp_com),
            (kd_com, c.kd_com),
            (kp_base, c.kp_base),
            (kd_base, c.kd_base),
        ):
            view[:] = value
        prm[:] = self._prm
        S[:] = self._S
        scalars[:] = (self._reg2, self._beta, self._mu, self._f_min, self._f_max, c.max_iter)
        self._tick_forces = views[14]  # the compiled tick's forces
        for i in range(4):
            self._A[0:3, 3 * i : 3 * i + 3] = np.eye(3)

        # Stance flags of each of the 16 contact patterns (bit i = foot i in stance).
        self._stance = [np.array([bool(mask >> i & 1) for i in range(4)]) for mask in range(16)]
        self._compiled = c.solver == "active_set"
        self.backend: ActiveSetBalance | OSQPBalance = (
            ActiveSetBalance(mu=self._mu, f_min=c.f_min, f_max=c.f_max, max_iter=c.max_iter)
            if self._compiled
            else OSQPBalance(
                mu=self._mu,
                f_min=c.f_min,
                f_max=c.f_max,
                eps_abs=c.eps_abs,
                eps_rel=c.eps_rel,
                max_iter=c.max_iter,
                check_termination=c.check_termination,
            )
        )
        """The QP backend of ``config.solver`` (``controllers.qp``). The active set's is
        called from the compiled kernels (``_solve_active_set``, inside the controller's tick
        ``_balance_tick_kernel``), OSQP's through its ``solve``."""
        # ``_solve_active_set``'s arguments for ``solve_wrench``, packed once (plain tuples
        # unbox fast).
        self._weights = (self._S, self._reg2, self._beta)
        self._bounds = (self._mu, self._f_min, self._f_max, int(c.max_iter))

    # ---- eq. (2) -------------------------------------------------------------------------
    def desired_dynamics(
        self, p_c, v_c, R, omega_world, p_c_des, v_c_des, R_des, omega_des, acc_ff=None
    ) -> np.ndarray:
        """Desired accelerations ``[p̈_c,d; ω̇_b,d]`` (6,), world frame, paper eq. (2).

        Args: CoM position ``p_c`` (m) and velocity ``v_c`` (m/s), body orientation ``R``
        (body → world), angular velocity ``omega_world`` (rad/s, world frame), and their
        desired values. ``acc_ff``: optional feedforward added to the result, (3,) linear
        acceleration (m/s²) or (6,) linear and angular acceleration, world frame.
        """
        args = (
            _as_array(p_c, (3,), "p_c"),
            _as_array(v_c, (3,), "v_c"),
            _as_array(R, (3, 3), "R"),
            _as_array(omega_world, (3,), "omega_world"),
            _as_array(p_c_des, (3,), "p_c_des"),
            _as_array(v_c_des, (3,), "v_c_des"),
            _as_array(R_des, (3, 3), "R_des"),
            _as_array(omega_des, (3,), "omega_des"),
        )
        out = np.empty(6)
        code = _pd_kernel(*args, self._gains, out)
        if code:
            name = _PD_NAMES[code - 1]
            raise ValueError(f"{name} = {args[code - 1]!r}: expected finite values (no NaN or inf)")
        if acc_ff is not None:
            ff = np.asarray(acc_ff, dtype=float)
            if ff.shape not in ((3,), (6,)):
                raise ValueError(f"acc_ff has shape {ff.shape}: expected (3,) or (6,)")
            if not np.isfinite(ff).all():
                raise ValueError(f"acc_ff = {ff!r}: expected finite values (no NaN or inf)")
            out[: ff.shape[0]] += ff
        return out

    # ---- eq. (3) -------------------------------------------------------------------------
    def desired_wrench(self, acc_des, R) -> np.ndarray:
        """``b_d = [m (p̈_c,d + g); I_G ω̇_b,d]`` (6,), paper eq. (3), with ``I_G = R I Rᵀ``."""
        acc = _as_array(acc_des, (6,), "acc_des")
        R = _as_array(R, (3, 3), "R")
        out = np.empty(6)
        if not _wrench_kernel(acc, R, self._mass, self._g, self._I_body, out):
            bad = ("acc_des", acc) if not np.isfinite(acc).all() else ("R", R)
            raise ValueError(f"{bad[0]} = {bad[1]!r}: expected finite values (no NaN or inf)")
        return out

    # ---- eq. (4) -------------------------------------------------------------------------
    def solve(self, acc_des, r_feet, contacts, R) -> BalanceSolution:
        """Optimal foot forces for desired accelerations, paper eq. (3)–(4).

        Args:
            acc_des: (6,) ``[p̈_c,d; ω̇_b,d]`` from eq. (2) (``desired_dynamics``), world frame.
            r_feet: (4, 3) foot positions minus the CoM position, world frame, m.
            contacts: (4,) scheduled contact per foot FR, FL, HR, HL (bool, or 0/1).
            R: (3, 3) body orientation (body → world), for ``I_G = R I Rᵀ``.
        """
        return self.solve_wrench(self.desired_wrench(acc_des, R), r_feet, contacts)

    def solve_wrench(self, b_d, r_feet, contacts) -> BalanceSolution:
        """The QP of eq. (4) for a given desired wrench ``b_d`` (6,): force (N) and torque
        (N·m) about the CoM, world frame. Same ``r_feet`` and ``contacts`` as ``solve``."""
        b = _as_array(b_d, (6,), "b_d")
        r = _as_array(r_feet, (4, 3), "r_feet")
        return self._solve_arrays(b, r, _contact_mask(contacts), b.copy())

    def _solve_arrays(self, b, r, mask: int, wrench_des: np.ndarray) -> BalanceSolution:
        """Eq. (4) for the checked ``b`` (6,), ``r`` (4, 3) and contact ``mask``;
        ``wrench_des`` is ``b`` as the solution records it (a copy, or ``b`` when fresh)."""
        t0 = time.perf_counter()
        if self._compiled:
            forces = np.empty((4, 3))
            residual = np.empty(6)
            code, status, changes = _solve_active_set(
                r,
                b,
                self._weights,
                self._bounds,
                self._stance[mask],
                self._f_prev,
                self._A,
                self._Px,
                self._q,
                self._x,
                forces,
                residual,
            )
            if code:
                name, val = ("r_feet", r) if code == 1 else ("b_d", b)
                raise ValueError(f"{name} = {val!r}: expected finite values (no NaN or inf)")
            return BalanceSolution(
                forces=forces,
                success=status == 0,
                status=_AS_STATUS[status],
                solve_time_s=time.perf_counter() - t0,
                wrench_residual=residual,
                wrench_des=wrench_des,
                iterations=changes,
            )
        code = _assemble_qp(r, b, self._S, self._reg2, self._beta, self._f_prev, self._A, self._Px, self._q)
        if code:
            name, val = ("r_feet", r) if code == 1 else ("b_d", b)
            raise ValueError(f"{name} = {val!r}: expected finite values (no NaN or inf)")
        res = self.backend.solve(self._Px, self._q, mask)
        ok = res.found
        forces = np.empty((4, 3))
        residual = np.empty(6)
        _finish(
            res.x if ok else self._q,
            ok,
            self._stance[mask],
            self._mu,
            self._f_min,
            self._f_max,
            self._A,
            b,
            forces,
            self._f_prev,
            residual,
        )
        if not ok:
            self.backend.restart(self._f_prev)  # from the fallback next time
        return BalanceSolution(
            forces=forces,
            success=ok,
            status=res.status,
            solve_time_s=time.perf_counter() - t0,
            wrench_residual=residual,
            wrench_des=wrench_des,
            iterations=res.iterations,
        )

    def compute(
        self, p_c, v_c, R, omega_world, p_c_des, v_c_des, R_des, omega_des, r_feet, contacts, acc_ff=None
    ) -> BalanceSolution:
        """Eq. (2) then eq. (3)–(4): ``solve(desired_dynamics(...), r_feet, contacts, R)``."""
        acc = self.desired_dynamics(p_c, v_c, R, omega_world, p_c_des, v_c_des, R_des, omega_des, acc_ff)
        return self.solve(acc, r_feet, contacts, R)

    def compute_trusted(
        self, p_c, v_c, R, omega_world, p_c_des, v_c_des, R_des, omega_des, r_feet, contacts
    ) -> BalanceSolution:
        """:meth:`compute` for the controller's own tick: float64 arrays of the right shapes
        (and bool contacts) by construction, so only their values are checked, inside the
        compiled kernels (a non-finite one re-runs :meth:`compute` for its error)."""
        b = np.empty(6)
        if _desired_wrench_kernel(
            p_c,
            v_c,
            R,
            omega_world,
            p_c_des,
            v_c_des,
            R_des,
            omega_des,
            self._gains_raw,
            self._prm,
            self._acc,
            b,
        ):
            return self.compute(
                p_c, v_c, R, omega_world, p_c_des, v_c_des, R_des, omega_des, r_feet, contacts
            )
        a = contacts.tolist()
        mask = (1 if a[0] else 0) | (2 if a[1] else 0) | (4 if a[2] else 0) | (8 if a[3] else 0)
        return self._solve_arrays(b, r_feet, mask, b)

    @property
    def compiled_tick(self) -> bool:
        """Whether :meth:`tick_forces` serves this backend (the active set's; OSQP's tick
        goes through :meth:`compute_trusted`)."""
        return self._compiled

    def tick_forces(self, feet, schedule, state, target, polygon):
        """The controller's balance-QP stage with the active-set backend in one compiled
        call (``_balance_tick_kernel``: eq. 10-15, the targets, eq. 2-4; its arguments are
        documented there): the forces :meth:`compute_trusted` gives for the same targets, to
        the bit, without building the targets and a :class:`BalanceSolution` in Python.

        Returns (forces (4, 3), status code of ``solve_stance``, 0 when solved; its text;
        wall time of the call, s), or None when an input is non-finite (nothing solved:
        the checked path, :meth:`compute_trusted`, gives the error). ``forces`` is reused
        by the next call: copy it to keep it."""
        t0 = time.perf_counter()
        code, status, _ = _balance_tick_kernel(feet, schedule, state, target, polygon, self._tick_flat)
        if code:
            return None
        return self._tick_forces, status, _AS_STATUS[status], time.perf_counter() - t0

    def reset(self) -> None:
        """Forget the previous solution (the β term's F_prev and the warm start)."""
        self._f_prev[:] = 0.0
        self.backend.reset()

    @property
    def previous_forces(self) -> np.ndarray:
        """(4, 3) the last returned forces F*_prev (a copy), world frame, N."""
        return self._f_prev.reshape(4, 3).copy()


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------


def _as_array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A C-contiguous float64 array of ``shape`` (finiteness is checked by the kernels)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.flags.c_contiguous:
        arr = value
    else:
        try:
            arr = np.ascontiguousarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} = {value!r}: expected a numeric array of shape {shape}") from exc
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}: expected {shape}")
    return arr


def _as_finite_array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = _as_array(value, shape, name)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} = {arr!r}: expected finite values (no NaN or inf)")
    return arr


def _contact_mask(contacts) -> int:
    """Bit mask of the scheduled contacts (bit i = foot i in stance)."""
    arr = contacts if type(contacts) is np.ndarray else np.asarray(contacts)
    if arr.shape != (4,):
        raise ValueError(f"contacts has shape {arr.shape}: expected (4,) booleans (FR, FL, HR, HL)")
    if arr.dtype != np.bool_:
        if arr.dtype.kind not in "iuf" or not np.all((arr == 0) | (arr == 1)):
            raise ValueError(f"contacts = {contacts!r}: expected 4 booleans or 0/1 values")
    a = arr.tolist()
    return (1 if a[0] else 0) | (2 if a[1] else 0) | (4 if a[2] else 0) | (8 if a[3] else 0)
