"""Dense dual active-set backend for the MPC's condensed QP of eq. (5) (``PyramidQP``).

The method is Goldfarb and Idnani's (Math. Programming 27, 1983), the algorithm of the
``quadprog`` package, in the form of Di Gaspero's QuadProg++, compiled with numba. It starts
from the unconstrained optimum −H⁻¹g, which is often feasible in steady gaits, adds the most
violated constraint at a time and drops those whose multipliers turn negative, and ends at
the exact optimum (no tolerance). The constraints are the six rows of each block (f_z ≥ f_min,
f_z ≤ f_max and the four faces of the friction pyramid, three nonzeros each), whose sparsity
the steps exploit; linearly dependent constraints are detected with a scale-free test. A
regular MPC QP of a trot takes 0–40 active-set changes, about 0.03 ms here
(benchmarks/bench_mpc.py). The solver keeps no state between solves.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from cheetah3_gym.controllers.linalg import cholesky_lower
from cheetah3_gym.controllers.qp import PyramidQP, QPResult

# Status codes of the kernels.
_OK = 0
_MAX_ITER = 1
_INFEASIBLE = 2
_NOT_PD = 3

STATUS_TEXT = {
    _OK: "solved",
    _MAX_ITER: "maximum iterations reached",
    _INFEASIBLE: "primal infeasible",
    _NOT_PD: "Hessian not positive definite",
}
"""Status text of each kernel status code."""


class ActiveSetQP:
    """Goldfarb–Idnani backend: ``solve(PyramidQP) -> QPResult`` (module docstring).

    Args: the friction coefficient ``mu`` and the normal-force bounds ``f_min``, ``f_max``
    (N) of every block, and ``max_iter``, the cap on active-set changes (it only stops
    runaways)."""

    def __init__(self, mu: float, f_min: float, f_max: float, max_iter: int) -> None:
        self._mu, self._f_min, self._f_max = float(mu), float(f_min), float(f_max)
        self._max_iter = int(max_iter)

    def solve(self, qp: PyramidQP) -> QPResult:
        """The optimum of ``qp``. ``qp.H`` and ``qp.g`` are scaled in place (a unit mean
        diagonal, which leaves the optimum unchanged)."""
        t0 = time.perf_counter()
        x = np.empty(qp.g.shape[0])
        status, changes = solve_scaled(qp.H, qp.g, self._mu, self._f_min, self._f_max, self._max_iter, x)
        return QPResult(x, status == _OK, STATUS_TEXT[status], int(changes), time.perf_counter() - t0)

    def reset(self) -> None:
        """Nothing to forget: the method keeps no state between solves."""


@njit(cache=True)
def solve_scaled(H, g, mu, f_min, f_max, max_iter, x):
    """:func:`active_set_qp` after scaling the objective to a unit mean diagonal (in place;
    no effect on the optimum). Returns (status, changes); an empty problem is solved. A
    Hessian that is not positive definite (its trace not positive included, which the
    scaling would otherwise flip into a maximisation) is refused with ``x`` all NaN."""
    n = g.shape[0]
    if n == 0:
        return _OK, 0
    tr = 0.0
    for i in range(n):
        tr += H[i, i]
    if not tr > 0.0:
        x[:] = np.nan
        return _NOT_PD, 0
    scale = n / tr
    for i in range(n):
        g[i] *= scale
        for j in range(n):
            H[i, j] *= scale
    status, changes = active_set_qp(H, g, mu, f_min, f_max, max_iter, x)
    if status == _NOT_PD:
        x[:] = np.nan
    return status, changes


@njit(cache=True)
def _constraint(t, mu, f_min, f_max):
    """Normal (n0, n1, n2) and offset c of constraint type t of a block: nᵀ f + c >= 0."""
    if t == 0:
        return 0.0, 0.0, 1.0, -f_min
    if t == 1:
        return 0.0, 0.0, -1.0, f_max
    if t == 2:
        return -1.0, 0.0, mu, 0.0
    if t == 3:
        return 1.0, 0.0, mu, 0.0
    if t == 4:
        return 0.0, -1.0, mu, 0.0
    return 0.0, 1.0, mu, 0.0


@njit(cache=True)
def _slacks(x, nb, mu, f_min, f_max, s):
    """s[6b + t] = nᵀ f_b + c for every constraint; returns the most negative value."""
    worst = 0.0
    for b in range(nb):
        fx = x[3 * b]
        fy = x[3 * b + 1]
        fz = x[3 * b + 2]
        mfz = mu * fz
        v0 = fz - f_min
        v1 = f_max - fz
        v2 = mfz - fx
        v3 = mfz + fx
        v4 = mfz - fy
        v5 = mfz + fy
        s[6 * b] = v0
        s[6 * b + 1] = v1
        s[6 * b + 2] = v2
        s[6 * b + 3] = v3
        s[6 * b + 4] = v4
        s[6 * b + 5] = v5
        worst = min(worst, v0, v1, v2, v3, v4, v5)
    return worst


@njit(cache=True)
def _delete_constraint(R, Jt, A, u, n, iq, drop):
    """Drop active constraint ``drop`` and restore R's triangularity (Givens). Returns new iq."""
    qq = -1
    for i in range(iq):
        if A[i] == drop:
            qq = i
            break
    for i in range(qq, iq - 1):
        A[i] = A[i + 1]
        u[i] = u[i + 1]
        for j in range(n):
            R[j, i] = R[j, i + 1]
    A[iq - 1] = A[iq]
    u[iq - 1] = u[iq]
    A[iq] = 0
    u[iq] = 0.0
    for j in range(iq):
        R[j, iq - 1] = 0.0
    iq -= 1
    if iq == 0:
        return iq
    for j in range(qq, iq):
        cc = R[j, j]
        ss = R[j + 1, j]
        h = math.hypot(cc, ss)
        if h == 0.0:
            continue
        cc /= h
        ss /= h
        R[j + 1, j] = 0.0
        if cc < 0.0:
            R[j, j] = -h
            cc = -cc
            ss = -ss
        else:
            R[j, j] = h
        xny = ss / (1.0 + cc)
        for k in range(j + 1, iq):
            t1 = R[j, k]
            t2 = R[j + 1, k]
            R[j, k] = t1 * cc + t2 * ss
            R[j + 1, k] = xny * (t1 + R[j, k]) - t2
        for k in range(n):
            t1 = Jt[j, k]
            t2 = Jt[j + 1, k]
            Jt[j, k] = t1 * cc + t2 * ss
            Jt[j + 1, k] = xny * (Jt[j, k] + t1) - t2
    return iq


