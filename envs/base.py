"""Base Gymnasium environment: the Cheetah 3 plant with the reference controller as the policy.

One environment step is ``ticks_per_step`` locomotion ticks (1 kHz) of the blind stack
(``controllers.locomotion``, paper Sec. III, Fig. 3) on the multi-rate simulator
(``cheetah3_gym.plant.simulator``, Sec. II-C); the policy acts at ``policy_rate`` (default 50 Hz,
20 ticks a step). With ``residual=None`` the reference controller acts alone; the residual
modes add a learned correction at one declared injection point, held for the whole step:

=================  ======  ======================================================  ===========================
``residual``       shape   what one action unit adds                               injection point
=================  ======  ======================================================  ===========================
``None``           (0,)    nothing: the reference policy                           —
``forces``         (12,)   per leg (x, y, z): (30, 30, 60) N to the planned        ``residual_forces`` (stance
                           ground reaction force, heading frame (estimated yaw)    feet only)
``footholds``      (12,)   per leg (x, y): 0.08 m to the planned foothold,         ``residual_footholds``,
                           heading frame, [FR x, FR y, FL x, …]; then 4 × 0.05 m   ``residual_apex``
                           to the swing apex (FR, FL, HR, HL)
``joint_torques``  (12,)   0.1 × the peak joint torque, (23, 23, 26.45) N·m per    ``residual_torques`` (leg
                           (ab/ad, hip, knee), legs FR, FL, HR, HL                 level, every 4.5 kHz step)
=================  ======  ======================================================  ===========================

Actions are ``Box(-1, 1)`` (float32), clipped to it; ``residual_scale`` multiplies every
bound. Bounds are our choice: a correction of about 15 % of a trotting stance foot's load
(mg/2 ≈ 220 N), a foothold shift of about a third of a trotting step, a tenth of the joint
torque envelope. A zero action leaves the reference controller bit for bit as without a
residual (``tests/envs/test_env_api.py`` holds it). An action must be real numbers (ints or
floats; not bools, complex numbers or strings) of the declared shape, and finite (large
values are clipped); anything else raises ``ValueError`` naming the action, and the
environment is left as it was, ready for the next step. With ``residual=None`` the action
is ``None`` or an empty array of shape (0,).

Observation (proprioceptive only, as on the robot; float64, clipped to the bounds given)
=====================================================================================

=========  ==========================  =====  =========================================  ===========
index      name                        size   meaning                                    bound
=========  ==========================  =====  =========================================  ===========
0–2        ``gyro``                     3     IMU angular rate, body frame, rad/s         ±50
3–5        ``accel``                    3     IMU specific force, body frame, m/s²        ±300
6–17       ``joint_angle``              12    encoders, rad (FR, FL, HR, HL × ab/ad,      ±20
                                              hip, knee)
18–29      ``joint_velocity``           12    leg-filtered joint velocities, rad/s        ±300
30–41      ``joint_torque``             12    drives' torque estimate from current, N·m   ±400
42         ``est_height``               1     estimated trunk height (world z), m         ±50
43–45      ``est_velocity_body``        3     estimated trunk velocity, body frame, m/s   ±20
46–48      ``est_gravity_body``         3     estimated unit gravity direction, body      ±1
                                              frame (roll and pitch)
49–51      ``est_omega_body``           3     estimator's angular rate, body frame, rad/s ±50
52–55      ``gait_phase``               4     phase within the current segment, [0, 1]   0–1
56–59      ``scheduled_contact``        4     gait schedule s_φ (1 = stance)              0–1
60–63      ``control_contact``          4     legs the controller treats as stance        0–1
64–67      ``contact_probability``      4     fused contact probability (Sec. III-A)      0–1
68–70      ``command``                  3     vx, vy (m/s, body/heading frame), yaw rate  ±10
                                              (rad/s) given to the controller
71–82      ``planned_force``            12    planned ground reaction forces, heading     ±2000
                                              frame, N (zero for swing legs)
83–94      ``planned_foothold``         12    swing legs: planned touchdown point;        ±5
                                              stance legs: the estimated foot position;
                                              relative to the estimated trunk position,
                                              heading frame, m
95–        ``last_action``              A     the previous action (A = 0 without a        ±1
                                              residual, else 12)
=========  ==========================  =====  =========================================  ===========

The heading frame is the world frame turned by the *estimated* yaw. Nothing in the
observation comes from ground truth; ground truth goes to ``info``.

Rewards (named terms in ``info["reward_<name>"]``; the reward is their sum)
=========================================================================

* ``tracking``: ``w · exp(−|v_xy − v_cmd|² / σ_v²) · Δt``, true horizontal velocity in the
  heading frame of the true yaw (relative to the belt on the treadmill);
* ``yaw_tracking``: ``w · exp(−(ψ̇ − ψ̇_cmd)² / σ_ψ²) · Δt``;
* ``survival``: ``w · Δt`` while not fallen;
* ``energy``: ``−w · ΔE``, battery energy of the motors over the step, J;
* ``progress``: task progress (stairs: forward distance gained toward the platform, m);
* ``fall``: ``−w`` once, on a fall or a diverged simulation;
* ``success``: ``+w`` once, on the task's success (stairs: standing on the platform).

Weights are :class:`RewardWeights` (keyword ``reward_weights``: a ``RewardWeights`` or a
dict of its fields).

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
``residual``            ``None``     ``None``, ``forces``, ``footholds``, ``joint_torques``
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

import math
import time
from dataclasses import dataclass, fields, replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from cheetah3_gym.controllers.interface import Residual, StackCommand
from cheetah3_gym.plant.metrics import MetricsRecorder
from cheetah3_gym.plant.params import Cheetah3Params
from cheetah3_gym.plant.records import GroundTruth
from cheetah3_gym.plant.rotations import roll_pitch_from_quaternion, rot_z, yaw_from_quaternion
from cheetah3_gym.plant.simulator import Randomization, SimConfig, Simulator

RESIDUAL_MODES: tuple[str | None, ...] = (None, "forces", "footholds", "joint_torques")
CONTROLLERS = ("mpc", "qp")
ESTIMATORS = ("kalman", "ground-truth")
KNEES = ("forward", "backward")

FORCE_SCALE_N = np.array([30.0, 30.0, 60.0])
"""Residual force bound per leg (x, y, z), heading frame, N (module docstring)."""
FOOTHOLD_SCALE_M = 0.08
APEX_SCALE_M = 0.05
JOINT_TORQUE_FRACTION = 0.1
"""Residual joint torque bound as a fraction of the peak joint torque."""

#: (name, size, bound) of every observation block, in order (the module docstring's table).
OBSERVATION_BLOCKS: tuple[tuple[str, int, float], ...] = (
    ("gyro", 3, 50.0),
    ("accel", 3, 300.0),
    ("joint_angle", 12, 20.0),
    ("joint_velocity", 12, 300.0),
    ("joint_torque", 12, 400.0),
    ("est_height", 1, 50.0),
    ("est_velocity_body", 3, 20.0),
    ("est_gravity_body", 3, 1.0),
    ("est_omega_body", 3, 50.0),
    ("gait_phase", 4, 1.0),
    ("scheduled_contact", 4, 1.0),
    ("control_contact", 4, 1.0),
    ("contact_probability", 4, 1.0),
    ("command", 3, 10.0),
    ("planned_force", 12, 2000.0),
    ("planned_foothold", 12, 5.0),
)
_UNIT_BLOCKS = ("gait_phase", "scheduled_contact", "control_contact", "contact_probability")


def observation_slices(action_size: int = 0) -> dict[str, slice]:
    """Name → slice of the observation vector (``last_action`` last)."""
    out, i = {}, 0
    for name, n, _ in OBSERVATION_BLOCKS:
        out[name] = slice(i, i + n)
        i += n
    out["last_action"] = slice(i, i + action_size)
    return out


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the named reward terms. Our choices (in the spirit of MuJoCo Playground's
    locomotion tasks): per-second terms are multiplied by the step's Δt, so the return does
    not depend on the policy rate."""

    tracking: float = 1.0
    """per s at perfect velocity tracking."""
    tracking_sigma: float = 0.25
    """m/s: the velocity error at which the tracking term falls to 1/e."""
    yaw_tracking: float = 0.5
    """per s at perfect yaw-rate tracking."""
    yaw_sigma: float = 0.5
    """rad/s."""
    survival: float = 0.5
    """per s alive."""
    energy: float = 0.002
    """per J of battery energy: a CoT of 0.5 at 1 m/s (≈ 220 W) costs ≈ 0.44 per s."""
    progress: float = 2.0
    """per m of task progress."""
    fall: float = 10.0
    """once, on a fall or divergence (subtracted)."""
    success: float = 10.0
    """once, on task success."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise ValueError(f"RewardWeights.{f.name} = {v!r}: expected a finite number >= 0")
        for name in ("tracking_sigma", "yaw_sigma"):
            if getattr(self, name) <= 0:
                raise ValueError(f"RewardWeights.{name} = {getattr(self, name)!r}: expected a number > 0")


_ZERO_COMMAND = (0.0, 0.0, 0.0)
REWARD_TERMS = ("tracking", "yaw_tracking", "survival", "energy", "progress", "fall", "success")


def _check_choice(name: str, value, choices) -> None:
    """``value`` must be one of ``choices`` (names, or None)."""
    if not ((value is None or isinstance(value, str)) and value in choices):
        raise ValueError(f"{name} = {value!r}: expected one of {list(choices)}")


def _is_real(value) -> bool:
    """A real number: Python or numpy int or float, not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _check_number(
    name: str, value, lo: float | None = None, hi: float | None = None, lo_open: bool = False
) -> float:
    if not _is_real(value) or not math.isfinite(value):
        raise ValueError(f"{name} = {value!r}: expected a finite number")
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v <= lo)):
        raise ValueError(f"{name} = {value!r}: expected a number {'>' if lo_open else '>='} {lo}")
    if hi is not None and v > hi:
        raise ValueError(f"{name} = {value!r}: expected a number <= {hi}")
    return v


