"""Convex model-predictive force planner, paper Sec. III-D, eq. (5).

The formulation is Di Carlo et al., "Dynamic Locomotion in the MIT Cheetah 3 Through Convex
Model-Predictive Control" (IROS 2018; the paper's ref. [17]).

Model (single rigid body, 13 states)::

    x = [Θ, p, ω, v, g] = [roll, pitch, yaw, px, py, pz, wx, wy, wz, vx, vy, vz, g]

with ω the angular velocity in the world frame and the constant gravity state g = 9.81 m/s²,
so the dynamics are linear without an affine term. Horizon step k is linearised about an
attitude Θ_k = (φ_k, θ_k, ψ_k) (Z-Y-X Euler angles, R = Rz Ry Rx) held over the step:

    dΘ/dt = E(θ_k, ψ_k)⁻¹ ω                   (a)
    dp/dt = v                                  (b)
    dω/dt = I_w,k⁻¹ Σ_i r_k,i × f_k,i,   I_w,k = R(Θ_k) I_body R(Θ_k)ᵀ      (c)
    dv/dt = Σ_i f_k,i / m − [0, 0, g]          (d)

with E the Euler-rate map ω = E Θ̇, E⁻¹ = [[cψ/cθ, sψ/cθ, 0], [−sψ, cψ, 0], [cψ tθ, sψ tθ, 1]].
The MPC paper assumes small roll and pitch, so that E⁻¹ = Rz(ψ)ᵀ and I_w = Rz I Rzᵀ
(``MPCConfig(linearize_roll_pitch=False)``). We linearise about the roll and pitch too
(default), because the stair posture of eq. (16)–(18) pitches the trunk by up to 33°: there
the small-angle model takes the world inertia about x as the body's 0.35 kg·m² instead of
I_xx cos²θ + I_zz sin²θ ≈ 0.88, and drops the yaw component of a roll rate (sin 33° = 0.54);
its predicted attitude was off by 13° over a horizon where ours is off by 0.13°
(``tests/controllers/test_convex_mpc.py``), and Stairs-v0 went from 8 to 10 of seeds 0–9.
At zero roll and pitch both models are the same.

In short ``ẋ = A_k x + B_k u`` with u = the 12 ground reaction forces (world frame, exerted by the
ground on the robot) of feet FR, FL, HR, HL and r_k,i the foot position minus the centre of mass
(world frame; it may change per horizon step for planned footholds). A_k is nilpotent
(A_k³ = 0), so the exact zero-order-hold discretisation is the finite series

    A_d = I + A dt + A² dt²/2,    B_d = (I dt + A dt²/2 + A² dt³/6) B.      (e)

The cost is the paper's eq. (5),

    J = Σ_{i=1..N} (x_i − x_i^ref)ᵀ Q (x_i − x_i^ref) + Σ_{k=0..N-1} u_kᵀ R u_k,   R = α I,

over horizon N with the friction pyramid |fx| ≤ μ fz, |fy| ≤ μ fz and f_min ≤ fz ≤ f_max for
feet in scheduled contact, and zero force for the others. Forces of swing feet are removed
from the problem, as in the MIT code.

Condensed QP. The predicted states are affine in the stacked stance forces U. Because every
A_k is nilpotent with the simple structure above, the response of x_i to the force f of a
stance foot at step j < i is known in closed form::

    Θ_i : dt² T_ij G_j f,   T_ij = E_j⁻¹/2 + Σ_{k=j+1}^{i-1} E_k⁻¹
    p_i : dt²/m (i − j − ½) f
    ω_i : dt G_j f,         G_j = I_w,j⁻¹ [r_j ×]
    v_i : dt/m f

so the Hessian H = Ψᵀ Q̄ Ψ + α I and the gradient are assembled block by block from 3 × 3
products (no 130 × 60 matrices are formed). ``ConvexMPC.condensed_dynamics`` builds the plain
stacked matrices (x = A_qp x0 + B_qp U) from ``discrete_dynamics`` for reference; a test holds
the two equal.

This module is the formulation: the model, the linearisation and the condensed QP
(``ConvexMPC.condensed_qp``, a ``controllers.qp.PyramidQP``, n = 3 × number of stance
foot-steps; 60 for a 10-step trot). A backend of ``controllers.qp`` solves it: by default
the dense dual active-set method of ``controllers.qp.active_set`` (Goldfarb and Idnani
1983, numba; the exact optimum, about 0.03 ms for a trot here, benchmarks/bench_mpc.py), or
OSQP (``MPCConfig(solver="osqp")``, ``controllers.qp.osqp_mpc``: one solver cached per
problem size, warm-started from the previous plan shifted by one step; about 0.25 ms). A
failed solve's iterate is made admissible here (``ConvexMPC.solve``).

Linearisation attitudes: ``yaw_linearization="reference"`` (default) linearises step k about
the reference attitude at its start (Θ_0 = attitude of x0, Θ_k = x_ref[k-1]), which predicts
turning better than a constant yaw; ``"initial"`` uses x0's attitude for every step, as the
MIT code does (with yaw only). Reference yaws are unwrapped (shifted by multiples of 2π) into a
continuous sequence that
starts next to x0's yaw, so a wrapped heading never yields a 2π error.

Conventions: ``x_ref[k]`` is the desired state x_{k+1} at time (k + 1)·dt; ``contacts[k]``,
``r_feet[k]`` and ``force_plan[k]`` belong to step k, from k·dt to (k + 1)·dt, so
``force_plan[0]`` (``MPCSolution.forces``) is what to apply now.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from cheetah3_gym.controllers.qp import PyramidBackend, PyramidQP, QPResult, scatter_blocks
from cheetah3_gym.controllers.qp.active_set import ActiveSetQP
from cheetah3_gym.controllers.qp.osqp_mpc import OSQPCondensed
from cheetah3_gym.plant.params import GRAVITY, Cheetah3Params
from cheetah3_gym.plant.rotations import skew_unchecked

STATE_DIM = 13
"""Length of the MPC state: roll, pitch, yaw, p (3), ω world (3), v (3), gravity."""
REF_DIM = 12
"""Tracked states (the gravity state is not tracked)."""
N_FEET = 4

# Codes of ``_check_inputs``.
_BAD_X0 = -1
_BAD_XREF = -2
_BAD_RFEET = -3
_BAD_CONTACTS = -4

_YAW_MODES = ("reference", "initial")
_SOLVERS = ("active_set", "osqp")


@dataclass(frozen=True)
class MPCConfig:
    """Convex MPC settings. Numbers from REFERENCE.md unless said otherwise."""

    horizon: int = 10
    """Steps in the horizon (MPC paper: one gait cycle, 10–16; MIT code 10)."""
    dt: float = 0.033
    """Step length, s: the Cheetah 3 re-plans every 33 ticks of 1 ms (MIT code, ≈ 30 Hz)."""
    mass: float | None = None
    """Total mass, kg; ``None``: the robot's (``Cheetah3Params.total_mass``, 45 kg for the
    project's robot, paper Table I; the MPC paper's robot weighed 43 kg)."""
    inertia: tuple[float, float, float] | None = None
    """Body inertia Ixx, Iyy, Izz in the body frame, kg·m²; ``None``: the robot's
    (``Cheetah3Params.body_inertia``, diag(0.35, 2.1, 2.1), paper Table I; the MPC paper
    used diag(0.41, 2.1, 2.1))."""
    q_weights: tuple[float, ...] = (5.0, 5.0, 10.0, 5.0, 5.0, 100.0, 0.01, 0.01, 0.3, 1.0, 1.0, 0.5)
    """Diagonal of Q for (roll, pitch, yaw, x, y, z, wx, wy, wz, vx, vy, vz). Our tuning for a
    45 kg robot with α = 1e-6, starting from the MPC paper (Θ 1, z 50, yaw rate 1, v 1) and the
    MIT code (0.25, 0.25, 10, 2, 2, 50, 0, 0, 0.3, 0.2, 0.2, 0.1), on a nonlinear single rigid
    body under this planner: roll/pitch 5 and z 100 settle a 5 cm / 5° offset in about 0.2 s
    and cut the trot's nose-down pitch at 1 m/s to about 0.6° (MIT Q: 2.2°); a small roll/pitch
    rate weight 0.01 halves the bound's pitch swing (MIT Q: ±9.7°, this Q: ±4.8°) without the
    height sag that larger rate weights cause; v 1 (MPC paper) tracks velocity commands to
    about 1 %. Retune in the full simulation if needed."""
    alpha: float = 1e-6
    """Force weight R = α I (MPC paper, Cheetah 3). The Mini Cheetah's 4e-5 is far too heavy for
    45 kg: the weight scales with mass²."""
    mu: float = 0.6
    """Friction coefficient of the 4-sided pyramid (MPC paper)."""
    f_min: float = 10.0
    """Least normal force of a stance foot, N (MPC paper)."""
    f_max: float = 666.0
    """Largest normal force of a stance foot, N (MPC paper)."""
    gravity: float = GRAVITY
    """Value of the constant gravity state, m/s²."""
    yaw_linearization: str = "reference"
    """``"reference"``: step k is linearised about the reference yaw at its start (better for
    turning; our choice). ``"initial"``: every step about x0's yaw (MIT code)."""
    linearize_roll_pitch: bool = True
    """Linearise each step about the roll and pitch of its attitude as well as the yaw (our
    choice; module docstring). ``False``: the MPC paper's small-angle model (Rz(ψ) only)."""
    solver: str = "active_set"
    """The QP backend: ``"active_set"``, the dense Goldfarb–Idnani dual active-set method in
    numba (``controllers.qp.active_set``; exact optimum, the fastest here, see
    benchmarks/bench_mpc.py), or ``"osqp"``, OSQP 1.x with cached solvers
    (``controllers.qp.osqp_mpc``)."""
    max_iter: int = 4000
    """Iteration cap: OSQP ADMM iterations (OSQP's default), or active-set changes (a regular
    MPC QP takes 0–40; the cap only stops runaways)."""
    eps_abs: float = 1e-6
    """OSQP absolute tolerance (our choice). The QP reaches OSQP scaled by 1/α (unit force
    weight); measured against the exact optimum, 1e-6 gives first-step forces within about
    0.15 N (1e-5: 2 N, 1e-4: 15 N when constraints bind), see benchmarks/bench_mpc.py."""
    eps_rel: float = 1e-6
    """OSQP relative tolerance (our choice, see ``eps_abs``)."""
    check_termination: int = 10
    """OSQP: check termination every this many iterations (OSQP default 25; 10 measured faster
    with warm starts here)."""
    adaptive_rho_interval: int = 0
    """OSQP: iterations between ρ updates; 0 lets OSQP pick from the setup time (its default)."""
    osqp_cache_size: int = 16
    """OSQP only: solvers kept, one per number of stance foot-steps (least recently used out)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("yaw_linearization", "solver"):
                continue
            if f.name == "linearize_roll_pitch":
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"MPCConfig.linearize_roll_pitch = {value!r}: expected True or False")
                continue
            if value is None and f.name in ("mass", "inertia"):
                continue  # the robot's (``for_robot``)
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                arr = np.array(np.nan)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"MPCConfig.{f.name} = {value!r}: expected finite numbers")
        if not (isinstance(self.horizon, (int, np.integer)) and self.horizon >= 1):
            raise ValueError(f"MPCConfig.horizon = {self.horizon!r}: expected an integer >= 1")
        for name in ("dt", "mass", "alpha", "mu", "f_max", "gravity", "eps_abs", "eps_rel"):
            if name == "mass" and self.mass is None:
                continue
            if not getattr(self, name) > 0:
                raise ValueError(f"MPCConfig.{name} = {getattr(self, name)!r}: expected > 0")
        if self.inertia is not None and (
            np.shape(self.inertia) != (3,) or not all(i > 0 for i in self.inertia)
        ):
            raise ValueError(f"MPCConfig.inertia = {self.inertia!r}: expected 3 positive numbers")
        if np.shape(self.q_weights) != (REF_DIM,) or not all(q >= 0 for q in self.q_weights):
            raise ValueError(
                f"MPCConfig.q_weights = {self.q_weights!r}: expected 12 numbers >= 0 "
                "(roll, pitch, yaw, x, y, z, wx, wy, wz, vx, vy, vz)"
            )
        if not 0 <= self.f_min <= self.f_max:
            raise ValueError(
                f"MPCConfig.f_min = {self.f_min!r}, f_max = {self.f_max!r}: expected 0 <= f_min <= f_max"
            )
        if self.yaw_linearization not in _YAW_MODES:
            raise ValueError(
                f"MPCConfig.yaw_linearization = {self.yaw_linearization!r}: expected one of {_YAW_MODES}"
            )
        if self.solver not in _SOLVERS:
            raise ValueError(f"MPCConfig.solver = {self.solver!r}: expected one of {_SOLVERS}")
        for name in ("max_iter", "check_termination", "osqp_cache_size"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 1):
                raise ValueError(f"MPCConfig.{name} = {v!r}: expected an integer >= 1")
        v = self.adaptive_rho_interval
        if not (isinstance(v, (int, np.integer)) and v >= 0):
            raise ValueError(f"MPCConfig.adaptive_rho_interval = {v!r}: expected an integer >= 0")

    def for_robot(self, params: Cheetah3Params) -> MPCConfig:
        """This config with the robot's mass and inertia where they are ``None``."""
        from dataclasses import replace

        return replace(
            self,
            mass=float(params.total_mass) if self.mass is None else self.mass,
            inertia=tuple(params.body_inertia) if self.inertia is None else self.inertia,
        )


