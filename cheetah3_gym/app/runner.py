"""Closed-loop runs of the reference controller on flat ground (the ``cheetah3 run`` job).

``run_flat(RunSpec(...))`` runs the ``Cheetah3/Flat-v0`` task (``envs.flat``) with the
reference policy: the same closed loop as every task. The controller sees only sensor
readings; ground truth goes to the metrics (and to the controller only with
``estimator="ground-truth"``). Numerical trouble never raises: a diverged simulation ends
the run with ``diverged=True`` and the metrics so far.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

from cheetah3_gym.plant.metrics import EpisodeMetrics
from cheetah3_gym.plant.simulator import Randomization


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
    walking_push_speed: float = 0.0
    """``LocomotionConfig.walking_push_speed``: while walking, re-anchor the reference at
    a velocity error above this (m/s; 0: off, the tasks' reference)."""
    gait_schedule: tuple[tuple[float, str], ...] = ()
    """(time s, gait) switches during the run, e.g. ((6, "bound"), (12, "trot"))."""
    ramp_s: float = 1.0
    """Stand still this long, then ramp the command up over the next ``ramp_s``."""
    height: float | None = None
    """``LocomotionConfig.height``, the nominal trunk height, m (None: the tasks' 0.45)."""
    body_pose: tuple[float, float, float] | None = None
    """Standing gaits: (roll rad, pitch rad, height m) offsets of the posture, commanded at
    ``manoeuvre_time`` (paper Fig. 6b; ``LocomotionController.set_body_pose``)."""
    lift_leg: str | None = None
    """Standing gaits: this leg turned above the body at ``manoeuvre_time`` while the other
    three balance (paper Fig. 6c; ``controllers.limb.leg_above_body``)."""
    manoeuvre_time: float = 2.5
    """s after the start of the run when ``body_pose`` or ``lift_leg`` begins."""
    settle_s: float = 3.0
    sensor_noise: bool = True
    video: str | None = None
    progress: bool = False
    randomization: Randomization | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration = {self.duration!r}: expected a positive number of seconds")
        for name in ("speed", "lateral", "yaw_rate", "push_n"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"{name} = {v!r}: expected a finite number")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed = {self.seed!r}: expected a non-negative int")
        if self.body_pose is not None or self.lift_leg is not None:
            from cheetah3_gym.controllers.gait import GAITS
            from cheetah3_gym.controllers.limb import BodyPose, leg_above_body

            what = "body_pose" if self.body_pose is not None else "lift_leg"
            if self.body_pose is not None and self.lift_leg is not None:
                raise ValueError("body_pose and lift_leg together: expected one standing manoeuvre per run")
            if self.gait not in GAITS or not GAITS[self.gait].is_standing:
                raise ValueError(f"{what} with gait = {self.gait!r}: expected a standing gait ('stand')")
            if self.body_pose is not None:
                if len(self.body_pose) != 3:
                    raise ValueError(
                        f"body_pose = {self.body_pose!r}: expected (roll rad, pitch rad, height m)"
                    )
                BodyPose(*self.body_pose)
            else:
                leg_above_body(self.lift_leg)
            t = self.manoeuvre_time
            if not (math.isfinite(t) and 0.0 < t < self.duration):
                raise ValueError(
                    f"manoeuvre_time = {t!r}: expected a time within the run (0 to {self.duration:g} s)"
                )


def make_env(spec: RunSpec, render_mode: str | None = None, env_class=None):
    """The ``Cheetah3/Flat-v0`` environment (``envs.flat.FlatEnv``) for a run: stand and
    ramp the command over ``ramp_s`` each, then hold it, with the spec's push, gait
    switches and stack options (``env_class``: a subclass of ``FlatEnv`` in its place, such
    as the bus's driven env). The command line may reach up to the envs; the plant's
    modules import neither the envs nor the controllers."""
    from dataclasses import replace

    from cheetah3_gym.controllers.locomotion import LocomotionConfig
    from cheetah3_gym.envs.flat import FlatEnv

    base = LocomotionConfig()
    config = base.replace(
        controller=spec.controller,
        estimator=spec.estimator,
        knees=spec.knees,
        contact_detection=spec.contact_detection,
        mpc=replace(base.mpc, solver=spec.mpc_solver),
        walking_push_speed=spec.walking_push_speed,
        height=base.height if spec.height is None else spec.height,
    )
    kw = dict(
        controller=spec.controller,
        gait=spec.gait,
        estimator=spec.estimator,
        knees=spec.knees,
        contact_detection=spec.contact_detection,
        sensor_noise=spec.sensor_noise,
        speed=spec.speed,
        lateral=spec.lateral,
        yaw_rate=spec.yaw_rate,
        duration_s=spec.duration,
        push_n=spec.push_n,
        push_time=spec.push_time,
        push_duration=spec.push_duration,
        gait_schedule=spec.gait_schedule,
        stand_s=spec.ramp_s,
        ramp_s=spec.ramp_s,
        settle_s=spec.settle_s,
        locomotion_config=config,
        randomization=spec.randomization,
    )
    if render_mode is not None:
        kw.update(render_mode=render_mode, width=640, height=360)
    return (env_class or FlatEnv)(**kw)


def tap_stack(env, fn) -> None:
    """Call ``fn(reading, output)`` after every tick of ``env``'s reference stack, while the
    simulator is still at the instant of ``reading`` (so the stack's estimate and the truth
    refer to the same state), for the current episode: the env's own tick observer
    (``Cheetah3Env.add_tick_observer``; nothing is patched). For measurements only: ``fn``
    must change nothing. Taps accumulate until :func:`untap_stack` or the next reset."""
    env.unwrapped.add_tick_observer(fn)


def untap_stack(env) -> None:
    """Remove every tap of :func:`tap_stack` from ``env``."""
    env.unwrapped.remove_tick_observer()


def tap_perception(env, settle_s: float):
    """A :class:`cheetah3_gym.plant.perception.PerceptionRecorder` fed every tick of ``env``'s
    stack (``cheetah3_gym.envs.observers.record_perception``): its estimate and its contact
    detector's ŝ against the simulator's truth."""
    from cheetah3_gym.envs.observers import record_perception

    return record_perception(env, settle_s)


def run_flat(spec: RunSpec, observer=None, hooks=None) -> EpisodeMetrics:
    """Run one episode of the flat task with the reference policy; its metrics, with
    ``extra["perception"]``: the estimator and the contact detector against ground truth
    (``cheetah3_gym.plant.perception``). ``observer(sim, stack)``, if given, is called after every
    tick of the stack (:func:`tap_stack`; reports sample energy and state with it).
    ``hooks`` (``cheetah3_gym.app.bus.BusHooks``: the LCM bus and log) gives the env class
    (``hooks.env_class``) and is called at the start (``start(env)``, after the reset),
    before every step (``before_step(env)``) and at the end (``close()``)."""
    env = make_env(
        spec,
        render_mode="rgb_array" if spec.video else None,
        env_class=None if hooks is None else hooks.env_class,
    )
    writer = _VideoWriter(spec.video, env.metadata["render_fps"]) if spec.video else None
    try:
        warm_up(env, spec.seed)
        env.reset(seed=spec.seed)
        perception = tap_perception(env, spec.settle_s)
        if observer is not None:
            sim, stack = env.sim, env.controller
            tap_stack(env, lambda reading, out: observer(sim, stack))
        if hooks is not None:
            hooks.start(env)
        if writer is not None:
            writer.append(env.render())
        steps = int(round(spec.duration * env.policy_rate))
        manoeuvre = spec.body_pose is not None or spec.lift_leg is not None
        for k in range(steps):
            if manoeuvre and env.sim.time >= spec.manoeuvre_time - 1e-9:
                _start_manoeuvre(env.controller, spec)
                manoeuvre = False
            if hooks is not None:
                hooks.before_step(env)
            _, _, terminated, _, _ = env.step(None)
            if writer is not None:
                writer.append(env.render())
            if terminated:
                break
            if spec.progress and k % int(env.policy_rate) == 0 and k:
                print(
                    f"\r  t = {env.sim.time:5.1f} / {spec.duration:.1f} s",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
        if spec.progress:
            print("", file=sys.stderr)
        record = env.episode_record()
        record.extra["perception"] = perception.finish()
        return record
    finally:
        if hooks is not None:
            hooks.close()
        if writer is not None:
            writer.close()
        env.close()


def _start_manoeuvre(stack, spec: RunSpec) -> None:
    """Begin the spec's standing manoeuvre (Fig. 6b pose or Fig. 6c leg above the body)."""
    if spec.body_pose is not None:
        stack.set_body_pose(*spec.body_pose)
    else:
        from cheetah3_gym.controllers.limb import leg_above_body

        stack.start_limb_motion(leg_above_body(spec.lift_leg))


def warm_up(env, seed: int, quiet: bool = False) -> bool:
    """Compile the tick's numba kernels before a timed run when they are not cached yet
    (saying so on stderr): one reset and step of ``env``, so that the run's real-time
    factor measures the run, not the compiler. Returns True when it compiled."""
    from cheetah3_gym.app.compile_cache import cold_kernels

    if not cold_kernels(env.controller.config):
        return False
    if not quiet:
        print(
            "cheetah3: compiling the numba kernels (once after an install, about 30 s; "
            "cached for later runs) ...",
            file=sys.stderr,
            flush=True,
        )
    env.reset(seed=seed)
    env.step(None)
    return True


class _VideoWriter:
    """mp4 of the environment's frames (tracking camera, one frame per environment step)."""

    def __init__(self, path: str, fps: float):
        import imageio.v2 as imageio

        self.writer = imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=8)

    def append(self, frame) -> None:
        self.writer.append_data(frame)

    def close(self) -> None:
        self.writer.close()
