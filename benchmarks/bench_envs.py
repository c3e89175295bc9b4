"""Environment speed: env steps per second for each task and residual mode, next to
physics alone on the same motion, plus the first ``gym.make`` + ``reset`` in a new
process, a ``render()`` frame, and (``--vector``) one against two processes.

Each environment runs ``--steps`` steps (50 Hz: 20 controller ticks a step) after a reset
and a warm-up; episodes that end are reset and the reset time is counted. "Physics alone"
replays the same motion on bare ``mj_step`` (a second, identical run logs the controls,
``Simulator.control_log``; ``bench_stack.replay``), and the ratio is the env's real-time
factor over physics alone's, in wall time and in this process's CPU time. Real-time
factor = simulated seconds / wall (or CPU) seconds.

Run: python benchmarks/bench_envs.py [--steps 200] [--repeats 3] [--vector] [--json]
     python benchmarks/bench_envs.py --envs-only --steps 50 [--tasks treadmill,stairs]
         [--residuals none,footholds]   (the env table alone, a short setting)
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from cheetah3_gym.plant.params import nominal_joint_angles  # noqa: E402
from cheetah3_gym.plant.records import LegCommand  # noqa: E402
from cheetah3_gym.plant.simulator import Simulator  # noqa: E402

TASKS = {
    "flat": ("cheetah3_gym.envs.flat", "FlatEnv", {}),
    "treadmill": ("cheetah3_gym.envs.treadmill", "TreadmillEnv", {}),
    "stairs": ("cheetah3_gym.envs.stairs", "StairsEnv", {}),
    "rope-pull": ("cheetah3_gym.envs.rope_pull", "RopePullEnv", {}),
    "rope-pull-stairs": ("cheetah3_gym.envs.rope_pull", "RopePullEnv", {"terrain": "stairs"}),
}
RESIDUALS = (None, "forces", "footholds", "joint_torques", "gait_timing")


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
    from cheetah3_gym.controllers.interface import StackCommand
    from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController

    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(gait="trot"))
    reading = sim.reset(seed=0)
    ctrl.reset(reading, sim.ground_truth())
    command = StackCommand(0.5)
    for _ in range(300):
        reading = sim.step(ctrl.step(reading, command).command)
    n = int(seconds * sim.config.control_rate)
    t0 = time.perf_counter()
    for _ in range(n):
        reading = sim.step(ctrl.step(reading, command).command)
    return seconds / (time.perf_counter() - t0)


def _make(module: str, cls: str, kwargs: dict, residual, **extra):
    import importlib

    return getattr(importlib.import_module(module), cls)(residual=residual, **kwargs, **extra)


def env_rate(module: str, cls: str, kwargs: dict, residual, steps: int, repeats: int = 1) -> dict:
    """Env steps per second after a warm-up, and physics alone on the same motion: a
    second, identical run logs the controls of every physics step (and the applied forces
    and surface velocities of every tick) and bare ``mj_step`` replays them (up to the
    first episode end, if any). ``ratio`` in wall time, ``cpu_ratio`` in this process's
    CPU time (less disturbed by other processes on a shared machine).

    With ``repeats`` R > 1 the env run (a new env, the same seed: the same motion) and the
    replay are each timed R times, alternating, and each side keeps its fastest run (the one
    least disturbed by the host, as ``timeit`` reports): one 4 s sample of each side moved
    physics alone by 2x between cases of one run on a shared machine."""
    from bench_stack import replay

    out = {"steps_per_s": 0.0, "rtf": 0.0, "cpu_rtf": 0.0, "physics_rtf": 0.0, "physics_cpu_rtf": 0.0}
    state = log = None
    for record in [True] + [False] * repeats:
        env = _make(module, cls, kwargs, residual)
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        if residual is None:
            act = lambda: None  # noqa: E731
        else:
            act = lambda rng=rng: rng.uniform(-0.3, 0.3, 12).astype(np.float32)  # noqa: E731
        for _ in range(20):
            env.step(act())
        if record:
            state = env.sim.physics_state()
            env.sim.control_log = []
        c0 = time.process_time()
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, _, _ = env.step(act())
            if terminated:
                if record and env.sim.control_log is not None:
                    log, env.sim.control_log = env.sim.control_log, None
                env.reset()
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        if record:
            log = env.sim.control_log if env.sim.control_log is not None else log
            model = env.model
        else:
            out["steps_per_s"] = max(out["steps_per_s"], steps / wall)
            out["rtf"] = max(out["rtf"], steps * env.dt / wall)
            out["cpu_rtf"] = max(out["cpu_rtf"], steps * env.dt / cpu)
            out["physics_rtf"] = max(out["physics_rtf"], replay(model, state, log)[0])
            out["physics_cpu_rtf"] = max(out["physics_cpu_rtf"], replay(model, state, log, cpu=True)[0])
        env.close()
    out["ratio"] = out["rtf"] / out["physics_rtf"]
    out["cpu_ratio"] = out["cpu_rtf"] / out["physics_cpu_rtf"]
    return out


def _vector_rate(n_envs: int, steps: int) -> float:
    """Env steps per second (all sub-environments together) of ``AsyncVectorEnv`` with
    ``n_envs`` processes of ``Cheetah3/Flat-v0``."""
    import gymnasium as gym

    import cheetah3_gym  # noqa: F401

    vec = gym.vector.AsyncVectorEnv([lambda: gym.make("Cheetah3/Flat-v0") for _ in range(n_envs)])
    vec.reset(seed=0)
    for _ in range(10):
        vec.step(np.zeros((n_envs, 0), dtype=np.float32))
    t0 = time.perf_counter()
    for _ in range(steps):
        vec.step(np.zeros((n_envs, 0), dtype=np.float32))
    wall = time.perf_counter() - t0
    vec.close()
    return n_envs * steps / wall


def first_make_and_reset_s() -> float:
    """``gym.make`` + ``reset`` of ``Cheetah3/Flat-v0`` in a new process (imports included)."""
    import subprocess
    import sys

    code = (
        "import time; t = time.perf_counter()\n"
        "import gymnasium as gym, cheetah3_gym\n"
        "env = gym.make('Cheetah3/Flat-v0'); env.reset(seed=0); env.step(None)\n"
        "print(time.perf_counter() - t)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def render_ms(frames: int = 20) -> float:
    """ms per ``render()`` frame at 640 × 360 (``rgb_array``), trotting on the stairs task."""
    env = _make(
        "cheetah3_gym.envs.stairs", "StairsEnv", {}, None, render_mode="rgb_array", width=640, height=360
    )
    env.reset(seed=0)
    env.render()
    wall = 0.0
    for _ in range(frames):
        env.step(None)
        t0 = time.perf_counter()
        env.render()
        wall += time.perf_counter() - t0
    env.close()
    return wall / frames * 1e3


def _choices(flag: str, value: str, valid: list[str]) -> list[str]:
    """The comma-separated names of ``value``; ``SystemExit`` naming a bad one."""
    names = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in names if v not in valid]
    if bad or not names:
        raise SystemExit(f"{flag} = {value!r}: expected comma-separated names from {', '.join(valid)}")
    return names


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200, help="env steps per measurement")
    ap.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="timed runs of each env and of its replay (the fastest of each kept)",
    )
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated s for the plant baselines")
    ap.add_argument("--vector", action="store_true", help="also AsyncVectorEnv with 1 and 2 processes")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--envs-only", action="store_true", help="only the task x residual table")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated, from " + ", ".join(TASKS))
    ap.add_argument(
        "--residuals",
        default=",".join(r or "none" for r in RESIDUALS),
        help="comma-separated, from " + ", ".join(r or "none" for r in RESIDUALS),
    )
    args = ap.parse_args()
    tasks = _choices("--tasks", args.tasks, list(TASKS))
    if args.repeats < 1:
        raise SystemExit(f"--repeats = {args.repeats}: expected 1 or more")
    residuals = [
        None if r == "none" else r
        for r in _choices("--residuals", args.residuals, [r or "none" for r in RESIDUALS])
    ]
    rows = {}
    if not args.envs_only:
        rows = {
            "first_make_reset_s": first_make_and_reset_s(),
            "warm_make_reset_s": first_make_and_reset_s(),
            "bare_physics_standing_rtf": bare_physics(args.seconds),
            "simulator_rtf": simulator_loop(args.seconds),
            "controller_on_simulator_rtf": controller_loop(args.seconds),
            "render_ms_640x360": render_ms(),
        }
    envs = []
    for task in tasks:
        module, cls, kw = TASKS[task]
        for residual in residuals:
            r = env_rate(module, cls, kw, residual, args.steps, args.repeats)
            envs.append({"task": task, "residual": residual or "none", **r})
    if args.vector:
        one = _vector_rate(1, args.steps)
        two = _vector_rate(2, args.steps)
        rows.update(vector_1_steps_per_s=one, vector_2_steps_per_s=two, vector_scaling=two / one)
    if args.json:
        print(json.dumps({**rows, "envs": envs}, indent=2))
        return
    if not args.envs_only:
        print(
            f"first make + reset in a new process    : {rows['first_make_reset_s']:6.2f} s "
            f"(again, warm cache: {rows['warm_make_reset_s']:.2f} s)"
        )
        print(
            f"bare MuJoCo, standing still            : {rows['bare_physics_standing_rtf']:6.1f} x real time"
        )
        print(f"simulator (leg loop + sensors)         : {rows['simulator_rtf']:6.1f} x real time")
        print(
            f"reference controller on the simulator  : {rows['controller_on_simulator_rtf']:6.2f} x real time"
        )
        print(f"render() 640 x 360                     : {rows['render_ms_640x360']:6.1f} ms per frame")
    if args.vector:
        print(
            f"AsyncVectorEnv Flat-v0: 1 process {rows['vector_1_steps_per_s']:.0f} steps/s, "
            f"2 processes {rows['vector_2_steps_per_s']:.0f} steps/s ({rows['vector_scaling']:.2f}x)"
        )
    print(
        f"{'task':18s} {'residual':14s} {'env steps/s':>12s} {'x real time':>12s} "
        f"{'physics alone x':>16s} {'ratio':>7s} {'CPU ratio':>10s}"
    )
    for r in envs:
        print(
            f"{r['task']:18s} {r['residual']:14s} {r['steps_per_s']:12.1f} {r['rtf']:12.2f} "
            f"{r['physics_rtf']:16.2f} {r['ratio']:7.3f} {r['cpu_ratio']:10.3f}"
        )
    if len(envs) > 1:
        ratios, cpu = [r["ratio"] for r in envs], [r["cpu_ratio"] for r in envs]
        print(
            f"median ratio {np.median(ratios):.3f} (min {min(ratios):.3f}), CPU-time {np.median(cpu):.3f} "
            f"(min {min(cpu):.3f}); at 0.5 or more: {sum(x >= 0.5 for x in ratios)} of {len(envs)} "
            f"(CPU-time {sum(x >= 0.5 for x in cpu)})"
        )


if __name__ == "__main__":
    main()