@dataclass
class MPCSolution:
    """Result of one MPC solve."""

    forces: np.ndarray
    """(4, 3) ground reaction forces to apply now (first step of the plan), world frame, N."""
    force_plan: np.ndarray
    """(horizon, 4, 3) planned forces per step; zero for feet not in contact."""
    success: bool
    """False when the QP solver failed; ``force_plan`` then holds a safe fallback (see
    ``ConvexMPC.solve``)."""
    status: str
    solve_time_s: float
    """Wall time of the whole ``solve`` call (validation, QP build and solve), s."""
    iterations: int
    """Active-set changes, or OSQP ADMM iterations."""
    n_variables: int = 0
    """Force variables in the QP (3 per stance foot-step)."""


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _check_inputs(x0, x_ref, r_feet, contacts):
    """0 if all inputs are finite (x_ref in its first 12 columns) and contacts are 0/1."""
    for i in range(x0.shape[0]):
        if not math.isfinite(x0[i]):
            return _BAD_X0
    for k in range(x_ref.shape[0]):
        for j in range(REF_DIM):
            if not math.isfinite(x_ref[k, j]):
                return _BAD_XREF
    for k in range(r_feet.shape[0]):
        for f in range(N_FEET):
            for j in range(3):
                if not math.isfinite(r_feet[k, f, j]):
                    return _BAD_RFEET
    for k in range(contacts.shape[0]):
        for f in range(N_FEET):
            c = contacts[k, f]
            if c != 0.0 and c != 1.0:
                return _BAD_CONTACTS
    return 0


