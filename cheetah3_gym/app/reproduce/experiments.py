"""The report's experiments: one episode each, run in worker processes (top-level functions,
named in the plan by :data:`EXPERIMENTS`), returning plain data.

* :func:`exp_flat`: a ``run_flat`` episode on flat ground with a :class:`_Sampler` on the
  tick (Fig. 5 power points, the power split, ladders, kicks, transitions, postures);
* :func:`exp_stand`: a standing manoeuvre on the balance QP (Fig. 6b poses, Fig. 6c leg above
  the body, ``controllers.limb``);
* :func:`exp_task`: one episode of a task environment (stairs, rope pulls);
* :func:`force_capability`: Sec. II-B's vertical force of one leg (closed form, no run).

The experiments import ``envs`` and ``controllers`` lazily, inside the functions.
"""

from __future__ import annotations

import math

import numpy as np

from cheetah3_gym.files import jsonable

# --------------------------------------------------------------------------------------
# Tick observers (run inside ``run_flat``; they read, never change, the simulation)
# --------------------------------------------------------------------------------------


class _Sampler:
    """1 s averages of battery power and speed after ``settle_s``, the power split by joint
    kind, tilt after ``watch_from`` and frames at given times."""

    def __init__(self, settle_s: float, frames_at=(), watch_from: float = math.inf, frame_size=(240, 320)):
        from cheetah3_gym.plant.actuators import motor_power_terms

        self._terms = motor_power_terms
        self.params = None  # the simulator's, at the first tick
        self.settle_s = settle_s
        self.points: list[tuple[float, float]] = []  # (speed m/s, power W)
        self._t0 = None
        self._path = 0.0
        self._last_xy = None
        self._win = None  # (t, path, energy) at window start
        self.copper = np.zeros(3)
        self.mech_pos = np.zeros(3)
        self.mech_neg = np.zeros(3)
        self._n_split = 0
        self.frames_at = sorted(frames_at)
        self.frames: list[np.ndarray] = []
        self._renderer = None
        self._frame_size = frame_size
        self.watch_from = watch_from
        self.max_tilt_after = 0.0
        self.peak_lateral_after = 0.0
        self.steady_path = 0.0
        self.steady_t = 0.0
        self._yaw_last = None
        self.steady_yaw = 0.0  # unwrapped yaw change after settle_s

    def __call__(self, sim, ctrl) -> None:
        d = sim.data
        if self.params is None:
            self.params = sim.params
        t = sim.time
        xy = (float(d.qpos[0]), float(d.qpos[1]))
        if self._last_xy is not None:
            step = math.hypot(xy[0] - self._last_xy[0], xy[1] - self._last_xy[1])
            self._path += step
            if t > self.settle_s:
                self.steady_path += step
                self.steady_t += sim.control_dt
        self._last_xy = xy
        if t >= self.settle_s:
            from cheetah3_gym.plant.metrics import yaw_from_quaternion

            yaw = yaw_from_quaternion(d.qpos[3:7])
            if self._yaw_last is not None:
                self.steady_yaw += math.remainder(yaw - self._yaw_last, 2 * math.pi)
            self._yaw_last = yaw
            if self._win is None:
                self._win = (t, self._path, sim.energy_j)
            elif t - self._win[0] >= 1.0 - 1e-9:
                dt = t - self._win[0]
                self.points.append(((self._path - self._win[1]) / dt, (sim.energy_j - self._win[2]) / dt))
                self._win = (t, self._path, sim.energy_j)
            cu, me = self._terms(self.params, d.actuator_force, d.qvel[6:18])
            self.copper += cu.reshape(4, 3).sum(0)
            self.mech_pos += np.clip(me, 0, None).reshape(4, 3).sum(0)
            self.mech_neg += np.clip(me, None, 0).reshape(4, 3).sum(0)
            self._n_split += 1
        if t >= self.watch_from:
            from cheetah3_gym.plant.metrics import roll_pitch_from_quaternion, yaw_from_quaternion

            roll, pitch = roll_pitch_from_quaternion(d.qpos[3:7])
            self.max_tilt_after = max(self.max_tilt_after, math.degrees(max(abs(roll), abs(pitch))))
            yaw = yaw_from_quaternion(d.qpos[3:7])
            vy = -math.sin(yaw) * d.qvel[0] + math.cos(yaw) * d.qvel[1]
            self.peak_lateral_after = max(self.peak_lateral_after, abs(vy))
        if self.frames_at and t >= self.frames_at[0] - 1e-9:
            self.frames_at.pop(0)
            self.frames.append(_render(sim, self))

    def power_split(self) -> dict:
        n = max(self._n_split, 1)
        return {
            "copper_w": (self.copper / n).tolist(),
            "mech_positive_w": (self.mech_pos / n).tolist(),
            "mech_negative_w": (self.mech_neg / n).tolist(),
        }


