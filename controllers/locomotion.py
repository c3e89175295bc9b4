"""The reference locomotion controller: the paper's architecture (Sec. III, Fig. 3).

One ``LocomotionController.step(reading)`` is one 1 kHz tick of the locomotion computer:

1. leg kinematics of the encoder readings (``cheetah3_gym.plant.kinematics``);
2. state estimation, Sec. III-H, eq. (19)–(23) (``controllers.estimation``), or ground
   truth for ablations;
3. contact detection, Sec. III-A / ref. [11] (``controllers.contact``): gait-phase prior,
   foot height and the foot force from joint torques (F = −J⁻ᵀ τ);
4. the event-based gait scheduler, Sec. III-A (``controllers.gait``);
5. the command filter: desired velocity and turning rate → smooth CoM and yaw reference;
6. posture adjustment, Sec. III-G, eq. (16)–(18): the plane through the latest footholds
   sets the desired roll, pitch and height;
7. ground-force control: the convex MPC, Sec. III-D, eq. (5) (``controllers.convex_mpc``),
   re-planned at 30 Hz and on contact events, or the balance QP, Sec. III-C, eq. (1)–(4)
   (``controllers.balance_qp``) every tick, whose desired CoM comes from the virtual
   predictive support polygon, Sec. III-F, eq. (10)–(15);
8. swing legs, Sec. III-E, eq. (6)–(9) (``controllers.swing``);
9. leg commands (Fig. 3): forces for stance legs, position targets and feedforward
   torques for swing legs, sent to the leg controllers (which run eq. 8 at 4.5 kHz).

The controller's whole interface to the world is one call (``controllers.interface``)::

    out = controller.step(reading, StackCommand(vx, vy, yaw_rate, gait), residual)

with ``out.command`` the ``LegCommand`` for the leg controllers and the rest of ``out``
the state estimate, gait and contact state, planned forces and footholds, and the
``Diagnostics``. Every part takes its robot numbers (mass, inertia, leg geometry, foot
radius) from the ``Cheetah3Params`` the controller is given.

Numerical trouble never raises: an MPC failure falls back to the previous plan, then to
the balance QP, then to a safe joint-PD stand; every such event is counted in
``out.diagnostics``.

Residuals (for learned policies on top of this controller, ``controllers.interface.Residual``):
forces (4, 3) N added to the planned ground reaction forces of stance feet, footholds
(4, 2) m added to the planned footholds, apex (4,) m added to the swing apex, torques
(12,) N·m added at the leg level. A zero residual leaves every command bit for bit as
without one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np
from numba import njit

from cheetah3_gym.controllers.balance_qp import BalanceConfig, BalanceController
from cheetah3_gym.controllers.choices import CONTROLLERS, ESTIMATORS, KNEES
from cheetah3_gym.controllers.command import CommandConfig, CommandFilter
from cheetah3_gym.controllers.contact import (
    ContactDetector,
    ContactDetectorConfig,
    ContactDetectorState,
    contact_step,
    detected_contact,
    estimate_foot_forces,
    foot_forces_kernel,
)
from cheetah3_gym.controllers.convex_mpc import ConvexMPC, MPCConfig
from cheetah3_gym.controllers.estimation import (
    EstimatorConfig,
    GroundTruthEstimator,
    KalmanState,
    OrientationState,
    StateEstimate,
    StateEstimator,
    _first_bad,
    estimator_step,
    quaternion_from_rotation,
)
from cheetah3_gym.controllers.gait import GAITS, GaitClockState, GaitScheduler, detector_inputs, gait_step
from cheetah3_gym.controllers.interface import ZERO_RESIDUAL, Diagnostics, Residual, StackCommand, StackOutput
from cheetah3_gym.controllers.limb import BodyPose, LimbMotion, LimbMotionRun
from cheetah3_gym.controllers.posture import fit_ground_plane, plane_posture
from cheetah3_gym.controllers.support_polygon import SupportPolygon, SupportPolygonConfig
from cheetah3_gym.controllers.swing import (
    LegDynamics,
    SwingConfig,
    SwingState,
    leg_command_params,
    tick_commands_kernel,
)
from cheetah3_gym.plant.kinematics import LegKinematics, all_legs_fk_jacobian, contact_point_measurements
from cheetah3_gym.plant.params import GRAVITY, SIDE_SIGN, Cheetah3Params, nominal_joint_angles
from cheetah3_gym.plant.records import GroundTruth, LegCommand, SensorReading
from cheetah3_gym.plant.rotations import rotation_from_rpy, rotation_from_up

_NO_COMMAND = StackCommand()


@dataclass(frozen=True)
class LocomotionConfig:
    """Options of the reference controller (ablations included)."""

    controller: str = "mpc"
    """``mpc`` (convex MPC, Sec. III-D) or ``qp`` (balance controller, Sec. III-C)."""
    estimator: str = "kalman"
    """``kalman`` (two-stage estimator, Sec. III-H) or ``ground-truth`` (ablation)."""
    contact_detection: bool = True
    """Probabilistic contact detection (Sec. III-A); off: the schedule is taken as truth."""
    schedule_only_gaits: tuple = ("bound",)
    """Gaits run as with ``contact_detection`` off (the schedule taken as truth): the
    bound's hard touchdowns read as early contacts at speed (57-104 in 14 s at 2.5 m/s) and
    re-phase its legs, which tripped it on 3 of 4 seeds at 2.5 m/s (roll or pitch past 60°),
    against 0 of 4 on its schedule alone (largest tilt 20°; 2.55 m/s steady in the report's
    gait table). The trot keeps the events: blind stair climbing needs them (v1 stairs
    success 86 % with, 64 % without)."""
    knees: str = "forward"
    """Knee direction (paper Fig. 6a): the same controllers either way."""
    gait: str = "trot"
    height: float = 0.45
    """Nominal trunk height z0 above the ground, m."""
    mpc_interval: int = 33
    mpc_gait_q_weights: tuple = (
        ("bound", (5.0, 5.0, 10.0, 5.0, 5.0, 100.0, 0.01, 0.01, 0.3, 3.0, 3.0, 0.5)),
    )
    """Per-gait MPC state weights replacing ``mpc.q_weights``: the bound's surge within a
    stride needs 3× the velocity weight (stride-averaged velocity RMSE 0.23 → 0.08 m/s at
    1.5 m/s in ``benchmarks/stack_cases.py``)."""
    mpc_dt_max: float = 0.04
    """Longest MPC step: the horizon covers about one gait cycle (bound: 10 × 0.04 s)."""
    """Ticks between MPC solves: 33 at 1 kHz ≈ 30 Hz (paper Sec. III-D)."""
    replan_on_contact_change: bool = True
    """Also re-plan when the set of stance legs changes (touchdown, lift-off)."""
    stance_kd: float = 10.0
    """Cartesian damping of stance legs about the planted-foot velocity, N·s/m."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    swing: SwingConfig = field(default_factory=SwingConfig)
    estimation: EstimatorConfig = field(default_factory=EstimatorConfig)
    contact: ContactDetectorConfig = field(default_factory=ContactDetectorConfig)
    command: CommandConfig = field(default_factory=CommandConfig)
    support_polygon: SupportPolygonConfig = field(default_factory=SupportPolygonConfig)
    stand_kp: float = 400.0
    """Joint PD of the safe stand (last fallback), N·m/rad."""
    stand_kd: float = 10.0
    step_to_recover: bool = True
    """In a standing gait, a push that sets the body moving faster than ``recover_speed``
    (estimated, relative to the command) or tilts it past ``recover_tilt`` starts stepping
    (``recover_gait``) with capture-point footholds (eq. 6) until the body has been slow for
    ``recover_settle`` s: four planted feet cannot resist a push whose tipping moment
    exceeds m g times half the stance width (300 N at the trunk: 135 N·m against 76 N·m)."""
    recover_speed: float = 0.25
    recover_tilt: float = 0.17
    recover_gait: str = "trot"
    recover_settle: float = 1.0
    walking_push_speed: float = 0.0
    """While walking (any gait but a standing one): a velocity error (estimate against the
    reference) above this many m/s re-anchors the reference at the robot's motion, as a
    standing robot's push recovery does, so that the plan goes with a kick and decelerates
    within the command filter's limits instead of demanding an instant stop (which, on two
    stance feet, trips the robot over its outer legs). 0 (the default): off, the reference
    the tasks are calibrated with."""
    recover_with_mpc: bool = True
    """Plan the recovery steps with the convex MPC even when ``controller='qp'``: stepping
    out of a push needs the prediction of the coming flight and stance phases (the paper:
    gaits other than a slow trot need the MPC)."""
    posture_gain: float = 1.0
    """Fraction of the fitted plane's tilt (eq. 16–18) taken as the desired roll and pitch.
    The paper follows the plane fully. With the raised trunk over steps
    (``rough_height``) the hind legs keep their reach at the full 32° of US stairs, and
    pitching with the stairs lifts the front knees clear of the next riser: on
    Stairs-v0 at 0.25 m/s a gain of 0.6 (cap 0.35 rad) climbed 17 of 24 seeds, 0.9
    (0.55 rad) 21 of 24, 1.0 (0.6 rad) 44 of 48."""
    posture_max: float = 0.6
    """Largest posture pitch, rad (34°: above the 32.5° of US stairs)."""
    posture_roll_max: float = 0.05
    """Largest posture roll, rad (3°). The plane of eq. (16)–(18) through four footholds
    on different steps (a foot on a tread, one still below the riser, a shank resting on
    an edge) tilts sideways by 15–20° although stairs have no cross slope, and a desired
    roll that large tips the trot over its diagonal support line: on Stairs-v0 a 0.35 rad
    cap climbed 4 of 8 seeds, 0.05 rad 8 of 8 (with the other stair settings)."""
    rough_height: float = 0.60
    """Trunk height above the ground plane while a step is detected (``rough_hold``), m
    (nominal ``height`` elsewhere). With forward-pointing knees the shank leans about
    50° forward of the foot at 0.45 m, so at 17.8 cm above the foot it is 0.23 m ahead:
    a foot anywhere in the front 0.23 m of a 0.279 m tread has its shank on the next
    step's edge, and a raised foot drives the knee into the next riser. Straighter legs
    shrink that (0.6 m: about 0.1 m): on Stairs-v0 at 0.25 m/s 0.45 m climbed 1 of 8
    seeds, 0.57 m 7 of 8, 0.60 m 7–8 of 8."""
    step_detect_height: float = 0.03
    """A foot planted this far off the ground plane (or touching down early) reveals a
    step: the swing apex rises to ``swing.rough_apex`` and the contact-height residual of
    eq. (23) is switched off for ``rough_hold`` s."""
    slip_speed: float = 0.25
    """m/s: stance feet moving faster than this are left out of the state estimate."""
    rough_speed_max: float = 0.25
    """m/s: largest commanded speed while a step is detected and the ground plane of
    eq. (16) slopes by more than ``rough_speed_slope`` (a careful stair trot, Sec.
    IV-C): at 0.4 m/s the feet reach the risers too fast to clear them. Blind
    Stairs-v0 at its 0.4 m/s command: 5 of seeds 0–9 climbed without the cap, 8 of 0–9
    and 36 of 0–39 with it (a 0.2 m/s cap: 7 of 0–9)."""
    rough_speed_gate: float = 0.6
    """m/s: the stair mode (cap, raised trunk, obstacle swing, weak height trust) applies
    only to commands up to this speed (a walk that meets stairs); faster commands are left
    alone: a 1.5 m/s bound on flat ground sets the rough mode
    too and its plane through the footholds tilts by up to 0.46 (estimator drift), and
    capping it there doubled its velocity error."""
    rough_speed_slope: float = 0.05
    """Gradient |∇z| of the fitted ground plane above which ``rough_speed_max`` applies:
    above the ≤ 0.035 the plane shows on flat ground in a trot without steps, below
    the first footholds on a step (US stairs are 0.64); 0.15 let the robot reach the
    first riser at full speed (7 of 10 seeds)."""
    rough_hold: float = 3.0
    rough_height_trust: float = 0.02
    plane_interval: int = 10
    """Ticks between refits of the ground plane through the planted feet (eq. 17)."""
    max_plan_age: int = 100
    """Ticks an old MPC plan may be reused after failures before falling back to the QP."""

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller = {self.controller!r}: expected one of {CONTROLLERS}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator = {self.estimator!r}: expected one of {ESTIMATORS}")
        if self.knees not in KNEES:
            raise ValueError(f"knees = {self.knees!r}: expected one of {KNEES}")
        if self.gait not in GAITS:
            raise ValueError(f"gait = {self.gait!r}: expected one of {sorted(GAITS)}")
        if not 0.25 <= self.height <= 0.6:
            raise ValueError(f"height = {self.height!r}: expected 0.25–0.6 m")
        if not (isinstance(self.mpc_interval, int) and self.mpc_interval >= 1):
            raise ValueError(f"mpc_interval = {self.mpc_interval!r}: expected an int >= 1")
        sog = self.schedule_only_gaits
        if not isinstance(sog, tuple) or any(g not in GAITS for g in sog):
            raise ValueError(f"schedule_only_gaits = {sog!r}: expected a tuple of gaits from {sorted(GAITS)}")
        w = self.walking_push_speed
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0.0):
            raise ValueError(f"walking_push_speed = {w!r}: expected a finite number >= 0 m/s (0: off)")

    def replace(self, **changes) -> LocomotionConfig:
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(
                f"unknown LocomotionConfig options {unknown}: expected names from {sorted(names)}"
            )
        from dataclasses import replace

        return replace(self, **changes)


