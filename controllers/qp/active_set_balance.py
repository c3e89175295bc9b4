"""Goldfarb–Idnani backend for the balance QP of eq. (4) (``controllers.balance_qp``).

The balance QP ``min ½ Fᵀ P F + qᵀ F`` over the 12 foot forces has exactly the constraints
the MPC's active-set kernel (``controllers.qp.active_set``) is written for: per stance foot
f_min ≤ f_z ≤ f_max and the four faces of the friction pyramid, a block of three forces each,
and zero forces on the swing feet. So the swing feet's variables are left out (their forces
are exactly 0) and the stance feet's 3n × 3n block of P is handed to ``solve_scaled``, which
starts from the unconstrained optimum and ends at the exact optimum (no tolerance, no warm
start, no state between solves: equal inputs give bitwise-equal forces). A tick of the QP
trot at 0.5 m/s has 6 variables (two stance feet) and a feasible unconstrained optimum (no
active-set change): about 5 µs a call (benchmarks/bench_balance_qp.py); problems whose
pyramid or bounds bind take up to about 10 changes.

``solve_stance`` is the kernel, which ``BalanceController`` calls from its own compiled tick;
:class:`ActiveSetBalance` wraps it with the interface of ``osqp_balance.OSQPBalance``
(``solve(Px, q, mask)``, with P's upper triangle in OSQP's CSC order).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from cheetah3_gym.controllers.linalg import all_finite
from cheetah3_gym.controllers.qp import QPResult
from cheetah3_gym.controllers.qp.active_set import STATUS_TEXT as _KERNEL_STATUS
from cheetah3_gym.controllers.qp.active_set import solve_scaled

_NON_FINITE = 4
"""Status code: P or q holds a NaN or inf, or the solve gave a non-finite force."""

STATUS_TEXT = {**_KERNEL_STATUS, _NON_FINITE: "non-finite problem data or solution"}
"""Status text of each status code of :func:`solve_stance` (0: ``"solved"``)."""


class ActiveSetBalance:
    """Goldfarb–Idnani backend of eq. (4): ``solve(Px, q, mask) -> QPResult`` (module
    docstring).

    Args (keyword only): the friction coefficient ``mu``, the normal-force bounds ``f_min``,
    ``f_max`` (N) and ``max_iter``, the cap on active-set changes (it only stops runaways)."""

    def __init__(self, *, mu: float, f_min: float, f_max: float, max_iter: int) -> None:
        self.mu, self.f_min, self.f_max = float(mu), float(f_min), float(f_max)
        self.max_iter = int(max_iter)
        self._stance = [np.array([bool(mask >> i & 1) for i in range(4)]) for mask in range(16)]

    def solve(self, Px: np.ndarray, q: np.ndarray, mask: int) -> QPResult:
        """Solve with P's upper triangle ``Px`` (78,) in CSC order, ``q`` (12,) and contact
        pattern ``mask`` (bit i = foot i in stance). Never raises on numerical trouble:
        ``found`` False and ``status`` says why, ``x`` is then all NaN on the stance feet."""
        t0 = time.perf_counter()
        x = np.empty(12)
        status, changes = solve_stance(
            Px, q, self._stance[mask], self.mu, self.f_min, self.f_max, self.max_iter, x
        )
        return QPResult(x, status == 0, STATUS_TEXT[status], int(changes), time.perf_counter() - t0)

    def restart(self, x: np.ndarray) -> None:
        """Nothing to restart: the method keeps no state between solves."""

    def reset(self) -> None:
        """Nothing to forget: the method keeps no state between solves."""


@njit(cache=True)
def solve_stance(Px, q, stance, mu, f_min, f_max, max_iter, x):
    """The optimum of ``min ½ Fᵀ P F + qᵀ F`` (eq. 4) into ``x`` (12,): the stance feet's
    forces within the friction pyramid and the normal-force bounds, the swing feet's 0.

    ``Px`` (78,) is P's upper triangle in CSC order (column j holds rows 0..j, as OSQP takes
    it), ``stance`` (4,) bool. Returns (status, changes), status 0 when solved; on any other
    status the stance feet's entries of ``x`` are NaN. Non-finite ``Px`` or ``q`` are refused
    (``_NON_FINITE``) before the solve."""
    for k in range(12):
        x[k] = 0.0
    if not all_finite(Px) or not all_finite(q):
        for i in range(4):
            if stance[i]:
                for k in range(3):
                    x[3 * i + k] = np.nan
        return _NON_FINITE, 0
    idx = np.empty(12, np.int64)
    n = 0
    for i in range(4):
        if stance[i]:
            for k in range(3):
                idx[n] = 3 * i + k
                n += 1
    H = np.empty((n, n))
    g = np.empty(n)
    for a in range(n):
        ia = idx[a]
        g[a] = q[ia]
        for c in range(a, n):
            ic = idx[c]  # ic >= ia: the entry (ia, ic) of column ic
            v = Px[ic * (ic + 1) // 2 + ia]
            H[a, c] = v
            H[c, a] = v
    xs = np.empty(n)
    status, changes = solve_scaled(H, g, mu, f_min, f_max, max_iter, xs)
    if status == 0 and not all_finite(xs):
        status = _NON_FINITE
    for a in range(n):
        x[idx[a]] = xs[a] if status == 0 else np.nan
    return status, changes


__all__ = ["ActiveSetBalance", "STATUS_TEXT", "solve_stance"]