def _render(sim, holder) -> np.ndarray:
    """A frame of the tracking camera, through the environments' offscreen renderer (its own
    GL context of ``envs.rendering.select_gl_backend``'s backend: EGL unless ``MUJOCO_GL``
    names another), so that a report made from Python renders headless as the command does."""
    from cheetah3_gym.envs.rendering import OffscreenRenderer

    if holder._renderer is None:
        h, w = holder._frame_size
        holder._renderer = OffscreenRenderer(sim.model, width=w, height=h)
    return holder._renderer.render(sim.data, sim.model.camera("tracking").id)


# --------------------------------------------------------------------------------------
# Experiments (top-level functions: they run in worker processes)
# --------------------------------------------------------------------------------------


def exp_flat(
    controller: str = "mpc",
    gait: str = "trot",
    speed: float = 0.0,
    lateral: float = 0.0,
    yaw_rate: float = 0.0,
    seed: int = 0,
    duration: float = 10.0,
    settle_s: float = 3.0,
    knees: str = "forward",
    push_n: float = 0.0,
    push_time: float = 5.0,
    frames_at=(),
    ramp_s: float = 1.0,
    walking_push_speed: float = 0.0,
    gait_schedule: tuple = (),
    watch_from: float | None = None,
    height: float | None = None,
) -> dict:
    """One ``run_flat`` episode with a :class:`_Sampler`: metrics, perception, 1 s power
    points, power split, tilt and lateral speed after ``push_time`` (when pushed), frames."""
    from cheetah3_gym.app.runner import RunSpec, run_flat

    spec = RunSpec(
        controller=controller,
        gait=gait,
        speed=speed,
        lateral=lateral,
        yaw_rate=yaw_rate,
        seed=seed,
        duration=duration,
        settle_s=settle_s,
        knees=knees,
        push_n=push_n,
        push_time=push_time,
        ramp_s=ramp_s,
        walking_push_speed=walking_push_speed,
        gait_schedule=tuple((float(t), str(g)) for t, g in gait_schedule),
        height=height,
    )
    if watch_from is None:
        watch_from = push_time if push_n else math.inf
    sampler = _Sampler(settle_s, frames_at=frames_at, watch_from=watch_from)
    m = run_flat(spec, observer=sampler).as_dict()
    if sampler._renderer is not None:
        sampler._renderer.close()
    return {
        "metrics": jsonable(m),
        "points": sampler.points,
        "split": sampler.power_split(),
        "steady_speed_mps": sampler.steady_path / sampler.steady_t if sampler.steady_t else float("nan"),
        "steady_yaw_rate_radps": sampler.steady_yaw / sampler.steady_t if sampler.steady_t else float("nan"),
        "max_tilt_after_deg": sampler.max_tilt_after,
        "peak_lateral_after_mps": sampler.peak_lateral_after,
        "frames": sampler.frames,
    }


