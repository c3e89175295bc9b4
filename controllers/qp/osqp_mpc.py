"""OSQP backend for the MPC's condensed QP of eq. (5) (``PyramidQP``).

OSQP 1.x solves ``min ½ Uᵀ P U + qᵀ U  s.t.  l ≤ C U ≤ u`` by ADMM. The problem reaches it
with the objective scaled by 1/α (a unit force weight; no effect on the optimum), which puts
its tolerances on a newton scale. ``C`` holds five rows per block (the four faces of the
friction pyramid, f_x ∓ μ f_z and f_y ∓ μ f_z, and the bounds f_min ≤ f_z ≤ f_max).

One solver is kept per problem size (number of stance foot-steps), set up on first use with
the actual P, so that OSQP's scaling fits the problem, and later updated in place
(``update(Px=..., q=...)``); the least recently used one goes when ``cache_size`` are held.
Each solve warm-starts from the previous optimum and its duals shifted by one horizon step;
a foot-step without a predecessor starts from an equal share of the weight and zero duals.
About 0.25 ms a trot solve here, dominated by OSQP's refactorisation
(benchmarks/bench_mpc.py).
"""

from __future__ import annotations

import time

import numpy as np
import osqp
import scipy.sparse as sp
from numba import njit

from cheetah3_gym.controllers.qp import PyramidQP, QPResult, scatter_blocks

_N_FEET = 4
_OSQP_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)