class LocomotionController:
    """The blind Cheetah 3 control stack: ``step(reading, command, residual) -> StackOutput``."""

    def __init__(self, config: LocomotionConfig | None = None, params: Cheetah3Params | None = None):
        self.config = cfg = config or LocomotionConfig()
        self.params = p = params or Cheetah3Params()
        self.dt = cfg.estimation.dt
        self.kin = LegKinematics(p)
        self.dyn = LegDynamics(p)
        self.estimator = (
            StateEstimator(cfg.estimation, p)
            if cfg.estimator == "kalman"
            else GroundTruthEstimator(cfg.estimation, p)
        )
        self._kalman = isinstance(self.estimator, StateEstimator)
        self.contact = ContactDetector(
            cfg.contact if cfg.contact_detection else _replace(cfg.contact, enabled=False)
        )
        self.gait = GaitScheduler(cfg.gait, dt=self.dt)
        self.command_filter = CommandFilter(cfg.command)
        self._mpcs: dict[tuple, ConvexMPC] = {}
        self.mpc = self._mpc_for(cfg.gait)
        self.balance = BalanceController(cfg.balance, p)
        self._polygon = SupportPolygon(cfg.support_polygon)
        self.swing_start = np.zeros((4, 3))
        self._g_body = np.zeros(3)
        self._trust = np.zeros(4)
        self._p_rel = np.zeros((4, 3))  # leg kinematics of the compiled tick, body frame
        self._jac = np.zeros((4, 3, 3))
        self._h_buf = np.zeros(4)
        self._ht_buf = np.zeros(4)
        self.touchdown_positions = np.zeros((4, 3))
        self._R_prev = np.eye(3)
        self._p_contact = np.zeros((4, 3))
        self._v_rel = np.zeros((4, 3))
        self._v_contact = np.zeros((4, 3))
        self._foot_world = np.zeros((4, 3))
        self._heights = np.zeros(4)
        self.command = LegCommand()
        self.stand_angles = nominal_joint_angles(p, cfg.height, cfg.knees)
        self.mass = p.total_mass
        self.hips = p.hip_positions.copy()
        # Nominal foot positions under the hips (with the ab/ad offset), body frame.
        self.nominal_feet = self.hips.copy()
        self.nominal_feet[:, 1] += SIDE_SIGN * p.abad_offset
        self._leg_params = leg_command_params(cfg.swing, cfg.height, p.foot_radius, cfg.stance_kd)
        self._residual = ZERO_RESIDUAL
        self._truth: GroundTruth | None = None
        self._detector_raw = tuple(self.contact.state)  # the plain tuples the kernels take
        self._kin_raw = (self.kin.hips, self.kin.sides, self.kin.d, self.kin.l1, self.kin.l2)
        self._inputs = tuple(
            EstimatorInputs(
                self._p_rel,
                self._jac,
                self._trust,
                self._p_contact,
                self._v_rel,
                self._v_contact,
                self._h_buf,
                self._ht_buf,
                self.touchdown_positions,
            )
        )
        self._gait_raw = tuple(self.gait.state)
        self._tick_params = np.zeros(1, dtype=TICK_PARAMS)
        self._tick_params[0]["foot_radius"] = p.foot_radius
        self._tick_params[0]["step_detect_height"] = cfg.step_detect_height
        self._tick_params[0]["gait_dt"] = self.gait.dt
        self._tick_params[0]["slip_speed"] = cfg.slip_speed
        self._tick_params[0]["rough_height_trust"] = cfg.rough_height_trust
        self.reset()

    # ------------------------------------------------------------------------------------
    def reset(self, reading: SensorReading | None = None, truth: GroundTruth | None = None) -> StackOutput:
        """Start an episode (nothing of the last one is kept); with ``reading``, initialise
        the estimator from it. Returns the output before the first tick."""
        cfg = self.config
        self.tick = 0
        self.diagnostics = Diagnostics()
        self.gait.reset(cfg.gait)
        self.command_filter.reset()
        for mpc in self._mpcs.values():
            mpc.reset()
        self.mpc = self._mpc_for(cfg.gait)
        self.balance.reset()
        self.contact.reset()
        self.forces = np.zeros((4, 3))
        self._plan = None
        self._last_stance = np.ones(4, dtype=bool)
        self._prev_swing = np.zeros(4, dtype=bool)
        self._liftoff = np.zeros(4, dtype=bool)
        self._zero3 = np.zeros(3)
        self._ok_arrays = (None,) * 6
        self._h_buf[:] = 0.0
        self._ht_buf[:] = 0.0
        self._late = np.zeros(4, dtype=bool)
        self._late_time = np.zeros(4)
        self._apex = np.zeros(4)
        self._grf = np.zeros((4, 3))
        self.footholds = np.zeros((4, 3))
        self.touchdown_positions[:] = 0.0
        self.plane = np.zeros(3)
        self.user_command = (0.0, 0.0, 0.0)
        self.requested_gait = cfg.gait
        self.limb: LimbMotionRun | None = None
        self.contact.set_enabled(self._use_events())
        self._early_prev = np.zeros(4, dtype=bool)
        self._late_prev = np.zeros(4, dtype=bool)
        self._posture_key = None
        self._planted_prev = np.zeros(4, dtype=bool)
        self._rough_until = 0
        self.recovering = False
        self._tracking_push = False
        self._slow_ticks = 0
        self._residual = ZERO_RESIDUAL
        self._command_gait = None
        self._R_prev[:] = np.eye(3)
        self.posture_des = (0.0, 0.0)
        self._posture_eff = (0.0, 0.0)  # posture_des plus the body pose: what is tracked
        self.body_pose = BodyPose()
        self._pose = np.zeros(3)  # current roll, pitch, height offsets of the body pose
        self._pose_active = False
        self._limb_control = np.ones(4, dtype=bool)
        self._limb_foothold = np.zeros(3)
        self.swing_start[:] = 0.0
        self._plan_start = 0
        self.reference = None
        self.contact_estimate = None
        self.command.clear()
        self._est_ready = False
        self._truth = truth
        self.estimate: StateEstimate | None = None
        self._swing_raw = tuple(
            SwingState(
                self._g_body,
                self._late,
                self._late_time,
                self._apex,
                self._prev_swing,
                self.swing_start,
                self.footholds,
                self.nominal_feet,
            )
        )
        self._buffers = tuple(
            SenseBuffers(
                self._foot_world,
                self._heights,
                self._grf,
                self._early_prev,
                self._late_prev,
                self._planted_prev,
                self._prev_swing,
                self.touchdown_positions,
                self._liftoff,
            )
        )
        standing = None
        if reading is not None:
            self._initialise(reading)
            standing = self._standing_estimate(reading)
        g = self.gait
        self.output = StackOutput(
            command=self.command,
            estimate=standing,
            gait_phase=g.phase,
            scheduled_contact=g.scheduled_contact,
            control_contact=g.control_contact,
            contact_probability=np.asarray(g.scheduled_contact, dtype=float),
            planned_forces=self.forces,
            footholds=self.footholds,
            diagnostics=self.diagnostics,
            ticks=0,
        )
        return self.output

    def _standing_estimate(self, reading: SensorReading) -> StateEstimate:
        """The state before the first tick: level by the accelerometer (zero yaw), at the
        height the leg kinematics give, at rest."""
        acc = reading.accel
        n = float(np.linalg.norm(acc))
        up = acc / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])
        R = rotation_from_up(up)
        p_rel, _ = self.kin.forward(reading.q)
        pos = np.array([0.0, 0.0, -p_rel[:, 2].mean() + self.params.foot_radius])
        roll, pitch = math.atan2(R[2, 1], R[2, 2]), math.asin(max(-1.0, min(1.0, -R[2, 0])))
        return StateEstimate(
            position=pos,
            velocity=np.zeros(3),
            rotation=R,
            quaternion=quaternion_from_rotation(R),
            rpy=np.array([roll, pitch, 0.0]),
            omega_world=R @ reading.gyro,
            omega_body=reading.gyro.copy(),
            foot_positions=pos + p_rel @ R.T,
            acceleration_world=np.zeros(3),
        )

    def _initialise(self, reading: SensorReading) -> None:
        p_rel, _ = self.kin.forward(reading.q)
        if self.config.estimator == "kalman":
            p_rel = p_rel - np.array([0.0, 0.0, self.params.foot_radius])
            z0 = -p_rel[:, 2].mean()
            if abs(np.linalg.norm(reading.accel) - GRAVITY) < 0.2 * GRAVITY:
                self.estimator.reset(
                    accel=reading.accel, p_rel_body=p_rel.copy(), position=np.array([0.0, 0.0, z0])
                )
            else:  # not at rest (e.g. dropped): assume level until the filter de-drifts
                self.estimator.reset(
                    quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
                    p_rel_body=p_rel.copy(),
                    position=np.array([0.0, 0.0, z0]),
                )
        else:
            self.estimator.reset()
        # Foothold memory for the posture plane: the feet where they stand now.
        self.touchdown_positions[:, :2] = p_rel[:, :2]
        self.touchdown_positions[:, 2] = 0.0
        self._est_ready = True

    def _set_gait(self, name: str) -> None:
        if name not in GAITS:
            raise ValueError(f"gait = {name!r}: expected one of {sorted(GAITS)}")
        if self.limb is not None and name != self.requested_gait:
            raise ValueError(
                f"gait = {name!r}: a limb motion of leg {self.limb.motion.leg} is running "
                f"(until {self.limb.motion.duration:.2f} s after its start); switch gaits after it"
            )
        if not GAITS[name].is_standing and self._pose_active:
            self.body_pose = BodyPose(  # walking: the pose offsets return to zero at their rates
                roll_rate=self.body_pose.roll_rate, height_rate=self.body_pose.height_rate
            )
        self.requested_gait = name
        self.contact.set_enabled(self._use_events())
        self.recovering = False
        self.gait.set_gait(name, transition_time=self.gait.safe_transition_time(name))
        self.mpc = self._mpc_for(name)
        self._plan = None

    def _push_recovery(self, est: StateEstimate, ref) -> None:
        """Event-based reaction to pushes while standing (see ``step_to_recover``)."""
        cfg = self.config
        if not GAITS[self.requested_gait].is_standing:
            if cfg.walking_push_speed > 0.0:
                dv = math.hypot(
                    est.velocity[0] - ref.velocity_world[0], est.velocity[1] - ref.velocity_world[1]
                )
                if dv > cfg.walking_push_speed:
                    if not self._tracking_push:
                        self.diagnostics.push_recoveries += 1
                    self._tracking_push = True
                    self.command_filter.track(est.velocity, est.rpy[2], est.position)
                else:
                    self._tracking_push = False
            return
        if not cfg.step_to_recover:
            return
        dv = math.hypot(est.velocity[0] - ref.velocity_world[0], est.velocity[1] - ref.velocity_world[1])
        if self.limb is not None:
            return  # the manoeuvre's CoM shift is not a push
        tilt = max(abs(est.rpy[0] - self._posture_eff[0]), abs(est.rpy[1] - self._posture_eff[1]))
        if not self.recovering:
            if dv > cfg.recover_speed or tilt > cfg.recover_tilt:
                self.recovering = True
                self._slow_ticks = 0
                self.diagnostics.push_recoveries += 1
                self.gait.set_gait(cfg.recover_gait, transition_time=0.0)
                self.mpc = self._mpc_for(cfg.recover_gait)
                self._plan = None
                # Go with the push: the reference starts at the current velocity and
                # ramps down within the command filter's acceleration limit (a hard stop
                # would tip the robot over its feet).
                self.command_filter.track(est.velocity, est.rpy[2], est.position)
            return
        if dv > cfg.recover_speed:
            # Still being pushed (or not yet caught): keep going with it.
            self.command_filter.track(est.velocity, est.rpy[2], est.position)
        self._slow_ticks = self._slow_ticks + 1 if dv < 0.3 * cfg.recover_speed and tilt < 0.05 else 0
        if self._slow_ticks * self.dt >= cfg.recover_settle:
            self.recovering = False
            self.gait.set_gait(self.requested_gait, transition_time=0.0)
            self.mpc = self._mpc_for(self.requested_gait)

    def _mpc_for(self, gait_name: str) -> ConvexMPC:
        """The MPC whose horizon spans about one gait cycle (MPC paper): step length
        period / horizon, kept within [``mpc.dt``, ``mpc_dt_max``]."""
        cfg = self.config
        period = GAITS[gait_name].period
        dt = min(max(cfg.mpc.dt, period / cfg.mpc.horizon), cfg.mpc_dt_max)
        dt = round(dt, 4)
        q = dict(cfg.mpc_gait_q_weights).get(gait_name, cfg.mpc.q_weights)
        key = (dt, tuple(q))
        if key not in self._mpcs:
            self._mpcs[key] = ConvexMPC(_replace(cfg.mpc, dt=dt, q_weights=tuple(q)), self.params)
        return self._mpcs[key]

    def _use_events(self) -> bool:
        """The gait scheduler reacts to detected contacts this tick (``contact_detection``
        on, the requested gait not in ``schedule_only_gaits``, and no limb motion running)."""
        return (
            self.config.contact_detection
            and self.requested_gait not in self.config.schedule_only_gaits
            and self.limb is None
        )

    # Standing manoeuvres (paper Fig. 6b, 6c; ``controllers.limb``) --------------------
    def set_body_pose(self, roll: float = 0.0, pitch: float = 0.0, height: float = 0.0, **rates) -> None:
        """Offsets of the standing posture (Fig. 6b): roll and pitch (rad) added to the
        desired orientation and ``height`` (m) to the desired CoM height, approached at
        :class:`~controllers.limb.BodyPose`'s rates. Only in a standing gait (a walking
        gait's posture is the terrain's, eq. 16–18); a later switch to a walking gait returns
        the offsets to zero."""
        pose = BodyPose(roll, pitch, height, **rates)
        if not GAITS[self.requested_gait].is_standing:
            raise ValueError(
                f"gait = {self.requested_gait!r}: a body pose needs a standing gait "
                f"(one of {sorted(n for n, g in GAITS.items() if g.is_standing)})"
            )
        self.body_pose = pose
        self._pose_active = True

    def start_limb_motion(self, motion: LimbMotion) -> None:
        """Begin ``motion`` now (Fig. 6c): its leg leaves the contact set after the CoM shift,
        follows the waypoints and comes back (see ``controllers.limb``). Needs a standing
        gait, no other limb motion and no push recovery running, and a first tick done."""
        if not isinstance(motion, LimbMotion):
            raise ValueError(f"motion = {motion!r}: expected a controllers.limb.LimbMotion")
        if not GAITS[self.requested_gait].is_standing:
            raise ValueError(f"gait = {self.requested_gait!r}: a limb motion needs a standing gait")
        if self.limb is not None:
            raise ValueError(f"a limb motion of leg {self.limb.motion.leg} is already running")
        if self.recovering:
            raise ValueError("a push recovery is running: start the limb motion after it")
        if self.estimate is None:
            raise ValueError("no tick has run yet: step the controller once before a limb motion")
        i = motion.leg_index
        self.limb = LimbMotionRun(motion, self.stand_angles.reshape(4, 3)[i], self.dt)
        self._plan = None
        self.contact.set_enabled(self._use_events())

    def _limb_tick(self, q) -> None:
        """Advance the limb motion one tick, or end it."""
        limb = self.limb
        g = self.gait
        limb.advance(np.asarray(q, dtype=float).reshape(4, 3)[limb.leg], g.phase, g.scheduled_contact)
        if limb.done:
            self.limb = None
            self._plan = None  # the MPC (if configured) re-plans from the three-leg stand
            self._limb_control[:] = True
            self.contact.set_enabled(self._use_events())
            return
        self._limb_control[:] = True
        self._limb_control[limb.leg] = limb.in_stance
        if limb.in_stance:
            self._limb_foothold[:] = self.touchdown_positions[limb.leg]
        else:  # the contact events took the free foot as planted: keep its last foothold
            self.touchdown_positions[limb.leg] = self._limb_foothold

    def _rough(self) -> bool:
        """Careful stair mode: a step was detected recently and the operator asks for a
        walking speed (up to ``rough_speed_gate``). A fast gait that trips the detector on
        flat ground (a bound's hard, early touchdowns) keeps its flat-ground settings."""
        if self.tick >= self._rough_until:
            return False
        vx, vy, _ = self.user_command
        return math.hypot(vx, vy) <= self.config.rough_speed_gate

    # ------------------------------------------------------------------------------------
    def step(
        self,
        reading: SensorReading,
        command: StackCommand | None = None,
        residual: Residual | None = None,
        *,
        truth: GroundTruth | None = None,
    ) -> StackOutput:
        """One 1 kHz tick: sensors, the operator's command and a residual in; leg commands,
        the estimate, gait and contact state, plans and diagnostics out. ``truth`` is read
        only with ``estimator='ground-truth'`` (an ablation) and is needed every tick then.
        Raises only on bad input (a non-finite command, an unknown gait, no truth for the
        ground-truth estimator); never on numerics."""
        if command is None:
            command = _NO_COMMAND
        elif not isinstance(command, StackCommand):
            raise ValueError(f"command = {command!r}: expected a StackCommand or None")
        command.check()
        if command.gait != self._command_gait:
            if command.gait is not None:
                if command.gait not in GAITS:
                    raise ValueError(f"gait = {command.gait!r}: expected one of {sorted(GAITS)}")
                self._set_gait(command.gait)
            self._command_gait = command.gait
        self.user_command = (float(command.vx), float(command.vy), float(command.yaw_rate))
        if residual is None:
            residual = ZERO_RESIDUAL
        elif not isinstance(residual, Residual):
            raise ValueError(f"residual = {residual!r}: expected a controllers.interface.Residual or None")
        self._residual = residual
        if truth is not None:
            self._truth = truth
        cmd = self._tick(self._checked_reading(reading))
        out = self.output
        g = self.gait
        out.command = cmd
        out.estimate = self.estimate
        out.gait_phase = g.phase
        out.scheduled_contact = g.scheduled_contact
        out.control_contact = g.control_contact
        out.contact_probability = self.contact_estimate.probability
        out.planned_forces = self.forces
        out.footholds = self.footholds
        out.ticks = self.tick
        return out

    def _tick(self, reading: SensorReading) -> LegCommand:
        d = self.diagnostics
        d.mpc_status = d.qp_status = d.force_source = ""
        if not self._est_ready:
            self._initialise(reading)
        cfg = self.config
        q, qd = reading.q, reading.qd
        gait = self.gait
        est, ce, n_early, n_late, step, any_planted = self._sense(reading)
        p_rel = self._p_rel
        foot_world = self._foot_world
        R = est.rotation
        yaw = est.rpy[2]
        liftoff = self._liftoff
        self._R_prev = R
        self.diagnostics.estimator_resets = self.estimator.numerical_resets
        self.estimate = est
        self.contact_estimate = ce
        if n_early or n_late:
            self.diagnostics.early_touchdowns += n_early
            self.diagnostics.late_touchdowns += n_late
        if step:
            if self.tick >= self._rough_until:
                self.diagnostics.steps_detected += 1
            self._rough_until = self.tick + int(cfg.rough_hold / self.dt)
        if self.limb is not None:  # before the plane refit: a free foot is no foothold
            self._limb_tick(q)
        a0, a1, a2 = self.plane  # z_ground below uses the plane before this tick's refit
        if any_planted and self.tick % cfg.plane_interval == 0:
            self.plane = fit_ground_plane(self.touchdown_positions)

        # --- 5. command and reference ----------------------------------------------------
        vx, vy, wz = self.user_command
        if self._rough() and math.hypot(self.plane[1], self.plane[2]) > cfg.rough_speed_slope:
            # Careful stair mode (Sec. IV-C): over detected steps on a tilted plane the
            # forward speed of a walking command is capped; the command filter ramps to it.
            v = math.hypot(vx, vy)
            if cfg.rough_speed_max < v <= cfg.rough_speed_gate:
                vx, vy = vx * cfg.rough_speed_max / v, vy * cfg.rough_speed_max / v
        ref = self.command_filter.update_trusted(vx, vy, wz, self.dt, float(yaw), est.position)
        self.reference = ref
        key = (self.plane[1], self.plane[2], round(ref.yaw, 3))
        if key != self._posture_key:  # eq. (16)–(18) posture, recomputed when it changes
            self._posture_key = key
            roll_p, pitch_p = plane_posture(self.plane, ref.yaw)
            lim, rlim = cfg.posture_max, cfg.posture_roll_max
            self.posture_des = (
                min(max(cfg.posture_gain * roll_p, -rlim), rlim),
                min(max(cfg.posture_gain * pitch_p, -lim), lim),
            )
        roll_d, pitch_d = self.posture_des
        z_ground = float(a0 + a1 * est.position[0] + a2 * est.position[1])
        z_des = z_ground + (cfg.rough_height if self._rough() else cfg.height)
        if self._pose_active:  # commanded standing pose (Fig. 6b), rate-limited
            pose = self._pose
            self.body_pose.step_toward(pose, self.dt)
            roll_d, pitch_d, z_des = roll_d + pose[0], pitch_d + pose[1], z_des + pose[2]
            bp = self.body_pose
            self._pose_active = bool(pose.any() or bp.roll or bp.pitch or bp.height)
        self._posture_eff = (roll_d, pitch_d)
        limb = self.limb
        self._push_recovery(est, ref)
        stance = gait.control_contact.copy()
        if limb is not None:
            stance[limb.leg] = limb.in_stance

        # --- 7. ground-force control ----------------------------------------------------
        # The trunk origin is the CoM of the controller model (the legs are light). A limb
        # motion balances on the balance QP (Sec. III-C), the paper's standing controller.
        if limb is None and (cfg.controller == "mpc" or (self.recovering and cfg.recover_with_mpc)):
            forces, masked = self._mpc_forces(est, ref, foot_world, stance, roll_d, pitch_d, z_des)
        else:
            r_feet = foot_world - est.position
            forces, masked = (
                self._qp_forces(est, ref, r_feet, stance, roll_d, pitch_d, z_des, foot_world),
                False,
            )
        if forces is None:
            return self._safe_stand(reading)
        res = self._residual
        planned = np.empty((4, 3))
        self.forces = planned

        # --- 8. swing legs and 9. leg commands: one compiled call (residual forces on
        # stance feet, the leg dynamics of eq. 7, swing trajectories and eq. 6-9) ----------
        cmd = self.command
        sc = cfg.swing
        rough = self._rough()
        tick_commands_kernel(
            (forces, planned),
            (q, qd),
            (stance, liftoff, p_rel, foot_world),
            self.plane,
            (R, est.position, est.velocity, est.omega_body, float(yaw)),
            (ref.velocity_world, float(ref.yaw_rate)),
            (res.forces, res.apex, res.torques, res.footholds),
            self._gait_raw,
            self._swing_raw,
            self.dyn.kernel_state,
            (
                masked,
                sc.rough_apex if rough else sc.apex,
                sc.rough_lift_delay if rough else 0.0,
                sc.rough_up if rough else 0.5,
            ),
            self._leg_params,
            cmd.data,
        )
        if limb is not None and not limb.in_stance:  # the free leg: joint PD on its path (eq. 8)
            i = limb.leg
            cmd.data[:, i, :] = 0.0
            cmd.q_des[i] = limb.q_des
            cmd.qd_des[i] = limb.qd_des
            cmd.kp_joint[i] = limb.motion.kp_joint
            cmd.kd_joint[i] = limb.motion.kd_joint
        self._last_stance = stance
        self.tick += 1
        return cmd

    # ------------------------------------------------------------------------------------
    def _checked_reading(self, reading: SensorReading) -> SensorReading:
        """The reading as the compiled tick takes it, converted or refused at the boundary:
        its arrays C-contiguous float64 of shapes (3,), (3,), (12,), (12,), (12,) (the
        same reading when they are; lists and other dtypes converted; anything else
        refused). Non-finite values are refused by the tick's first stage (the
        estimator's error, before any state changes)."""
        g, a, q, qd, tau = reading.gyro, reading.accel, reading.q, reading.qd, reading.tau
        ok = self._ok_arrays  # the arrays last found good (a simulator reuses its reading's)
        if g is ok[0] and a is ok[1] and q is ok[2] and qd is ok[3] and tau is ok[4] and g.dtype is ok[5]:
            return reading  # dtype objects are interned: is float64 still
        if not isinstance(reading, SensorReading):
            raise ValueError(f"reading = {reading!r}: expected a SensorReading")
        arrays = []
        for name, value, n, what in (
            ("gyro", g, 3, "body angular velocities, rad/s"),
            ("accel", a, 3, "body specific forces, m/s²"),
            ("q", q, 12, "joint values (legs FR, FL, HR, HL)"),
            ("qd", qd, 12, "joint values (legs FR, FL, HR, HL)"),
            ("tau", tau, 12, "joint torques, N·m (legs FR, FL, HR, HL)"),
        ):
            if not (type(value) is np.ndarray and value.dtype == np.float64 and value.flags.c_contiguous):
                try:
                    value = np.ascontiguousarray(value, dtype=np.float64)
                except (TypeError, ValueError):
                    value = None
            if value is None or value.shape != (n,):
                raise ValueError(f"reading.{name} = {getattr(reading, name)!r}: expected {n} {what}")
            arrays.append(value)
        if all(
            v is getattr(reading, f) for v, f in zip(arrays, ("gyro", "accel", "q", "qd", "tau"), strict=True)
        ):
            self._ok_arrays = (g, a, q, qd, tau, g.dtype)
            return reading
        return SensorReading(reading.time, *arrays)

    def _load_truth(self) -> None:
        """The ground-truth estimator's state for this tick (``step(..., truth=...)``)."""
        t = self._truth
        if t is None:
            raise RuntimeError("estimator='ground-truth' needs step(..., truth=...) every tick")
        self.estimator.set_truth(
            t.position, t.velocity_world, t.quaternion, t.omega_body, foot_positions=t.foot_positions_world
        )

    def _sense(self, reading: SensorReading):
        """Stages 2-4 (kinematics, state estimation eq. 19-23, foot forces, contact fusion,
        gait scheduler, contact events) in two compiled calls, for either estimator (the
        ground-truth one is read between them). ``tests/controllers/reference_sense.py``
        is the same stages called one by one, and gives the same numbers to the bit."""
        g = self.gait
        est_obj = self.estimator
        if not self._kalman:
            self._load_truth()
        rpy = np.empty(3)
        omega_world = np.empty(3)
        prev = self.estimate
        gyro, accel = reading.gyro, reading.accel
        bad, stage, code, rows, kappa = _sense_kernel(
            reading.q,
            reading.qd,
            gyro,
            accel,
            self._kin_raw,
            self._gait_raw,
            g.control_contact if self.limb is None else g.control_contact & self._limb_control,
            self._inputs,
            self._R_prev,
            self._zero3 if prev is None else prev.velocity,
            self.plane,
            est_obj.kernel_state,
            self._tick_params,
            (prev is not None, self._rough(), g.gait.is_standing, est_obj.fused_ready),
            rpy,
            omega_world,
        )
        if bad:  # a non-finite reading: the checked estimator gives the error
            est_obj.update(
                gyro, accel, self._p_contact, self._v_contact, self._trust, self._h_buf, self._ht_buf
            )
        est = est_obj.finish_fused(
            stage,
            code,
            rows,
            kappa,
            gyro,
            accel,
            self._p_contact,
            self._v_contact,
            self._trust,
            self._h_buf,
            self._ht_buf,
            rpy,
            omega_world,
        )
        det = self.contact
        bad, n_early, n_late, step, any_planted = _contact_kernel(
            est.position,
            est.rotation,
            self._p_rel,
            self._jac,
            reading.tau,
            self.plane,
            self._buffers,
            self._detector_raw,
            det.params,
            self._gait_raw,
            g.params,
            self._use_events(),
            self._tick_params,
        )
        if bad == 1:  # non-finite torques: the checked function gives the error
            estimate_foot_forces(self._jac, reading.tau, est.rotation)
        if bad == 2:  # non-finite heights or forces: the checked fusion gives the error
            det.update_from_scheduler(g, self._heights, self._grf[:, 2])
        return est, det.estimate(), n_early, n_late, step, any_planted

    def _mpc_forces(self, est, ref, foot_world, stance, roll_d, pitch_d, z_des):
        """(forces, masked): the plan's row for now, to be multiplied by the stance flags in
        the compiled leg stage (``masked``), or the fallback QP's forces (not masked)."""
        cfg = self.config
        mcfg = cfg.mpc
        replan = (
            self._plan is None
            or self.tick % cfg.mpc_interval == 0
            or (cfg.replan_on_contact_change and stance.tobytes() != self._last_stance.tobytes())
        )
        r_feet = None
        if replan:
            r_feet = foot_world - est.position
            x0 = np.concatenate([est.rpy, est.position, est.omega_world, est.velocity, [GRAVITY]])
            x_ref = self.command_filter.trajectory(mcfg.horizon, mcfg.dt, z_des, roll_d, pitch_d)
            table = self.gait.contact_table(mcfg.horizon, mcfg.dt).astype(float)
            table[0] = stance
            # Lever arms per horizon step: stance feet where they stand, swing feet at their
            # planned footholds, both relative to the CoM predicted from where it is now
            # moving at the reference velocity (not to the reference position itself).
            steps = (np.arange(mcfg.horizon) * mcfg.dt)[:, None]
            com_pred = est.position[None, :] + steps * ref.velocity_world[None, :]
            feet = np.where(stance[:, None], est.position + r_feet, self.footholds)
            r_h = feet[None, :, :] - com_pred[:, None, :]
            sol = self.mpc.solve(x0, x_ref, r_h, table)
            d = self.diagnostics
            d.mpc_solves += 1
            d.mpc_solve_times_s.append(sol.solve_time_s)
            d.mpc_status = sol.status
            if sol.success and np.isfinite(sol.forces).all():
                self._plan = sol.force_plan.copy()
                self._plan_start = self.tick
            else:
                d.mpc_failures += 1
        if self._plan is None or self.tick - self._plan_start > cfg.max_plan_age:
            if r_feet is None:
                r_feet = foot_world - est.position
            return self._fallback_qp(est, ref, r_feet, stance, roll_d, pitch_d, z_des), False
        age = self.tick - self._plan_start
        if age >= cfg.mpc_interval:
            self.diagnostics.plan_reuses += 1
            self.diagnostics.force_source = "mpc_reused"
        else:
            self.diagnostics.force_source = "mpc"
        k = min(int(age * self.dt / mcfg.dt), mcfg.horizon - 1)
        return self._plan[k], True

    def _fallback_qp(self, est, ref, r_feet, stance, roll_d, pitch_d, z_des):
        self.diagnostics.qp_fallbacks += 1
        forces = self._qp_forces(est, ref, r_feet, stance, roll_d, pitch_d, z_des, est.position + r_feet)
        self.diagnostics.force_source = "qp_fallback"
        return forces

    def _qp_forces(self, est, ref, r_feet, stance, roll_d, pitch_d, z_des, foot_world):
        gait = self.gait
        limb = self.limb
        if limb is None:
            com_xy = self._polygon.update(foot_world, gait.phase, gait.scheduled_contact)  # eq. (10)-(15)
        else:  # the free leg as the polygon sees it (controllers.limb)
            com_xy = self._polygon.update(foot_world, limb.poly_phase, limb.poly_scheduled)
        # The support polygon sets the CoM target in the direction of travel only when the
        # robot is not commanded to move; with a velocity command, the reference position
        # leads and the polygon biases it (paper Sec. III-F).
        p_des = np.array([ref.position_xy[0], ref.position_xy[1], z_des])
        moving = math.hypot(ref.velocity_world[0], ref.velocity_world[1]) > 1e-3
        p_des[:2] = 0.5 * (p_des[:2] + com_xy) if moving else com_xy
        R_des = rotation_from_rpy(roll_d, pitch_d, ref.yaw)
        omega_des = np.array([0.0, 0.0, ref.yaw_rate])
        sol = self.balance.compute_trusted(
            est.position,
            est.velocity,
            est.rotation,
            est.omega_world,
            p_des,
            ref.velocity_world,
            R_des,
            omega_des,
            r_feet,
            stance,
        )
        d = self.diagnostics
        d.qp_solves += 1
        d.qp_solve_times_s.append(sol.solve_time_s)
        d.qp_status = sol.status
        d.force_source = "qp"
        if not sol.success:
            d.qp_failures += 1
            if not np.isfinite(sol.forces).all():
                return None
        return sol.forces

    def _safe_stand(self, reading: SensorReading) -> LegCommand:
        self.diagnostics.stand_fallbacks += 1
        self.diagnostics.force_source = "stand"
        cmd = self.command
        cmd.clear()
        cmd.q_des[:] = self.stand_angles.reshape(4, 3)
        cmd.kp_joint[:] = self.config.stand_kp
        cmd.kd_joint[:] = self.config.stand_kd
        self.tick += 1
        return cmd


