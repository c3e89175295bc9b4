"""Base Gymnasium environment: the Cheetah 3 plant with the reference controller as the policy.

One environment step is ``ticks_per_step`` locomotion ticks (1 kHz) of the blind stack
(``controllers.locomotion``, paper Sec. III, Fig. 3) on the multi-rate simulator
(``cheetah3_gym.plant.simulator``, Sec. II-C); the policy acts at ``policy_rate`` (default 50 Hz,
20 ticks a step). With ``residual=None`` the reference controller acts alone; the residual
modes add a learned correction at one declared injection point, held for the whole step.

The base env is split by concern, one module each (as MuJoCo Playground's locomotion envs):

======================  ==================================================================
module                  what it holds
======================  ==================================================================
``envs.constants``      names and numbers: residual modes and bounds, observation layout,
                        reward terms
``envs.validation``     keyword checks shared by every task (``check_number``, ...)
``envs.residuals``      the action: its table, checks, and injection into the stack
``envs.observations``   the observation: its table, space and vector
``envs.rewards``        the named ``_reward_*`` terms, ``RewardWeights``; reward = their sum
``envs.operator``       the joystick operator who steers the robot back to the task's line
``envs.rendering``      offscreen frames and the viewer; the task worlds' lighting
this module             ``Cheetah3Env``: the tick loop, episode end, info, metrics, hooks
======================  ==================================================================

Tick observers: ``env.add_tick_observer(fn)`` calls ``fn(reading, output)`` after every
locomotion tick of the stack, while the simulator is still at the instant of ``reading``
(so the stack's estimate and the truth refer to the same state), until the next
``reset()`` (which builds a fresh controller) or ``remove_tick_observer(fn)``. For
measurements, logs and the bus: ``fn`` must change nothing.

Info (every step; ground truth lives here, never in the observation)
====================================================================

``time`` (s), ``x_position``, ``y_position``, ``z_position`` (trunk, world, m),
``x_velocity``, ``y_velocity`` (true velocity in the heading frame of the true yaw,
relative to the walking surface: the belt on the treadmill, m/s), ``yaw_rate`` (rad/s),
``command`` (the controller's command), ``fell``, ``diverged``, ``termination`` (``""``
while running; ``fall``, ``diverged``, ``off_belt``, ``success``), ``success`` (so far),
``solver_failures``, ``energy_j`` (battery energy since reset), ``reward_<term>``; and
``metrics`` at the end of an episode.

Episode end
===========

* terminated on a fall (trunk touches anything, or |roll| or |pitch| > 60°,
  ``cheetah3_gym.plant.metrics``), on a diverged simulation (``info["diverged"] = True``), and on
  task events (leaving the treadmill belt; reaching the stairs' platform);
* truncated by Gymnasium's ``TimeLimit`` at the task's ``episode_duration_s ×
  policy_rate`` (registration's ``max_episode_steps`` is that of the default settings;
  ``envs.wrappers.EpisodeMetricsInfo`` moves the limit with settings that change the
  episode's length, such as a policy rate, a treadmill schedule or rope pulls on the
  stairs; a ``max_episode_steps`` passed to ``gym.make`` overrides it);
* at the end of an episode ``info["metrics"]`` holds the scoring metrics (success,
  fell, distance, CoT, tracking errors, solver failures, diverged, task extras); the env
  adds it on termination, the ``EpisodeMetricsInfo`` wrapper that registration puts
  after ``TimeLimit`` adds it on truncation. ``episode_metrics()`` gives it at any time
  after the first ``reset()``.

Arguments common to every task
==============================

======================  ===========  ======================================================
keyword                 default      meaning
======================  ===========  ======================================================
``controller``          ``"mpc"``    ``mpc`` (convex MPC, Sec. III-D) or ``qp`` (balance
                                     QP, Sec. III-C)
``gait``                ``"trot"``   any registered gait (``controllers.gait.GAITS``)
``estimator``           ``"kalman"`` ``kalman`` (Sec. III-H) or ``ground-truth`` (ablation)
``contact_detection``   ``True``     contact detection (Sec. III-A); off: schedule as truth
``knees``               ``"forward"`` knee direction (Fig. 6a)
``residual``            ``None``     ``None``, ``forces``, ``footholds``, ``joint_torques``,
                                     ``gait_timing``
``residual_scale``      ``1.0``      multiplier on the residual bounds
``policy_rate``         ``50.0``     Hz, in [1, 1000]; must divide the 1 kHz control rate
``stand_s``             ``0.5``      s standing before the gait starts
``ramp_s``              ``1.0``      s over which the command ramps up after ``stand_s``
``operator_gain``       per task     1/s: a joystick operator who steers the robot back to
                                     the task's centre line and heading from its true pose
                                     (``_operator``); 0 = off. Treadmill 0.5, rope pulls on
                                     stairs 0.5, others 0
``sensor_noise``        ``True``     IMU noise and bias, encoder quantisation
``randomization``       ``None``     ``cheetah3_gym.plant.simulator.Randomization`` (kept apart
                                     from the tasks: friction, payload, torque gains, ...)
``reward_weights``      defaults     ``RewardWeights`` or a dict of its fields
``render_mode``         ``None``     ``rgb_array`` (offscreen, tracking camera) or ``human``
``width``, ``height``   640, 480     frame size for ``rgb_array``, at most 1280 × 720
                                     (the model's offscreen buffer)
``params``              ``None``     ``Cheetah3Params`` of the robot (``None``: the default
                                     parameters); the controller plans with the same numbers
``locomotion_config``   ``None``     ``controllers.locomotion.LocomotionConfig``: the
                                     reference stack's options (ablations); the keywords
                                     above left at their defaults take its values, others
                                     must agree with it
======================  ===========  ======================================================

Unknown keywords and bad values raise ``ValueError`` at construction, naming the valid
choices.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from cheetah3_gym.controllers.interface import Residual, StackCommand
from cheetah3_gym.envs.constants import (
    CONTROLLERS,
    ESTIMATORS,
    KNEES,
    MAX_POLICY_RATE_HZ,
    OBSERVATION_BLOCKS,
    RENDER_MODES,
    RESIDUAL_MODES,
    REWARD_TERMS,
    ZERO_COMMAND,
)
from cheetah3_gym.envs.observations import ObservationWriter, observation_slices
from cheetah3_gym.envs.operator import DEFAULT_OPERATOR_CLIP, operator_command
from cheetah3_gym.envs.residuals import ResidualInjection
from cheetah3_gym.envs.rewards import RewardWeights, reward_terms, reward_weights_from, total_reward
from cheetah3_gym.envs.validation import check_bool, check_choice, check_number
from cheetah3_gym.plant.metrics import MetricsRecorder
from cheetah3_gym.plant.params import Cheetah3Params
from cheetah3_gym.plant.records import GroundTruth, SensorReading
from cheetah3_gym.plant.rotations import roll_pitch_from_quaternion, yaw_from_quaternion
from cheetah3_gym.plant.simulator import Randomization, SimConfig, Simulator

__all__ = [
    "OBSERVATION_BLOCKS",
    "RESIDUAL_MODES",
    "REWARD_TERMS",
    "Cheetah3Env",
    "RewardWeights",
    "TickObserver",
    "observation_slices",
]

TickObserver = Callable[[SensorReading, Any], None]
"""``fn(reading, output)`` after a locomotion tick (``Cheetah3Env.add_tick_observer``)."""

_NO_PLANAR_VELOCITY = (0.0, 0.0, 0.0)
_REWARD_INFO_KEYS = tuple((k, f"reward_{k}") for k in REWARD_TERMS)
"""(term, its ``info`` key), built once."""


class Cheetah3Env(gym.Env):
    """Base class of the Cheetah 3 tasks (module docstring: actions, observations, rewards).

    Subclasses add terrain (``_build_terrain``), find their ids (``_setup_task``), draw
    per-episode randomness (``_reset_task``), give the command (``_command``), act on the
    world each tick (``_pre_tick``), and add task terms, termination and metrics.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(
        self,
        *,
        controller: str = "mpc",
        gait: str = "trot",
        estimator: str = "kalman",
        contact_detection: bool = True,
        knees: str = "forward",
        residual: str | None = None,
        residual_scale: float = 1.0,
        policy_rate: float = 50.0,
        stand_s: float = 0.5,
        ramp_s: float = 1.0,
        operator_gain: float = 0.0,
        sensor_noise: bool = True,
        randomization: Randomization | None = None,
        reward_weights: RewardWeights | dict | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        params: Cheetah3Params | None = None,
        locomotion_config=None,
        **unknown: Any,
    ):
        if unknown:
            valid = sorted(self.valid_keywords())
            raise ValueError(
                f"unknown keyword(s) {sorted(unknown)} for {type(self).__name__}: expected names from {valid}"
            )
        from cheetah3_gym.controllers.gait import GAITS

        check_choice("controller", controller, CONTROLLERS)
        check_choice("estimator", estimator, ESTIMATORS)
        check_choice("knees", knees, KNEES)
        check_choice("residual", residual, RESIDUAL_MODES)
        if not isinstance(gait, str) or gait not in GAITS:
            raise ValueError(f"gait = {gait!r}: expected one of {sorted(GAITS)}")
        check_choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        check_bool("contact_detection", contact_detection)
        check_bool("sensor_noise", sensor_noise)
        self.residual_scale = check_number("residual_scale", residual_scale, 0.0, 10.0, lo_open=True)
        self.stand_s = check_number("stand_s", stand_s, 0.0, 10.0)
        self.ramp_s = check_number("ramp_s", ramp_s, 0.0, 10.0)
        self.operator_gain = check_number("operator_gain", operator_gain, 0.0, 10.0)
        # At most 1000 control ticks (1 s) per step: a slower policy is not a locomotion policy.
        policy_rate = check_number("policy_rate", policy_rate, 1.0, MAX_POLICY_RATE_HZ)
        if randomization is not None and not isinstance(randomization, Randomization):
            raise ValueError(
                f"randomization = {randomization!r}: "
                "expected a cheetah3_gym.plant.simulator.Randomization or None"
            )
        self.reward_weights = reward_weights_from(reward_weights)
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 16 <= v <= 4096:
                raise ValueError(f"{name} = {v!r}: expected an int in [16, 4096] pixels")
        if params is not None and not isinstance(params, Cheetah3Params):
            raise ValueError(
                f"params = {params!r}: expected a cheetah3_gym.plant.params.Cheetah3Params "
                "or None (the default parameters)"
            )
        if render_mode == "human":
            from cheetah3_gym.envs.rendering import has_display

            if not has_display():
                raise RuntimeError(
                    "render_mode='human' needs a display (DISPLAY and WAYLAND_DISPLAY "
                    "are unset): use render_mode='rgb_array' for offscreen frames"
                )
        elif render_mode == "rgb_array":
            from cheetah3_gym.envs.rendering import select_gl_backend

            select_gl_backend()

        sim_cfg = SimConfig(sensor_noise=sensor_noise, randomization=randomization or Randomization())
        self._setup_rates(policy_rate, sim_cfg.control_rate)
        if locomotion_config is not None:
            controller, estimator, contact_detection, knees = _merge_locomotion_config(
                locomotion_config,
                controller=controller,
                estimator=estimator,
                contact_detection=contact_detection,
                knees=knees,
            )
        self.controller_name, self.gait_name, self.estimator_name = controller, gait, estimator
        self.contact_detection, self.knees = contact_detection, knees
        self.residual = residual
        self.params = params or Cheetah3Params()
        # reset() settles the robot before every episode; the constructor's settle would
        # be thrown away.
        self.sim = Simulator(self.params, sim_cfg, spec_fn=self._build_world, reset=False)
        self.model, self.data = self.sim.model, self.sim.data
        self._setup_rendering(render_mode, width, height)
        self.dt = self.ticks_per_step * self.sim.control_dt
        self._setup_controller(locomotion_config)

        # Ids and views of the trunk's state in ``data``, computed once.
        self._trunk_id = self.sim.trunk_id
        d = self.data
        self._qpos, self._qvel = d.qpos, d.qvel
        self._trunk_views = (d.qpos[0:3], d.qpos[3:7], d.qvel[0:3], d.qvel[3:6])
        """Position (world, m), quaternion (w, x, y, z), velocity (world, m/s) and angular
        rate (body, rad/s) of the trunk: views of ``data.qpos`` / ``data.qvel``."""
        self._camera_id = self.model.camera("tracking").id
        self._mass = self.params.total_mass

        # Action and observation.
        self._injection = ResidualInjection(residual, self.residual_scale, self.params.joint_max_torque)
        self.action_size = self._injection.action_size
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.action_size,), dtype=np.float32)
        self._obs_writer = ObservationWriter(self.action_size)
        self._obs_slices = self._obs_writer.slices
        self.observation_space = self._obs_writer.space
        self._action = np.zeros(self.action_size)

        self._tick_observers: list[TickObserver] = []
        self._zero3 = np.zeros(3)
        self._setup_task()
        self._episode_started = False
        self._reading = self.sim.reading
        self._reset_state()

    def _setup_rates(self, policy_rate: float, control_rate: float) -> None:
        """``ticks_per_step`` and the policy rate it gives (it must divide the control rate)."""
        ratio = control_rate / policy_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"policy_rate = {policy_rate!r}: expected a rate that divides the "
                f"{control_rate:g} Hz control rate (e.g. 25, 50, 100, 200)"
            )
        self.ticks_per_step = int(round(ratio))
        self.policy_rate = control_rate / self.ticks_per_step
        self.metadata = dict(self.metadata)
        self.metadata["render_fps"] = (
            int(self.policy_rate) if float(self.policy_rate).is_integer() else self.policy_rate
        )

    def _setup_rendering(self, render_mode: str | None, width: int, height: int) -> None:
        """The render mode and frame size (at most the model's offscreen buffer); the scene's
        look (``envs.rendering.setup_scene_model``)."""
        from cheetah3_gym.envs.rendering import setup_scene_model

        setup_scene_model(self.model)
        vis = self.model.vis.global_
        for name, v, most in (("width", width, vis.offwidth), ("height", height, vis.offheight)):
            if v > most:
                raise ValueError(
                    f"{name} = {v!r}: expected at most {most} pixels (the model's "
                    f"offscreen buffer is {vis.offwidth}x{vis.offheight})"
                )
        self.render_mode = render_mode
        self._width, self._height = int(width), int(height)
        self._renderer = None
        self._viewer = None

    def _setup_controller(self, locomotion_config) -> None:
        """The reference stack's configuration and a first controller (``reset()`` builds a
        fresh one every episode)."""
        from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController

        base_config = locomotion_config if locomotion_config is not None else LocomotionConfig()
        self.loco_config = base_config.replace(
            controller=self.controller_name,
            estimator=self.estimator_name,
            contact_detection=self.contact_detection,
            knees=self.knees,
            gait="stand",
        )
        self._controller_cls = LocomotionController
        self.controller = LocomotionController(self.loco_config, self.params)
        self._out = self.controller.output
        self._residual: Residual | None = None
        self._needs_truth = self.estimator_name == "ground-truth"

    def _build_world(self, spec: mujoco.MjSpec) -> None:
        from cheetah3_gym.envs.rendering import setup_scene_spec
        from cheetah3_gym.envs.terrain import add_sky

        add_sky(spec)
        setup_scene_spec(spec)
        self._build_terrain(spec)

    # ------------------------------------------------------------------------------------
    # Tick observers (module docstring).
    def add_tick_observer(self, fn: TickObserver) -> None:
        """Call ``fn(reading, output)`` after every locomotion tick of the stack, with the
        reading the stack stepped on and its ``StackOutput``, before the simulator moves
        on, until the next ``reset()`` or :meth:`remove_tick_observer`. Observers run in
        the order they were added; they must change nothing."""
        if not callable(fn):
            raise ValueError(f"observer = {fn!r}: expected a callable fn(reading, output)")
        self._tick_observers.append(fn)

    def remove_tick_observer(self, fn: TickObserver | None = None) -> None:
        """Remove ``fn`` (``ValueError`` when it is not observing), or every observer when
        ``fn`` is None."""
        if fn is None:
            self._tick_observers.clear()
            return
        try:
            self._tick_observers.remove(fn)
        except ValueError:
            raise ValueError(f"observer = {fn!r}: not an observer of this environment") from None

    # ------------------------------------------------------------------------------------
    # Hooks for tasks.
    def _build_terrain(self, spec: mujoco.MjSpec) -> None:
        """Add the task's world to the spec (called once, before compiling)."""

    def _setup_task(self) -> None:
        """Precompute the task's ids after the model is compiled."""

    def _before_sim_reset(self) -> None:
        """Put the world's run-time model values back to rest before the simulator resets
        (its reset may settle the robot with a few physics steps)."""

    def _reset_task(self, rng: np.random.Generator) -> None:
        """Per-episode task state after the simulator's reset; randomness only from ``rng``."""

    def _command(self, t: float) -> tuple[float, float, float]:
        """Operator command at time t (after ``stand_s``; each tick after ``_pre_tick(t)``):
        vx, vy, yaw rate. Return the same tuple while the command holds: the tick loop
        then reuses its ``StackCommand``."""
        return (0.0, 0.0, 0.0)

    operator_clip = DEFAULT_OPERATOR_CLIP
    """Largest operator correction: (m/s, rad/s)."""

    def _operator(
        self, vx: float, x_target: float | None = None, y_line: float = 0.0
    ) -> tuple[float, float, float]:
        """The operator's joystick (``envs.operator.operator_command``) with this env's
        ``operator_gain`` and ``operator_clip``, from the true trunk pose."""
        return operator_command(self._qpos, vx, self.operator_gain, self.operator_clip, x_target, y_line)

    def _ramp(self, t: float) -> float:
        """Command scale in [0, 1]: 0 until ``stand_s``, then a linear ramp over ``ramp_s``."""
        if t < self.stand_s:
            return 0.0
        return 1.0 if self.ramp_s <= 0 else min(1.0, (t - self.stand_s) / self.ramp_s)

    def _render_option(self, option: mujoco.MjvOption) -> None:
        """Adjust what renderers show (visual groups) before a frame."""

    def _decorate_scene(self, scene: mujoco.MjvScene) -> None:
        """Add decoration geoms (``envs.rendering.add_box``) to a frame's scene, after the
        model's geoms (renders only)."""

    def _pre_tick(self, t: float) -> None:
        """Act on the world before the tick starting at t (external forces, belt, rope),
        before the tick's command (``_command``); not called unless a task overrides it."""

    def _make_recorder(self) -> MetricsRecorder:
        """The episode's metrics recorder (tracking errors count from 1 s after the ramp)."""
        return MetricsRecorder(
            self._mass, settle_s=self.stand_s + self.ramp_s + 1.0, control_dt=self.sim.control_dt
        )

    def _gait_command(self, t: float) -> str | None:
        """The gait in the controller's command at time t: ``None`` (stand) until
        ``stand_s``, the task's gait after."""
        return self.gait_name if self._walking else None

    def _extra_metrics(self, diagnostics) -> dict[str, Any]:
        """More keyword arguments for ``MetricsRecorder.finish`` (from the stack's
        ``Diagnostics``)."""
        return {}

    def _surface_truth(self, truth: GroundTruth) -> GroundTruth:
        """Ground truth as the ground-truth estimator must see it: relative to the surface
        the robot walks on (the belt: trunk and feet shifted by the belt's travel, velocity
        less the belt's), as the Kalman filter's leg odometry measures it (eq. 22-23);
        unchanged on fixed ground."""
        offset, v_frame = self._frame_offset(), self._frame_velocity()
        if offset is self._zero3 and v_frame is self._zero3:
            return truth
        return replace(
            truth,
            position=truth.position + offset,
            velocity_world=truth.velocity_world - v_frame,
            foot_positions_world=truth.foot_positions_world + offset,
        )

    def _frame_velocity(self) -> np.ndarray:
        """World velocity of the surface the robot walks on (the belt); zero elsewhere
        (``self._zero3``). The same array at every call, updated in place: the tick loop
        takes it once a step."""
        return self._zero3

    def _frame_offset(self) -> np.ndarray:
        """Added to world positions to get positions relative to that surface (minus its
        displacement since reset); zero elsewhere (``self._zero3``). The same array at
        every call, updated in place, as ``_frame_velocity``."""
        return self._zero3

    def _task_termination(self) -> str | None:
        """A reason string when the task ends the episode (other than a fall)."""
        return None

    def _task_rewards(self) -> dict[str, float]:
        """Task terms for this step (``progress``, ``success``), unweighted by Δt already."""
        return {}

    def _success(self) -> bool:
        """Task success so far (at the end of an episode: the episode's success)."""
        return not (self._fell or self.sim.diverged or self._termination not in (None, "success"))

    def _task_metrics(self) -> dict[str, Any]:
        return {}

    @property
    def episode_duration_s(self) -> float:
        """The task's nominal episode length (registration's max_episode_steps / rate)."""
        return 10.0

    @classmethod
    def valid_keywords(cls) -> set[str]:
        names = set()
        for klass in cls.__mro__:
            init = klass.__dict__.get("__init__")
            if init is None:
                continue
            for p in inspect.signature(init).parameters.values():
                if p.kind == p.KEYWORD_ONLY:
                    names.add(p.name)
        return names

    # ------------------------------------------------------------------------------------
    def _reset_state(self) -> None:
        self._step_count = 0
        self._fell = False
        self._termination: str | None = None
        self._walking = False
        self._cmd = ZERO_COMMAND
        self._stack_command = (None, None, None)  # the last (command, gait, StackCommand)
        self._recorder = self._make_recorder()
        self._energy_prev = 0.0
        self._wall = 0.0
        self._action[:] = 0.0
        self._returns = dict.fromkeys(REWARD_TERMS, 0.0)
        self._metrics_cache = None
        self._tick_observers.clear()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"options = {options!r}: this environment takes no reset options")
        rng = self.np_random
        sim_seed = int(rng.integers(0, 2**31 - 1))
        self._reset_state()
        self._before_sim_reset()
        self._reading = self.sim.reset(seed=sim_seed, height=self.loco_config.height, knees=self.knees)
        self.data.xfrc_applied[:] = 0.0
        self._reset_task(rng)
        truth = self.sim.ground_truth()
        # A fresh controller every episode (about 2 ms): nothing of the last episode's
        # internal state (filters, plans, warm starts) can reach this one.
        self.controller = self._controller_cls(self.loco_config, self.params)
        self._out = self.controller.reset(self._reading, truth)
        self._residual = None
        self._episode_started = True
        obs = self._observation()
        info = self._info(dict.fromkeys(REWARD_TERMS, 0.0), self._planar_velocity())
        if self.render_mode == "human":
            self.render()
        return obs, info

    # ------------------------------------------------------------------------------------
    def _apply_action(self, action) -> None:
        """Check the action (``envs.residuals``) and turn it into the stack's residual,
        from the heading frame of the estimated yaw; the env is unchanged on a bad one."""
        a = self._injection.action_array(action)
        if a is None:
            return
        self._action[:] = a
        est = self._out.estimate
        yaw = float(est.rpy[2]) if est is not None else 0.0
        self._residual = self._injection.residual(a, yaw)

    def step(self, action):
        if not self._episode_started:
            raise RuntimeError("call reset() before step()")
        if self._termination is not None:
            raise RuntimeError(f"the episode has ended ({self._termination}): call reset()")
        self._apply_action(action)
        self._run_ticks()
        self._step_count += 1

        sim = self.sim
        if sim.diverged:
            self._termination = "diverged"
        elif self._fell:
            self._termination = "fall"
        else:
            self._termination = self._task_termination()
        planar = self._planar_velocity()
        terms = self._rewards(planar)
        reward = total_reward(terms)
        returns = self._returns
        for k in REWARD_TERMS:
            returns[k] += terms[k]
        terminated = self._termination is not None
        obs = self._observation()
        info = self._info(terms, planar)
        if terminated:
            info["metrics"] = self.episode_metrics()
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), terminated, False, info

    def _run_ticks(self) -> None:
        """The step's locomotion ticks: task action on the world, command, the stack's
        tick, the tick observers, the simulator's physics steps, the metrics; stops early
        on a fall or a diverged simulation.

        The per-tick Python is kept small (issue 18): look-ups hoisted out of the loop, the
        surface frame's arrays taken once a step (tasks update them in place), the
        ``StackCommand`` rebuilt only when the command or the gait changes (the
        controller then skips its checks), and the metrics with the trunk's contact test
        in one compiled call (the recorder's arrays bound once a step)."""
        sim, ctrl = self.sim, self.controller
        record = self._recorder.record
        sim_step, ctrl_step = sim.step, ctrl.step
        data = self.data
        reading = self._reading
        residual = self._residual
        out = self._out
        observers = self._tick_observers
        zero3 = self._zero3
        trunk, trunk_geom = self._trunk_views, sim.trunk_geom_id
        stand_s, control_dt = self.stand_s, sim.control_dt
        walking = self._walking
        command_fn, gait_fn = self._command, self._gait_command
        pre_tick = None if type(self)._pre_tick is Cheetah3Env._pre_tick else self._pre_tick
        offset, v_frame = self._frame_offset(), self._frame_velocity()
        self._recorder.bind(trunk, (offset, v_frame), (offset is not zero3, v_frame is not zero3), trunk_geom)
        needs_truth = self._needs_truth
        last_cmd, last_gait, stack_cmd = self._stack_command
        fell = False
        t_wall = time.perf_counter()
        for _ in range(self.ticks_per_step):
            t = sim.tick * control_dt
            if not walking and t >= stand_s:
                self._walking = walking = True
            if pre_tick is not None:
                pre_tick(t)
            cmd = command_fn(t) if walking else ZERO_COMMAND
            self._cmd = cmd
            gait = gait_fn(t)
            if not (cmd is last_cmd or _same_floats(cmd, last_cmd)) or gait != last_gait:
                last_cmd, last_gait = cmd, gait
                stack_cmd = StackCommand(cmd[0], cmd[1], cmd[2], gait)
            truth = self._surface_truth(sim.ground_truth()) if needs_truth else None
            out = ctrl_step(reading, stack_cmd, residual, truth=truth)
            if observers:
                for fn in observers:
                    fn(reading, out)
            reading = sim_step(out.command)
            if record(reading.time, cmd, data.contact.geom):
                self._fell = fell = True
            if fell or sim.diverged:
                break
        self._stack_command = (last_cmd, last_gait, stack_cmd)
        self._reading = reading
        self._out = out
        self._wall += time.perf_counter() - t_wall

    # ------------------------------------------------------------------------------------
    def _true_planar_velocity(self) -> tuple[float, float, float]:
        """(vx, vy) in the heading frame of the true yaw, relative to the walking surface,
        and the true yaw rate."""
        # Plain floats (the same operations as on NumPy's scalars), returned as NumPy's.
        q = self._qpos[3:7].tolist()
        yaw = yaw_from_quaternion(q)
        roll, pitch = roll_pitch_from_quaternion(q)
        vx, vy, _, _, wy, wz = self._qvel[0:6].tolist()
        fx, fy, _ = self._frame_velocity().tolist()
        v0, v1 = vx - fx, vy - fy
        c, s = math.cos(yaw), math.sin(yaw)
        yaw_rate = (math.sin(roll) * wy + math.cos(roll) * wz) / max(math.cos(pitch), 1e-3)
        return np.float64(c * v0 + s * v1), np.float64(-s * v0 + c * v1), np.float64(yaw_rate)

    def _planar_velocity(self) -> tuple[float, float, float] | None:
        """:meth:`_true_planar_velocity`, or None on a diverged simulation."""
        return None if self.sim.diverged else self._true_planar_velocity()

    def _rewards(self, planar: tuple[float, float, float] | None) -> dict[str, float]:
        """The step's named reward terms (``envs.rewards.reward_terms``)."""
        energy = self.sim.energy_j
        de = energy - self._energy_prev if math.isfinite(energy) else 0.0
        self._energy_prev = energy
        ended_badly = self._termination in ("fall", "diverged")
        return reward_terms(
            self.reward_weights, self.dt, planar, self._cmd, de, ended_badly, self._task_rewards()
        )

    def _observation(self) -> np.ndarray:
        return self._obs_writer.write(self._reading, self._out, self._cmd, self._action)

    def _info(self, terms: dict[str, float], planar: tuple[float, float, float] | None) -> dict[str, Any]:
        d = self.data
        sim = self.sim
        vx, vy, wz = _NO_PLANAR_VELOCITY if planar is None else planar
        qpos = d.qpos
        info = {
            "time": sim.time,
            "x_position": float(qpos[0]),
            "y_position": float(qpos[1]),
            "z_position": float(qpos[2]),
            "x_velocity": vx,
            "y_velocity": vy,
            "yaw_rate": wz,
            "command": np.array(self._cmd, dtype=float),
            "fell": bool(self._fell),
            "diverged": bool(sim.diverged),
            "termination": self._termination or "",
            "success": bool(self._success()),
            "solver_failures": int(self._out.diagnostics.solver_failures),
            "energy_j": float(sim.energy_j),
        }
        for k, key in _REWARD_INFO_KEYS:
            info[key] = float(terms[k])
        if self.residual == "gait_timing":  # its clamps to the scheduler's rules (envs.residuals)
            info["gait_timing_clamps"] = int(self._out.diagnostics.gait_timing_clamps)
        return info

    def episode_record(self):
        """The recorder's ``cheetah3_gym.plant.metrics.EpisodeMetrics`` of the episode so far (the
        stack's counters included; without the env's termination, return and task extras)."""
        dg = self._out.diagnostics
        return self._recorder.finish(
            self.sim.energy_j,
            self._wall,
            solver_failures=dg.solver_failures,
            fallbacks=dg.fallbacks,
            estimator_resets=dg.estimator_resets,
            diverged=bool(self.sim.diverged),
            early_touchdowns=dg.early_touchdowns,
            late_touchdowns=dg.late_touchdowns,
            **self._extra_metrics(dg),
        )

    def episode_metrics(self) -> dict[str, Any]:
        """Scoring metrics of the episode so far (all ground truth): success, fell,
        distance_m, cot, velocity_rmse_mps, solver_failures, diverged, termination,
        env_steps (environment steps taken), return, reward terms' sums, and the task's
        extras. Raises ``RuntimeError`` before the first ``reset()`` (no episode yet)."""
        if not self._episode_started:
            raise RuntimeError(
                "episode_metrics() before the first reset(): no episode has started; call reset() first"
            )
        m = self.episode_record().as_dict()
        m["fell"] = bool(self._fell)
        m["success"] = bool(self._success())
        m["termination"] = self._termination or ("time_limit" if self._step_count else "")
        m["env_steps"] = self._step_count
        m["return"] = float(sum(self._returns.values()))
        for k in REWARD_TERMS:
            m[f"return_{k}"] = float(self._returns[k])
        m.update(self._task_metrics())
        return m

    # ------------------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode: pass render_mode='rgb_array' "
                "or 'human' at construction"
            )
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                from cheetah3_gym.envs.rendering import OffscreenRenderer

                self._renderer = OffscreenRenderer(self.model, self._width, self._height)
            self._render_option(self._renderer.option)
            return self._renderer.render(self.data, self._camera_id, self._decorate_scene)
        if self._viewer is None:
            from cheetah3_gym.envs.rendering import HumanViewer

            self._viewer = HumanViewer(self.model, self.data, self._camera_id)
        self._viewer.sync(self.sim.time, self._render_option, self._decorate_scene)
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _same_floats(a: tuple, b: tuple | None) -> bool:
    """The two commands hold the same floats bit for bit: ``==``, and the same sign where
    zero (``0.0 == -0.0``, and the stack's arithmetic can tell them apart)."""
    if a != b:
        return False
    for u, v in zip(a, b, strict=True):
        if not u and u is not v and math.copysign(1.0, u) != math.copysign(1.0, v):
            return False
    return True


def _merge_locomotion_config(config, **keywords) -> tuple:
    """The stack keywords (controller, estimator, contact_detection, knees) with a given
    ``LocomotionConfig``: a keyword left at its default takes the config's value; one set
    otherwise must agree with the config."""
    from cheetah3_gym.controllers.locomotion import LocomotionConfig

    if not isinstance(config, LocomotionConfig):
        raise ValueError(
            f"locomotion_config = {config!r}: expected a controllers.locomotion.LocomotionConfig or None"
        )
    default = LocomotionConfig()
    out = []
    for name, value in keywords.items():
        own = getattr(config, name)
        if value != getattr(default, name) and value != own:
            raise ValueError(
                f"{name} = {value!r} but locomotion_config.{name} = {own!r}: "
                "give the choice once (or the same in both)"
            )
        out.append(own)
    return tuple(out)
