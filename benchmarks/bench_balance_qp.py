"""Balance QP (paper eq. 4) at 1 kHz: where its time goes, per backend.

Records the ``compute_trusted`` inputs of 2 s of the blind QP trot on OSQP (0.5 m/s, after
0.5 s; the active set's trot calls ``tick_forces``, the whole stage compiled), then replays
them through fresh ``BalanceController``s ``--repeats`` times, the two backends interleaved:
the whole call per tick with the active set (``controllers.qp.active_set_balance``, the
default: eq. 4's assembly, solve and projection in one compiled call) and with OSQP
(``controllers.qp.osqp_balance``), OSQP's own three calls (``update_data_vec``,
``update_data_mat``, which re-scales the problem and refactors the KKT matrix, and
``solve``), and the active-set kernel alone (``solve_stance``) on OSQP's problems, with
its active-set changes and the largest force difference to OSQP's solution.

    python benchmarks/bench_balance_qp.py [--repeats 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cheetah3_gym.controllers.balance_qp import BalanceConfig, BalanceController  # noqa: E402
from cheetah3_gym.controllers.interface import StackCommand  # noqa: E402
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController  # noqa: E402
from cheetah3_gym.controllers.qp.active_set_balance import solve_stance  # noqa: E402
from cheetah3_gym.plant.simulator import Simulator  # noqa: E402


def record(ticks: int = 2000, warmup: int = 500) -> list[tuple]:
    """The arguments of every ``compute_trusted`` call of a QP trot on OSQP (copies)."""
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller="qp", gait="trot", balance_solver="osqp"))
    reading = sim.reset(seed=0)
    ctrl.reset(reading)
    calls = []
    real = ctrl.balance.compute_trusted

    def spy(*args):
        calls.append(tuple(np.array(a, copy=True) for a in args))
        return real(*args)

    ctrl.balance.compute_trusted = spy
    command = StackCommand(0.5)
    for _ in range(warmup + ticks):
        reading = sim.step(ctrl.step(reading, command).command)
    return calls[warmup:]


class _TimedOSQP:
    """OSQP's extension object with its three per-tick calls timed."""

    def __init__(self, raw, totals):
        self._raw, self._t = raw, totals

    def _timed(self, k, fn, *args):
        t0 = time.perf_counter()
        fn(*args)
        self._t[k] += time.perf_counter() - t0

    def update_data_vec(self, *args):
        self._timed(0, self._raw.update_data_vec, *args)

    def update_data_mat(self, *args):
        self._timed(1, self._raw.update_data_mat, *args)

    def solve(self):
        self._timed(2, self._raw.solve)

    info = property(lambda self: self._raw.info)
    solution = property(lambda self: self._raw.solution)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    calls = record()
    n = len(calls)
    whole: dict[str, list[float]] = {"active_set": [], "osqp": []}
    parts = np.zeros(3)
    for _ in range(args.repeats):
        for solver, times in whole.items():
            ctrl = BalanceController(BalanceConfig(solver=solver))
            t0 = time.perf_counter()
            for a in calls:
                ctrl.compute_trusted(*a)
            times.append((time.perf_counter() - t0) / n)
        ctrl = BalanceController(BalanceConfig(solver="osqp"))
        ctrl.backend._raw = _TimedOSQP(ctrl.backend._raw, parts)
        for a in calls:
            ctrl.compute_trusted(*a)
    parts /= args.repeats * n
    # The active-set kernel alone on OSQP's problems (P, q after each OSQP tick).
    ctrl = BalanceController(BalanceConfig(solver="osqp"))
    cfg = ctrl.config
    t_as, changes, diff = [], [], 0.0
    x = np.empty(12)
    for a in calls:
        forces = ctrl.compute_trusted(*a).forces.reshape(12)
        t0 = time.perf_counter()
        _, ch = solve_stance(ctrl._Px, ctrl._q, a[-1], cfg.mu, cfg.f_min, cfg.f_max, cfg.max_iter, x)
        t_as.append(time.perf_counter() - t0)
        changes.append(ch)
        diff = max(diff, float(np.abs(x - forces).max()))
    w = {k: np.array(v) * 1e6 for k, v in whole.items()}
    print(f"{n} ticks of the QP trot replayed {args.repeats} times (µs per tick)")
    for solver, label in (("active_set", "active set"), ("osqp", "OSQP")):
        v = w[solver]
        name = f"compute_trusted (eq. 2-4, {label})"
        print(f"  {name:36s} {np.median(v):7.1f}  (min {v.min():.1f})")
    print(f"    OSQP update_data_vec (q, l, u)      {parts[0] * 1e6:7.1f}")
    print(f"    OSQP update_data_mat (P)            {parts[1] * 1e6:7.1f}  (re-scaling, KKT refactorisation)")
    print(f"    OSQP solve (ADMM)                   {parts[2] * 1e6:7.1f}")
    print(
        f"  active-set kernel on OSQP's QPs       {np.median(t_as) * 1e6:7.1f}  (kernel only; "
        f"{np.median(changes):.0f} changes median, {max(changes)} max; max |F - F_osqp| = {diff:.3f} N)"
    )


if __name__ == "__main__":
    main()
