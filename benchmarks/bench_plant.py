"""Plant speed: bare MuJoCo stepping vs the simulator with its leg loop and sensors.

Prints simulated seconds per wall second for each, and their ratio, measured in one run.
Run: python benchmarks/bench_plant.py [--seconds 5]
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402

from cheetah3_gym.plant.params import nominal_joint_angles  # noqa: E402
from cheetah3_gym.plant.records import LegCommand  # noqa: E402
from cheetah3_gym.plant.simulator import Simulator  # noqa: E402


def bare_physics(sim: Simulator, seconds: float) -> float:
    """Bare mj_step of the same model (same standing state, constant ctrl)."""
    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.data.qpos
    d.qvel[:] = sim.data.qvel
    d.act[:] = sim.data.act
    d.ctrl[:] = sim.data.ctrl
    n = int(seconds / m.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return seconds / (time.perf_counter() - t0)


def simulator_loop(sim: Simulator, seconds: float) -> float:
    cmd = LegCommand.joint_pd(nominal_joint_angles(), kp=400.0, kd=10.0)
    n = int(seconds * sim.config.control_rate)
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step(cmd)
    return seconds / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per measurement")
    args = ap.parse_args()
    sim = Simulator()
    sim.reset(seed=0)
    cmd = LegCommand.joint_pd(nominal_joint_angles(), kp=400.0, kd=10.0)
    for _ in range(500):  # settle, compile the kernels
        sim.step(cmd)
    bare = bare_physics(sim, args.seconds)
    full = simulator_loop(sim, args.seconds)
    print(f"bare MuJoCo (4.5 kHz)            : {bare:6.1f} x real time")
    print(f"simulator (leg loop + sensors)   : {full:6.1f} x real time")
    print(f"ratio simulator / bare           : {full / bare:6.2f}")


if __name__ == "__main__":
    main()