@njit(cache=True)
def _attitudes(x0, x_ref, reference_mode, roll_pitch, att, yaw_ref):
    """Linearisation attitudes ``att`` (N, 3) = (roll, pitch, yaw) per step, and the
    unwrapped reference yaws ``yaw_ref`` (N,).

    Step 0 is linearised about x0's attitude; step k ≥ 1 about the reference at its start
    (x_ref[k − 1]) in ``reference_mode``, else about x0's again. Without ``roll_pitch`` roll
    and pitch are taken as zero (the MPC paper's small-angle model)."""
    n = x_ref.shape[0]
    two_pi = 2.0 * math.pi
    prev = x0[2]
    for k in range(n):
        y = x_ref[k, 2]
        y += two_pi * math.floor((prev - y) / two_pi + 0.5)
        yaw_ref[k] = y
        prev = y
    for k in range(n):
        src_ref = reference_mode and k > 0
        att[k, 2] = yaw_ref[k - 1] if src_ref else x0[2]
        if not roll_pitch:
            att[k, 0] = 0.0
            att[k, 1] = 0.0
        elif src_ref:
            att[k, 0] = x_ref[k - 1, 0]
            att[k, 1] = x_ref[k - 1, 1]
        else:
            att[k, 0] = x0[0]
            att[k, 1] = x0[1]


