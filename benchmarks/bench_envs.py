"""Environment speed: env steps per second for each task and residual mode, next to bare
physics, the simulator's leg loop and the reference controller alone, in one run.

Each environment runs ``--steps`` steps (50 Hz: 20 controller ticks a step) after a reset
and a warm-up; episodes that end are reset and the reset time is counted. Real-time factor
= simulated seconds / wall seconds.

Run: python benchmarks/bench_envs.py [--steps 200] [--json]
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from cheetah3_gym.params import nominal_joint_angles  # noqa: E402
from cheetah3_gym.records import LegCommand  # noqa: E402
from cheetah3_gym.simulator import Simulator  # noqa: E402

TASKS = {
    "treadmill": ("envs.treadmill", "TreadmillEnv", {}),
    "stairs": ("envs.stairs", "StairsEnv", {}),
    "rope-pull": ("envs.rope_pull", "RopePullEnv", {}),
    "rope-pull-stairs": ("envs.rope_pull", "RopePullEnv", {"terrain": "stairs"}),
}
RESIDUALS = (None, "forces", "footholds", "joint_torques")


def bare_physics(seconds: float) -> float:
    """mj_step of the robot model standing, constant ctrl: simulated s per wall s."""
    sim = Simulator()
    sim.reset(seed=0)
    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.data.qpos
    n = int(seconds / m.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return seconds / (time.perf_counter() - t0)


def simulator_loop(seconds: float) -> float:
    sim = Simulator()
    sim.reset(seed=0)
    cmd = LegCommand.joint_pd(nominal_joint_angles(), kp=400.0, kd=10.0)
    for _ in range(200):
        sim.step(cmd)
    n = int(seconds * sim.config.control_rate)
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step(cmd)
    return seconds / (time.perf_counter() - t0)


def controller_loop(seconds: float) -> float:
    """The reference controller trotting on the simulator, no environment around it."""
    from controllers.locomotion import LocomotionConfig, LocomotionController

    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(gait="trot"))
    reading = sim.reset(seed=0)
    ctrl.reset(reading, sim.ground_truth())
    ctrl.set_command(0.5, 0.0, 0.0)
    for _ in range(300):
        reading = sim.step(ctrl.step(reading))
    n = int(seconds * sim.config.control_rate)
    t0 = time.perf_counter()
    for _ in range(n):
        reading = sim.step(ctrl.step(reading))
    return seconds / (time.perf_counter() - t0)


def env_rate(module: str, cls: str, kwargs: dict, residual, steps: int) -> tuple[float, float]:
    import importlib

    env = getattr(importlib.import_module(module), cls)(residual=residual, **kwargs)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    act = (lambda: None) if residual is None else (lambda: rng.uniform(-0.3, 0.3, 12).astype(np.float32))
    for _ in range(20):
        env.step(act())
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, _, _ = env.step(act())
        if terminated:
            env.reset()
    wall = time.perf_counter() - t0
    env.close()
    return steps / wall, steps * env.dt / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200, help="env steps per measurement")
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated s for the plant baselines")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = {"bare_physics_rtf": bare_physics(args.seconds),
            "simulator_rtf": simulator_loop(args.seconds),
            "controller_on_simulator_rtf": controller_loop(args.seconds)}
    envs = []
    for task, (module, cls, kw) in TASKS.items():
        for residual in RESIDUALS:
            sps, rtf = env_rate(module, cls, kw, residual, args.steps)
            envs.append({"task": task, "residual": residual or "none", "steps_per_s": sps, "rtf": rtf})
    if args.json:
        print(json.dumps({**rows, "envs": envs}, indent=2))
        return
    print(f"bare MuJoCo (4.5 kHz physics)          : {rows['bare_physics_rtf']:6.1f} x real time")
    print(f"simulator (leg loop + sensors)         : {rows['simulator_rtf']:6.1f} x real time")
    print(f"reference controller on the simulator  : {rows['controller_on_simulator_rtf']:6.2f} x real time")
    print(f"{'task':18s} {'residual':14s} {'env steps/s':>12s} {'x real time':>12s}")
    for r in envs:
        print(f"{r['task']:18s} {r['residual']:14s} {r['steps_per_s']:12.1f} {r['rtf']:12.2f}")


if __name__ == "__main__":
    main()