@njit(cache=True)
def active_set_qp(H, g, mu, f_min, f_max, max_iter, x):
    """Goldfarb–Idnani dual active-set solve of min ½ xᵀHx + gᵀx s.t. the stance-foot
    constraints of eq. (5) (friction pyramid and normal-force bounds, 6 rows per block,
    ``PyramidQP``).

    H must be positive definite. Writes the optimum into ``x``; returns (status, changes).
    The code follows Goldfarb & Idnani (1983) in the form of Di Gaspero's QuadProg++, with the
    sparsity of the constraints (3 nonzeros each) exploited and a scale-free test for linearly
    dependent constraints.
    """
    n = H.shape[0]
    nb = n // 3
    m = 6 * nb
    tol = 1e-9 * max(1.0, f_max)

    # Cholesky H = L Lᵀ.
    L = np.zeros((n, n))
    if not cholesky_lower(H, L, n):
        return _NOT_PD, 0
    # Unconstrained optimum x = −H⁻¹ g.
    y = np.empty(n)
    for i in range(n):
        s = -g[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]
    slack = np.empty(m)
    if _slacks(x, nb, mu, f_min, f_max, slack) >= -tol:
        return _OK, 0

    # Jt = Jᵀ = L⁻¹ (rows of Jt are the columns of J = L⁻ᵀ).
    Jt = np.zeros((n, n))
    for i in range(n):
        inv = 1.0 / L[i, i]
        for k in range(i):
            lik = L[i, k]
            if lik != 0.0:
                for jj in range(k + 1):
                    Jt[i, jj] -= lik * Jt[k, jj]
        Jt[i, i] = 1.0
        for jj in range(i + 1):
            Jt[i, jj] *= inv

    R = np.zeros((n, n))
    d = np.empty(n)
    z = np.empty(n)
    r = np.empty(n + 1)
    u = np.zeros(n + 1)
    A = np.zeros(n + 1, np.int64)
    active = np.zeros(m, np.bool_)
    iq = 0
    changes = 0

    while True:
        # Step 1: choose the most violated constraint.
        _slacks(x, nb, mu, f_min, f_max, slack)
        ip = -1
        worst = -tol
        for i in range(m):
            if not active[i] and slack[i] < worst:
                worst = slack[i]
                ip = i
        if ip < 0:
            return _OK, changes
        blk = ip // 6
        o = 3 * blk
        n0, n1, n2, _c = _constraint(ip % 6, mu, f_min, f_max)
        u[iq] = 0.0
        A[iq] = ip
        # Step 2: step directions, until ip is added.
        while True:
            if changes >= max_iter:
                return _MAX_ITER, changes
            # d = Jᵀ n_p
            dn2 = 0.0
            for k in range(n):
                dk = Jt[k, o] * n0 + Jt[k, o + 1] * n1 + Jt[k, o + 2] * n2
                d[k] = dk
                dn2 += dk * dk
            # z = J₂ d₂ (primal direction), r = R⁻¹ d₁ (negative dual direction)
            for i in range(n):
                z[i] = 0.0
            zn = 0.0
            for k in range(iq, n):
                dk = d[k]
                zn += dk * dk
                if dk != 0.0:
                    for i in range(n):
                        z[i] += dk * Jt[k, i]
            for i in range(iq - 1, -1, -1):
                s = d[i]
                for jj in range(i + 1, iq):
                    s -= R[i, jj] * r[jj]
                r[i] = s / R[i, i]
            # Step lengths: t1 keeps the duals >= 0, t2 makes ip active.
            t1 = math.inf
            l_drop = -1
            for k in range(iq):
                if r[k] > 0.0:
                    ratio = u[k] / r[k]
                    if ratio < t1:
                        t1 = ratio
                        l_drop = A[k]
            t2 = math.inf
            if zn > 1e-12 * dn2:
                # zᵀ n_p = |d₂|² (= zn) > 0
                t2 = -slack[ip] / zn
                if t2 < 0.0:
                    t2 = math.inf
            t = min(t1, t2)
            if t == math.inf:
                return _INFEASIBLE, changes
            changes += 1
            for k in range(iq):
                u[k] -= t * r[k]
            u[iq] += t
            if t2 == math.inf:
                # Dual step only: drop l_drop.
                active[l_drop] = False
                iq = _delete_constraint(R, Jt, A, u, n, iq, l_drop)
                continue
            for i in range(n):
                x[i] += t * z[i]
            if t2 <= t1:
                # Full step: add ip (Givens rotations zero d[iq+1:], applied to J).
                for jj in range(n - 1, iq, -1):
                    cc = d[jj - 1]
                    ss = d[jj]
                    h = math.hypot(cc, ss)
                    if h == 0.0:
                        continue
                    d[jj] = 0.0
                    ss /= h
                    cc /= h
                    if cc < 0.0:
                        cc = -cc
                        ss = -ss
                        d[jj - 1] = -h
                    else:
                        d[jj - 1] = h
                    xny = ss / (1.0 + cc)
                    for k in range(n):
                        a1 = Jt[jj - 1, k]
                        a2 = Jt[jj, k]
                        Jt[jj - 1, k] = a1 * cc + a2 * ss
                        Jt[jj, k] = xny * (a1 + Jt[jj - 1, k]) - a2
                iq += 1
                for i in range(iq):
                    R[i, iq - 1] = d[i]
                active[ip] = True
                break
            # Partial step: drop l_drop, recompute the slack of ip and try again.
            active[l_drop] = False
            iq = _delete_constraint(R, Jt, A, u, n, iq, l_drop)
            slack[ip] = n0 * x[o] + n1 * x[o + 1] + n2 * x[o + 2] + _c


__all__ = ["ActiveSetQP", "STATUS_TEXT", "active_set_qp", "solve_scaled"]