def exp_stand(
    seed: int = 0,
    pose: tuple = (0.0, 0.0, 0.0),
    limb: bool = False,
    leg: str = "FR",
    start: float = 2.5,
    hold_s: float = 2.0,
    frames_at=(),
) -> dict:
    """A standing manoeuvre on the balance QP (paper Fig. 6b, 6c; ``controllers.limb``): a
    commanded body ``pose`` or the ``leg_above_body`` limb motion of ``leg``, started at
    ``start`` s. Reports the tilt and height reached (true state), the free leg's joint
    tracking and whether it came back into the contact set."""
    from cheetah3_gym.app.runner import RunSpec, make_env, tap_stack, warm_up
    from cheetah3_gym.controllers.limb import leg_above_body
    from cheetah3_gym.plant.metrics import roll_pitch_from_quaternion

    motion = leg_above_body(leg) if limb else None
    t_move = motion.duration if motion else max(abs(pose[0]), abs(pose[1])) / 0.4 + abs(pose[2]) / 0.1
    duration = start + t_move + hold_s
    env = make_env(RunSpec(controller="qp", gait="stand", speed=0.0, duration=duration, seed=seed))
    holder = _Sampler(0.0, frames_at=frames_at, frame_size=(480, 640))
    sim = stack = None  # the env's, after its reset
    tr: dict = {"t": [], "roll": [], "pitch": [], "z": [], "free": [], "q": [], "q_des": []}

    def observe(reading, out) -> None:
        d = sim.data
        r, p = roll_pitch_from_quaternion(d.qpos[3:7])
        tr["t"].append(sim.time)
        tr["roll"].append(r)
        tr["pitch"].append(p)
        tr["z"].append(float(d.qpos[2]))
        run = stack.limb
        free = run is not None and not run.in_stance
        tr["free"].append(free)
        tr["q"].append(d.qpos[7 + 3 * li : 10 + 3 * li].copy())
        tr["q_des"].append(run.q_des.copy() if free else np.full(3, np.nan))
        if holder.frames_at and sim.time >= holder.frames_at[0] - 1e-9:
            holder.frames_at.pop(0)
            holder.frames.append(_render(sim, holder)[40:340, 100:540].copy())  # the robot, close up

    li = motion.leg_index if motion else 0
    fell = False
    try:
        warm_up(env, seed, quiet=True)
        env.reset(seed=seed)
        sim, stack = env.sim, env.controller
        tap_stack(env, observe)
        started = False
        for _ in range(int(round(duration * env.policy_rate))):
            if not started and sim.time >= start - 1e-9:
                if motion is not None:
                    stack.start_limb_motion(motion)
                else:
                    stack.set_body_pose(*pose)
                started = True
            _, _, terminated, _, _ = env.step(None)
            if terminated:
                fell = True
                break
        diag = stack.diagnostics
        qp_failures, fallbacks = diag.qp_failures, diag.stand_fallbacks
        finished = stack.limb is None
    finally:
        if holder._renderer is not None:
            holder._renderer.close()
        env.close()
    t = np.asarray(tr["t"])
    roll, pitch, z = (np.degrees(tr["roll"]), np.degrees(tr["pitch"]), np.asarray(tr["z"]))
    after = t >= start
    last = t >= t[-1] - 0.5
    out = {
        "fell": fell,
        "qp_failures": qp_failures,
        "stand_fallbacks": fallbacks,
        "command": list(pose),
        "final_roll_deg": float(roll[last].mean()),
        "final_pitch_deg": float(pitch[last].mean()),
        "final_height_m": float(z[last].mean()),
        "start_height_m": float(z[t < start][-1]) if (t < start).any() else float("nan"),
        "max_tilt_deg": float(np.max(np.maximum(abs(roll[after]), abs(pitch[after]))))
        if after.any()
        else 0.0,
        "frames": holder.frames,
    }
    if motion is not None:
        free = np.asarray(tr["free"])
        q, qd = np.asarray(tr["q"]), np.asarray(tr["q_des"])
        err = np.abs(q[free] - qd[free]) if free.any() else np.zeros((1, 3))
        out.update(
            finished=finished,
            free_s=float(free.sum() * sim.control_dt),
            highest_hip_rad=float(q[free, 1].min()) if free.any() else float("nan"),
            knee_range_rad=[float(q[free, 2].min()), float(q[free, 2].max())] if free.any() else [],
            joint_rms_error_rad=float(np.sqrt(np.mean(err**2))),
            joint_max_error_rad=float(err.max()),
            max_tilt_free_deg=float(np.max(np.maximum(abs(roll[free]), abs(pitch[free]))))
            if free.any()
            else 0.0,
        )
    return out


