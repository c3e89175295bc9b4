"""``cheetah3 reproduce``: the paper's experiments re-run in simulation, written as a report.

    cheetah3 reproduce [--out DIR] [--quick] [--workers N]

Runs the experiments of the Cheetah 3 paper (Bledt et al., IROS 2018, Sec. II-B, III-A,
III-H, IV) and of its companion MPC paper (Di Carlo et al., IROS 2018) on the simulated
robot with the blind reference controller (Kalman estimator, contact detection, sensor
noise), and writes ``DIR/report.md``, ``DIR/report.html`` (static, the same content),
``DIR/results.json`` (every number) and ``DIR/figures/*.png``. Every simulated figure
stands beside the paper's, with the ratio simulated / paper.

Experiments (``Settings`` gives their sizes; ``--quick`` uses fewer points and seeds):

* **Fig. 5**: battery power and CoT against speed for the trot (balance QP and convex MPC),
  the bound and the pace, as 1 s averages of steady-state running, with a linear fit of
  power to speed per gait. The paper ran on a treadmill; a belt at constant speed is an
  inertial frame, so the runs here are on flat ground at the commanded speed (the same
  physics, without the belt's edges).
* **Sec. II-B**: vertical force capability of one leg against leg extension, the foot
  straight below the hip: the largest |f_z| with every joint torque ``|Jᵀ f| ≤ τ_max``
  (``Cheetah3Params.joint_max_torque``), from the closed-form leg kinematics.
* **Power budget**: where the battery power goes (copper loss per joint kind, mechanical
  power) standing and trotting, for the CoT comparison.
* **Gaits** (MPC paper): each registered gait over a speed ladder; the top speed is the
  highest rung held for ``hold_s`` without a fall, on every seed, at a steady speed
  within 15 % of the command; lateral trot and turning in place; kick recovery.
* **Sec. IV-C, Fig. 7**: blind stairs (``Cheetah3/Stairs-v0`` defaults) over seeds with a
  strip of frames; rope pulls on the stairs (``Cheetah3/RopePull-v0``, ``terrain="stairs"``).
* **Fig. 6**: postures with the same controllers: knees backward while trotting, an
  exaggerated yaw of the trunk over planted feet, commanded roll and pitch poses, and a
  leg turned fully above the body while the other three balance (``controllers.limb``).
* **Sec. III-A, III-H**: perception, per gait and on the stairs
  (``cheetah3_gym.plant.perception``).

This module belongs to the command-line layer: it imports ``envs`` and ``controllers``
(lazily, inside the experiment functions) and matplotlib (``pip install matplotlib``).
"""

from __future__ import annotations

import html
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field

import numpy as np

# --------------------------------------------------------------------------------------
# The papers' numbers (each with where it comes from)
# --------------------------------------------------------------------------------------

PAPER = {
    "lowest_cot_trot": (0.45, "Paper Sec. IV-A and abstract: lowest CoT 0.45, trotting"),
    "force_min_extension_n": (700.0, "Paper Sec. II-B: over 700 N per leg, leg minimally extended"),
    "force_70pct_extension_n": (1000.0, "Paper Sec. II-B: over 1000 N per leg at 70 % extension"),
    "trot": (1.2, "MPC paper: trot to 1.2 m/s"),
    "trot-run": (1.7, "MPC paper: flying trot 1.7 m/s"),
    "bound": (2.5, "MPC paper: bound 2.5 m/s"),
    "gallop": (3.0, "MPC paper: rotary gallop 3.0 m/s"),
    "lateral_mps": (1.0, "MPC paper: 1 m/s lateral"),
    "yaw_rate_radps": (math.pi, "MPC paper: 180°/s yaw"),
    "kick_mps": (1.0, "MPC paper: recovers from kicks over 1 m/s sideways"),
    "kick_tilt_deg": (10.0, "MPC paper: within about 10° of roll and pitch"),
}

#: Gaits whose hardware speed the MPC paper gives (the others have no paper number).
GAIT_NAMES_PAPER = {
    "trot": "trot",
    "trot-run": "flying trot",
    "bound": "bound",
    "gallop": "rotary gallop",
    "pace": "pace",
    "pronk": "pronk",
    "walk": "walk",
}


KICK_TRACK_SPEED = 0.5
"""m/s: ``walking_push_speed`` of the *tracked* kick cases (own choice: a 300 N kick raises
the velocity error past it within about 0.1 s; the tasks' rope pulls raise 1-1.8 m/s, which
is why the tasks' reference leaves the option off)."""


#: Speeds (m/s) that each moving gait holds on the blind stack with margin: the closed-loop
#: tests' speeds and the gait table's held rungs (``tests/controllers/
#: test_gaits_closed_loop.py``, this report). A transition runs at the middle of the two
#: gaits' common range; pairs without one (the walk and the gallop) get none.
GAIT_SPEED_RANGE = {
    "walk": (0.2, 0.5),
    "trot": (0.3, 2.0),
    "trot-run": (1.2, 2.5),
    "pace": (0.5, 1.25),
    "pronk": (0.5, 1.0),
    "bound": (1.0, 2.0),
    "gallop": (1.8, 3.0),
}


def transition_speed(g1: str, g2: str) -> float | None:
    """The speed of the g1 → g2 transition run (the middle of the common range), or None."""
    lo = max(GAIT_SPEED_RANGE[g1][0], GAIT_SPEED_RANGE[g2][0])
    hi = min(GAIT_SPEED_RANGE[g1][1], GAIT_SPEED_RANGE[g2][1])
    return round(0.5 * (lo + hi), 2) if lo <= hi else None


@dataclass(frozen=True)
class Settings:
    """How much of each experiment to run."""

    name: str
    fig5: dict = field(default_factory=dict)
    """(gait, controller) label → commanded speeds, m/s."""
    fig5_points_s: float = 8.0
    """Seconds of 1 s points per run, after ``settle_s``."""
    settle_s: float = 3.0
    ladders: dict = field(default_factory=dict)
    """Gait → speed ladder, m/s."""
    hold_s: float = 10.0
    seeds: int = 3
    transition_gaits: tuple = ()
    """Gaits of the transition matrix: every ordered pair at a speed both hold."""
    transition_s: float = 4.0
    """Seconds in each gait of a transition run."""
    stairs_seeds: int = 10
    rope_seeds: int = 10
    task_max_steps: int | None = None
    """Cap on a task episode's policy steps (50 Hz), for tests; None: the task's own limit."""
    frames: bool = True
    stance_heights: tuple = (0.45, 0.50, 0.55, 0.58)
    """Trunk heights, m, of the stance-height sweep of the MPC trot's power (the first is
    the tasks' ``LocomotionConfig.height``)."""
    stance_speeds: tuple = (1.0, 1.5, 2.0)
    """Commanded speeds, m/s, of the stance-height sweep."""


FULL = Settings(
    name="full",
    fig5={
        "trot-qp": (0.25, 0.5, 0.75, 1.0, 1.25),
        "trot-mpc": (0.5, 0.75, 1.0, 1.25, 1.5, 2.0),
        "bound-mpc": (1.0, 1.5, 2.0),
        "pace-mpc": (0.5, 0.75, 1.0, 1.25),
    },
    ladders={
        "trot": (1.0, 1.5, 2.0, 2.5),
        "trot-run": (1.5, 2.0, 2.5, 3.0),
        "bound": (1.5, 2.0, 2.5),
        "gallop": (2.0, 2.5, 3.0),
        "pace": (1.0, 1.5, 2.0),
        "pronk": (0.5, 1.0, 1.5),
        "walk": (0.3, 0.5, 0.8),
    },
    hold_s=10.0,
    seeds=3,
    transition_gaits=("walk", "trot", "trot-run", "pace", "pronk", "bound", "gallop"),
    stairs_seeds=10,
    rope_seeds=10,
)