class EstimatorInputs(NamedTuple):
    """The tick's own arrays of stage 2 (preallocated), written by :func:`_sense_kernel`."""

    p_rel: np.ndarray
    """(4, 3) foot centres relative to the body, body frame, m (leg kinematics)."""
    jac: np.ndarray
    """(4, 3, 3) foot Jacobians, body frame."""
    trust: np.ndarray
    """(4,) the KF's trust per foot."""
    p_contact: np.ndarray
    """(4, 3) contact points relative to the body, body frame, m."""
    v_rel: np.ndarray
    """(4, 3) foot-centre velocities relative to the body (J q̇), body frame, m/s."""
    v_contact: np.ndarray
    """(4, 3) contact-point velocities relative to the body, body frame, m/s."""
    height: np.ndarray
    """(4,) assumed contact heights h_i of eq. (23), m."""
    height_trust: np.ndarray
    """(4,) weight of each contact-height residual."""
    touchdown: np.ndarray
    """(4, 3) the latest footholds, world frame (``SenseBuffers.touchdown``)."""


@njit(cache=True)
def _sense_kernel(
    q,
    qd,
    gyro,
    accel,
    kin,
    gait,
    control,
    inputs,
    R_prev,
    v_prev,
    plane,
    estimator,
    prm,
    flags,
    rpy,
    omega_world,
):
    """Stage 2 of the tick: leg kinematics, the KF's foot trust, contact-point
    measurements (with the previous tick's orientation), the slip guard, the contact
    heights (flat ground, or the plane through the footholds in careful stair mode, weakly
    trusted), then both estimator stages (eq. 19-23, :func:`~controllers.estimation.
    estimator_step`). ``kin``: the legs' (hips, sides, d, l1, l2); ``gait``, ``inputs``:
    the plain tuples of a ``GaitClockState`` and an :class:`EstimatorInputs`;
    ``estimator``: the estimator's ``kernel_state``; ``prm``: a (1,) :data:`TICK_PARAMS`
    record; ``flags``: (a previous estimate exists, careful stair mode, a standing gait,
    the estimator steps here: its ``fused_ready``). Returns (bad, stage, code, rows, κ):
    ``bad`` the first non-finite input's code (nothing estimated then); stage −1: the
    estimator did not step (its ``finish_fused`` does)."""
    hips, sides, d, l1, l2 = kin
    b = EstimatorInputs(*inputs)
    gs = GaitClockState(*gait)
    p = prm[0]
    has_estimate, rough, standing, run_estimator = flags
    trust, p_contact, v_contact, height, height_trust = (
        b.trust,
        b.p_contact,
        b.v_contact,
        b.height,
        b.height_trust,
    )
    scheduled, phase, _, _ = detector_inputs(gs)
    all_legs_fk_jacobian(q, hips, sides, d, l1, l2, b.p_rel, b.jac)
    _foot_trust_kernel(standing, scheduled, control, phase, trust)
    contact_point_measurements(q, qd, b.p_rel, b.jac, R_prev[2], p.foot_radius, p_contact, b.v_rel, v_contact)
    if has_estimate:
        _slip_guard(v_prev, gyro, p_contact, v_contact, R_prev, p.slip_speed, trust)
    a0, a1, a2 = plane[0], plane[1], plane[2]
    touchdown = b.touchdown
    for i in range(4):
        if rough:
            height[i] = a0 + a1 * touchdown[i, 0] + a2 * touchdown[i, 1]
            height_trust[i] = trust[i] * p.rough_height_trust
        else:
            height[i] = 0.0
            height_trust[i] = trust[i]
    bad = _first_bad(gyro, accel, p_contact, v_contact, trust, height, height_trust)
    if bad:
        return bad, 0, 0, 0, 0.0
    if not run_estimator:
        return 0, -1, 0, 0, 0.0
    o_raw, kf_raw, est_params = estimator
    stage, code, rows, kappa = estimator_step(
        OrientationState(*o_raw),
        KalmanState(*kf_raw),
        est_params,
        gyro,
        accel,
        p_contact,
        v_contact,
        trust,
        height_trust,
        height,
        rpy,
        omega_world,
    )
    return 0, stage, code, rows, kappa