@njit(cache=True)
def _step_maps(att, d0, d1, d2, T, W):
    """Per step k, at the attitude att[k] = (φ, θ, ψ) (Z-Y-X Euler angles, R = Rz Ry Rx):

    T[k] = E(θ, ψ)⁻¹, the map from the world angular velocity to the Euler-angle rates,
           [[cψ/cθ, sψ/cθ, 0], [−sψ, cψ, 0], [cψ tθ, sψ tθ, 1]]  (Rz(ψ)ᵀ at θ = 0);
    W[k] = R I_body⁻¹ Rᵀ, the inverse world-frame inertia (Rz diag(d) Rzᵀ at φ = θ = 0).

    cos θ is kept ≥ 0.1 (pitch within ±84°) so that T stays finite."""
    n = att.shape[0]
    for k in range(n):
        cr = math.cos(att[k, 0])
        sr = math.sin(att[k, 0])
        cp = math.cos(att[k, 1])
        sp = math.sin(att[k, 1])
        cy = math.cos(att[k, 2])
        sy = math.sin(att[k, 2])
        cpi = 1.0 / max(cp, 0.1)
        T[k, 0, 0] = cy * cpi
        T[k, 0, 1] = sy * cpi
        T[k, 0, 2] = 0.0
        T[k, 1, 0] = -sy
        T[k, 1, 1] = cy
        T[k, 1, 2] = 0.0
        T[k, 2, 0] = cy * sp * cpi
        T[k, 2, 1] = sy * sp * cpi
        T[k, 2, 2] = 1.0
        r00 = cy * cp
        r01 = cy * sp * sr - sy * cr
        r02 = cy * sp * cr + sy * sr
        r10 = sy * cp
        r11 = sy * sp * sr + cy * cr
        r12 = sy * sp * cr - cy * sr
        r20 = -sp
        r21 = cp * sr
        r22 = cp * cr
        W[k, 0, 0] = r00 * r00 * d0 + r01 * r01 * d1 + r02 * r02 * d2
        W[k, 0, 1] = r00 * r10 * d0 + r01 * r11 * d1 + r02 * r12 * d2
        W[k, 0, 2] = r00 * r20 * d0 + r01 * r21 * d1 + r02 * r22 * d2
        W[k, 1, 1] = r10 * r10 * d0 + r11 * r11 * d1 + r12 * r12 * d2
        W[k, 1, 2] = r10 * r20 * d0 + r11 * r21 * d1 + r12 * r22 * d2
        W[k, 2, 2] = r20 * r20 * d0 + r21 * r21 * d1 + r22 * r22 * d2
        W[k, 1, 0] = W[k, 0, 1]
        W[k, 2, 0] = W[k, 0, 2]
        W[k, 2, 1] = W[k, 1, 2]