QUICK = Settings(
    name="quick",
    fig5={"trot-qp": (0.5, 1.0), "trot-mpc": (0.5, 1.0, 1.5), "bound-mpc": (1.5,), "pace-mpc": (0.75,)},
    fig5_points_s=4.0,
    ladders={
        "trot": (1.5, 2.5),
        "trot-run": (2.0, 3.0),
        "bound": (2.0, 2.5),
        "gallop": (2.5, 3.0),
        "pace": (1.0, 1.5),
        "pronk": (0.5, 1.0),
        "walk": (0.5,),
    },
    hold_s=5.0,
    seeds=1,
    transition_gaits=("trot", "pace", "bound"),
    transition_s=3.0,
    stairs_seeds=2,
    rope_seeds=2,
    stance_heights=(0.45, 0.58),
    stance_speeds=(1.5, 2.0),
)

#: Smallest setting: every experiment and figure, seconds of simulation each (tests).
SMOKE = Settings(
    name="smoke",
    fig5={"trot-qp": (0.5,), "trot-mpc": (1.0,), "bound-mpc": (1.5,), "pace-mpc": (0.75,)},
    fig5_points_s=1.0,
    settle_s=2.2,
    ladders={
        "trot": (1.0,),
        "trot-run": (1.5,),
        "bound": (1.5,),
        "gallop": (2.0,),
        "pace": (1.0,),
        "pronk": (0.5,),
        "walk": (0.3,),
    },
    hold_s=1.0,
    seeds=1,
    transition_gaits=("trot", "pace"),
    transition_s=1.0,
    stairs_seeds=1,
    rope_seeds=1,
    task_max_steps=150,
    stance_heights=(0.45, 0.55),
    stance_speeds=(1.0,),
)

SETTINGS = {"full": FULL, "quick": QUICK, "smoke": SMOKE}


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
    import mujoco

    if holder._renderer is None:
        h, w = holder._frame_size
        holder._renderer = mujoco.Renderer(sim.model, height=h, width=w)
    mujoco.mj_kinematics(sim.model, sim.data)
    mujoco.mj_camlight(sim.model, sim.data)
    holder._renderer.update_scene(sim.data, camera=sim.model.camera("tracking").id)
    return holder._renderer.render().copy()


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
        "metrics": _jsonable(m),
        "points": sampler.points,
        "split": sampler.power_split(),
        "steady_speed_mps": sampler.steady_path / sampler.steady_t if sampler.steady_t else float("nan"),
        "steady_yaw_rate_radps": sampler.steady_yaw / sampler.steady_t if sampler.steady_t else float("nan"),
        "max_tilt_after_deg": sampler.max_tilt_after,
        "peak_lateral_after_mps": sampler.peak_lateral_after,
        "frames": sampler.frames,
    }


#: Fig. 6b: commanded standing poses, (roll rad, pitch rad, height offset m).
FIG6B_POSES = {"roll": (0.4, 0.0, 0.0), "pitch-down": (0.0, 0.35, -0.08)}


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
    return {"metrics": _jsonable(metrics), "perception": perception.finish(), "frames": frames, "seed": seed}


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


# --------------------------------------------------------------------------------------
# The plan: every job of a report
# --------------------------------------------------------------------------------------

#: s: the runner stands 1 s, then ramps the command over 1 s.
RAMP_END_S = 2.0


def ladder_jobs(ladders: dict, seeds: int, hold_s: float) -> list[tuple[str, str, dict]]:
    """Top-speed protocol: every rung of every gait's ladder on seeds 0..seeds-1, held
    ``hold_s`` after the stand and ramp; the steady speed is measured from 1 s after the
    ramp (or half the hold, if shorter)."""
    return [
        (
            f"ladder/{gait}/{v}/{seed}",
            "exp_flat",
            dict(
                gait=gait,
                speed=v,
                seed=seed,
                settle_s=RAMP_END_S + min(1.0, 0.5 * hold_s),
                duration=RAMP_END_S + hold_s,
            ),
        )
        for gait, speeds in ladders.items()
        for v in speeds
        for seed in range(seeds)
    ]


def gait_table(results: dict, ladders: dict, seeds: int) -> dict:
    """Per gait: each rung (falls over seeds, steady speed, largest tilt, held or not, mean
    perception) and the top speed: the highest rung such that it and every rung below it
    were held (no fall on any seed, steady speed ≥ 85 % of the command)."""
    table = {}
    for gait, speeds in ladders.items():
        top, top_speed, rungs = None, float("nan"), []
        for v in speeds:
            recs = [results[f"ladder/{gait}/{v}/{seed}"] for seed in range(seeds)]
            fell = sum(bool(r["metrics"]["fell"] or r["metrics"]["diverged"]) for r in recs)
            speeds_ok = [
                r["steady_speed_mps"]
                for r in recs
                if r["steady_speed_mps"] is not None and math.isfinite(r["steady_speed_mps"])
            ]
            speed = float(np.mean(speeds_ok)) if speeds_ok else float("nan")
            tilt = float(max(r["metrics"]["max_tilt_deg"] for r in recs))
            held = fell == 0 and speed >= 0.85 * v
            rungs.append(
                {
                    "command_mps": v,
                    "falls": fell,
                    "seeds": len(recs),
                    "steady_speed_mps": speed,
                    "max_tilt_deg": tilt,
                    "held": held,
                    "perception": _mean_dicts([r["metrics"].get("perception", {}) for r in recs]),
                }
            )
            if held and all(x["held"] for x in rungs):
                top, top_speed = v, speed
        paper = PAPER.get(gait, (float("nan"), ""))[0]
        table[gait] = {"rungs": rungs, "top_command_mps": top, "top_speed_mps": top_speed, "paper_mps": paper}
    return table


