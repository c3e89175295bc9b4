"""QP solver backends of the force controllers, kept apart from the formulations.

The formulations build the problems from the paper's equations: the convex MPC's condensed
QP of eq. (5) (``controllers.convex_mpc``) and the balance QP of eq. (4)
(``controllers.balance_qp``). A backend solves one and reports how it went in a
:class:`QPResult` (found or not, status, iterations, time), as qpsolvers' ``Solution`` does:

========================================  ================================================================
``active_set.ActiveSetQP``                eq. (5) by a dense Goldfarb–Idnani dual active-set method
                                          (numba): the exact optimum, the MPC's default
``osqp_mpc.OSQPCondensed``                eq. (5) by OSQP: one solver per problem size, warm-started
                                          from the previous plan shifted by one horizon step
``active_set_balance.ActiveSetBalance``   eq. (4) by the same method over the stance feet's forces
                                          (swing feet 0): the exact optimum, the default of
                                          ``BalanceConfig.solver`` (the stack's with ``controller="qp"``),
                                          called from the controller's compiled tick
``osqp_balance.OSQPBalance``              eq. (4) by OSQP: one 12-variable problem built once, updated
                                          in place and warm-started every tick (the MPC's limb motions
                                          and fallbacks: ``LocomotionConfig.balance_solver="auto"``)
========================================  ================================================================

Each backend has ``solve(problem) -> QPResult``, which never raises on numerical trouble
(``found`` False, ``status`` says why), and ``reset()``, which forgets everything carried
between solves (warm starts), so that the next solves match a fresh backend exactly.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
from numba import njit


class PyramidQP(NamedTuple):
    """The condensed MPC problem of eq. (5) as the backends see it::

        min ½ Uᵀ H U + gᵀ U   s.t.  |f_x|, |f_y| ≤ μ f_z,  f_min ≤ f_z ≤ f_max  per block

    over the stance forces U = (f_0, f_1, ...), one block f_b = (f_x, f_y, f_z) (world
    frame, N) per foot in scheduled contact at a horizon step; μ, f_min and f_max are the
    backend's. Blocks are ordered by step, then foot."""

    H: np.ndarray
    """(n, n) Hessian, symmetric positive definite, n = 3 × number of blocks."""
    g: np.ndarray
    """(n,) gradient."""
    step: np.ndarray
    """(n / 3,) int64: the horizon step of each block."""
    foot: np.ndarray
    """(n / 3,) int64: the foot (0–3: FR, FL, HR, HL) of each block."""


class QPResult(NamedTuple):
    """Outcome of one backend solve."""

    x: np.ndarray
    """The optimum; when not ``found``, the solver's last iterate (possibly non-finite, or
    None when the solver raised)."""
    found: bool
    """True when the solver reports an optimum (within its tolerance) with finite values."""
    status: str
    """The solver's status text (``"solved"``, ``"maximum iterations reached"``, ...)."""
    iterations: int
    """Active-set changes, or OSQP ADMM iterations."""
    solve_time_s: float
    """Wall time of the backend's solve (update, warm start, solve), s."""


class PyramidBackend(Protocol):
    """What the MPC asks of a backend of ``PyramidQP`` (``active_set.ActiveSetQP``,
    ``osqp_mpc.OSQPCondensed``)."""

    def solve(self, qp: PyramidQP) -> QPResult:
        """The optimum of ``qp`` (or why there is none); may overwrite ``qp.H`` and ``qp.g``."""
        ...

    def reset(self) -> None:
        """Forget everything carried between solves."""
        ...


@njit(cache=True)
def scatter_blocks(v, step, foot, out):
    """Per-block values into a horizon table: ``out[step[b], foot[b], :] = v[w b : w (b + 1)]``
    with w = ``out.shape[2]`` (3 for forces, 5 for OSQP's constraint duals). Entries of
    ``out`` without a block are left as they are."""
    w = out.shape[2]
    for b in range(step.shape[0]):
        for r in range(w):
            out[step[b], foot[b], r] = v[w * b + r]


__all__ = ["PyramidBackend", "PyramidQP", "QPResult", "scatter_blocks"]
