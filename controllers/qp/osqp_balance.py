"""OSQP backend for the balance QP of eq. (4) (``controllers.balance_qp``).

OSQP 1.x solves ``min ½ Fᵀ P F + qᵀ F  s.t.  l ≤ C F ≤ u`` over the 12 foot forces. The
problem is set up once, with a dense, explicit upper-triangular pattern for ``P`` (78
entries, exact zeros kept) and a constant ``C`` of 28 rows: rows 0–11 bound each force
component (f_min ≤ f_z ≤ f_max for a stance foot, all three components 0 for a swing foot),
rows 12–27 are the friction pyramid (f_x − μ f_z ≤ 0, f_x + μ f_z ≥ 0, f_y − μ f_z ≤ 0,
f_y + μ f_z ≥ 0 per foot). Each ``solve`` updates ``Px`` and ``q`` in place, ``l`` and ``u``
only when the contact pattern changes (one precomputed pair per pattern), and warm-starts from
the previous solution.

OSQP's extension object is called directly (saving ≈ 10 µs of Python bookkeeping in the
``osqp.OSQP`` wrapper per call), with the public API as a fallback. ρ adaptation runs on a
fixed iteration interval, so equal inputs give bitwise-equal forces.
"""

from __future__ import annotations

import time

import numpy as np
import osqp
import scipy.sparse as sp

from cheetah3_gym.controllers.linalg import all_finite
from cheetah3_gym.controllers.qp import QPResult

_INF = 1e30  # OSQP_INFTY: OSQP treats bounds beyond this as infinite.
_SOLVED = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))


class OSQPBalance:
    """OSQP backend of eq. (4): ``solve(Px, q, mask) -> QPResult`` (module docstring).

    Args (keyword only): the friction coefficient ``mu`` and normal-force bounds ``f_min``,
    ``f_max`` (N), and OSQP's ``eps_abs``, ``eps_rel``, ``max_iter`` and
    ``check_termination`` (ρ adapts every ``5 × check_termination`` iterations). Not
    thread-safe."""

    def __init__(
        self,
        *,
        mu: float,
        f_min: float,
        f_max: float,
        eps_abs: float,
        eps_rel: float,
        max_iter: int,
        check_termination: int,
    ) -> None:
        # P: dense upper triangle in CSC order (column j holds rows 0..j), 78 explicit entries.
        p_rows = np.concatenate([np.arange(j + 1) for j in range(12)])
        p_indptr = np.concatenate([[0], np.cumsum(np.arange(1, 13))])
        P0 = sp.csc_matrix((np.ones(78), p_rows, p_indptr), shape=(12, 12))
        C = np.zeros((28, 12))
        C[:12, :12] = np.eye(12)
        for i in range(4):
            r0, x, y, z = 12 + 4 * i, 3 * i, 3 * i + 1, 3 * i + 2
            C[r0, x], C[r0, z] = 1.0, -mu
            C[r0 + 1, x], C[r0 + 1, z] = 1.0, mu
            C[r0 + 2, y], C[r0 + 2, z] = 1.0, -mu
            C[r0 + 3, y], C[r0 + 3, z] = 1.0, mu
        # Bounds for each of the 16 contact patterns (bit i = foot i in stance).
        self._bounds: list[tuple[np.ndarray, np.ndarray]] = []
        for mask in range(16):
            lo, hi = np.zeros(28), np.zeros(28)
            for i in range(4):
                r0 = 12 + 4 * i
                lo[r0 : r0 + 4] = (-_INF, 0.0, -_INF, 0.0)
                hi[r0 : r0 + 4] = (0.0, _INF, 0.0, _INF)
                if mask >> i & 1:
                    lo[3 * i : 3 * i + 3] = (-_INF, -_INF, f_min)
                    hi[3 * i : 3 * i + 3] = (_INF, _INF, f_max)
            self._bounds.append((lo, hi))
        settings = dict(
            verbose=False,
            polishing=False,
            warm_starting=True,
            eps_abs=float(eps_abs),
            eps_rel=float(eps_rel),
            max_iter=int(max_iter),
            check_termination=int(check_termination),
            # A fixed ρ-adaptation interval keeps results deterministic (OSQP's
            # default, 0, adapts on a wall-clock schedule).
            adaptive_rho_interval=5 * int(check_termination),
        )
        self._osqp = osqp.OSQP()
        lo, hi = self._bounds[0]
        self._osqp.setup(P0, np.zeros(12), sp.csc_matrix(C), lo, hi, **settings)
        self._mask = 0
        self._y_zero = np.zeros(28)
        self._status_text: dict[int, str] = {}
        # The extension object behind osqp.OSQP: calling it directly saves ≈ 10 µs per tick of
        # Python bookkeeping in the wrapper (namespace building, derivative caches). Fall back
        # to the public API if a future osqp release hides it.
        raw = getattr(self._osqp, "_solver", None)
        self._raw = (
            raw
            if all(
                hasattr(raw, a) for a in ("update_data_vec", "update_data_mat", "solve", "info", "solution")
            )
            else None
        )

    def solve(self, Px: np.ndarray, q: np.ndarray, mask: int) -> QPResult:
        """Solve with P's upper triangle ``Px`` (78,) in CSC order, ``q`` (12,) and the
        bounds of contact pattern ``mask`` (bit i = foot i in stance). Never raises: an
        exception inside OSQP gives ``found`` False and its text in ``status``."""
        t0 = time.perf_counter()
        try:
            raw = self._raw
            if raw is not None:
                # Positional arguments: pybind11 parses keywords about 1 µs slower per call.
                if mask != self._mask:
                    lo, hi = self._bounds[mask]
                    raw.update_data_vec(q, lo, hi)  # (q, l, u)
                else:
                    raw.update_data_vec(q, None, None)
                raw.update_data_mat(Px, None, None, None)  # (P_x, P_i, A_x, A_i)
                self._mask = mask
                raw.solve()
                info = raw.info
                status_val, iterations = info.status_val, info.iter
                status = self._status_text.get(status_val)
                if status is None:  # the text of a code never changes: look it up once
                    status = self._status_text[status_val] = str(info.status)
                x = raw.solution.x
            else:
                if mask != self._mask:
                    lo, hi = self._bounds[mask]
                    self._osqp.update(q=q, l=lo, u=hi, Px=Px)
                else:
                    self._osqp.update(q=q, Px=Px)
                self._mask = mask
                res = self._osqp.solve(raise_error=False)
                status_val, status, iterations = res.info.status_val, str(res.info.status), res.info.iter
                x = res.x
            found = status_val in _SOLVED
            if found:
                if x.shape != (12,) or not all_finite(x):
                    found, status = False, f"{status} (non-finite solution)"
        except Exception as exc:  # numerical trouble must never raise inside an episode
            self._mask = -1  # force a bounds update next time
            x, found, status, iterations = None, False, f"solver error: {type(exc).__name__}: {exc}", 0
        return QPResult(x, found, status, int(iterations), time.perf_counter() - t0)

    def restart(self, x: np.ndarray) -> None:
        """Warm-start the next solve from ``x`` (12,) with zero duals (after a failure)."""
        try:
            self._osqp.warm_start(x=x.copy(), y=self._y_zero)
        except Exception:  # pragma: no cover - defensive
            pass

    def reset(self) -> None:
        """Forget the warm start (zero primal and dual)."""
        self._osqp.warm_start(x=np.zeros(12), y=np.zeros(28))


__all__ = ["OSQPBalance"]