def plan(s: Settings) -> list[tuple[str, str, dict]]:
    """(key, experiment function name, keyword arguments) of every job."""
    jobs: list[tuple[str, str, dict]] = []
    for label, speeds in s.fig5.items():
        gait, controller = label.rsplit("-", 1)
        for v in speeds:
            jobs.append(
                (
                    f"fig5/{label}/{v}",
                    "exp_flat",
                    dict(
                        controller=controller,
                        gait=gait,
                        speed=v,
                        seed=0,
                        settle_s=s.settle_s,
                        duration=s.settle_s + s.fig5_points_s + 0.05,
                    ),
                )
            )
    jobs += ladder_jobs(s.ladders, s.seeds, s.hold_s)
    hold = RAMP_END_S + s.hold_s
    jobs.append(
        ("command/lateral", "exp_flat", dict(gait="trot", lateral=1.0, settle_s=3.0, duration=max(hold, 3.5)))
    )
    jobs.append(
        (
            "command/yaw",
            "exp_flat",
            dict(gait="trot", yaw_rate=math.pi, settle_s=3.0, duration=max(hold, 3.5)),
        )
    )
    for label, gait, v, push, track in (
        ("stand-300", "stand", 0.0, 300.0, 0.0),
        ("trot-1.0-200", "trot", 1.0, 200.0, 0.0),
        ("trot-1.0-300", "trot", 1.0, 300.0, 0.0),
        ("trot-1.0-300-tracked", "trot", 1.0, 300.0, KICK_TRACK_SPEED),
        ("trot-1.5-400-tracked", "trot", 1.5, 400.0, KICK_TRACK_SPEED),
    ):
        for seed in range(s.seeds):
            jobs.append(
                (
                    f"kick/{label}/{seed}",
                    "exp_flat",
                    dict(
                        gait=gait,
                        speed=v,
                        seed=seed,
                        push_n=push,
                        push_time=6.0 + 0.137 * seed,  # a different gait phase per seed
                        settle_s=3.0,
                        duration=6.0 + 0.137 * seed + (3.0 if s.name != "smoke" else 0.5),
                        walking_push_speed=track,
                    ),
                )
            )
    for g1 in s.transition_gaits:
        for g2 in s.transition_gaits:
            v = transition_speed(g1, g2) if g1 != g2 else None
            if v is None:
                continue
            t_switch = 3.0 + s.transition_s
            jobs.append(
                (
                    f"transition/{g1}/{g2}",
                    "exp_flat",
                    dict(
                        gait=g1,
                        speed=v,
                        gait_schedule=((t_switch, g2),),
                        settle_s=3.0,
                        duration=t_switch + s.transition_s,
                        watch_from=t_switch,
                    ),
                )
            )
    for h in s.stance_heights:
        for v in s.stance_speeds:
            jobs.append(
                (
                    f"stance-height/{h}/{v}",
                    "exp_flat",
                    dict(
                        gait="trot",
                        speed=v,
                        height=h,
                        settle_s=s.settle_s,
                        duration=s.settle_s + s.fig5_points_s,
                    ),
                )
            )
    jobs.append(
        (
            "power/stand",
            "exp_flat",
            dict(gait="stand", settle_s=s.settle_s, duration=s.settle_s + s.fig5_points_s),
        )
    )
    f = s.frames
    jobs.append(
        (
            "posture/knees-backward",
            "exp_flat",
            dict(
                gait="trot",
                speed=1.0,
                knees="backward",
                settle_s=2.5,
                duration=4.0,
                frames_at=(3.0, 3.15) if f else (),
            ),
        )
    )
    jobs.append(
        (
            "posture/yaw",
            "exp_flat",
            dict(
                gait="stand",
                yaw_rate=0.4,
                settle_s=2.5,
                duration=3.0 if s.name != "smoke" else 2.6,
                frames_at=((2.5,) if s.name == "smoke" else (2.99,)) if f else (),
            ),
        )
    )
    # Fig. 6b/6c: standing manoeuvres on the balance QP (controllers.limb).
    from cheetah3_gym.controllers.limb import LEG_ABOVE_BODY_DURATIONS

    wp_t = 2.5 + 1.0 + np.cumsum(LEG_ABOVE_BODY_DURATIONS)  # start + CoM shift + each waypoint
    jobs.append(
        (
            "posture/legs-above",
            "exp_stand",
            dict(limb=True, frames_at=tuple(float(t) for t in wp_t[1:5]) if f else ()),
        )
    )
    for name, pose in FIG6B_POSES.items():
        jobs.append(
            (
                f"posture/{name}",
                "exp_stand",
                dict(pose=pose, hold_s=2.0 if s.name != "smoke" else 0.5, frames_at=(5.0,) if f else ()),
            )
        )
    for seed in range(s.stairs_seeds):
        jobs.append(
            (
                f"stairs/{seed}",
                "exp_task",
                dict(
                    task="stairs",
                    seed=seed,
                    max_steps=s.task_max_steps,
                    frames_every_s=2.0 if (f and seed == 0) else 0.0,
                ),
            )
        )
    for seed in range(s.rope_seeds):
        jobs.append(
            (
                f"rope-stairs/{seed}",
                "exp_task",
                dict(task="rope-pull", terrain="stairs", seed=seed, max_steps=s.task_max_steps),
            )
        )
    return jobs


def _run_job(job):
    key, fn, kw = job
    t0 = time.perf_counter()
    out = globals()[fn](**kw)
    out["wall_s"] = time.perf_counter() - t0
    return key, out


def run_all(s: Settings, workers: int = 1, progress: bool = True) -> dict:
    """Run every job of ``plan(s)`` (in ``workers`` processes) and return {key: result}."""
    jobs = plan(s)
    results: dict = {}
    t0 = time.perf_counter()
    bar = _Progress(len(jobs), enabled=progress)
    if workers <= 1:
        for job in jobs:
            key, out = _run_job(job)
            results[key] = out
            bar.update(key)
    else:
        with ProcessPoolExecutor(workers) as pool:
            futures = [pool.submit(_run_job, job) for job in jobs]
            for fut in as_completed(futures):
                key, out = fut.result()
                results[key] = out
                bar.update(key)
    bar.close()
    results["_wall_s"] = time.perf_counter() - t0
    return results


class _Progress:
    """A one-line progress bar on stderr (jobs done / total, elapsed, last job)."""

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.done, self.enabled = total, 0, enabled
        self.t0 = time.perf_counter()
        self.update("")

    def update(self, key: str) -> None:
        if key:
            self.done += 1
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        el = time.perf_counter() - self.t0
        print(
            f"\r  [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} jobs, "
            f"{el:5.0f} s  {key[:40]:40s}",
            end="",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr)


# --------------------------------------------------------------------------------------
# Analysis: results → tables
# --------------------------------------------------------------------------------------


