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
(12,) N·m added at the leg level, phase offsets and swing scales (4,) each moving the gait
schedule (``GaitScheduler.set_timing``, taken up when a new residual arrives and clamped to
the scheduler's rules; the clamps are counted in ``Diagnostics.gait_timing_clamps``). A
zero residual leaves every command bit for bit as without one.
"""

from __future__ import annotations

import math

import numpy as np

from cheetah3_gym.controllers.balance_qp import BalanceController
from cheetah3_gym.controllers.choices import CONTROLLERS, ESTIMATORS, KNEES
from cheetah3_gym.controllers.command import CommandFilter
from cheetah3_gym.controllers.contact import (
    ContactDetector,
    estimate_foot_forces,
)
from cheetah3_gym.controllers.convex_mpc import ConvexMPC
from cheetah3_gym.controllers.estimation import (
    GroundTruthEstimator,
    StateEstimate,
    StateEstimator,
    quaternion_from_rotation,
)
from cheetah3_gym.controllers.estimation.fused import ESTIMATE_RECORD_SIZE, OMEGA_WORLD_SLICE, RPY_SLICE
from cheetah3_gym.controllers.gait import GAITS, GaitScheduler
from cheetah3_gym.controllers.ground_forces import GroundForces
from cheetah3_gym.controllers.interface import ZERO_RESIDUAL, Diagnostics, Residual, StackCommand, StackOutput
from cheetah3_gym.controllers.limb import BodyPose, LimbMotionRun
from cheetah3_gym.controllers.locomotion_config import LocomotionConfig
from cheetah3_gym.controllers.locomotion_kernels import (
    MPC_TICK_PARAMS,
    TICK_PARAMS,
    _contact_kernel,
    _mpc_tick_kernel,
    _mpc_walk_kernel,
    _sense_contact_kernel,
    sense_buffers,
    sense_views,
    walk_table,
)
from cheetah3_gym.controllers.manoeuvres import StandingManoeuvres
from cheetah3_gym.controllers.posture import fit_ground_plane_trusted, plane_posture_trusted
from cheetah3_gym.controllers.push_recovery import PushRecovery
from cheetah3_gym.controllers.stair_mode import StairMode
from cheetah3_gym.controllers.support_polygon import SupportPolygon
from cheetah3_gym.controllers.swing import (
    LegDynamics,
    leg_command_params,
    swing_state,
    tick_commands_kernel,
)
from cheetah3_gym.plant.kinematics import LegKinematics
from cheetah3_gym.plant.params import GRAVITY, SIDE_SIGN, Cheetah3Params, nominal_joint_angles
from cheetah3_gym.plant.records import GroundTruth, LegCommand, SensorReading
from cheetah3_gym.plant.rotations import rotation_from_up

__all__ = ["CONTROLLERS", "ESTIMATORS", "KNEES", "LocomotionConfig", "LocomotionController"]

_NO_COMMAND = StackCommand()
_ZERO_OFFSETS, _ZERO_SCALES = ZERO_RESIDUAL.phase_offsets, ZERO_RESIDUAL.swing_scale


class LocomotionController(PushRecovery, StandingManoeuvres, StairMode, GroundForces):
    """The blind Cheetah 3 control stack: ``step(reading, command, residual) -> StackOutput``.

    The tick's orchestration lives here; the parts of it that are one concern each are
    in their own modules, as bases of this class over its state: push recovery
    (``controllers.push_recovery``), the standing manoeuvres of Fig. 6b-c
    (``controllers.manoeuvres``), the careful stair mode (``controllers.stair_mode``) and
    the ground-force control with its fallbacks (``controllers.ground_forces``)."""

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
        self._estimator_state = self.estimator.kernel_state  # built once by the estimator
        self.contact = ContactDetector(
            cfg.contact if cfg.contact_detection else _replace(cfg.contact, enabled=False)
        )
        self.gait = GaitScheduler(cfg.gait, dt=self.dt)
        self.command_filter = CommandFilter(cfg.command)
        self._mpcs: dict[tuple, ConvexMPC] = {}
        self.mpc = self._mpc_for(cfg.gait)
        self.balance = BalanceController(cfg.balance, p)
        self._polygon = SupportPolygon(cfg.support_polygon)
        self._R_prev = np.eye(3)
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
        self._kin_raw = (self.kin.hips, self.kin.sides, self.kin.d, self.kin.l1, self.kin.l2)
        self._gait_raw = self.gait.kernel_state
        self._gait_pair = (self._gait_raw, self.gait.params)
        self._detector_pair = (self.contact.kernel_state, self.contact.params)
        self._tick_params = np.zeros(1, dtype=TICK_PARAMS)
        self._tick_params[0]["foot_radius"] = p.foot_radius
        self._tick_params[0]["step_detect_height"] = cfg.step_detect_height
        self._tick_params[0]["gait_dt"] = self.gait.dt
        self._tick_params[0]["slip_speed"] = cfg.slip_speed
        self._tick_params[0]["rough_height_trust"] = cfg.rough_height_trust
        self._mpc_tick_params = mtp = np.zeros(1, dtype=MPC_TICK_PARAMS)
        for name, value in (
            ("tick_dt", self.dt),
            ("mpc_dt", cfg.mpc.dt),
            ("horizon", cfg.mpc.horizon),
            ("mpc_interval", cfg.mpc_interval),
            ("max_plan_age", cfg.max_plan_age),
            ("replan_on_contact_change", cfg.replan_on_contact_change),
            ("apex", cfg.swing.apex),
            ("rough_apex", cfg.swing.rough_apex),
            ("rough_lift_delay", cfg.swing.rough_lift_delay),
            ("rough_up", cfg.swing.rough_up),
            ("plane_interval", cfg.plane_interval),
            ("rough_hold_ticks", int(cfg.rough_hold / self.dt)),
            ("rough_speed_gate", cfg.rough_speed_gate),
            ("rough_speed_slope", cfg.rough_speed_slope),
            ("rough_speed_max", cfg.rough_speed_max),
        ):
            mtp[0][name] = value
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
        self._zero3 = np.zeros(3)
        self._ok_arrays = (None,) * 6
        # The swing state and the sensing buffers: fresh zero arrays every episode, a few
        # flat ones that cross into the compiled tick (SWING_LAYOUT, SENSE_LAYOUT) with
        # their fields as views.
        swing, self._swing_raw = swing_state(self.nominal_feet)
        self._g_body, self._late, self._late_time, self._apex = swing[:4]
        self._prev_swing, self.swing_start, self.footholds = swing[4:7]
        self._buffers = sense_buffers(self._prev_swing)
        inputs, sense = sense_views(self._buffers)
        self._p_rel, self._jac, self._trust, self._p_contact, self._v_rel, self._v_contact = inputs[:6]
        self._h_buf, self._ht_buf, self.touchdown_positions = inputs[6:]
        self._foot_world, self._heights, self._grf = sense[:3]
        self._early_prev, self._late_prev, self._planted_prev, _, _, self._liftoff = sense[3:]
        self.plane = np.zeros(3)
        self._plane_coeffs = (0.0, 0.0, 0.0)  # the plane's (a0, a1, a2) as floats
        self.user_command = (0.0, 0.0, 0.0)
        self.requested_gait = cfg.gait
        self._mpc_walking = self._mpc_walks()
        self.limb: LimbMotionRun | None = None
        self.contact.set_enabled(self._use_events())
        self._posture_key = None
        self._posture_plane = None  # the plane coefficients and yaw interval of the key
        self._yaw_lo = self._yaw_hi = math.nan
        self._rough_until = 0
        self.recovering = False
        self._tracking_push = False
        self._slow_ticks = 0
        self._residual = ZERO_RESIDUAL
        self._timing_from = ZERO_RESIDUAL  # the residual whose gait timing is held
        self._timing_zero = True  # the scheduler holds ZERO_RESIDUAL's timing (none)
        self._residual_raw = _residual_raw(ZERO_RESIDUAL)
        self._command_gait = None
        self._last_command = None  # the StackCommand last checked
        self._R_prev[:] = np.eye(3)
        self.posture_des = (0.0, 0.0)
        self._posture_eff = (0.0, 0.0)  # posture_des plus the body pose: what is tracked
        self.body_pose = BodyPose()
        self._pose = np.zeros(3)  # current roll, pitch, height offsets of the body pose
        self._pose_active = False
        self._limb_control = np.ones(4, dtype=bool)
        self._limb_foothold = np.zeros(3)
        self._plan_start = 0
        self._reference_ready = False  # the command filter holds this episode's reference
        self._contact_ready = False
        self.command.clear()
        self._est_ready = False
        self._truth = truth
        self.estimate: StateEstimate | None = None
        self._tick_states = (self._gait_raw, self._swing_raw, self.dyn.kernel_state)
        """The components' states as ``tick_commands_kernel`` takes them."""
        self._walk_sense = (
            self._kin_raw,
            self._gait_pair,
            self._buffers,
            self._estimator_state,
            self._detector_pair,
            self._tick_params,
        )
        self._walk_legs = (self._swing_raw, self.dyn.kernel_state, self._leg_params)
        """What ``_mpc_walk_tuples`` takes of the components' states (built once per episode)."""
        self._walk_table = None
        """``walk_table``'s (table, leg lengths, arrays) of this episode's arrays and the reading's
        (built at the first walking tick, again when the reading's arrays change)."""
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
        self._mpc_walking = self._mpc_walks()
        self.contact.set_enabled(self._use_events())
        self.recovering = False
        self.gait.set_gait(name, transition_time=self.gait.safe_transition_time(name))
        self.mpc = self._mpc_for(name)
        self._plan = None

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

    def _mpc_walks(self) -> bool:
        """The MPC sets the forces of the requested gait, a walking one (push recovery is
        the walking kind then: it re-anchors the reference after the forces, never changes
        the gait): the ticks between solves may run as one compiled call
        (``_mpc_tick_kernel``)."""
        return self.config.controller == "mpc" and not GAITS[self.requested_gait].is_standing

    def _use_events(self) -> bool:
        """The gait scheduler reacts to detected contacts this tick (``contact_detection``
        on, the requested gait not in ``schedule_only_gaits``, and no limb motion running)."""
        return (
            self.config.contact_detection
            and self.requested_gait not in self.config.schedule_only_gaits
            and self.limb is None
        )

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
        if command is not self._last_command:  # a StackCommand is immutable: checked once
            if not isinstance(command, StackCommand):
                raise ValueError(f"command = {command!r}: expected a StackCommand or None")
            command.check()
            if command.gait != self._command_gait:
                if command.gait is not None:
                    if command.gait not in GAITS:
                        raise ValueError(f"gait = {command.gait!r}: expected one of {sorted(GAITS)}")
                    self._set_gait(command.gait)
                self._command_gait = command.gait
            self.user_command = (float(command.vx), float(command.vy), float(command.yaw_rate))
            self._last_command = command
        if residual is None:
            residual = ZERO_RESIDUAL
        elif not isinstance(residual, Residual):
            raise ValueError(f"residual = {residual!r}: expected a controllers.interface.Residual or None")
        self._residual = residual
        if residual is not self._timing_from:  # a new residual: its gait timing, checked
            self._timing_from = residual
            self._residual_raw = _residual_raw(residual)
            d, k = residual.phase_offsets, residual.swing_scale
            # ZERO_RESIDUAL's arrays (the other modes' residuals share them) once held
            # hold again without a call: the schedule is untouched then.
            zero = d is _ZERO_OFFSETS and k is _ZERO_SCALES
            if not (zero and self._timing_zero):
                self.gait.set_timing(d, k)
            self._timing_zero = zero
        self.diagnostics.gait_timing_clamps = self.gait.timing_clamps
        if truth is not None:
            self._truth = truth
        cmd = self._tick(self._checked_reading(reading))
        out = self.output  # its gait views and footholds are the episode's arrays (reset)
        out.command = cmd
        out.estimate = self.estimate
        out.contact_probability = self.contact.probability()
        out.planned_forces = self.forces
        out.ticks = self.tick
        return out

    def _tick(self, reading: SensorReading) -> LegCommand:
        d = self.diagnostics
        d.mpc_status = d.qp_status = d.force_source = ""
        if not self._est_ready:
            self._initialise(reading)
        cfg = self.config
        gait = self.gait
        walking = (
            self._mpc_walking
            and self._plan is not None
            and self.limb is None
            and not self._pose_active
            and self._kalman
        )
        planned = np.empty((4, 3)) if walking else None
        est, record, n_early, n_late, step, any_planted, walk = self._sense(reading, walking, planned)
        R = est.rotation
        self._R_prev = R
        self.diagnostics.estimator_resets = self.estimator.numerical_resets
        self.estimate = est
        self._contact_ready = True
        if n_early or n_late:
            self.diagnostics.early_touchdowns += n_early
            self.diagnostics.late_touchdowns += n_late
        if step:
            if self.tick >= self._rough_until:
                self.diagnostics.steps_detected += 1
            self._rough_until = self.tick + int(cfg.rough_hold / self.dt)
        if self.limb is not None:  # before the plane refit: a free foot is no foothold
            self._limb_tick(reading.q)
        a0, a1, a2 = self._plane_coeffs  # z_ground below uses the plane before this tick's refit
        cf = self.command_filter
        self._reference_ready = True
        if walk is not None:  # the compiled walking tick went past stages 2-4
            stage, refit, rough, age, dv, plane_next = walk
            if refit:
                self.plane = plane_next
                self._plane_coeffs = tuple(plane_next.tolist())
        else:
            if any_planted and self.tick % cfg.plane_interval == 0:
                self.plane = fit_ground_plane_trusted(self.touchdown_positions)
                self._plane_coeffs = tuple(self.plane.tolist())
            # --- 5. command and reference ------------------------------------------------
            rough = self._rough()  # careful stair mode, fixed for the rest of the tick
            vx, vy, wz = self._stair_command(rough)
            stage = 0
            if walking and record is not None:
                # 5, 7-9 between MPC solves in one compiled call (stages 2-4 took the
                # Python steps): it tells a tick that re-plans or falls back, whose steps
                # follow in Python with the filter updated.
                used, age, dv = _mpc_tick_kernel(
                    (*cf.kernel_state, vx, vy, wz),
                    record,
                    (self._plan, self._plan_start, self.tick, rough),
                    (gait.control_contact, self._last_stance, self._liftoff, self._p_rel, self._foot_world),
                    self._joints_raw,
                    self.plane,
                    self._residual_raw,
                    self._tick_states,
                    self._mpc_tick_params,
                    self._leg_params,
                    (planned, self.command.data),
                )
                stage = 2 if used else 1
        if stage:
            if stage == 2:
                self.forces = planned
                if age >= cfg.mpc_interval:
                    d.plan_reuses += 1
                    d.force_source = "mpc_reused"
                else:
                    d.force_source = "mpc"
                self._update_posture(cf.yaw)  # ψ_d of this tick's update
                self._posture_eff = self.posture_des
                if cfg.walking_push_speed > 0.0:
                    self._walking_push(dv, est)
                self.tick += 1
                return self.command
            ref = cf.reference_views()
            px, py, _ = est.position.tolist()
        else:  # 5: the command filter in Python
            px, py, _ = est.position.tolist()
            ref = cf.update_tick(vx, vy, wz, self.dt, float(est.rpy[2]), px, py)
        p_rel, foot_world, liftoff, yaw = self._p_rel, self._foot_world, self._liftoff, est.rpy[2]
        self._update_posture(ref.yaw)
        roll_d, pitch_d = self.posture_des
        z_ground = a0 + a1 * px + a2 * py
        z_des = z_ground + (cfg.rough_height if rough else cfg.height)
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
            forces, masked = (
                self._qp_forces(est, ref, (foot_world, foot_world), stance, roll_d, pitch_d, z_des),
                False,
            )
        if forces is None:
            return self._safe_stand(reading)
        planned = np.empty((4, 3))
        self.forces = planned

        # --- 8. swing legs and 9. leg commands: one compiled call (residual forces on
        # stance feet, the leg dynamics of eq. 7, swing trajectories and eq. 6-9) ----------
        cmd = self.command
        sc = cfg.swing
        tick_commands_kernel(
            (forces, planned),
            self._joints_raw,
            (stance, liftoff, p_rel, foot_world),
            self.plane,
            (R, est.position, est.velocity, est.omega_body, float(yaw)),
            (ref.velocity_world, float(ref.yaw_rate)),
            self._residual_raw,
            self._tick_states,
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

    def _update_posture(self, yaw_d: float) -> None:
        """``posture_des``: the posture of eq. (16)–(18) for the ground plane and this tick's
        ψ_d ``yaw_d``, clamped and scaled by ``posture_gain``, kept while the key (plane
        slopes, ψ_d to 1 mrad) holds (the posture of the key's first tick)."""
        cfg = self.config
        coeffs = self._plane_coeffs
        if coeffs is not self._posture_plane or not self._yaw_lo <= yaw_d <= self._yaw_hi:
            # The key (plane slopes, ψ_d to 1 mrad) may have changed: inside the interval
            # of yaws that round alike, on the same plane, it has not. The interval is
            # found when the key holds (while ψ_d turns through the steps it is not used).
            key = (*coeffs[1:], round(yaw_d, 3))
            self._posture_plane = coeffs
            if key == self._posture_key:
                self._yaw_lo, self._yaw_hi = _round3_interval(key[2], yaw_d)
            else:  # eq. (16)–(18) posture, recomputed when it changes
                self._yaw_lo = self._yaw_hi = math.nan
                self._posture_key = key
                roll_p, pitch_p = plane_posture_trusted(coeffs[1], coeffs[2], yaw_d)
                lim, rlim = cfg.posture_max, cfg.posture_roll_max
                self.posture_des = (
                    min(max(cfg.posture_gain * roll_p, -rlim), rlim),
                    min(max(cfg.posture_gain * pitch_p, -lim), lim),
                )

    @property
    def reference(self):
        """The last tick's command-filter ``Reference`` (fresh arrays, the caller's to
        keep), or None before the first tick."""
        if not self._reference_ready:
            return None
        r = self.command_filter.reference_views()
        return r._replace(
            velocity_body=r.velocity_body.copy(),
            velocity_world=r.velocity_world.copy(),
            position_xy=r.position_xy.copy(),
            command=r.command.copy(),
        )

    @property
    def contact_estimate(self):
        """The last tick's ``ContactEstimate`` (fresh arrays), or None before the first
        tick."""
        return self.contact.estimate() if self._contact_ready else None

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
        g, a, q, qd, tau = arrays
        self._reading_raw = (q, qd, g, a, tau)  # the tuples the kernels take
        self._walk_table = None  # its addresses are the old arrays'
        self._joints_raw = (q, qd)
        if all(
            v is getattr(reading, f) for v, f in zip(arrays, ("gyro", "accel", "q", "qd", "tau"), strict=True)
        ):
            self._ok_arrays = (g, a, q, qd, tau, g.dtype)
            return reading
        self._ok_arrays = (None,) * 6  # the tuples are the converted arrays'
        return SensorReading(reading.time, *arrays)

    def _load_truth(self) -> None:
        """The ground-truth estimator's state for this tick (``step(..., truth=...)``)."""
        t = self._truth
        if t is None:
            raise RuntimeError("estimator='ground-truth' needs step(..., truth=...) every tick")
        self.estimator.set_truth(
            t.position, t.velocity_world, t.quaternion, t.omega_body, foot_positions=t.foot_positions_world
        )

    def _sense(self, reading: SensorReading, walking: bool = False, planned: np.ndarray | None = None):
        """Stages 2-4 (kinematics, state estimation eq. 19-23, foot forces, contact fusion,
        gait scheduler, contact events): one compiled call on the common tick
        (``_sense_contact_kernel``), two with Python between them when the estimator
        needs a recovery or is the ground-truth one (read between them).
        ``tests/controllers/reference_sense.py`` is the same stages called one by one, and
        gives the same numbers to the bit. Returns (the estimate, the estimate record its
        arrays are views into, or None when they are the estimator's own, new early
        touchdowns, new late touchdowns, a step detected, any foot planted, ``walk``).

        ``walking``: the MPC's walking tick between solves may run whole in this call
        (``_mpc_walk_kernel``, with the planned forces into ``planned``); ``walk`` is then
        (stage 1: re-plan or fall back, the filter updated; 2: the leg commands written, the
        plane refit, the careful stair mode, the plan's age, the walking push speed, the
        refit's plane) when it went past stages 2-4, else None (the Python steps follow)."""
        g = self.gait
        est_obj = self.estimator
        kalman = self._kalman
        if not kalman:
            self._load_truth()
        record = np.empty(ESTIMATE_RECORD_SIZE)  # this tick's estimate (fresh arrays)
        prev = self.estimate
        gyro, accel, tau = reading.gyro, reading.accel, reading.tau
        use_events = self._use_events()
        det = self.contact
        flags = (
            prev is not None,
            self.tick < self._rough_until and self._rough(),
            g.gait.is_standing,
            kalman and est_obj.fused_ready,
            use_events,
        )
        previous = (self._R_prev, self._zero3 if prev is None else prev.velocity)
        walk = None
        if walking:  # the whole tick in one call (limb is None)
            plane_next = np.empty(3) if self.tick % self.config.plane_interval == 0 else self.plane
            walk_arrays = self._walk_table
            if walk_arrays is None:  # kept while the table is used: it holds their addresses
                walk_arrays = self._walk_table = walk_table(
                    self._reading_raw,
                    self._walk_sense,
                    self.command_filter.kernel_state,
                    self._walk_legs,
                    self.command.data,
                    self._mpc_tick_params,
                )
            sensed_out, *walk = _mpc_walk_kernel(
                walk_arrays[0],
                walk_arrays[1],
                previous,
                flags,
                record,
                (self.plane, plane_next),
                self.user_command,
                (self._plan, self._plan_start, self.tick, self._rough_until),
                (self._last_stance, self._residual_raw),
                planned,
            )
            if walk[0]:
                walk.append(plane_next)
            else:
                walk = None
        else:
            sensed_out = _sense_contact_kernel(
                self._reading_raw,
                self._kin_raw,
                self._gait_pair,
                g.control_contact if self.limb is None else g.control_contact & self._limb_control,
                self._buffers,
                previous,
                self.plane,
                self._estimator_state,
                self._detector_pair,
                self._tick_params,
                flags,
                record,
            )
        bad, stage, code, rows, kappa, sensed, c_bad, n_early, n_late, step, any_planted = sensed_out
        if sensed:
            est = est_obj.finish_record(rows, kappa, record)
        else:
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
                record[RPY_SLICE],
                record[OMEGA_WORLD_SLICE],
            )
            record = None  # the estimate's arrays are not the record's
            c_bad, n_early, n_late, step, any_planted = _contact_kernel(
                (est.position, est.rotation),
                tau,
                self.plane,
                self._buffers,
                self._detector_pair,
                self._gait_pair,
                use_events,
                self._tick_params,
            )
        if c_bad == 1:  # non-finite torques: the checked function gives the error
            estimate_foot_forces(self._jac, tau, est.rotation)
        if c_bad == 2:  # non-finite heights or forces: the checked fusion gives the error
            det.update_from_scheduler(g, self._heights, self._grf[:, 2])
        return est, record, n_early, n_late, step, any_planted, walk


def _residual_raw(res: Residual) -> np.ndarray:
    """The residual's forces, apex, torques and footholds in one flat (36,) array, as the
    leg-commands kernel takes them (one array crosses, not four): built once per residual
    (frozen, its arrays read-only; so is this copy)."""
    raw = np.concatenate([res.forces.ravel(), res.apex, res.torques, res.footholds.ravel()])
    raw.flags.writeable = False
    return raw


def _round3_interval(r: float, yaw: float) -> tuple[float, float]:
    """(lo, hi) with lo <= yaw <= hi, both rounding to ``r = round(yaw, 3)``, so that every
    yaw in [lo, hi] does (rounding to 3 decimals is monotone): r ± 0.49 mrad, checked (just
    [yaw, yaw] where the floats are too coarse for that)."""
    lo, hi = r - 0.00049, r + 0.00049
    if round(lo, 3) != r or round(hi, 3) != r:
        return yaw, yaw
    return min(lo, yaw), max(hi, yaw)


def _replace(cfg, **changes):
    from dataclasses import replace

    return replace(cfg, **changes)