class SenseBuffers(NamedTuple):
    """The tick's own arrays of stages 3-4 (preallocated at reset), updated in place."""

    foot_world: np.ndarray
    """(4, 3) foot centres, world frame, m."""
    heights: np.ndarray
    """(4,) contact-point heights above the ground plane, m."""
    grf: np.ndarray
    """(4, 3) ground reaction forces from the joint torques, world frame, N."""
    early_prev: np.ndarray
    """(4,) bool: early touchdown at the last tick (events count rising edges)."""
    late_prev: np.ndarray
    """(4,) bool: late touchdown at the last tick."""
    planted_prev: np.ndarray
    """(4,) bool: in control stance and detected in contact at the last tick."""
    prev_swing: np.ndarray
    """(4,) bool: in swing at the last tick's leg commands."""
    touchdown: np.ndarray
    """(4, 3) the latest footholds (contact points), world frame: the posture plane's."""
    liftoff: np.ndarray
    """(4,) bool: lift-off this tick (swing now, not at the last tick)."""


TICK_PARAMS = np.dtype(
    [
        ("foot_radius", np.float64),
        ("step_detect_height", np.float64),
        ("gait_dt", np.float64),
        ("slip_speed", np.float64),
        ("rough_height_trust", np.float64),
    ],
    align=True,
)
"""The tick's constants of stages 3-4 (a record with named fields, built once per
controller): the foot radius (m), ``LocomotionConfig.step_detect_height`` (m) and the
gait scheduler's step (s)."""