@njit(cache=True)
def _build_qp(x0, x_ref, r_feet, contacts, reference_mode, roll_pitch, prm):
    """Condensed QP of eq. (5): min ½ Uᵀ H U + gᵀ U over the stance forces U.

    ``prm`` = [mass, dt, gravity, alpha, 1/Ixx, 1/Iyy, 1/Izz, q (12)]. Returns
    (H (n, n), g (n,), blk_step (nb,), blk_foot (nb,)): H = Ψᵀ Q̄ Ψ + α I and
    g = Ψᵀ Q̄ (x_free − x_ref) with Ψ the map from U to the stacked states x_1..x_N (module
    docstring), blocks ordered by step, then foot.
    """
    N = x_ref.shape[0]
    mass = prm[0]
    dt = prm[1]
    alpha = prm[3]
    q = prm[7:19]

    nb = 0
    for k in range(N):
        for f in range(N_FEET):
            if contacts[k, f] != 0.0:
                nb += 1
    blk_step = np.empty(nb, np.int64)
    blk_foot = np.empty(nb, np.int64)
    b = 0
    for k in range(N):
        for f in range(N_FEET):
            if contacts[k, f] != 0.0:
                blk_step[b] = k
                blk_foot[b] = f
                b += 1
    n = 3 * nb

    att = np.empty((N, 3))
    yaw_ref = np.empty(N)
    _attitudes(x0, x_ref, reference_mode, roll_pitch, att, yaw_ref)
    T = np.empty((N, 3, 3))
    W = np.empty((N, 3, 3))
    _step_maps(att, prm[4], prm[5], prm[6], T, W)

    # Tij[i, j] = T_j/2 + Σ_{k=j+1}^{i-1} T_k (j < i): the Euler-angle response at step i to
    # a unit angular-velocity change at step j, per dt².
    Tij = np.zeros((N + 1, N, 3, 3))
    for j in range(N):
        for a in range(3):
            for c in range(3):
                acc = 0.5 * T[j, a, c]
                Tij[j + 1, j, a, c] = acc
                for i in range(j + 2, N + 1):
                    acc += T[i - 1, a, c]
                    Tij[i, j, a, c] = acc

    dt2 = dt * dt
    dt4 = dt2 * dt2
    inv_m2 = 1.0 / (mass * mass)

    # M[j, k] = dt⁴ Σ_{i>k} T_ijᵀ Q_Θ T_ik + dt² (N − k) Q_ω  (j <= k), and the scalar
    # position sums sp[j, k] = Σ_{i>k} (i − j − ½)(i − k − ½).
    M = np.zeros((N, N, 3, 3))
    spos = np.zeros((N, N))
    for j in range(N):
        for k in range(j, N):
            s_p = 0.0
            for i in range(k + 1, N + 1):
                s_p += (i - j - 0.5) * (i - k - 0.5)
                for a in range(3):
                    for c in range(3):
                        acc = 0.0
                        for t in range(3):
                            acc += q[t] * Tij[i, j, t, a] * Tij[i, k, t, c]
                        M[j, k, a, c] += acc
            cnt = N - k
            for a in range(3):
                for c in range(3):
                    M[j, k, a, c] *= dt4
                M[j, k, a, a] += dt2 * cnt * q[6 + a]
            spos[j, k] = s_p

    # G_b = I_w⁻¹ [r ×] per stance block.
    G = np.empty((nb, 3, 3))
    for b in range(nb):
        k = blk_step[b]
        f = blk_foot[b]
        rx = r_feet[k, f, 0]
        ry = r_feet[k, f, 1]
        rz = r_feet[k, f, 2]
        # [r×] = [[0, −rz, ry], [rz, 0, −rx], [−ry, rx, 0]]
        for a in range(3):
            w0 = W[k, a, 0]
            w1 = W[k, a, 1]
            w2 = W[k, a, 2]
            G[b, a, 0] = w1 * rz - w2 * ry
            G[b, a, 1] = -w0 * rz + w2 * rx
            G[b, a, 2] = w0 * ry - w1 * rx

    H = np.empty((n, n))
    tmp = np.empty((3, 3))
    for b in range(nb):
        j = blk_step[b]
        for c_ in range(b, nb):
            k = blk_step[c_]
            # tmp = M[j, k] @ G_c
            for r in range(3):
                for col in range(3):
                    acc = 0.0
                    for t in range(3):
                        acc += M[j, k, r, t] * G[c_, t, col]
                    tmp[r, col] = acc
            cnt = N - k
            s_p = spos[j, k]
            for r in range(3):
                for col in range(3):
                    acc = 0.0
                    for t in range(3):
                        acc += G[b, t, r] * tmp[t, col]
                    if r == col:
                        acc += (dt4 * s_p * q[3 + r] + dt2 * cnt * q[9 + r]) * inv_m2
                        if b == c_:
                            acc += alpha
                    H[3 * b + r, 3 * c_ + col] = acc
                    H[3 * c_ + col, 3 * b + r] = acc

    # Free response errors e_i = x_free,i − x_ref,i (i = 1..N, row i − 1).
    e = np.empty((N, REF_DIM))
    th0 = x0[0]
    th1 = x0[1]
    th2 = x0[2]
    w0 = x0[6]
    w1 = x0[7]
    w2 = x0[8]
    for i in range(1, N + 1):
        k = i - 1
        th0 += dt * (T[k, 0, 0] * w0 + T[k, 0, 1] * w1 + T[k, 0, 2] * w2)
        th1 += dt * (T[k, 1, 0] * w0 + T[k, 1, 1] * w1 + T[k, 1, 2] * w2)
        th2 += dt * (T[k, 2, 0] * w0 + T[k, 2, 1] * w1 + T[k, 2, 2] * w2)
        t = i * dt
        e[k, 0] = th0 - x_ref[k, 0]
        e[k, 1] = th1 - x_ref[k, 1]
        e[k, 2] = th2 - yaw_ref[k]
        e[k, 3] = x0[3] + x0[9] * t - x_ref[k, 3]
        e[k, 4] = x0[4] + x0[10] * t - x_ref[k, 4]
        e[k, 5] = x0[5] + x0[11] * t - 0.5 * x0[12] * t * t - x_ref[k, 5]
        e[k, 6] = x0[6] - x_ref[k, 6]
        e[k, 7] = x0[7] - x_ref[k, 7]
        e[k, 8] = x0[8] - x_ref[k, 8]
        e[k, 9] = x0[9] - x_ref[k, 9]
        e[k, 10] = x0[10] - x_ref[k, 10]
        e[k, 11] = x0[11] - x0[12] * t - x_ref[k, 11]

    # Per step j: aG_j (multiplies G_bᵀ) and aL_j (linear part) of the gradient.
    aG = np.zeros((N, 3))
    aL = np.zeros((N, 3))
    for j in range(N):
        for i in range(j + 1, N + 1):
            row = i - 1
            zj = i - j - 0.5
            for a in range(3):
                acc = 0.0
                for t in range(3):
                    acc += Tij[i, j, t, a] * q[t] * e[row, t]
                aG[j, a] += dt2 * acc + dt * q[6 + a] * e[row, 6 + a]
                aL[j, a] += (dt2 * zj * q[3 + a] * e[row, 3 + a] + dt * q[9 + a] * e[row, 9 + a]) / mass

    g = np.empty(n)
    for b in range(nb):
        j = blk_step[b]
        for r in range(3):
            g[3 * b + r] = G[b, 0, r] * aG[j, 0] + G[b, 1, r] * aG[j, 1] + G[b, 2, r] * aG[j, 2] + aL[j, r]
    return H, g, blk_step, blk_foot


@njit(cache=True)
def _fallback(x, blk_step, contacts, mu, f_min, f_max, weight):
    """Make a failed iterate admissible: non-finite → equal share of the weight; fz clipped to
    [f_min, f_max], fx and fy to the friction pyramid."""
    nb = blk_step.shape[0]
    for b in range(nb):
        ok = True
        for r in range(3):
            if not math.isfinite(x[3 * b + r]):
                ok = False
        if not ok:
            k = blk_step[b]
            cnt = 0.0
            for f in range(N_FEET):
                cnt += contacts[k, f]
            x[3 * b] = 0.0
            x[3 * b + 1] = 0.0
            x[3 * b + 2] = weight / cnt
        fz = min(max(x[3 * b + 2], f_min), f_max)
        lim = mu * fz
        x[3 * b] = min(max(x[3 * b], -lim), lim)
        x[3 * b + 1] = min(max(x[3 * b + 1], -lim), lim)
        x[3 * b + 2] = fz