def analyse(s: Settings, results: dict, params=None) -> dict:
    """The report's numbers from the raw results (JSON-ready)."""
    from cheetah3_gym.plant.params import GRAVITY, Cheetah3Params

    p = params or Cheetah3Params()
    mg = p.total_mass * GRAVITY
    out: dict = {"settings": _settings_dict(s), "wall_s": results.get("_wall_s")}
    # Fig. 5 --------------------------------------------------------------------------
    fig5 = {}
    for label, speeds in s.fig5.items():
        pts, falls, runs = [], 0, []
        for v in speeds:
            r = results[f"fig5/{label}/{v}"]
            fell = bool(r["metrics"]["fell"] or r["metrics"]["diverged"])
            falls += fell
            if not fell:
                pts += [(sp, pw, v) for sp, pw in r["points"] if sp > 0.05]
            runs.append(
                {
                    "command_mps": v,
                    "fell": fell,
                    "split": r["split"],
                    "perception": r["metrics"].get("perception", {}),
                }
            )
        arr = np.array([(a, b) for a, b, _ in pts]) if pts else np.zeros((0, 2))
        # A line through the points of one commanded speed only says how the speed wobbles.
        distinct = len({c for _, _, c in pts})
        fit = np.polyfit(arr[:, 0], arr[:, 1], 1).tolist() if distinct >= 2 else None
        cot = (arr[:, 1] / (mg * arr[:, 0])).tolist() if len(arr) else []
        best = int(np.argmin(cot)) if cot else None
        fig5[label] = {
            "points": [(a, b, c) for a, b, c in pts],
            "cot": cot,
            "fit_w": fit,
            "falls": falls,
            "runs": runs,
            "min_cot": float(cot[best]) if cot else float("nan"),
            "min_cot_point": list(pts[best]) if cot else None,
        }
    out["fig5"] = fig5
    # Power budget: standing (the kick experiment's stand before its push) and trotting.
    out["force"] = force_capability(p)
    # Gaits ---------------------------------------------------------------------------
    table = gait_table(results, s.ladders, s.seeds)
    out["gaits"] = table
    lat, yaw = results["command/lateral"], results["command/yaw"]
    out["commands"] = {
        "lateral": {
            "command": 1.0,
            "fell": lat["metrics"]["fell"],
            "steady_mps": lat["steady_speed_mps"],
            "rmse_mps": lat["metrics"]["velocity_rmse_mps"],
            "paper": PAPER["lateral_mps"][0],
        },
        "yaw": {
            "command": math.pi,
            "fell": yaw["metrics"]["fell"],
            "rmse_radps": yaw["metrics"]["yaw_rate_rmse_radps"],
            "paper": PAPER["yaw_rate_radps"][0],
            "steady_radps": yaw["steady_yaw_rate_radps"],
        },
    }
    kicks: dict = {}
    for key, r in results.items():
        if key.startswith("kick/"):
            label = key.split("/")[1]
            kicks.setdefault(label, []).append(r)
    out["kicks"] = {
        label: {
            "seeds": len(rs),
            "falls": sum(bool(r["metrics"]["fell"]) for r in rs),
            "peak_lateral_mps": float(np.mean([r["peak_lateral_after_mps"] for r in rs])),
            "max_tilt_deg": float(max(r["max_tilt_after_deg"] for r in rs)),
            "tracked": label.endswith("-tracked"),
        }
        for label, rs in kicks.items()
    }
    transitions: dict = {}
    for key, r in results.items():
        if key.startswith("transition/"):
            _, g1, g2 = key.split("/")
            transitions.setdefault(g1, {})[g2] = {
                "speed_mps": transition_speed(g1, g2),
                "fell": bool(r["metrics"]["fell"] or r["metrics"]["diverged"]),
                "max_tilt_after_deg": r["max_tilt_after_deg"],
            }
    out["transitions"] = {"gaits": list(s.transition_gaits), "matrix": transitions}
    stand = results.get("power/stand")
    trot = results.get(f"fig5/trot-mpc/{s.fig5['trot-mpc'][-1]}") if "trot-mpc" in s.fig5 else None
    out["power_budget"] = {
        "stand": stand["split"] if stand else None,
        "trot": trot["split"] if trot else None,
        "trot_speed_mps": s.fig5["trot-mpc"][-1] if trot else None,
    }
    # Stance-height sweep of the MPC trot's power (the motion of the tasks is the first) --
    sweep = {}
    for h in s.stance_heights:
        row = {}
        for v in s.stance_speeds:
            r = results[f"stance-height/{h}/{v}"]
            fell = bool(r["metrics"]["fell"] or r["metrics"]["diverged"])
            sp = r["steady_speed_mps"]
            # Battery power after settle_s: copper loss plus net mechanical power, per tick
            # (the terms of the 1 s points, without their window).
            split = r["split"]
            net = (
                np.sum(split["copper_w"])
                + np.sum(split["mech_positive_w"])
                + np.sum(split["mech_negative_w"])
            )
            power = float("nan") if fell else float(net)
            row[str(v)] = {
                "fell": fell,
                "power_w": power,
                "steady_speed_mps": sp,
                "cot": power / (mg * sp) if math.isfinite(power) and sp > 0.05 else float("nan"),
                "copper_w": float(np.sum(r["split"]["copper_w"])),
            }
        sweep[str(h)] = row
    out["stance_height"] = sweep
    # Stairs and rope pulls -------------------------------------------------------------
    for name in ("stairs", "rope-stairs"):
        recs = [results[k] for k in sorted(results) if k.startswith(name + "/")]
        out[name] = {
            "episodes": len(recs),
            "success": int(sum(bool(r["metrics"].get("success")) for r in recs)),
            "terminations": [r["metrics"].get("termination") for r in recs],
            "perception": _mean_dicts([r["perception"] for r in recs]),
            "pulls": [r["metrics"].get("pulls") for r in recs],
        }
    # Fig. 6b/6c: standing manoeuvres -------------------------------------------------
    out["stand_moves"] = {
        k.split("/", 1)[1]: {kk: v for kk, v in r.items() if kk != "frames"}
        for k, r in results.items()
        if k.startswith("posture/") and "fell" in r
    }
    # Perception per gait (the lowest rung of each ladder, the steadiest run) -----------
    perc = {}
    for gait in s.ladders:
        perc[gait] = table[gait]["rungs"][0]["perception"]
    perc["stairs"] = out["stairs"]["perception"]
    out["perception"] = perc
    return out


def _mean_dicts(dicts: list[dict]) -> dict:
    keys = set().union(*dicts) if dicts else set()
    out = {}
    for k in sorted(keys):
        vals = [float(d[k]) for d in dicts if d.get(k) is not None and math.isfinite(float(d[k]))]
        out[k] = float(np.mean(vals)) if vals else float("nan")
    return out


def _settings_dict(s: Settings) -> dict:
    d = asdict(s)
    d["fig5"] = {k: list(v) for k, v in s.fig5.items()}
    d["ladders"] = {k: list(v) for k, v in s.ladders.items()}
    return d


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else None
    return v


# --------------------------------------------------------------------------------------
# Writing: figures, Markdown, HTML
# --------------------------------------------------------------------------------------

FIGURES = (
    "fig5_power_cot.png",
    "force_capability.png",
    "power_budget.png",
    "stance_height.png",
    "gait_speeds.png",
    "stairs_strip.png",
    "postures.png",
    "limb_motion.png",
    "perception.png",
)


def write_figures(a: dict, results: dict, figdir: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(figdir, exist_ok=True)
    written = []

    def save(fig, name):
        path = os.path.join(figdir, name)
        fig.savefig(path, dpi=80)
        plt.close(fig)
        written.append(name)

    # Fig. 5: power and CoT against speed.
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    colours = {
        "trot-qp": "tab:blue",
        "trot-mpc": "tab:orange",
        "bound-mpc": "tab:green",
        "pace-mpc": "tab:red",
    }
    for label, f in a["fig5"].items():
        pts = np.array([(x, y) for x, y, _ in f["points"]]) if f["points"] else np.zeros((0, 2))
        c = colours.get(label, None)
        if len(pts):
            ax1.scatter(pts[:, 0], pts[:, 1], s=10, color=c, label=label)
            ax2.scatter(pts[:, 0], f["cot"], s=10, color=c, label=label)
        if f["fit_w"] is not None and len(pts):
            xs = np.linspace(pts[:, 0].min(), pts[:, 0].max(), 10)
            ax1.plot(xs, np.polyval(f["fit_w"], xs), color=c)
    ax2.axhline(PAPER["lowest_cot_trot"][0], color="k", ls="--", lw=1, label="paper: lowest trot CoT 0.45")
    ax1.set(xlabel="speed, m/s", ylabel="battery power, W", title="power (1 s averages, linear fits)")
    ax2.set(xlabel="speed, m/s", ylabel="CoT = P / (m g v)", title="cost of transport")
    ax1.legend(fontsize=7)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "fig5_power_cot.png")

    # Sec. II-B: force capability.
    fc = a["force"]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(np.array(fc["extension"]) * 100, fc["force_n"], label="simulated leg (Jᵀ f ≤ τ_max)")
    ax.scatter(
        [30, 70],
        [PAPER["force_min_extension_n"][0], PAPER["force_70pct_extension_n"][0]],
        color="k",
        marker="v",
        label="paper: over 700 N / over 1000 N",
    )
    ax.axhline(fc["body_weight_n"], color="grey", ls=":", label="body weight")
    ax.set(xlabel="leg extension, % of l1 + l2", ylabel="vertical force capability, N", ylim=(0, 3000))
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "force_capability.png")

    # Power budget.
    fig, ax = plt.subplots(figsize=(6, 3.5))
    kinds = ["abad", "hip", "knee"]
    pb = a["power_budget"]
    width = 0.35
    for i, (name, split) in enumerate(
        (("stand", pb["stand"]), (f"trot {pb['trot_speed_mps']} m/s", pb["trot"]))
    ):
        if split is None:
            continue
        x = np.arange(3) + i * width
        ax.bar(x, split["copper_w"], width, label=f"{name}: copper loss", alpha=0.8)
        ax.bar(
            x,
            split["mech_positive_w"],
            width,
            bottom=split["copper_w"],
            label=f"{name}: positive mech.",
            alpha=0.5,
            hatch="//",
        )
    ax.set_xticks(np.arange(3) + width / 2, kinds)
    ax.set(ylabel="W, four legs", title="where the battery power goes")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "power_budget.png")

    # Stance-height sweep.
    sh = a.get("stance_height") or {}
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for h, row in sh.items():
        vs = [float(v) for v in row if not row[v]["fell"]]
        ax.plot(vs, [row[str(v)]["cot"] for v in vs], "o-", label=f"trunk {float(h):.2f} m")
    ax.axhline(PAPER["lowest_cot_trot"][0], color="k", ls="--", label="paper: lowest trot CoT 0.45")
    ax.set(xlabel="speed, m/s", ylabel="CoT", title="MPC trot: CoT against stance height")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "stance_height.png")

    # Gait speeds.
    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = list(a["gaits"])
    sim_v = [a["gaits"][g]["top_speed_mps"] if a["gaits"][g]["top_command_mps"] else 0.0 for g in names]
    paper_v = [a["gaits"][g]["paper_mps"] for g in names]
    x = np.arange(len(names))
    ax.bar(x - 0.2, sim_v, 0.4, label="simulated top speed")
    ax.bar(x + 0.2, [v if math.isfinite(v) else 0.0 for v in paper_v], 0.4, label="MPC paper (hardware)")
    ax.set_xticks(x, names, fontsize=8)
    ax.set(ylabel="m/s")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "gait_speeds.png")

    # Frame strips.
    stairs0 = results.get("stairs/0", {}).get("frames") or []
    _strip(plt, stairs0, os.path.join(figdir, "stairs_strip.png"), "blind stairs, seed 0 (every 2 s)")
    written.append("stairs_strip.png")
    post = (results.get("posture/knees-backward", {}).get("frames") or [])[:1] + (
        results.get("posture/yaw", {}).get("frames") or []
    )[:1]
    _strip(
        plt,
        post,
        os.path.join(figdir, "postures.png"),
        "knees backward, trotting 1 m/s | trunk yawed over planted feet",
    )
    written.append("postures.png")
    limb = (results.get("posture/legs-above", {}).get("frames") or [])[:4]
    poses = [(results.get(f"posture/{n}", {}).get("frames") or [None])[0] for n in FIG6B_POSES]
    _strip(
        plt,
        limb + [p for p in poses if p is not None],
        os.path.join(figdir, "limb_motion.png"),
        "front-right leg forward, straight up above the trunk, knee backward, knee forward "
        "(Fig. 6c) | roll 0.4 rad, pitch 0.35 rad lowered 8 cm (Fig. 6b)",
    )
    written.append("limb_motion.png")

    # Perception.
    perc = a["perception"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.5))
    names = list(perc)
    x = np.arange(len(names))
    ax1.bar(x - 0.2, [_nz(perc[n].get("velocity_rmse_mps")) for n in names], 0.4, label="velocity RMSE, m/s")
    ax1.bar(x + 0.2, [_nz(perc[n].get("height_rmse_m")) * 10 for n in names], 0.4, label="height RMSE, dm")
    ax1.set_xticks(x, names, fontsize=8)
    ax1.legend(fontsize=7)
    ax1.set(title="state estimator against truth")
    ax2.bar(x - 0.2, [_nz(perc[n].get("contact_precision")) for n in names], 0.4, label="precision")
    ax2.bar(x + 0.2, [_nz(perc[n].get("contact_recall")) for n in names], 0.4, label="recall")
    ax2.set_xticks(x, names, fontsize=8)
    ax2.set(ylim=(0.5, 1.0), title="contact detection against true contacts")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    save(fig, "perception.png")
    return written