@njit(cache=True)
def _contact_kernel(
    position,
    R,
    p_rel,
    jac,
    tau,
    plane,
    buffers,
    detector,
    detector_params,
    gait,
    gait_params,
    use_detection,
    prm,
):
    """Stages 3-4 of the tick: feet in the world and their heights, foot forces
    (−J⁻ᵀ τ), the contact detector's step (ref. [11], :func:`~controllers.contact.
    contact_step`), the gait scheduler's step with the detected contacts or none (the
    ablation; :func:`~controllers.gait.gait_step`), and the contact events. ``buffers``,
    ``detector`` and ``gait`` are the plain tuples of a :class:`SenseBuffers`, a
    ``ContactDetectorState`` and a ``GaitClockState`` (numba unboxes a plain tuple of
    arrays faster than a NamedTuple of them; the names are restored here); ``prm`` a
    (1,) :data:`TICK_PARAMS` record. Returns (bad, new early touchdowns, new late
    touchdowns, step detected, any foot planted); ``bad`` 1: torques not finite, 2:
    fusion inputs not finite (nothing after it done)."""
    b = SenseBuffers(*buffers)
    det = ContactDetectorState(*detector)
    gs = GaitClockState(*gait)
    p = prm[0]
    _feet_in_world(position, R, p_rel, plane, p.foot_radius, b.foot_world, b.heights)
    if foot_forces_kernel(jac, tau, R, _FORCE_DAMPING2, b.grf) != 0:
        return 1, 0, 0, False, False
    scheduled, phase, stance_T, swing_T = detector_inputs(gs)
    if contact_step(det, detector_params, scheduled, phase, stance_T, swing_T, b.heights, b.grf[:, 2]):
        return 2, 0, 0, False, False
    contact, early, late = detected_contact(det)
    if use_detection:
        for i in range(4):
            gs.estimate[i] = contact[i]
    gait_step(gs, gait_params, p.gait_dt, use_detection)
    n_early, n_late, step, any_planted = _contact_events(
        gs.control,
        contact,
        early,
        late,
        b.early_prev,
        b.late_prev,
        b.planted_prev,
        b.prev_swing,
        b.foot_world,
        plane,
        p.foot_radius,
        p.step_detect_height,
        b.touchdown,
        b.liftoff,
    )
    return 0, n_early, n_late, step, any_planted