class OSQPCondensed:
    """OSQP backend: ``solve(PyramidQP) -> QPResult`` (module docstring).

    Args (keyword only): ``horizon`` (steps of the problems' tables), the friction
    coefficient ``mu`` and normal-force bounds ``f_min``, ``f_max`` (N) of every block, the
    robot's ``weight`` m g (N, for the warm start of new foot-steps), ``cost_scale`` (the
    factor on H and g, 1/α), OSQP's ``eps_abs``, ``eps_rel``, ``max_iter``,
    ``check_termination`` and ``adaptive_rho_interval``, and ``cache_size`` (solvers kept).
    """

    def __init__(
        self,
        *,
        horizon: int,
        mu: float,
        f_min: float,
        f_max: float,
        weight: float,
        cost_scale: float,
        eps_abs: float,
        eps_rel: float,
        max_iter: int,
        check_termination: int,
        adaptive_rho_interval: int,
        cache_size: int,
    ) -> None:
        self._N = int(horizon)
        self._mu, self._f_min, self._f_max = float(mu), float(f_min), float(f_max)
        self._weight = float(weight)
        self._scale = float(cost_scale)
        self._settings = dict(
            verbose=False,
            polishing=False,
            warm_starting=True,
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=int(max_iter),
            check_termination=int(check_termination),
            adaptive_rho_interval=int(adaptive_rho_interval),
        )
        self._cache_size = int(cache_size)
        self._solvers: dict[int, tuple] = {}  # blocks -> (solver, rows, cols), LRU order
        self._prev_plan: np.ndarray | None = None  # (N, 4, 3) last optimum per step and foot
        self._prev_y: np.ndarray | None = None  # (N, 4, 5) its constraint duals
        self._prev_contacts: np.ndarray | None = None  # (N, 4) its blocks, 0/1

    def solve(self, qp: PyramidQP) -> QPResult:
        """Update (or set up) the solver of this size, warm-start and solve; never raises on
        a failed solve (``found`` False; the iterate, or NaN where OSQP gave none)."""
        t0 = time.perf_counter()
        N = self._N
        n = qp.g.size
        contacts = np.zeros((N, _N_FEET))
        contacts[qp.step, qp.foot] = 1.0
        if n == 0:
            self._prev_plan = np.zeros((N, _N_FEET, 3))
            self._prev_contacts = contacts
            self._prev_y = np.zeros((N, _N_FEET, 5))
            return QPResult(np.zeros(0), True, "solved", 0, time.perf_counter() - t0)
        solver = self._solver_for(qp.H, qp.g)
        if self._prev_plan is None:
            solver.warm_start(x=np.zeros(n), y=np.zeros(5 * (n // 3)))
        else:
            x_ws = np.empty(n)
            y_ws = np.empty(5 * (n // 3))
            _shift_guess(
                self._prev_plan,
                self._prev_y,
                self._prev_contacts,
                qp.step,
                qp.foot,
                contacts,
                self._weight,
                x_ws,
                y_ws,
            )
            solver.warm_start(x=x_ws, y=y_ws)
        res = solver.solve(raise_error=False)
        x = res.x
        ok = res.info.status_val == _OSQP_SOLVED and x is not None and np.all(np.isfinite(x))
        x = np.array(x, dtype=float) if x is not None else np.full(n, np.nan)
        if ok:
            self._prev_plan = np.zeros((N, _N_FEET, 3))
            scatter_blocks(x, qp.step, qp.foot, self._prev_plan)
            self._prev_contacts = contacts
            self._prev_y = np.zeros((N, _N_FEET, 5))
            scatter_blocks(res.y, qp.step, qp.foot, self._prev_y)
        else:
            self._prev_plan = None
        return QPResult(x, bool(ok), str(res.info.status), int(res.info.iter), time.perf_counter() - t0)

    def reset(self) -> None:
        """Forget the warm start and the cached solvers (with their adapted step sizes)."""
        self._solvers.clear()
        self._prev_plan = None
        self._prev_contacts = None
        self._prev_y = None

    def _solver_for(self, H: np.ndarray, g: np.ndarray):
        """The cached solver for this size with P, q set (set up on first use)."""
        n = g.size
        nb = n // 3
        s = self._scale
        entry = self._solvers.pop(nb, None)
        if entry is None:
            rows, cols = np.tril_indices(n)  # row-major lower = column-major upper
            # Upper-triangular CSC pattern with every entry kept (exact zeros included).
            indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
            P = sp.csc_matrix((H[rows, cols] * s, cols, indptr), shape=(n, n))
            mu = self._mu
            blk = np.array(
                [[1.0, 0.0, -mu], [1.0, 0.0, mu], [0.0, 1.0, -mu], [0.0, 1.0, mu], [0.0, 0.0, 1.0]]
            )
            C = sp.block_diag([sp.csc_matrix(blk)] * nb, format="csc")
            inf = np.inf
            lo = np.tile([-inf, 0.0, -inf, 0.0, self._f_min], nb)
            hi = np.tile([0.0, inf, 0.0, inf, self._f_max], nb)
            solver = osqp.OSQP()
            solver.setup(P=P, q=g * s, A=C, l=lo, u=hi, **self._settings)
            entry = (solver, rows, cols)
            if len(self._solvers) >= self._cache_size:
                self._solvers.pop(next(iter(self._solvers)))
        else:
            solver, rows, cols = entry
            solver.update(Px=H[rows, cols] * s, q=g * s)
        self._solvers[nb] = entry  # most recently used last
        return solver


@njit(cache=True)
def _shift_guess(prev_plan, prev_y, prev_contacts, blk_step, blk_foot, contacts, weight, x, y):
    """Warm start: the previous plan and duals shifted by one step; a foot-step without a
    predecessor gets an equal share of the weight and zero duals."""
    N = contacts.shape[0]
    for b in range(blk_step.shape[0]):
        k = blk_step[b]
        f = blk_foot[b]
        if k + 1 < N and prev_contacts[k + 1, f] != 0.0:
            for r in range(3):
                x[3 * b + r] = prev_plan[k + 1, f, r]
            for r in range(5):
                y[5 * b + r] = prev_y[k + 1, f, r]
        else:
            cnt = 0.0
            for ff in range(_N_FEET):
                cnt += contacts[k, ff]
            x[3 * b] = 0.0
            x[3 * b + 1] = 0.0
            x[3 * b + 2] = weight / cnt
            for r in range(5):
                y[5 * b + r] = 0.0


__all__ = ["OSQPCondensed"]
