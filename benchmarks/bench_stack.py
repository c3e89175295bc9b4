"""Full-stack speed: MPC trot and QP trot (estimator, contact detection, noise on) next to
bare physics, measured in one run, plus MPC and balance-QP solve-time percentiles and a
per-stage breakdown of the 1 kHz tick.

    python benchmarks/bench_stack.py [--seconds 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from cheetah3_gym.runner import RunSpec, run_flat  # noqa: E402
from cheetah3_gym.simulator import Simulator  # noqa: E402
from controllers.locomotion import LocomotionConfig, LocomotionController  # noqa: E402


def bare_physics(seconds: float) -> float:
    sim = Simulator()
    sim.reset(seed=0)
    m, d = sim.model, sim.data
    n = int(seconds / m.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return seconds / (time.perf_counter() - t0)


def stack(controller: str, seconds: float):
    spec = RunSpec(controller=controller, gait="trot", speed=1.0 if controller == "mpc" else 0.5,
                   duration=seconds + 2.0, seed=0)
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller=controller, gait="stand"))
    m = run_flat(spec, sim=sim, controller=ctrl)
    return m, ctrl


def breakdown(seconds: float) -> dict[str, float]:
    """Mean µs per 1 ms tick spent in physics+leg loop vs the locomotion controller."""
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    r = sim.reset(seed=0)
    ctrl.reset(r)
    ctrl.set_command(1.0)
    n = int(seconds * 1000)
    t_ctrl = t_sim = 0.0
    for _ in range(n):
        t0 = time.perf_counter()
        cmd = ctrl.step(r)
        t1 = time.perf_counter()
        r = sim.step(cmd)
        t2 = time.perf_counter()
        t_ctrl += t1 - t0
        t_sim += t2 - t1
    return {"controller_us": t_ctrl / n * 1e6, "simulator_us": t_sim / n * 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    stack("mpc", 0.5)  # compile the numba kernels
    bare = bare_physics(args.seconds)
    m_mpc, c_mpc = stack("mpc", args.seconds)
    m_qp, c_qp = stack("qp", args.seconds)
    parts = breakdown(min(args.seconds, 3.0))
    print(f"bare MuJoCo physics (4.5 kHz)         : {bare:6.2f} x real time")
    print(f"full stack, MPC trot 1.0 m/s          : {m_mpc.realtime_factor:6.2f} x real time "
          f"({m_mpc.realtime_factor / bare:5.1%} of bare physics)")
    print(f"full stack, QP trot 0.5 m/s           : {m_qp.realtime_factor:6.2f} x real time "
          f"({m_qp.realtime_factor / bare:5.1%} of bare physics)")
    mpc_t = np.array(c_mpc.mpc_solve_times) * 1e3
    qp_t = np.array(c_qp.qp_solve_times) * 1e3
    print(f"MPC solve ms  median {np.median(mpc_t):.3f}  p90 {np.percentile(mpc_t, 90):.3f}  "
          f"p99 {np.percentile(mpc_t, 99):.3f}  (n = {mpc_t.size})")
    print(f"QP solve ms   median {np.median(qp_t):.3f}  p90 {np.percentile(qp_t, 90):.3f}  "
          f"p99 {np.percentile(qp_t, 99):.3f}  (n = {qp_t.size})")
    print(f"per tick: controller {parts['controller_us']:.0f} us, simulator (4-5 physics steps + "
          f"leg kernel + sensors) {parts['simulator_us']:.0f} us")


if __name__ == "__main__":
    main()