@njit(cache=True)
def _feet_in_world(position, R, p_rel, plane, foot_radius, foot_world, heights):
    """Foot centres in the world frame (p + R p_rel) and their heights above the ground
    plane z = a0 + a1 x + a2 y (contact points: less the foot radius)."""
    for i in range(4):
        for a in range(3):
            foot_world[i, a] = position[a] + (
                R[a, 0] * p_rel[i, 0] + R[a, 1] * p_rel[i, 1] + R[a, 2] * p_rel[i, 2]
            )
        ground = plane[0] + plane[1] * foot_world[i, 0] + plane[2] * foot_world[i, 1] + foot_radius
        heights[i] = foot_world[i, 2] - ground


@njit(cache=True)
def _slip_guard(v_body_world, w_body, p_c, v_c, R, slip_speed, trust):
    """Zero the trust of feet whose contact point moves: v_b + R (ω × p_c + ṗ_c)."""
    for i in range(4):
        rx = w_body[1] * p_c[i, 2] - w_body[2] * p_c[i, 1] + v_c[i, 0]
        ry = w_body[2] * p_c[i, 0] - w_body[0] * p_c[i, 2] + v_c[i, 1]
        rz = w_body[0] * p_c[i, 1] - w_body[1] * p_c[i, 0] + v_c[i, 2]
        s = 0.0
        for a in range(3):
            v = v_body_world[a] + R[a, 0] * rx + R[a, 1] * ry + R[a, 2] * rz
            s += v * v
        if s > slip_speed * slip_speed:
            trust[i] = 0.0