def exp_task(
    task: str, seed: int, frames_every_s: float = 0.0, max_steps: int | None = None, **task_kwargs
) -> dict:
    """One episode of a task environment with the reference controller: its metrics,
    perception (a probe on the controller's tick) and frames every ``frames_every_s``."""
    from cheetah3_gym.app.runner import tap_perception
    from cheetah3_gym.envs.runner import make_task_env

    env, _ = make_task_env(
        task, render_mode="rgb_array" if frames_every_s else None, max_episode_steps=max_steps, **task_kwargs
    )
    base = env.unwrapped
    env.reset(seed=seed)
    sim = base.sim
    perception = tap_perception(env, settle_s=base.stand_s + 1.0)
    frames, next_frame = [], 0.0
    info: dict = {}
    try:
        while True:
            if frames_every_s and sim.time >= next_frame - 1e-9:
                frames.append(env.render()[::2, ::2].copy())
                next_frame += frames_every_s
            _, _, terminated, truncated, info = env.step(None)
            if terminated or truncated:
                break
        if frames_every_s:
            frames.append(env.render()[::2, ::2].copy())
        metrics = info.get("metrics") or base.episode_metrics()
    finally:
        env.close()
    return {"metrics": jsonable(metrics), "perception": perception.finish(), "frames": frames, "seed": seed}


def force_capability(params=None, extensions=None) -> dict:
    """Sec. II-B: the largest vertical ground force of one leg, foot straight below the hip,
    against extension (hip-to-foot-contact distance / (l1 + l2)), limited by every joint's
    peak torque through ``τ = Jᵀ f``. Knee forward; sagittal plane (ab/ad at zero)."""
    from cheetah3_gym.plant.kinematics import leg_fk_jacobian
    from cheetah3_gym.plant.params import SIDE_SIGN, Cheetah3Params, nominal_joint_angles

    p = params or Cheetah3Params()
    ext = np.linspace(0.30, 0.95, 27) if extensions is None else np.asarray(extensions, dtype=float)
    tau_max = p.joint_max_torque
    hip = p.hip_position(0)
    leg_len = p.thigh_length + p.shank_length
    force, limiting = [], []
    for e in ext:
        q = nominal_joint_angles(p, height=e * leg_len + p.foot_radius)[0:3]
        pos, jac = np.empty(3), np.empty((3, 3))
        leg_fk_jacobian(
            q[0],
            q[1],
            q[2],
            hip[0],
            hip[1],
            SIDE_SIGN[0],
            p.abad_offset,
            p.thigh_length,
            p.shank_length,
            pos,
            jac,
        )
        per_unit = np.abs(jac.T @ np.array([0.0, 0.0, 1.0]))  # joint torque per N of f_z
        with np.errstate(divide="ignore"):
            caps = np.where(per_unit > 1e-9, tau_max / per_unit, np.inf)
        force.append(float(caps.min()))
        limiting.append(["abad", "hip", "knee"][int(np.argmin(caps))])
    return {
        "extension": ext.tolist(),
        "force_n": force,
        "limiting_joint": limiting,
        "body_weight_n": p.total_mass * 9.81,
        "leg_length_m": p.thigh_length + p.shank_length,
        # Foot under the hip: τ_knee = f l2 √(1 − e²) for l1 = l2, so the folded leg's limit.
        "folded_limit_n": float(tau_max[2] / p.shank_length),
    }


#: Experiment functions by the name a job of the plan gives.
EXPERIMENTS = {"exp_flat": exp_flat, "exp_stand": exp_stand, "exp_task": exp_task}