# --------------------------------------------------------------------------------------------
# Planner
# --------------------------------------------------------------------------------------------


class ConvexMPC:
    """Convex MPC force planner, paper Sec. III-D, eq. (5) (Di Carlo et al. 2018).

    Typical use at 30 Hz::

        mpc = ConvexMPC()
        sol = mpc.solve(x0, x_ref, r_feet, contacts)
        if sol.success:
            forces_world = sol.forces          # (4, 3), ground on robot, N
    """

    def __init__(self, config: MPCConfig = MPCConfig(), params: Cheetah3Params | None = None) -> None:
        if not isinstance(config, MPCConfig):
            raise ValueError(f"config = {config!r}: expected an MPCConfig")
        self.config = config = config.for_robot(params or Cheetah3Params())
        c = config
        self._N = int(c.horizon)
        self._prm = np.array(
            [
                c.mass,
                c.dt,
                c.gravity,
                c.alpha,
                1.0 / c.inertia[0],
                1.0 / c.inertia[1],
                1.0 / c.inertia[2],
                *c.q_weights,
            ],
            dtype=float,
        )
        self._ref_mode = c.yaw_linearization == "reference"
        self._roll_pitch = bool(c.linearize_roll_pitch)
        self._r_buf = np.empty((self._N, N_FEET, 3))
        self._weight = c.mass * c.gravity
        self.backend: PyramidBackend = (
            ActiveSetQP(c.mu, c.f_min, c.f_max, c.max_iter)
            if c.solver == "active_set"
            else OSQPCondensed(
                horizon=self._N,
                mu=c.mu,
                f_min=c.f_min,
                f_max=c.f_max,
                weight=self._weight,
                cost_scale=1.0 / c.alpha,
                eps_abs=c.eps_abs,
                eps_rel=c.eps_rel,
                max_iter=c.max_iter,
                check_termination=c.check_termination,
                adaptive_rho_interval=c.adaptive_rho_interval,
                cache_size=c.osqp_cache_size,
            )
        )
        """The QP backend of ``config.solver`` (``controllers.qp``)."""

    # ---------------------------------------------------------------------------- model ---
    def continuous_dynamics(
        self, yaw: float, r_feet: np.ndarray, roll: float = 0.0, pitch: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (A (13, 13), B (13, 12)) of the model (a)–(d) (module docstring),
        linearised about the attitude (``roll``, ``pitch``, ``yaw``);
        ``r_feet`` (4, 3) foot positions minus CoM, world frame."""
        att = np.array(
            [
                [
                    self._check_scalar(roll, "roll"),
                    self._check_scalar(pitch, "pitch"),
                    self._check_scalar(yaw, "yaw"),
                ]
            ]
        )
        r = self._check_array(r_feet, (N_FEET, 3), "r_feet")
        c = self.config
        T = np.empty((1, 3, 3))
        W = np.empty((1, 3, 3))
        _step_maps(att, 1.0 / c.inertia[0], 1.0 / c.inertia[1], 1.0 / c.inertia[2], T, W)
        A = np.zeros((STATE_DIM, STATE_DIM))
        A[0:3, 6:9] = T[0]
        A[3:6, 9:12] = np.eye(3)
        A[11, 12] = -1.0
        B = np.zeros((STATE_DIM, 3 * N_FEET))
        for i in range(N_FEET):
            B[6:9, 3 * i : 3 * i + 3] = W[0] @ skew_unchecked(r[i])
            B[9:12, 3 * i : 3 * i + 3] = np.eye(3) / c.mass
        return A, B

    def discrete_dynamics(
        self, yaw: float, r_feet: np.ndarray, roll: float = 0.0, pitch: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation (e), (Ad (13, 13), Bd (13, 12)) over ``dt``.

        A³ = 0, so exp(A dt) = I + A dt + A² dt²/2 and ∫₀^dt exp(A s) ds B =
        (I dt + A dt²/2 + A² dt³/6) B exactly."""
        A, B = self.continuous_dynamics(yaw, r_feet, roll, pitch)
        dt = self.config.dt
        A2 = A @ A
        Ad = np.eye(STATE_DIM) + A * dt + A2 * (dt * dt / 2.0)
        Bd = (np.eye(STATE_DIM) * dt + A * (dt * dt / 2.0) + A2 * (dt**3 / 6.0)) @ B
        return Ad, Bd

    def linearization_attitudes(self, x0: np.ndarray, x_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(attitudes (roll, pitch, yaw) used to linearise each step (N, 3), unwrapped
        reference yaws (N,)). Roll and pitch are zero with ``linearize_roll_pitch=False``."""
        x0, x_ref, _, _ = self._validate(x0, x_ref, np.zeros((N_FEET, 3)), np.ones((self._N, N_FEET)))
        att = np.empty((self._N, 3))
        yaw_ref = np.empty(self._N)
        _attitudes(x0, x_ref, self._ref_mode, self._roll_pitch, att, yaw_ref)
        return att, yaw_ref

    def _attitude_rows(self, attitudes: np.ndarray) -> np.ndarray:
        """(N, 3) attitudes from (N,) yaws (zero roll and pitch) or (N, 3) rows."""
        a = np.asarray(attitudes, dtype=float)
        if a.shape == (self._N,):
            a = np.stack([np.zeros(self._N), np.zeros(self._N), a], axis=1)
        return self._check_array(a, (self._N, 3), "attitudes")

    def condensed_dynamics(self, attitudes: np.ndarray, r_feet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stacked prediction x_{1..N} = A_qp x0 + B_qp u_{0..N-1}, built step by step from
        ``discrete_dynamics``: A_qp (13N, 13), B_qp (13N, 12N) with all 12 forces per step.
        ``attitudes``: per-step linearisation yaws (N,) or (roll, pitch, yaw) rows (N, 3).
        A plain reference construction (tests, analysis); ``solve`` uses the structured one."""
        N = self._N
        att = self._attitude_rows(attitudes)
        r = self._broadcast_r(r_feet)
        Aqp = np.zeros((STATE_DIM * N, STATE_DIM))
        Bqp = np.zeros((STATE_DIM * N, 3 * N_FEET * N))
        phi = np.eye(STATE_DIM)
        prev_rows = None
        for k in range(N):
            Ad, Bd = self.discrete_dynamics(float(att[k, 2]), r[k], float(att[k, 0]), float(att[k, 1]))
            phi = Ad @ phi
            rows = slice(STATE_DIM * k, STATE_DIM * (k + 1))
            Aqp[rows] = phi
            if prev_rows is not None:
                Bqp[rows, : 12 * k] = Ad @ Bqp[prev_rows, : 12 * k]
            Bqp[rows, 12 * k : 12 * (k + 1)] = Bd
            prev_rows = rows
        return Aqp, Bqp

    def condensed_qp(
        self, x0: np.ndarray, x_ref: np.ndarray, r_feet: np.ndarray, contacts: np.ndarray
    ) -> PyramidQP:
        """The condensed QP of eq. (5) that ``solve`` hands to its backend, for the same
        arguments: J = ½ UᵀHU + gᵀU + const over the stance forces U, blocks of 3 ordered as
        (``step``, ``foot``) (``controllers.qp.PyramidQP``), H = Ψᵀ Q̄ Ψ + α I and
        g = Ψᵀ Q̄ (x_free − x_ref) (module docstring). For analysis and tests: the matrices
        that ``condensed_dynamics`` gives densely, assembled block by block."""
        x0, x_ref, r, ct = self._validate(x0, x_ref, r_feet, contacts)
        return PyramidQP(*_build_qp(x0, x_ref, r, ct, self._ref_mode, self._roll_pitch, self._prm))

    def predict(
        self, x0: np.ndarray, force_plan: np.ndarray, r_feet: np.ndarray, attitudes: np.ndarray | None = None
    ) -> np.ndarray:
        """Roll the discrete model forward under ``force_plan`` (N, 4, 3): states x_1..x_N
        (N, 13). ``attitudes``: linearisation yaws (N,) or (roll, pitch, yaw) rows (N, 3)
        (default: x0's yaw, zero roll and pitch, for all steps)."""
        x = self._check_array(x0, (STATE_DIM,), "x0").copy()
        u = self._check_array(force_plan, (self._N, N_FEET, 3), "force_plan")
        r = self._broadcast_r(r_feet)
        if attitudes is None:
            attitudes = np.full(self._N, x[2])
        att = self._attitude_rows(attitudes)
        out = np.empty((self._N, STATE_DIM))
        for k in range(self._N):
            Ad, Bd = self.discrete_dynamics(float(att[k, 2]), r[k], float(att[k, 0]), float(att[k, 1]))
            x = Ad @ x + Bd @ u[k].reshape(-1)
            out[k] = x
        return out

    # ---------------------------------------------------------------------------- solve ---
    def solve(
        self, x0: np.ndarray, x_ref: np.ndarray, r_feet: np.ndarray, contacts: np.ndarray
    ) -> MPCSolution:
        """Plan ground reaction forces over the horizon, paper eq. (5).

        Args:
            x0: (13,) current state [rpy, p, ω world, v, g] (g must equal ``config.gravity``),
                or (12,) without the gravity state.
            x_ref: (horizon, 12) or (horizon, 13) desired states x_1..x_N (a 13th column is
                ignored).
            r_feet: (4, 3) foot positions minus CoM in the world frame, the same for every
                step, or (horizon, 4, 3) per step (planned footholds).
            contacts: (horizon, 4) scheduled contact per step and foot, 0 or 1.

        Returns:
            MPCSolution. On a solver failure (``success`` False) ``force_plan`` is the
            solver's last iterate made admissible (normal forces clipped to [f_min, f_max],
            tangential ones to the pyramid; non-finite values replaced by an equal share of the
            weight), so that it is safe to apply while the caller falls back.

        Raises:
            ValueError: on wrong shapes, non-finite values, contacts not 0/1, or a gravity
                state that differs from ``config.gravity``.
        """
        t0 = time.perf_counter()
        N = self._N
        x0 = self._fast_array(x0, "x0")
        if x0.shape == (REF_DIM,):
            x0 = np.append(x0, self.config.gravity)
        elif x0.shape != (STATE_DIM,):
            raise ValueError(f"x0 has shape {x0.shape}: expected (13,) or (12,)")
        x_ref = self._fast_array(x_ref, "x_ref")
        if x_ref.ndim != 2 or x_ref.shape[0] != N or x_ref.shape[1] not in (REF_DIM, STATE_DIM):
            raise ValueError(f"x_ref has shape {x_ref.shape}: expected ({N}, 12) or ({N}, 13)")
        r_feet = self._fast_array(r_feet, "r_feet")
        if r_feet.shape == (N_FEET, 3):
            self._r_buf[:] = r_feet
            r_feet = self._r_buf
        elif r_feet.shape != (N, N_FEET, 3):
            raise ValueError(f"r_feet has shape {r_feet.shape}: expected (4, 3) or ({N}, 4, 3)")
        contacts = self._fast_array(contacts, "contacts")
        if contacts.shape != (N, N_FEET):
            raise ValueError(f"contacts has shape {contacts.shape}: expected ({N}, 4)")
        self._check_gravity(x0)
        code = _check_inputs(x0, x_ref, r_feet, contacts)
        if code != 0:
            self._raise_input(code, x0, contacts)
        qp = PyramidQP(*_build_qp(x0, x_ref, r_feet, contacts, self._ref_mode, self._roll_pitch, self._prm))
        res: QPResult = self.backend.solve(qp)
        x = res.x
        if not res.found:
            c = self.config
            _fallback(x, qp.step, contacts, c.mu, c.f_min, c.f_max, self._weight)
        plan = np.zeros((N, N_FEET, 3))
        scatter_blocks(x, qp.step, qp.foot, plan)
        n = qp.g.shape[0]
        return MPCSolution(
            forces=plan[0].copy(),
            force_plan=plan,
            success=res.found,
            status=res.status if n else "no foot in contact",
            solve_time_s=time.perf_counter() - t0,
            iterations=res.iterations,
            n_variables=n,
        )

    def reset(self) -> None:
        """Forget everything carried between solves (the backend's warm start and cached
        solvers), so that the next solves match a fresh planner exactly."""
        self.backend.reset()

    # ---------------------------------------------------------------------------- checks --
    @staticmethod
    def _fast_array(value, name: str) -> np.ndarray:
        if type(value) is np.ndarray and value.dtype == np.float64 and value.flags.c_contiguous:
            return value
        try:
            return np.ascontiguousarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} = {value!r}: expected an array of numbers") from exc

    def _check_gravity(self, x0: np.ndarray) -> None:
        g = self.config.gravity
        if abs(x0[12] - g) > 1e-6 * g:
            raise ValueError(
                f"x0[12] = {x0[12]!r}: expected the gravity state {g!r} "
                "(MPCConfig.gravity; positive, as dv/dt = Σf/m − [0, 0, g])"
            )

    def _raise_input(self, code: int, x0: np.ndarray, contacts: np.ndarray) -> None:
        if code == _BAD_X0:
            text = np.array2string(x0, precision=4, max_line_width=100000)
            raise ValueError(f"x0 = {text}: expected finite numbers")
        if code == _BAD_XREF:
            raise ValueError("x_ref: expected finite numbers in its first 12 columns")
        if code == _BAD_RFEET:
            raise ValueError("r_feet: expected finite numbers")
        bad = contacts[(contacts != 0) & (contacts != 1)]
        raise ValueError(f"contacts contain {bad[:3]!r}: expected 0 or 1")

    def _validate(self, x0, x_ref, r_feet, contacts):
        """Shape and value checks shared by the helper methods (not the hot path)."""
        N = self._N
        x0 = self._fast_array(x0, "x0")
        if x0.shape == (REF_DIM,):
            x0 = np.append(x0, self.config.gravity)
        if x0.shape != (STATE_DIM,):
            raise ValueError(f"x0 has shape {x0.shape}: expected (13,) or (12,)")
        x_ref = self._fast_array(x_ref, "x_ref")
        if x_ref.ndim != 2 or x_ref.shape[0] != N or x_ref.shape[1] not in (REF_DIM, STATE_DIM):
            raise ValueError(f"x_ref has shape {x_ref.shape}: expected ({N}, 12) or ({N}, 13)")
        r = np.ascontiguousarray(self._broadcast_r(r_feet))
        contacts = self._fast_array(contacts, "contacts")
        if contacts.shape != (N, N_FEET):
            raise ValueError(f"contacts has shape {contacts.shape}: expected ({N}, 4)")
        code = _check_inputs(x0, x_ref, r, contacts)
        if code != 0:
            self._raise_input(code, x0, contacts)
        self._check_gravity(x0)
        return x0, x_ref, r, contacts

    def _broadcast_r(self, r_feet) -> np.ndarray:
        N = self._N
        r = self._fast_array(r_feet, "r_feet")
        if r.shape == (N_FEET, 3):
            r = np.broadcast_to(r, (N, N_FEET, 3))
        elif r.shape != (N, N_FEET, 3):
            raise ValueError(f"r_feet has shape {r.shape}: expected (4, 3) or ({N}, 4, 3)")
        if not np.all(np.isfinite(r)):
            raise ValueError("r_feet: expected finite numbers")
        return r

    @staticmethod
    def _check_scalar(value, name: str) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name} = {value!r}: expected a number") from exc
        if not math.isfinite(v):
            raise ValueError(f"{name} = {value!r}: expected a finite number")
        return v

    def _check_array(self, value, shape: tuple, name: str) -> np.ndarray:
        a = self._fast_array(value, name)
        if a.shape != shape:
            raise ValueError(f"{name} has shape {a.shape}: expected {shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: expected finite numbers")
        return a


__all__ = ["MPCConfig", "MPCSolution", "ConvexMPC", "STATE_DIM", "REF_DIM"]