def _nz(v) -> float:
    return 0.0 if v is None or not math.isfinite(float(v)) else float(v)


def _strip(plt, frames, path, title) -> None:
    n = max(len(frames), 1)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.6))
    axes = np.atleast_1d(axes)
    for ax in axes:
        ax.axis("off")
    if not frames:
        axes[0].text(0.5, 0.5, "no frames rendered", ha="center", va="center")
    for ax, img in zip(axes, frames, strict=False):
        ax.imshow(img)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _fmt(v, spec=".2f") -> str:
    if v is None:
        return "–"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "–" if not math.isfinite(f) else format(f, spec)


def _ratio(sim, paper) -> str:
    try:
        s, p = float(sim), float(paper)
    except (TypeError, ValueError):
        return "–"
    if not (math.isfinite(s) and math.isfinite(p)) or p == 0:
        return "–"
    return f"{s / p:.2f}"


def _ordered(d: dict, order) -> dict:
    """``d`` with the keys of ``order`` first, in that order (JSON round trips sort keys)."""
    return {**{k: d[k] for k in order if k in d}, **{k: v for k, v in d.items() if k not in order}}


def markdown(a: dict) -> str:
    """The report as Markdown."""
    a = dict(a)
    a["fig5"] = _ordered(a["fig5"], ("trot-qp", "trot-mpc", "bound-mpc", "pace-mpc"))
    a["gaits"] = _ordered(a["gaits"], tuple(GAIT_NAMES_PAPER))
    a["perception"] = _ordered(a["perception"], (*GAIT_NAMES_PAPER, "stairs"))
    s = a["settings"]
    L: list[str] = []
    L.append("# The Cheetah 3 paper, reproduced in simulation\n")
    flag = {"full": "", "quick": " --quick"}.get(s["name"], f" --settings {s['name']}")
    L.append(
        f"Generated by `cheetah3 reproduce{flag}` ({s['name']} settings, {_fmt(a.get('wall_s'), '.0f')} s "
        "of wall time). The blind reference controller throughout: Kalman estimator, contact "
        'detection, sensor noise. "Paper" is Bledt et al., IROS 2018; "MPC paper" Di Carlo et al., '
        "IROS 2018 (hardware figures). Ratio = simulated / paper.\n"
    )
    # Fig. 5
    L.append("## Fig. 5: power and cost of transport against speed\n")
    L.append("![Fig. 5](figures/fig5_power_cot.png)\n")
    L.append(
        "Points: 1 s averages of battery power (motors only; the computer's 85 W excluded, as in "
        "the paper) over steady running on flat ground at the commanded speed. Lines: linear fits "
        "of power to speed.\n"
    )
    L.append("| gait | speeds run, m/s | falls | power fit P = a + b v | lowest CoT | paper | ratio |")
    L.append("|---|---|---|---|---|---|---|")
    for label, f in a["fig5"].items():
        speeds = ", ".join(_fmt(r["command_mps"], "g") for r in f["runs"])
        fit = (
            f"{_fmt(f['fit_w'][1], '.0f')} W + {_fmt(f['fit_w'][0], '.0f')} W·s/m · v" if f["fit_w"] else "–"
        )
        paper = PAPER["lowest_cot_trot"][0] if label.startswith("trot") else None
        L.append(
            f"| {label} | {speeds} | {f['falls']} | {fit} | {_fmt(f['min_cot'])} | "
            f"{_fmt(paper) if paper else 'not stated'} | {_ratio(f['min_cot'], paper) if paper else '–'} |"
        )
    L.append("")
    L.append("### Where the power goes\n")
    L.append("![power budget](figures/power_budget.png)\n")
    pb = a["power_budget"]
    for name, split in (
        ("standing", pb["stand"]),
        (f"trotting at {pb['trot_speed_mps']} m/s (MPC)", pb["trot"]),
    ):
        if split is None:
            continue
        cu, mp, mn = (np.sum(split[k]) for k in ("copper_w", "mech_positive_w", "mech_negative_w"))
        L.append(
            f"- {name}: copper loss {cu:.0f} W (abad {split['copper_w'][0]:.0f}, hip "
            f"{split['copper_w'][1]:.0f}, knee {split['copper_w'][2]:.0f}), positive mechanical power "
            f"{mp:.0f} W, braking {abs(mn):.0f} W (fed back to the bus, averaged over the run)."
        )
    tm = a["fig5"].get("trot-mpc")
    if tm and tm["min_cot_point"]:
        v, pw, cmd = tm["min_cot_point"]
        run = next(r for r in tm["runs"] if r["command_mps"] == cmd)
        cu = float(np.sum(run["split"]["copper_w"]))
        knee = run["split"]["copper_w"][2]
        net = float(np.sum(run["split"]["mech_positive_w"]) + np.sum(run["split"]["mech_negative_w"]))
        mg = a["force"]["body_weight_n"]
        paper_w = PAPER["lowest_cot_trot"][0] * mg * v
        stand_cu = float(np.sum(pb["stand"]["copper_w"])) if pb["stand"] else float("nan")
        run_pts = [q for q in tm["points"] if q[2] == cmd]
        run_p = float(np.mean([q[1] for q in run_pts]))
        run_v = float(np.mean([q[0] for q in run_pts]))
        L.append(
            f"\nThe MPC trot's lowest 1 s CoT is {tm['min_cot']:.2f} ({pw:.0f} W at {v:.2f} m/s, in "
            f"the {cmd:g} m/s run); the paper's 0.45 at that speed would be {paper_w:.0f} W "
            f"(the simulation draws {pw / paper_w:.2f}× that). The 1 s points scatter: "
            "averaged over the whole "
            f"{cmd:g} m/s run the trot draws {run_p:.0f} W (CoT {run_p / (mg * run_v):.2f}), "
            f"{cu:.0f} W of it copper loss ({knee:.0f} W in the knees) and {net:.0f} W net "
            "mechanical power. Standing alone costs "
            f"{stand_cu:.0f} W of copper loss, as much as the paper's lowest CoT (0.45) at "
            f"{stand_cu / (0.45 * mg):.2f} m/s: with the foot under the hip the knee carries the "
            "whole vertical load (the hip's moment arm is zero); hand-derived for the nominal "
            "stance (``cheetah3_gym.plant.params``, module docstring): 184 W. In the other reading of "
            "the MIT constants (i = τ / (K_t N), P = i² R) every copper loss here would be 1.5× "
            "larger."
        )
        if tm["fit_w"] is not None:
            b, a0 = tm["fit_w"]
            slack = PAPER["lowest_cot_trot"][0] * mg - b
            where = (
                f"at {a0 / slack:.1f} m/s"
                if slack > 0 and a0 > 0
                else f"at no speed (its CoT tends to {b / mg:.2f} at high speed)"
            )
            L.append(
                f"By its linear power fit ({a0:.0f} W + {b:.0f} W·s/m · v) the MPC trot would reach "
                f"the paper's CoT 0.45 {where}."
            )
        per = []
        for r in tm["runs"]:
            q = [x for x in tm["points"] if x[2] == r["command_mps"]]
            if q:
                pm, vm = float(np.mean([x[1] for x in q])), float(np.mean([x[0] for x in q]))
                per.append(f"{r['command_mps']:g} m/s: {pm:.0f} W, CoT {pm / (mg * vm):.2f}")
        if per:
            L.append("Mean power and CoT of the MPC trot per commanded speed: " + "; ".join(per) + ".")
    L.append(
        "\nThe power model (``cheetah3_gym.plant.actuators``, constants and derivation in "
        "``Cheetah3Params``): i_q = τ / (1.5 K_t N), P = 1.5 R i_q² + τ ω per motor, the MIT actuator "
        "model's convention. Copper loss of force production dominates, as the paper says of the "
        'hardware ("dominated by force production cost rather than the mechanical CoT"). The '
        "simulated battery power leaves out what the hardware's battery current includes beyond "
        "the motors' copper and mechanical power: the drives' switching and conduction losses and "
        "the leg controllers' electronics (the paper gives no figure for them). The stance "
        "height 0.45 m is the MIT code's Cheetah 3 body height; the legs then work at 66 % "
        'extension (hip to ground), near the paper\'s "typical" 70 %.\n'
    )
    sh = a.get("stance_height") or {}
    if sh:
        mg = a["force"]["body_weight_n"]
        l_sum = a["force"]["leg_length_m"]
        speeds = list(next(iter(sh.values())))
        L.append("### Stance height: where the rest of the power goes\n")
        L.append("![stance height](figures/stance_height.png)\n")
        L.append(
            "The same MPC trot and the same power model with only the nominal trunk height "
            "changed (``LocomotionConfig.height``; 0.45 m is the tasks' height, the others are "
            "a sensitivity sweep, not a tuning: the paper does not state the stance height of its "
            "treadmill runs). Mean battery power over the steady running, CoT = P / (m g v).\n"
        )
        L.append(
            "| trunk height | extension (hip to ground) | "
            + " | ".join(f"{v} m/s: P, CoT" for v in speeds)
            + " | lowest CoT / paper 0.45 |"
        )
        L.append("|---|---|" + "---|" * len(speeds) + "---|")
        for h, row in sh.items():
            cells, cots = [], []
            for v in speeds:
                c = row[v]
                if c["fell"]:
                    cells.append("fell")
                else:
                    cells.append(f"{c['power_w']:.0f} W, {c['cot']:.2f}")
                    cots.append(c["cot"])
            best = min(cots) if cots else float("nan")
            ext = float(h) / l_sum  # hip to ground, as a fraction of l1 + l2
            L.append(
                f"| {float(h):.2f} m | {ext * 100:.0f} % | " + " | ".join(cells) + f" | {best / 0.45:.2f} |"
            )
        lo = min(sh, key=float)
        hi = max(sh, key=float)
        v_ref = speeds[len(speeds) // 2]
        p_lo, p_hi = sh[lo][v_ref]["power_w"], sh[hi][v_ref]["power_w"]
        if math.isfinite(p_lo) and math.isfinite(p_hi):
            L.append(
                f"\nAt {v_ref} m/s the trot at {float(hi):.2f} m draws {p_lo - p_hi:.0f} W less than at "
                f"{float(lo):.2f} m ({p_hi / p_lo:.2f}×), nearly all of it knee copper loss "
                f"({sh[lo][v_ref]['copper_w']:.0f} → {sh[hi][v_ref]['copper_w']:.0f} W of copper loss): with "
                "the foot under the hip the knee's torque is the leg load times the knee's horizontal "
                "offset, l · √(1 − e²) for extension e, and copper loss goes with its square. The "
                "simulated trot's gap to the paper's CoT is therefore a matter of posture, which the "
                "paper leaves open, not of the power model: with the same model a taller stance "
                "reaches the paper's lowest CoT. The tasks keep 0.45 m (their trot must not move)."
            )
        L.append("")
    # Force capability
    fc = a["force"]
    ext = np.array(fc["extension"])
    f_min = fc["force_n"][0]
    f70 = float(np.interp(0.70, ext, fc["force_n"]))
    L.append("## Sec. II-B: vertical force capability per leg\n")
    L.append("![force capability](figures/force_capability.png)\n")
    L.append(
        "Largest vertical ground force with every joint within its peak torque (Table II, knee "
        "×1.15), foot straight below the hip, from the leg Jacobian.\n"
    )
    L.append("| extension | simulated, N | limiting joint | paper | ratio |")
    L.append("|---|---|---|---|---|")
    L.append(
        f"| {ext[0] * 100:.0f} % (least computed) | {f_min:.0f} | {fc['limiting_joint'][0]} | over 700 N | "
        f"{_ratio(f_min, 700.0)} |"
    )
    L.append(f"| 70 % | {f70:.0f} | knee | over 1000 N | {_ratio(f70, 1000.0)} |")
    L.append(
        f"| → 0 (folded; τ_knee / l2) | {fc['folded_limit_n']:.0f} | knee | over 700 N | "
        f"{_ratio(fc['folded_limit_n'], 700.0)} |"
    )
    L.append("")
    # Gaits
    L.append("## Gaits and speeds (MPC paper)\n")
    L.append("![gait speeds](figures/gait_speeds.png)\n")
    st = a["settings"]
    L.append(
        f"Top speed: the highest rung of the ladder held {st['hold_s']:g} s after the 2 s stand and "
        f"ramp without a fall on each of {st['seeds']} seed(s), at a steady speed of at least 85 % of "
        "the command, with every lower rung held too (the steady speed is what the table reports). "
        "The command filter caps the forward speed at 3.0 m/s (`CommandConfig.max_forward_speed`, "
        "the MPC paper's fastest gait), so no ladder goes higher.\n"
    )
    L.append("| gait | ladder, m/s (falls/seeds) | top command | steady speed | hardware | ratio |")
    L.append("|---|---|---|---|---|---|")
    for g, row in a["gaits"].items():
        lad = ", ".join(
            f"{r['command_mps']:g} ({r['falls']}/{r['seeds']}{'' if r['held'] else ', not held'})"
            for r in row["rungs"]
        )
        paper = row["paper_mps"] if row["paper_mps"] is not None else float("nan")
        L.append(
            f"| {GAIT_NAMES_PAPER.get(g, g)} (`{g}`) | {lad} | {_fmt(row['top_command_mps'], 'g')} | "
            f"{_fmt(row['top_speed_mps']) if row['top_command_mps'] else '–'} | "
            f"{_fmt(paper) if math.isfinite(paper) else 'not stated'} | "
            f"{_ratio(row['top_speed_mps'], paper) if row['top_command_mps'] else '–'} |"
        )
    c = a["commands"]
    cl, cy = c["lateral"], c["yaw"]
    L.append(
        f"| lateral trot, m/s | 1.0 sideways: {'fell' if cl['fell'] else 'held'}, RMSE "
        f"{_fmt(cl['rmse_mps'])} m/s | 1.0 | {_fmt(cl['steady_mps'])} | 1.00 | "
        f"{_ratio(cl['steady_mps'], cl['paper'])} |"
    )
    L.append(
        f"| trot turning in place, rad/s | π: {'fell' if cy['fell'] else 'held'}, yaw-rate RMSE "
        f"{_fmt(cy['rmse_radps'])} rad/s | 3.14 | {_fmt(cy['steady_radps'])} | 3.14 | "
        f"{_ratio(cy['steady_radps'], cy['paper'])} |"
    )
    L.append("")
    L.append("### Kick recovery\n")
    L.append(
        "A lateral force on the trunk for 0.2 s; peak true sideways speed and largest roll or pitch "
        "after it. MPC paper: kicks over 1 m/s sideways recovered within about 10°.\n"
    )
    L.append(
        "Cases marked *tracked* set `LocomotionConfig.walking_push_speed` "
        f"= {KICK_TRACK_SPEED} m/s: while walking, a velocity error above it re-anchors the "
        "reference at the robot's motion (as the standing robot's push recovery does), so the plan "
        "goes with the kick and decelerates within the command filter's limits. It is off in the "
        "tasks' reference (rope pulls raise velocity errors of 1 to 1.8 m/s, so turning it on "
        "would change the calibrated tasks); without it the trot is tripped over its outer legs "
        "by the plan's demand for an instant stop.\n"
    )
    L.append("| case | falls / seeds | mean peak sideways speed, m/s | largest tilt, ° | paper |")
    L.append("|---|---|---|---|---|")
    for k, r in a["kicks"].items():
        label = k.replace("-tracked", " N, tracked") if r["tracked"] else f"{k} N"
        L.append(
            f"| {label} | {r['falls']}/{r['seeds']} | {_fmt(r['peak_lateral_mps'])} | "
            f"{_fmt(r['max_tilt_deg'], '.1f')} | > 1 m/s within 10° |"
        )
    L.append("")
    tr = a.get("transitions", {"gaits": [], "matrix": {}})
    if tr["gaits"]:
        L.append("### Gait transitions\n")
        L.append(
            f"Each cell: a run in the row's gait switched to the column's (the scheduler's smooth "
            f"transition), {a['settings'].get('transition_s', 4.0):g} s in each, at the middle of "
            "the speeds both gaits hold (`GAIT_SPEED_RANGE`); the largest roll or pitch after the "
            "switch, or *fell*. \u2013: the two gaits share no speed.\n"
        )
        g = tr["gaits"]
        L.append("| from \\ to | " + " | ".join(g) + " |")
        L.append("|---|" + "---|" * len(g))
        for g1 in g:
            cells = []
            for g2 in g:
                c = tr["matrix"].get(g1, {}).get(g2)
                if g1 == g2:
                    cells.append("")
                elif c is None:
                    cells.append("\u2013")
                elif c["fell"]:
                    cells.append(f"**fell** ({c['speed_mps']:g} m/s)")
                else:
                    cells.append(f"{_fmt(c['max_tilt_after_deg'], '.0f')}° ({c['speed_mps']:g} m/s)")
            L.append(f"| {g1} | " + " | ".join(cells) + " |")
        L.append("")
    # Stairs
    L.append("## Sec. IV-C, Fig. 7: blind stairs and rope pulls\n")
    L.append("![stairs](figures/stairs_strip.png)\n")
    sa, ra = a["stairs"], a["rope-stairs"]
    L.append("| experiment | success | terminations | paper |")
    L.append("|---|---|---|---|")
    L.append(
        f"| stairs, 17.8 cm rise, 27.9 cm run, 4 steps to a platform | {sa['success']}/{sa['episodes']} | "
        f"{', '.join(str(t) for t in sa['terminations'])} | climbed blind (hardware, no success rate) |"
    )
    L.append(
        f"| rope pulls on the stairs | {ra['success']}/{ra['episodes']} | "
        f"{', '.join(str(t) for t in ra['terminations'])} | pulled off the steps, kept climbing |"
    )
    L.append("")
    # Postures
    L.append("## Fig. 6: postures\n")
    L.append("![postures](figures/postures.png)\n")
    L.append(
        "Knees backward: the same controllers trot with the knees pointing backward (Fig. 6a). "
        "Exaggerated yaw: the trunk turned over planted feet by a yaw-rate command in the "
        "standing gait (Fig. 6b).\n"
    )
    L.append("![limb motion](figures/limb_motion.png)\n")
    sm = a.get("stand_moves", {})
    L.append(
        "Standing manoeuvres on the balance QP (Sec. III-C) with the blind estimator "
        "(``controllers.limb``). A commanded body pose (Fig. 6b: ``set_body_pose``) offsets "
        "the QP's desired orientation and height, rate-limited. A free leg (Fig. 6c: "
        "``start_limb_motion``): the support polygon of eq. (10)–(15) first slides the CoM "
        "onto the other three feet, then the front-right leg leaves the contact set and "
        "follows joint-space waypoints, fully above the body, the hip being continuous and "
        "the knee turning both ways, and comes back into the contact set. The paper gives "
        "photographs, not numbers; the table states what the simulation reached (true state).\n"
    )
    L.append("| manoeuvre | commanded | reached | ratio | largest tilt, ° | fell |")
    L.append("|---|---|---|---|---|---|")
    for name in FIG6B_POSES:
        r = sm.get(name)
        if not r:
            continue
        roll_c, pitch_c, dz = (math.degrees(r["command"][0]), math.degrees(r["command"][1]), r["command"][2])
        if roll_c:
            cmd, got, ratio = (
                f"roll {roll_c:.1f}°",
                f"{r['final_roll_deg']:.1f}°",
                r["final_roll_deg"] / roll_c,
            )
        else:
            cmd = f"pitch {pitch_c:.1f}°, height {dz * 100:+.0f} cm"
            got = f"{r['final_pitch_deg']:.1f}°, {(r['final_height_m'] - r['start_height_m']) * 100:+.1f} cm"
            ratio = r["final_pitch_deg"] / pitch_c
        L.append(f"| pose `{name}` | {cmd} | {got} | {ratio:.2f} | {r['max_tilt_deg']:.1f} | {r['fell']} |")
    r = sm.get("legs-above")
    if r:
        L.append(
            f"| front-right leg above the body | hip −3.0 rad, knee −1.4 to 2.2 rad | hip "
            f"{r['highest_hip_rad']:.2f} rad, knee {r['knee_range_rad'][0]:.2f} to "
            f"{r['knee_range_rad'][1]:.2f} rad; joint error RMS {r['joint_rms_error_rad']:.3f}, "
            f"max {r['joint_max_error_rad']:.3f} rad; {r['free_s']:.1f} s on three legs; "
            f"{'back on four legs' if r['finished'] else 'not back on four legs'} | – | "
            f"{r['max_tilt_deg']:.1f} | {r['fell']} |"
        )
    L.append("")
    # Perception
    L.append("## Sec. III-A, III-H: blind perception\n")
    L.append("![perception](figures/perception.png)\n")
    L.append(
        "Estimator against ground truth over the steady state; the contact detector's output ŝ "
        "against the simulator's true foot contacts, per leg and tick; touchdown and lift-off "
        "events matched within 50 ms (delay: detected minus true, negative = early). A true "
        "contact is any contact of the foot, so on the stairs a swing foot brushing a riser or a "
        "tread's edge counts as one, which the detector (rightly, for the gait) does not report: "
        "its recall and the touchdowns found there are lower bounds. Flat-ground height errors are "
        "small because the estimator's contact-height measurement (eq. 23) is exact on flat "
        "ground. The paper and ref. [11] give no numbers for the hardware's estimator here; the "
        "table stands alone.\n"
    )
    L.append(
        "| run | velocity RMSE, m/s | height RMSE, mm | roll / pitch RMSE, ° | contact precision / recall | "
        "touchdowns found, delay ms | lift-offs found, delay ms |"
    )
    L.append("|---|---|---|---|---|---|---|")
    for n, pc in a["perception"].items():
        L.append(
            f"| {n} | {_fmt(pc.get('velocity_rmse_mps'), '.3f')} | "
            f"{_fmt(_mm(pc.get('height_rmse_m')), '.1f')} | "
            f"{_fmt(pc.get('roll_rmse_deg'))} / {_fmt(pc.get('pitch_rmse_deg'))} | "
            f"{_fmt(pc.get('contact_precision'), '.3f')} / {_fmt(pc.get('contact_recall'), '.3f')} | "
            f"{_fmt(_pct(pc.get('touchdown_detected')), '.0f')} %, "
            f"{_fmt(pc.get('touchdown_delay_ms'), '.1f')} | "
            f"{_fmt(_pct(pc.get('liftoff_detected')), '.0f')} %, {_fmt(pc.get('liftoff_delay_ms'), '.1f')} |"
        )
    L.append("")
    L.append("Every number of this report is in `results.json` beside it.\n")
    return "\n".join(L)


def _mm(v):
    return None if v is None else float(v) * 1e3


def _pct(v):
    return None if v is None else float(v) * 100


def to_html(md: str, title: str = "Cheetah 3 reproduced") -> str:
    """A static page of the report: the Markdown subset ``markdown`` writes (headings, tables,
    images, paragraphs, lists), no external resources."""
    import re

    def inline(text: str) -> str:
        t = html.escape(text)
        t = re.sub(r"!\[([^\]]*)\]\(([^)]+)\)", r'<img alt="\1" src="\2">', t)
        t = re.sub(r"``([^`]+)``|`([^`]+)`", lambda m: f"<code>{m.group(1) or m.group(2)}</code>", t)
        return t

    out = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
        (
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
            "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 6px;font-size:90%}"
            "img{max-width:100%}</style></head><body>"
        ),
    ]
    lines = md.split("\n")
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{inline(line[level:].strip())}</h{level}>")
        elif line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            out.append("<table>")
            for j, r in enumerate(rows):
                if j == 1 and all(set(c) <= set("-: ") for c in r):
                    continue
                tag = "th" if j == 0 else "td"
                out.append("<tr>" + "".join(f"<{tag}>{inline(c)}</{tag}>" for c in r) + "</tr>")
            out.append("</table>")
            continue
        elif line.startswith("- "):
            out.append("<ul>")
            while i < len(lines) and lines[i].startswith("- "):
                out.append(f"<li>{inline(lines[i][2:])}</li>")
                i += 1
            out.append("</ul>")
            continue
        elif line.strip():
            out.append(f"<p>{inline(line)}</p>")
        i += 1
    out.append("</body></html>")
    return "\n".join(out)


