"""Closed-loop runs of the reference controller on the simulator (the ``cheetah3 run`` job).

``run_flat(RunSpec(...))`` simulates the blind stack on flat ground: the controller sees
only sensor readings; ground truth goes to the metrics (and to the controller only with
``estimator="ground-truth"``). Numerical trouble never raises: a diverged simulation ends
the run with ``diverged=True`` and the metrics so far.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from cheetah3_gym.metrics import EpisodeMetrics, MetricsRecorder
from cheetah3_gym.simulator import SimConfig, Simulator


@dataclass(frozen=True)
class RunSpec:
    controller: str = "mpc"
    gait: str = "trot"
    speed: float = 1.0
    lateral: float = 0.0
    yaw_rate: float = 0.0
    duration: float = 10.0
    seed: int = 0
    estimator: str = "kalman"
    knees: str = "forward"
    contact_detection: bool = True
    mpc_solver: str = "active_set"
    """The convex MPC's QP solver: ``active_set`` (dense dual active set, numba) or ``osqp``."""
    push_n: float = 0.0
    """Lateral push on the trunk, N, for ``push_duration`` s starting at ``push_time``."""
    push_time: float = 5.0
    push_duration: float = 0.2
    gait_schedule: tuple[tuple[float, str], ...] = ()
    """(time s, gait) switches during the run, e.g. ((6, "bound"), (12, "trot"))."""
    ramp_s: float = 1.0
    """Stand still this long, then ramp the command up over the next ``ramp_s``."""
    settle_s: float = 3.0
    sensor_noise: bool = True
    video: str | None = None
    progress: bool = False
    sim: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration = {self.duration!r}: expected a positive number of seconds")
        for name in ("speed", "lateral", "yaw_rate", "push_n"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"{name} = {v!r}: expected a finite number")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed = {self.seed!r}: expected a non-negative int")


def make_controller(spec: RunSpec, params=None):
    from controllers.locomotion import LocomotionConfig, LocomotionController

    from dataclasses import replace

    base = LocomotionConfig()
    cfg = LocomotionConfig(controller=spec.controller, estimator=spec.estimator,
                           contact_detection=spec.contact_detection, knees=spec.knees,
                           gait="stand" if spec.ramp_s > 0 else spec.gait,
                           mpc=replace(base.mpc, solver=spec.mpc_solver))
    return LocomotionController(cfg, params)


def run_flat(spec: RunSpec, sim: Simulator | None = None, controller=None) -> EpisodeMetrics:
    """Run one episode on flat ground and return its metrics."""
    from dataclasses import replace

    sim_cfg = spec.sim if spec.sensor_noise else replace(spec.sim, sensor_noise=False)
    sim = sim or Simulator(config=sim_cfg)
    ctrl = controller or make_controller(spec, sim.params)
    reading = sim.reset(seed=spec.seed, height=ctrl.config.height, knees=spec.knees)
    truth = sim.ground_truth()
    ctrl.reset(reading, truth)
    from controllers.gait import GAITS

    # Velocity is compared stride-averaged: over one period of the commanded gait.
    rec = MetricsRecorder(sim.params.total_mass, settle_s=spec.settle_s,
                          smoothing_s=GAITS[spec.gait].period, control_dt=sim.control_dt)
    n = int(round(spec.duration / sim.control_dt))
    push_start = int(round(spec.push_time / sim.control_dt))
    push_end = push_start + int(round(spec.push_duration / sim.control_dt))
    trunk = sim.trunk_id
    schedule = sorted(spec.gait_schedule)
    next_switch = 0
    renderer = _VideoWriter(sim, spec.video) if spec.video else None
    gt_needed = spec.estimator == "ground-truth"
    walking = spec.ramp_s <= 0
    t0 = time.perf_counter()
    fell = False
    for k in range(n):
        t = k * sim.control_dt
        if not walking and t >= spec.ramp_s:
            ctrl.set_gait(spec.gait)
            walking = True
        if next_switch < len(schedule) and t >= schedule[next_switch][0]:
            ctrl.set_gait(schedule[next_switch][1])
            next_switch += 1
        scale = min(1.0, max(0.0, (t - spec.ramp_s) / spec.ramp_s)) if spec.ramp_s > 0 else 1.0
        command = (spec.speed * scale, spec.lateral * scale, spec.yaw_rate * scale)
        ctrl.set_command(*command)
        if gt_needed:
            ctrl.set_truth(sim.ground_truth())
        leg_cmd = ctrl.step(reading)
        sim.data.xfrc_applied[trunk, :] = 0.0
        if spec.push_n and push_start <= k < push_end:
            sim.data.xfrc_applied[trunk, 1] = spec.push_n
        reading = sim.step(leg_cmd)
        d = sim.data
        full_cmd = command if walking else (0.0, 0.0, 0.0)
        if rec.record(reading.time, d.qpos[0:3], d.qpos[3:7], d.qvel[0:3], d.qvel[3:6], full_cmd,
                      sim.trunk_touches_ground()):
            fell = True
        if renderer is not None:
            renderer.maybe_capture(k)
        if sim.diverged or fell:
            break
        if spec.progress and k % 1000 == 0 and k:
            print(f"\r  t = {t:5.1f} / {spec.duration:.1f} s", end="", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    if spec.progress:
        print("", file=sys.stderr)
    if renderer is not None:
        renderer.close()
    c = ctrl.counters
    metrics = rec.finish(sim.energy_j, wall, solver_failures=ctrl.solver_failures,
                         fallbacks=c["qp_fallbacks"] + c["stand_fallbacks"],
                         estimator_resets=c["estimator_resets"], diverged=sim.diverged,
                         mpc_solve_ms_median=_pct(ctrl.mpc_solve_times, 50),
                         mpc_solve_ms_p99=_pct(ctrl.mpc_solve_times, 99),
                         qp_solve_ms_median=_pct(ctrl.qp_solve_times, 50),
                         early_touchdowns=c["early_touchdowns"], late_touchdowns=c["late_touchdowns"])
    return metrics


def _pct(samples, q):
    return float(np.percentile(samples, q) * 1e3) if samples else float("nan")


class _VideoWriter:
    """Offscreen mp4 from the tracking camera at 30 fps."""

    def __init__(self, sim: Simulator, path: str, fps: int = 30, width: int = 640, height: int = 360):
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")
        import imageio.v2 as imageio
        import mujoco

        self.sim = sim
        self.every = max(1, int(round(1.0 / (fps * sim.control_dt))))
        self.renderer = mujoco.Renderer(sim.model, height=height, width=width)
        self.camera = sim.model.camera("tracking").id
        self.writer = imageio.get_writer(path, fps=fps, codec="libx264", quality=7,
                                         macro_block_size=8)

    def maybe_capture(self, k: int) -> None:
        if k % self.every:
            return
        import mujoco

        mujoco.mj_kinematics(self.sim.model, self.sim.data)
        mujoco.mj_camlight(self.sim.model, self.sim.data)
        self.renderer.update_scene(self.sim.data, camera=self.camera)
        self.writer.append_data(self.renderer.render())

    def close(self) -> None:
        self.writer.close()
        self.renderer.close()