def _check_range(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} = {value!r}: expected (low, high), two numbers")
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"{name} = {value!r}: expected (low, high), two numbers") from None
    if len(items) != 2 or not all(_is_real(x) for x in items):
        raise ValueError(f"{name} = {value!r}: expected (low, high), two numbers")
    a, b = float(items[0]), float(items[1])
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise ValueError(f"{name} = {value!r}: expected (low, high) with {lo} <= low <= high <= {hi}")
    return a, b


class Cheetah3Env(gym.Env):
    """Base class of the Cheetah 3 tasks (module docstring: actions, observations, rewards).

    Subclasses add terrain (``_build_terrain``), find their ids (``_setup_task``), draw
    per-episode randomness (``_reset_task``), give the command (``_command``), act on the
    world each tick (``_pre_tick``), and add task terms, termination and metrics.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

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
        from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController

        _check_choice("controller", controller, CONTROLLERS)
        _check_choice("estimator", estimator, ESTIMATORS)
        _check_choice("knees", knees, KNEES)
        _check_choice("residual", residual, RESIDUAL_MODES)
        if not isinstance(gait, str) or gait not in GAITS:
            raise ValueError(f"gait = {gait!r}: expected one of {sorted(GAITS)}")
        _check_choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        if not isinstance(contact_detection, bool):
            raise ValueError(f"contact_detection = {contact_detection!r}: expected True or False")
        if not isinstance(sensor_noise, bool):
            raise ValueError(f"sensor_noise = {sensor_noise!r}: expected True or False")
        self.residual_scale = _check_number("residual_scale", residual_scale, 0.0, 10.0, lo_open=True)
        self.stand_s = _check_number("stand_s", stand_s, 0.0, 10.0)
        self.ramp_s = _check_number("ramp_s", ramp_s, 0.0, 10.0)
        self.operator_gain = _check_number("operator_gain", operator_gain, 0.0, 10.0)
        # At most 1000 control ticks (1 s) per step: a slower policy is not a locomotion policy.
        policy_rate = _check_number("policy_rate", policy_rate, 1.0, 1000.0)
        if randomization is not None and not isinstance(randomization, Randomization):
            raise ValueError(
                f"randomization = {randomization!r}: "
                "expected a cheetah3_gym.plant.simulator.Randomization or None"
            )
        if reward_weights is None:
            reward_weights = RewardWeights()
        elif isinstance(reward_weights, dict):
            names = {f.name for f in fields(RewardWeights)}
            bad = sorted(set(reward_weights) - names, key=repr)
            if bad:
                raise ValueError(f"reward_weights keys {bad}: expected names from {sorted(names)}")
            try:
                reward_weights = replace(RewardWeights(), **reward_weights)
            except ValueError as exc:
                raise ValueError(f"reward_weights = {reward_weights!r}: {exc}") from None
        elif not isinstance(reward_weights, RewardWeights):
            raise ValueError(f"reward_weights = {reward_weights!r}: expected a RewardWeights or a dict")
        self.reward_weights = reward_weights
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 16 <= v <= 4096:
                raise ValueError(f"{name} = {v!r}: expected an int in [16, 4096] pixels")
        if params is not None and not isinstance(params, Cheetah3Params):
            raise ValueError(
                f"params = {params!r}: expected a cheetah3_gym.plant.params.Cheetah3Params "
                "or None (the default parameters)"
            )

        sim_cfg = SimConfig(sensor_noise=sensor_noise, randomization=randomization or Randomization())
        ratio = sim_cfg.control_rate / policy_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"policy_rate = {policy_rate!r}: expected a rate that divides the "
                f"{sim_cfg.control_rate:g} Hz control rate (e.g. 25, 50, 100, 200)"
            )
        self.ticks_per_step = int(round(ratio))
        self.policy_rate = sim_cfg.control_rate / self.ticks_per_step
        self.metadata = dict(self.metadata)
        self.metadata["render_fps"] = (
            int(self.policy_rate) if float(self.policy_rate).is_integer() else self.policy_rate
        )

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
        self.sim = Simulator(self.params, sim_cfg, spec_fn=self._build_world)
        self.model, self.data = self.sim.model, self.sim.data
        from cheetah3_gym.envs.rendering import setup_scene_model

        setup_scene_model(self.model)
        vis = self.model.vis.global_
        for name, v, most in (("width", width, vis.offwidth), ("height", height, vis.offheight)):
            if v > most:
                raise ValueError(
                    f"{name} = {v!r}: expected at most {most} pixels (the model's "
                    f"offscreen buffer is {vis.offwidth}x{vis.offheight})"
                )
        self.dt = self.ticks_per_step * self.sim.control_dt
        base_config = locomotion_config if locomotion_config is not None else LocomotionConfig()
        self.loco_config = base_config.replace(
            controller=controller,
            estimator=estimator,
            contact_detection=contact_detection,
            knees=knees,
            gait="stand",
        )
        self._controller_cls = LocomotionController
        self.controller = LocomotionController(self.loco_config, self.params)
        self._out = self.controller.output
        self._residual: Residual | None = None
        self._needs_truth = estimator == "ground-truth"

        # Ids, computed once.
        m = self.model
        self._trunk_id = self.sim.trunk_id
        self._camera_id = m.camera("tracking").id
        self._mass = self.params.total_mass

        # Spaces.
        self.action_size = 0 if residual is None else 12
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.action_size,), dtype=np.float32)
        self._obs_slices = observation_slices(self.action_size)
        high = np.concatenate([np.full(n, b) for _, n, b in OBSERVATION_BLOCKS] + [np.ones(self.action_size)])
        low = -high
        for name in _UNIT_BLOCKS:
            low[self._obs_slices[name]] = 0.0
        self._obs_low, self._obs_high = low, high
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._action = np.zeros(self.action_size)
        tau_max = self.params.joint_max_torque
        self._torque_scale = (JOINT_TORQUE_FRACTION * np.tile(tau_max, 4)) * self.residual_scale
        self._force_scale = FORCE_SCALE_N * self.residual_scale
        self._foothold_scale = FOOTHOLD_SCALE_M * self.residual_scale
        self._apex_scale = APEX_SCALE_M * self.residual_scale

        if render_mode == "human":
            from cheetah3_gym.envs.rendering import has_display

            if not has_display():
                raise RuntimeError(
                    "render_mode='human' needs a display (DISPLAY and WAYLAND_DISPLAY "
                    "are unset): use render_mode='rgb_array' for offscreen frames"
                )
        self.render_mode = render_mode
        self._width, self._height = int(width), int(height)
        self._renderer = None
        self._viewer = None

        self._zero3 = np.zeros(3)
        self._setup_task()
        self._episode_started = False
        self._reading = self.sim.reading
        self._reset_state()

    def _build_world(self, spec: mujoco.MjSpec) -> None:
        from cheetah3_gym.envs.rendering import setup_scene_spec
        from cheetah3_gym.envs.terrain import add_sky

        add_sky(spec)
        setup_scene_spec(spec)
        self._build_terrain(spec)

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
        """Operator command at time t (after ``stand_s``): vx, vy, yaw rate."""
        return (0.0, 0.0, 0.0)

    operator_clip = (0.3, 0.3)
    """Largest operator correction: (m/s, rad/s)."""

    def _operator(
        self, vx: float, x_target: float | None = None, y_line: float = 0.0
    ) -> tuple[float, float, float]:
        """The operator's joystick: the forward command ``vx`` plus corrections, from the
        true trunk pose, toward heading 0, the line y = ``y_line`` and (if given) the point
        x = ``x_target``: gain ``operator_gain`` (1/s) on each error, in the heading frame,
        clipped to ``operator_clip``. The paper's experiments were driven by a person
        with a joystick who kept the robot on the treadmill and the stairs; a blind robot
        cannot see its heading drift (the gyro bias) or a rope's sideways shove, so without
        this the robot walks off the belt or the side of the stairs. The corrections are
        part of ``command`` in the observation, like any operator input; the true pose
        itself is not."""
        k = self.operator_gain
        if k <= 0.0:
            return (vx, 0.0, 0.0)
        d = self.data
        yaw = yaw_from_quaternion(d.qpos[3:7])
        ex = 0.0 if x_target is None else x_target - float(d.qpos[0])
        ey = y_line - float(d.qpos[1])
        c, s = math.cos(yaw), math.sin(yaw)
        vmax, wmax = self.operator_clip
        return (
            vx + min(max(k * (c * ex + s * ey), -vmax), vmax),
            min(max(k * (-s * ex + c * ey), -vmax), vmax),
            min(max(-k * yaw, -wmax), wmax),
        )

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
        """Act on the world before the tick starting at t (external forces, belt, rope)."""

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
        """World velocity of the surface the robot walks on (the belt); zero elsewhere."""
        return self._zero3

    def _frame_offset(self) -> np.ndarray:
        """Added to world positions to get positions relative to that surface (minus its
        displacement since reset); zero elsewhere."""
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
        import inspect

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
        self._cmd = (0.0, 0.0, 0.0)
        self._recorder = self._make_recorder()
        self._energy_prev = 0.0
        self._wall = 0.0
        self._action[:] = 0.0
        self._returns = {k: 0.0 for k in REWARD_TERMS}
        self._metrics_cache = None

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
        info = self._info(self._empty_terms())
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _empty_terms(self) -> dict[str, float]:
        return {k: 0.0 for k in REWARD_TERMS}

    # ------------------------------------------------------------------------------------
    def _action_array(self, action) -> np.ndarray | None:
        """The action as a float64 array of the declared shape, or ``ValueError`` naming it:
        real numbers only (no bools, complex numbers, strings or objects); ``None`` or an
        empty array of shape (0,) where the residual is ``None``."""
        if action is None:
            if self.residual is None:
                return None
            raise ValueError(
                f"action = None: expected an array of shape ({self.action_size},) "
                f"for residual={self.residual!r}"
            )
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):  # ragged nested sequences
            raise ValueError(
                f"action = {_short_repr(action)}: expected an array of real numbers of "
                f"shape ({self.action_size},)"
            ) from None
        if a.dtype.kind not in "iuf":
            raise ValueError(
                f"action = {_short_repr(action)}: expected real numbers (int or float), got dtype {a.dtype}"
            )
        if self.residual is None:
            if a.shape != (0,):
                raise ValueError(
                    f"action has shape {a.shape}: residual=None takes no action "
                    "(None or an empty array of shape (0,))"
                )
            return None
        if a.shape != (self.action_size,):
            raise ValueError(
                f"action has shape {a.shape}: expected ({self.action_size},) for residual={self.residual!r}"
            )
        return a.astype(np.float64)

    def _apply_action(self, action) -> None:
        a = self._action_array(action)
        if a is None:
            return
        if not np.isfinite(a).all():
            raise ValueError(
                f"action = {a!r} holds NaN or infinite values: expected finite values in [-1, 1]"
            )
        a = np.clip(a, -1.0, 1.0)
        self._action[:] = a
        est = self._out.estimate
        yaw = float(est.rpy[2]) if est is not None else 0.0
        # Heading frame (estimated yaw) → the controller's world frame; + 0.0 turns −0.0 into
        # 0.0, so that a zero action is exactly the zero residual.
        if self.residual == "forces":
            f = a.reshape(4, 3) * self._force_scale
            self._residual = Residual(forces=f @ rot_z(yaw).T + 0.0)
        elif self.residual == "footholds":
            c, s = math.cos(yaw), math.sin(yaw)
            xy = a[:8].reshape(4, 2) * self._foothold_scale
            fh = np.empty((4, 2))
            fh[:, 0] = c * xy[:, 0] - s * xy[:, 1] + 0.0
            fh[:, 1] = s * xy[:, 0] + c * xy[:, 1] + 0.0
            self._residual = Residual(footholds=fh, apex=a[8:] * self._apex_scale + 0.0)
        else:
            self._residual = Residual(torques=a * self._torque_scale + 0.0)

    def step(self, action):
        if not self._episode_started:
            raise RuntimeError("call reset() before step()")
        if self._termination is not None:
            raise RuntimeError(f"the episode has ended ({self._termination}): call reset()")
        self._apply_action(action)
        sim, ctrl, d = self.sim, self.controller, self.data
        rec = self._recorder
        reading = self._reading
        residual = self._residual
        out = self._out
        t_wall = time.perf_counter()
        for _ in range(self.ticks_per_step):
            t = sim.time
            if not self._walking and t >= self.stand_s:
                self._walking = True
            cmd = self._command(t) if self._walking else _ZERO_COMMAND
            self._cmd = cmd
            self._pre_tick(t)
            truth = self._surface_truth(sim.ground_truth()) if self._needs_truth else None
            out = ctrl.step(
                reading, StackCommand(cmd[0], cmd[1], cmd[2], self._gait_command(t)), residual, truth=truth
            )
            reading = sim.step(out.command)
            offset = self._frame_offset()
            v_frame = self._frame_velocity()
            pos = d.qpos[0:3] + offset if offset is not self._zero3 else d.qpos[0:3]
            vel = d.qvel[0:3] - v_frame if v_frame is not self._zero3 else d.qvel[0:3]
            if rec.record(reading.time, pos, d.qpos[3:7], vel, d.qvel[3:6], cmd, sim.trunk_touches_ground()):
                self._fell = True
            if sim.diverged or self._fell:
                break
        self._reading = reading
        self._out = out
        self._wall += time.perf_counter() - t_wall
        self._step_count += 1

        if sim.diverged:
            self._termination = "diverged"
        elif self._fell:
            self._termination = "fall"
        else:
            self._termination = self._task_termination()
        terms = self._rewards()
        reward = 0.0
        for k in REWARD_TERMS:
            reward += terms[k]
            self._returns[k] += terms[k]
        terminated = self._termination is not None
        obs = self._observation()
        info = self._info(terms)
        if terminated:
            info["metrics"] = self.episode_metrics()
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), terminated, False, info

    # ------------------------------------------------------------------------------------
    def _true_planar_velocity(self) -> tuple[float, float, float]:
        """(vx, vy) in the heading frame of the true yaw, relative to the walking surface,
        and the true yaw rate."""
        d = self.data
        q = d.qpos[3:7]
        yaw = yaw_from_quaternion(q)
        roll, pitch = roll_pitch_from_quaternion(q)
        v = d.qvel[0:3] - self._frame_velocity()
        c, s = math.cos(yaw), math.sin(yaw)
        w = d.qvel[3:6]
        yaw_rate = (math.sin(roll) * w[1] + math.cos(roll) * w[2]) / max(math.cos(pitch), 1e-3)
        return c * v[0] + s * v[1], -s * v[0] + c * v[1], yaw_rate

    def _rewards(self) -> dict[str, float]:
        w = self.reward_weights
        dt = self.dt
        terms = self._empty_terms()
        ended_badly = self._termination in ("fall", "diverged")
        if not self.sim.diverged:
            vx, vy, wz = self._true_planar_velocity()
            cx, cy, cw = self._cmd
            err2 = (vx - cx) ** 2 + (vy - cy) ** 2
            terms["tracking"] = w.tracking * math.exp(-err2 / w.tracking_sigma**2) * dt
            terms["yaw_tracking"] = w.yaw_tracking * math.exp(-((wz - cw) ** 2) / w.yaw_sigma**2) * dt
        if not ended_badly:
            terms["survival"] = w.survival * dt
        energy = self.sim.energy_j
        de = energy - self._energy_prev if math.isfinite(energy) else 0.0
        self._energy_prev = energy
        terms["energy"] = -w.energy * de
        if ended_badly:
            terms["fall"] = -w.fall
        for k, v in self._task_rewards().items():
            terms[k] = v
        return terms

    def _observation(self) -> np.ndarray:
        out = self._out
        rd = self._reading
        obs = np.empty(self._obs_high.shape[0])
        sl = self._obs_slices
        obs[sl["gyro"]] = rd.gyro
        obs[sl["accel"]] = rd.accel
        obs[sl["joint_angle"]] = rd.q
        obs[sl["joint_velocity"]] = rd.qd
        obs[sl["joint_torque"]] = rd.tau
        # (Before the first tick the controller's output holds the standing state the
        # estimator starts from.)
        est = out.estimate
        R = est.rotation
        pos = est.position
        vel = est.velocity
        omega = est.omega_body
        yaw = float(est.rpy[2])
        foot_world = est.foot_positions
        obs[sl["est_height"]] = pos[2]
        obs[sl["est_velocity_body"]] = R.T @ vel
        obs[sl["est_gravity_body"]] = -R[2, :]
        obs[sl["est_omega_body"]] = omega
        obs[sl["gait_phase"]] = out.gait_phase
        obs[sl["scheduled_contact"]] = out.scheduled_contact
        stance = np.asarray(out.control_contact, dtype=bool)
        obs[sl["control_contact"]] = stance
        obs[sl["contact_probability"]] = out.contact_probability
        obs[sl["command"]] = self._cmd
        Rz = rot_z(yaw)
        obs[sl["planned_force"]] = (np.asarray(out.planned_forces) @ Rz).ravel()
        target = np.where(stance[:, None], foot_world, out.footholds)
        obs[sl["planned_foothold"]] = ((target - pos) @ Rz).ravel()
        obs[sl["last_action"]] = self._action
        np.nan_to_num(obs, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        np.clip(obs, self._obs_low, self._obs_high, out=obs)
        return obs

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        d = self.data
        vx, vy, wz = self._true_planar_velocity() if not self.sim.diverged else (0.0, 0.0, 0.0)
        info = {
            "time": self.sim.time,
            "x_position": float(d.qpos[0]),
            "y_position": float(d.qpos[1]),
            "z_position": float(d.qpos[2]),
            "x_velocity": vx,
            "y_velocity": vy,
            "yaw_rate": wz,
            "command": np.array(self._cmd, dtype=float),
            "fell": bool(self._fell),
            "diverged": bool(self.sim.diverged),
            "termination": self._termination or "",
            "success": bool(self._success()),
            "solver_failures": int(self._out.diagnostics.solver_failures),
            "energy_j": float(self.sim.energy_j),
        }
        for k in REWARD_TERMS:
            info[f"reward_{k}"] = float(terms[k])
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


def _short_repr(value, limit: int = 80) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters (for error messages)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