def _write_atomic(path: str, text: str) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def reproduce(out_dir: str, settings: Settings, workers: int = 1, progress: bool = True) -> dict:
    """Run everything and write the report into ``out_dir``; returns the analysis."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise RuntimeError(
            "cheetah3 reproduce draws its figures with matplotlib: pip install matplotlib"
        ) from None
    os.makedirs(out_dir, exist_ok=True)
    results = run_all(settings, workers=workers, progress=progress)
    a = analyse(settings, results)
    a["figures"] = write_figures(a, results, os.path.join(out_dir, "figures"))
    md = markdown(a)
    _write_atomic(os.path.join(out_dir, "report.md"), md)
    _write_atomic(os.path.join(out_dir, "report.html"), to_html(md))
    _write_atomic(os.path.join(out_dir, "results.json"), json.dumps(_jsonable(a), indent=1))
    return a


def rerender(out_dir: str) -> dict:
    """Write ``report.md`` and ``report.html`` again from ``out_dir/results.json`` (the
    figures stay as they are): for a change of the report's text without re-running."""
    path = os.path.join(out_dir, "results.json")
    if not os.path.exists(path):
        raise RuntimeError(f"{path}: no results to render (run cheetah3 reproduce --out {out_dir} first)")
    with open(path, encoding="utf-8") as fh:
        a = json.load(fh)
    md = markdown(a)
    _write_atomic(os.path.join(out_dir, "report.md"), md)
    _write_atomic(os.path.join(out_dir, "report.html"), to_html(md))
    return a


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------