_FORCE_DAMPING2 = 0.01**2
"""λ² of ``estimate_foot_forces``'s damped inverse at its default λ = 0.01 m."""


@njit(cache=True)
def _contact_events(
    stance,
    contact,
    early,
    late,
    early_prev,
    late_prev,
    planted_prev,
    prev_swing,
    foot_world,
    plane,
    foot_radius,
    step_height,
    touchdown,
    liftoff,
):
    """One tick's contact events. Returns (new early touchdowns, new late touchdowns,
    a step detected, any foot planted); updates the previous-tick flags, writes the
    planted feet's contact points into ``touchdown`` and lift-offs (swing now, not the
    tick before) into ``liftoff``."""
    n_early = 0
    n_late = 0
    step = False
    any_planted = False
    a0, a1, a2 = plane[0], plane[1], plane[2]
    for i in range(4):
        if early[i] and not early_prev[i]:
            n_early += 1
        if late[i] and not late_prev[i]:
            n_late += 1
        early_prev[i] = early[i]
        late_prev[i] = late[i]
        planted = stance[i] and contact[i]
        if planted and not planted_prev[i]:
            off = foot_world[i, 2] - foot_radius - (a0 + a1 * foot_world[i, 0] + a2 * foot_world[i, 1])
            if abs(off) > step_height or early[i]:
                step = True
        planted_prev[i] = planted
        if planted:
            any_planted = True
            touchdown[i, 0] = foot_world[i, 0]
            touchdown[i, 1] = foot_world[i, 1]
            touchdown[i, 2] = foot_world[i, 2] - foot_radius
        liftoff[i] = (not stance[i]) and not prev_swing[i]
    return n_early, n_late, step, any_planted


@njit(cache=True)
def _foot_trust_kernel(standing, scheduled, control, phase, out):
    for i in range(4):
        if not control[i]:
            out[i] = 0.0
        elif standing:
            out[i] = 1.0
        elif not scheduled[i]:
            out[i] = 0.0  # early (unexpected) contact: an obstacle, not a foothold yet
        else:
            ph = phase[i]
            out[i] = min(1.0, max(0.0, min(ph, 1.0 - ph) / 0.2))


def _replace(cfg, **changes):
    from dataclasses import replace

    return replace(cfg, **changes)