def add_parser(subparsers) -> None:
    ap = subparsers.add_parser("reproduce", help="re-run the paper's experiments and write a report")
    ap.set_defaults(handler=main)
    ap.add_argument("--out", default="reproduce_report", help="output folder (default: reproduce_report)")
    ap.add_argument("--quick", action="store_true", help="few points and seeds (about 5 minutes)")
    ap.add_argument("--settings", choices=sorted(SETTINGS), default=None, help=_suppress())
    ap.add_argument("--rerender", action="store_true", help=_suppress())
    ap.add_argument(
        "--workers",
        type=int,
        default=max(1, min(4, (os.cpu_count() or 1))),
        help="worker processes (default: CPU count, at most 4)",
    )


def _suppress():
    import argparse

    return argparse.SUPPRESS


def main(args) -> int:
    if args.workers < 1:
        print(f"cheetah3 reproduce: --workers {args.workers}: expected a positive integer", file=sys.stderr)
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen frames, before MuJoCo loads
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    settings = SETTINGS[args.settings] if args.settings else (QUICK if args.quick else FULL)
    t0 = time.perf_counter()
    try:
        if args.rerender:
            rerender(args.out)
        else:
            reproduce(args.out, settings, workers=args.workers, progress=sys.stderr.isatty())
    except RuntimeError as exc:
        print(f"cheetah3 reproduce: {exc}", file=sys.stderr)
        return 2
    print(
        f"cheetah3 reproduce: report written to {os.path.join(args.out, 'report.md')} "
        f"(and report.html, results.json, figures/) in {time.perf_counter() - t0:.0f} s"
    )
    return 0


__all__ = [
    "FULL",
    "PAPER",
    "QUICK",
    "SMOKE",
    "Settings",
    "add_parser",
    "analyse",
    "force_capability",
    "main",
    "markdown",
    "plan",
    "reproduce",
    "run_all",
    "to_html",
]
