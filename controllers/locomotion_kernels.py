"""The locomotion tick's compiled stages 2-4 (``controllers.locomotion``): the sensing
kernel (leg kinematics, foot trust, contact-point measurements, slip guard, contact heights
and the estimator's step, eq. 19-23) and the contact kernel (feet in the world, foot
forces, the contact detector's and the gait clock's steps, contact events), over the
tick's own typed buffers and the components' states; ``tests/controllers/reference_sense.py``
is their Python reference."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import carray, from_dtype, njit

from cheetah3_gym.controllers.command import COMMAND_PARAMS, _update_kernel
from cheetah3_gym.controllers.contact import (
    CONTACT_PARAMS,
    contact_step,
    contact_views,
    detected_contact,
    foot_forces_kernel,
)
from cheetah3_gym.controllers.estimation import ESTIMATOR_PARAMS, OrientationState, _first_bad, estimator_step
from cheetah3_gym.controllers.estimation.fused import write_estimate_record
from cheetah3_gym.controllers.estimation.kalman import kalman_views
from cheetah3_gym.controllers.gait import GAIT_PARAMS, detector_inputs, gait_step, gait_views
from cheetah3_gym.controllers.posture import _fit_plane_kernel
from cheetah3_gym.controllers.swing import LEG_COMMAND_PARAMS, tick_commands_kernel
from cheetah3_gym.plant.addresses import (
    address,
    array_table,
    bool_1d,
    f64_1d,
    f64_2d,
    f64_3d,
    i64_1d,
    pointer_intrinsic,
)
from cheetah3_gym.plant.fmath import hypot2
from cheetah3_gym.plant.kinematics import all_legs_fk_jacobian, contact_point_measurements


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
def _sense_kernel(reading, kin, gait, control, buffers, previous, plane, estimator, prm, flags, out):
    """Stage 2 of the tick: leg kinematics, the KF's foot trust, contact-point
    measurements (with the previous tick's orientation), the slip guard, the contact
    heights (flat ground, or the plane through the footholds in careful stair mode, weakly
    trusted), then both estimator stages (eq. 19-23, :func:`~controllers.estimation.
    estimator_step`). ``reading``: the sensors' (q, q̇, gyro, accel); ``kin``: the legs'
    (hips, sides, d, l1, l2); ``gait``: a ``GaitScheduler``'s ``kernel_state``;
    ``buffers``: the tick's flat buffers (:func:`sense_buffers`); ``control``: the
    control-stance flags; ``previous``: the previous estimate's (R, v_b world); ``estimator``: the
    estimator's ``kernel_state``; ``prm``: a (1,) :data:`TICK_PARAMS` record; ``flags``:
    (a previous estimate exists, careful stair mode, a standing gait, the estimator steps
    here: its ``fused_ready``); ``out``: the estimate's (rpy, ω world) (3,) each, written
    when the estimator steps. Returns (bad, stage, code, rows, κ):
    ``bad`` the first non-finite input's code (nothing estimated then); stage −1: the
    estimator did not step (its ``finish_fused`` does)."""
    q, qd, gyro, accel = reading
    R_prev, v_prev = previous
    rpy, omega_world = out
    hips, sides, d, l1, l2 = kin
    b = sense_views(buffers)[0]
    gs = gait_views(gait)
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
        kalman_views(kf_raw),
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


@njit(cache=True)
def _sense_contact_kernel(
    reading, kin, gait, control, buffers, previous, plane, estimator, detector, prm, flags, record
):
    """Stages 2-4 of the common tick in one call: :func:`_sense_kernel`, then, when the
    estimator stepped cleanly (stage 1, KF code 0: no recovery for Python to run), the
    estimate into ``record`` (:func:`~controllers.estimation.fused.write_estimate_record`)
    and :func:`_contact_kernel` on it. One call instead of two: the arrays both stages
    take cross into the compiled code once.

    ``reading``: the sensors' (q, q̇, gyro, accel, τ); ``kin``: as for
    :func:`_sense_kernel`; ``gait``: the gait clock's (state, params); ``buffers``: the
    tick's flat buffers (:func:`sense_buffers`);
    ``detector``: the contact detector's (state, params); ``flags``: :func:`_sense_kernel`'s
    four and whether the gait reacts to detected contacts; ``record``: a fresh (43,)
    estimate record (``estimation.fused.ESTIMATE_RECORD_SIZE``), whose rpy and ω world
    slices (``RPY_SLICE``, ``OMEGA_WORLD_SLICE``) the estimator writes. Returns (bad,
    stage, code, rows, κ, sensed, contact bad, new early touchdowns, new late
    touchdowns, step detected, any foot planted):
    :func:`_sense_kernel`'s five, ``sensed`` whether the contact stages ran (else the
    caller finishes the estimate and calls :func:`_contact_kernel`) and their results."""
    q, qd, gyro, accel, tau = reading
    gait_state, _ = gait
    has_estimate, rough, standing, run_estimator, use_detection = flags
    bad, stage, code, rows, kappa = _sense_kernel(
        (q, qd, gyro, accel),
        kin,
        gait_state,
        control,
        buffers,
        previous,
        plane,
        estimator,
        prm,
        (has_estimate, rough, standing, run_estimator),
        (record[19:22], record[22:25]),  # RPY_SLICE, OMEGA_WORLD_SLICE
    )
    if bad or stage != 1 or code != 0:
        return bad, stage, code, rows, kappa, False, 0, 0, 0, False, False
    o_raw, kf_raw, _ = estimator
    write_estimate_record(OrientationState(*o_raw), kalman_views(kf_raw), gyro, record)
    c_bad, n_early, n_late, step, any_planted = _contact_kernel(
        (record[0:3], record[6:15].reshape(3, 3)),
        tau,
        plane,
        buffers,
        detector,
        gait,
        use_detection,
        prm,
    )
    return bad, stage, code, rows, kappa, True, c_bad, n_early, n_late, step, any_planted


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


SENSE_LAYOUT = (
    (
        ("p_rel", (4, 3)),
        ("jac", (4, 3, 3)),
        ("trust", (4,)),
        ("p_contact", (4, 3)),
        ("v_rel", (4, 3)),
        ("v_contact", (4, 3)),
        ("height", (4,)),
        ("height_trust", (4,)),
        ("touchdown", (4, 3)),
        ("foot_world", (4, 3)),
        ("heights", (4,)),
        ("grf", (4, 3)),
    ),
    (("early_prev", (4,)), ("late_prev", (4,)), ("planted_prev", (4,)), ("liftoff", (4,))),
)
"""How the controller keeps the arrays of an :class:`EstimatorInputs` and a
:class:`SenseBuffers`: the float64 fields in one flat array and the bool ones in another
(row-major, in these orders; ``touchdown`` is both classes' field, ``prev_swing`` the
swing state's, ``controllers.swing.SWING_LAYOUT``), so that they cross into the compiled
tick as three arrays (:func:`sense_views`)."""


def sense_buffers(prev_swing: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero flat buffers of :data:`SENSE_LAYOUT` and the swing state's ``prev_swing`` (4,)
    bool: the plain tuple the compiled tick takes (:func:`sense_views` gives their
    fields)."""
    floats, bools = (
        np.zeros(sum(int(np.prod(shape)) for _, shape in fields), dtype=dtype)
        for fields, dtype in zip(SENSE_LAYOUT, (np.float64, np.bool_), strict=True)
    )
    return floats, bools, prev_swing


@njit(cache=True)
def sense_views(buffers):
    """The :class:`EstimatorInputs` and the :class:`SenseBuffers` of
    :func:`sense_buffers`' arrays (:data:`SENSE_LAYOUT`), as views."""
    floats, bools, prev_swing = buffers
    touchdown = floats[96:108].reshape(4, 3)
    inputs = EstimatorInputs(
        floats[0:12].reshape(4, 3),
        floats[12:48].reshape(4, 3, 3),
        floats[48:52],
        floats[52:64].reshape(4, 3),
        floats[64:76].reshape(4, 3),
        floats[76:88].reshape(4, 3),
        floats[88:92],
        floats[92:96],
        touchdown,
    )
    sense = SenseBuffers(
        floats[108:120].reshape(4, 3),
        floats[120:124],
        floats[124:136].reshape(4, 3),
        bools[0:4],
        bools[4:8],
        bools[8:12],
        prev_swing,
        touchdown,
        bools[12:16],
    )
    return inputs, sense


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
"""The tick's constants of stages 2-4 (a record with named fields, built once per
controller): the foot radius (m), ``LocomotionConfig.step_detect_height`` (m), the
gait scheduler's step (s), and ``LocomotionConfig.slip_speed`` (m/s) and
``rough_height_trust`` (the slip guard and the careful stair mode's contact heights)."""


@njit(cache=True)
def _contact_kernel(pose, tau, plane, buffers, detector, gait, use_detection, prm):
    """Stages 3-4 of the tick: feet in the world and their heights, foot forces
    (−J⁻ᵀ τ), the contact detector's step (ref. [11], :func:`~controllers.contact.
    contact_step`), the gait scheduler's step with the detected contacts or none (the
    ablation; :func:`~controllers.gait.gait_step`, with the gait-timing residual its state
    holds), and the contact events. ``pose``: the estimate's (p_b world, R); ``tau``: the
    joint torques; ``buffers``: the tick's flat buffers (:func:`sense_buffers`: the legs'
    kinematics of :class:`EstimatorInputs` read, a :class:`SenseBuffers` written);
    ``detector``, ``gait``: the contact detector's and the gait clock's (state, params),
    the states a ``ContactDetector``'s and a ``GaitScheduler``'s ``kernel_state`` (numba
    unboxes a plain tuple of few arrays faster than a NamedTuple of many; the names are
    restored here); ``prm``: a (1,) :data:`TICK_PARAMS` record.
    Returns (bad, new early touchdowns, new late touchdowns, step detected, any foot
    planted); ``bad`` 1: torques not finite, 2: fusion inputs not finite (nothing after it
    done)."""
    position, R = pose
    detector_state, detector_params = detector
    gait_state, gait_params = gait
    inputs, b = sense_views(buffers)
    det = contact_views(detector_state)
    gs = gait_views(gait_state)
    p = prm[0]
    _feet_in_world(position, R, inputs.p_rel, plane, p.foot_radius, b.foot_world, b.heights)
    if foot_forces_kernel(inputs.jac, tau, R, _FORCE_DAMPING2, b.grf) != 0:
        return 1, 0, 0, False, False
    scheduled, phase, stance_T, swing_T = detector_inputs(gs)
    if contact_step(det, detector_params, scheduled, phase, stance_T, swing_T, b.heights, b.grf[:, 2]):
        return 2, 0, 0, False, False
    contact, early, late = detected_contact(det)
    if use_detection:
        for i in range(4):
            gs.estimate[i] = contact[i]
    gait_step(gs, gait_params, p.gait_dt, use_detection)
    n_early, n_late, step, any_planted = _contact_events(gs.control, contact, early, late, b, plane, prm)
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
def _contact_events(stance, contact, early, late, buffers, plane, prm):
    """One tick's contact events from the control stance and the detector's contact,
    early and late flags (4,) each, over the :class:`SenseBuffers` ``buffers``, the ground
    plane and the (1,) :data:`TICK_PARAMS` record ``prm``. Returns (new early touchdowns,
    new late touchdowns, a step detected, any foot planted); updates the previous-tick
    flags, writes the planted feet's contact points into ``touchdown`` and lift-offs
    (swing now, not the tick before) into ``liftoff``."""
    b = buffers
    early_prev, late_prev, planted_prev, prev_swing = b.early_prev, b.late_prev, b.planted_prev, b.prev_swing
    foot_world, touchdown, liftoff = b.foot_world, b.touchdown, b.liftoff
    foot_radius, step_height = prm[0].foot_radius, prm[0].step_detect_height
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


MPC_TICK_PARAMS = np.dtype(
    [
        ("tick_dt", np.float64),
        ("mpc_dt", np.float64),
        ("horizon", np.int64),
        ("mpc_interval", np.int64),
        ("max_plan_age", np.int64),
        ("replan_on_contact_change", np.bool_),
        ("apex", np.float64),
        ("rough_apex", np.float64),
        ("rough_lift_delay", np.float64),
        ("rough_up", np.float64),
        ("plane_interval", np.int64),
        ("rough_hold_ticks", np.int64),
        ("rough_speed_gate", np.float64),
        ("rough_speed_slope", np.float64),
        ("rough_speed_max", np.float64),
    ],
    align=True,
)
"""The constants of the MPC tick between solves (:func:`_mpc_tick_kernel`; a record with
named fields, built once per controller): the tick (s), ``LocomotionConfig.mpc.dt`` (s, the
plan's step) and ``.horizon``, ``mpc_interval``, ``max_plan_age`` (ticks) and
``replan_on_contact_change``, the swing apex (m) of flat ground and of the careful stair
mode with that mode's lift delay (s) and rise fraction (``SwingConfig``; 0 and 0.5 on flat
ground), and for :func:`_mpc_walk_kernel` ``LocomotionConfig.plane_interval`` (ticks),
``rough_hold`` in ticks and ``rough_speed_gate``, ``rough_speed_slope`` and
``rough_speed_max`` (the careful stair mode's, ``controllers.stair_mode``)."""


@njit(cache=True)
def _mpc_tick_kernel(command, record, plan, feet, joints, plane, residual, states, prm, leg_prm, out):
    """Stages 5, 7-9 of an MPC tick between solves, in one call: the command filter's
    update (``controllers.command._update_kernel``, from the estimate's yaw and xy), then,
    unless the tick re-plans (every ``mpc_interval`` ticks, or when the control stance
    differs from the last tick's with ``replan_on_contact_change``) or the plan is older than
    ``max_plan_age``, the plan's row for now (eq. 5's force at the plan step that the tick's
    age falls in, masked by the stance flags) through
    :func:`~controllers.swing.tick_commands_kernel` (residual forces, eq. 7, swing
    trajectories and eq. 6-9): what ``GroundForces._mpc_forces`` and the leg stage do on
    such a tick, to the bit, without the Python between them.

    ``command``: the command filter's ``kernel_state`` (state, params, output) and the
    operator's (vx, vy, yaw rate) after the stair mode; ``record``: this tick's estimate
    record (``estimation.fused``, written by :func:`_sense_contact_kernel`); ``plan``: (force
    plan (horizon, 4, 3), the tick it was solved at, this tick, careful stair mode);
    ``feet``: (the gait's control stance, the last tick's stance (4,) bool, overwritten with
    this tick's when the plan is used, lift-off, p_rel body, foot centres world);
    ``joints``: (q, q̇); ``residual``, ``states``, ``leg_prm``: as
    :func:`~controllers.swing.tick_commands_kernel` takes them; ``prm``: a (1,)
    :data:`MPC_TICK_PARAMS` record; ``out``: (planned forces (4, 3), leg command data).

    Returns (plan used, the plan's age in ticks, |v_b − ṗ_d| in xy, m/s: the walking push
    test's speed, as ``math.hypot`` gives it); nothing but the filter is updated when the
    plan is not used (the caller re-plans or falls back)."""
    filter_state, filter_params, ref, vx, vy, wz = command
    force_plan, plan_start, tick, rough = plan
    control, stance, liftoff, p_rel, foot_world = feet
    planned, cmd = out
    p = prm[0]
    yaw = record[21]  # RPY_SLICE's yaw
    _update_kernel(filter_state, filter_params, vx, vy, wz, p.tick_dt, yaw, record[0], record[1], ref)
    velocity = record[3:6]
    dv = hypot2(velocity[0] - ref[2], velocity[1] - ref[3])
    age = tick - plan_start
    replan = tick % p.mpc_interval == 0
    if p.replan_on_contact_change:
        for i in range(4):
            if control[i] != stance[i]:
                replan = True
    if replan or age > p.max_plan_age:
        return False, age, dv
    for i in range(4):
        stance[i] = control[i]
    k = min(int(age * p.tick_dt / p.mpc_dt), p.horizon - 1)
    tick_commands_kernel(
        (force_plan[k], planned),
        joints,
        (stance, liftoff, p_rel, foot_world),
        plane,
        (record[6:15].reshape(3, 3), record[0:3], velocity, record[25:28], yaw),
        (ref[2:5], ref[6]),
        residual,
        states,
        (
            True,
            p.rough_apex if rough else p.apex,
            p.rough_lift_delay if rough else 0.0,
            p.rough_up if rough else 0.5,
        ),
        leg_prm,
        cmd,
    )
    return True, age, dv


def walk_table(reading, sense, command_filter, legs, command_data, prm) -> tuple:
    """What :func:`_mpc_walk_kernel` takes of an episode's arrays, built once (again when
    the reading's arrays change): (their :func:`array_table`, the leg lengths (d, l1, l2),
    the arrays, for the caller to keep while it uses the table). ``reading``, ``sense``,
    ``legs`` and ``prm`` as :func:`_mpc_walk_tuples` takes them, ``command_filter`` the
    filter's ``kernel_state``, ``command_data`` the leg command's (11, 4, 3) array. The
    order here is the one :func:`_mpc_walk_kernel` reads them back in."""
    kin, gait, buffers, estimator, detector, tick_prm = sense
    (gait_f, gait_b, gait_i), gait_prm = gait
    floats, bools, prev_swing = buffers
    (orient_q, orient_p), (kf_f, kf_i), est_prm = estimator
    (det_b, det_i, det_f), det_prm = detector
    filter_state, filter_prm, filter_out = command_filter
    (swing_f, swing_b), (dyn_model, dyn_axes, dyn_work), leg_prm = legs
    arrays = (
        *reading,  # 0-4: q, q̇, gyro, accel, τ
        kin[0],  # 5: hips (4, 3)
        kin[1],  # 6: sides
        gait_f,  # 7
        gait_i,  # 8
        floats,  # 9: SENSE_LAYOUT's floats
        orient_q,  # 10
        orient_p,  # 11: (3, 3)
        kf_f,  # 12
        kf_i,  # 13
        det_i,  # 14
        det_f,  # 15: (4, 4)
        filter_state,  # 16
        filter_out,  # 17
        swing_f,  # 18
        dyn_model,  # 19
        dyn_axes,  # 20
        dyn_work,  # 21
        command_data,  # 22: (11, 4, 3)
        gait_b,  # 23: bool
        bools,  # 24: SENSE_LAYOUT's bools
        prev_swing,  # 25: bool
        det_b,  # 26: bool
        swing_b,  # 27: bool
        gait_prm,  # 28: the records, (1,) each
        est_prm,  # 29
        det_prm,  # 30
        tick_prm,  # 31
        filter_prm,  # 32
        leg_prm,  # 33
        prm,  # 34
    )
    for k, (a, (dtype, ndim)) in enumerate(zip(arrays, _WALK_LAYOUT, strict=True)):
        if not isinstance(a, np.ndarray) or a.dtype != dtype or a.ndim != ndim:
            raise ValueError(
                f"walk_table array {k} = {a!r}: expected a {ndim}-D {dtype} array "
                "(the layout _mpc_walk_kernel reads)"
            )
    return array_table(arrays), tuple(kin[2:]), arrays


_WALK_RECORDS = (
    GAIT_PARAMS,
    ESTIMATOR_PARAMS,
    CONTACT_PARAMS,
    TICK_PARAMS,
    COMMAND_PARAMS,
    LEG_COMMAND_PARAMS,
    MPC_TICK_PARAMS,
)
"""The record dtypes at the end of :func:`walk_table`, in its order."""

_F8, _I8, _B = np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_)
_WALK_LAYOUT = (
    ((_F8, 1),) * 5
    + ((_F8, 2), (_F8, 1), (_F8, 1), (_I8, 1), (_F8, 1), (_F8, 1), (_F8, 2), (_F8, 1), (_I8, 1))
    + ((_I8, 1), (_F8, 2), (_F8, 1), (_F8, 1), (_F8, 1), (_F8, 1), (_I8, 1), (_F8, 1), (_F8, 3))
    + ((_B, 1),) * 5
    + tuple((d, 1) for d in _WALK_RECORDS)
)
"""(dtype, dimensions) of each array of :func:`walk_table`, in its order."""


_GAIT_PRM, _EST_PRM, _DET_PRM, _TICK_PRM, _FILTER_PRM, _LEG_PRM, _MPC_PRM = (
    pointer_intrinsic(from_dtype(d)) for d in _WALK_RECORDS
)
"""Typed pointers of the records in :func:`walk_table` (numba's record types of their dtypes)."""


@njit(cache=True)
def _mpc_walk_kernel(table, lengths, previous, flags, record, plane, command, plan, mpc, planned):
    """:func:`_mpc_walk_tuples` with the episode's arrays read from ``table``
    (:func:`walk_table`: one array crosses for thirty-five, about 4 µs a tick less of
    numba's unboxing) and the leg lengths ``lengths``; ``command``: the operator's (vx,
    vy, yaw rate); ``mpc``: (the last tick's stance, the residual); ``planned``: the
    planned forces' (4, 3) array. The rest and the results as :func:`_mpc_walk_tuples`'."""
    t = table
    reading = (f64_1d(t, 0), f64_1d(t, 1), f64_1d(t, 2), f64_1d(t, 3), f64_1d(t, 4))
    kin = (f64_2d(t, 5), f64_1d(t, 6), lengths[0], lengths[1], lengths[2])
    gait = ((f64_1d(t, 7), bool_1d(t, 23), i64_1d(t, 8)), carray(_GAIT_PRM(address(t, 28)), 1))
    buffers = (f64_1d(t, 9), bool_1d(t, 24), bool_1d(t, 25))
    estimator = (
        (f64_1d(t, 10), f64_2d(t, 11)),
        (f64_1d(t, 12), i64_1d(t, 13)),
        carray(_EST_PRM(address(t, 29)), 1),
    )
    detector = ((bool_1d(t, 26), i64_1d(t, 14), f64_2d(t, 15)), carray(_DET_PRM(address(t, 30)), 1))
    tick_prm = carray(_TICK_PRM(address(t, 31)), 1)
    ux, uy, uw = command
    legs = (
        (f64_1d(t, 18), bool_1d(t, 27)),
        (f64_1d(t, 19), i64_1d(t, 20), f64_1d(t, 21)),
        carray(_LEG_PRM(address(t, 33)), 1),
    )
    return _mpc_walk_tuples(
        reading,
        (kin, gait, buffers, estimator, detector, tick_prm),
        previous,
        flags,
        record,
        plane,
        (f64_1d(t, 16), carray(_FILTER_PRM(address(t, 32)), 1), f64_1d(t, 17), ux, uy, uw),
        plan,
        (mpc[0], mpc[1], legs),
        carray(_MPC_PRM(address(t, 34)), 1),
        (planned, f64_3d(t, 22)),
    )


@njit(cache=True)
def _mpc_walk_tuples(reading, sense, previous, flags, record, plane, command, plan, mpc, prm, out):
    """The whole tick of the MPC in a walking gait between solves, in one call: stages 2-4
    (:func:`_sense_contact_kernel`), then, when they ran cleanly, the ground plane's refit
    through the latest footholds every ``plane_interval`` ticks with a foot planted (eq. 17,
    ``controllers.posture._fit_plane_kernel``), the careful stair mode and its command
    (``StairMode._rough``, ``_stair_command``, a detected step holding the mode for
    ``rough_hold``), and :func:`_mpc_tick_kernel`: what the controller's Python does
    between those calls, to the bit.

    ``reading``: the sensors' (q, q̇, gyro, accel, τ); ``sense``: (kin, gait, buffers,
    estimator, detector, tick params), built once per episode, and ``previous``, as
    :func:`_sense_contact_kernel` takes them; ``flags``: its five; ``record``: a fresh
    estimate record; ``plane``: (the ground plane, a fresh (3,) array for its refit on a
    refit tick, else any (3,) array); ``command``:
    the command filter's ``kernel_state`` and the operator's (vx, vy, yaw rate); ``plan``:
    (force plan, the tick it was solved at, this tick, the tick the careful stair mode ends
    before); ``mpc``: (the last tick's stance, the residual, (the swing state, the leg
    dynamics' state, the leg parameters)), the states and parameters that
    :func:`_mpc_tick_kernel` takes with the gait's (the tuple built once per episode); ``prm``: a (1,)
    :data:`MPC_TICK_PARAMS` record; ``out``: (planned forces, leg command data).

    Returns (:func:`_sense_contact_kernel`'s eleven, stage, plane refit, careful stair
    mode, the plan's age, the walking push speed): stage 0, stopped after stages 2-4 (not
    run cleanly, or a non-finite plane: the caller's Python takes the tick from there); 1,
    the filter updated but the tick re-plans or falls back; 2, the leg commands written."""
    q, qd, gyro, accel, tau = reading
    kin, gait, buffers, estimator, detector, tick_prm = sense
    ground, ground_next = plane
    filter_state, filter_params, ref, ux, uy, uw = command
    force_plan, plan_start, tick, rough_until = plan
    stance, residual, legs = mpc
    swing, dynamics, leg_prm = legs
    p = prm[0]
    control = gait_views(gait[0]).control
    sensed = _sense_contact_kernel(
        reading, kin, gait, control, buffers, previous, ground, estimator, detector, tick_prm, flags, record
    )
    step, any_planted = sensed[9], sensed[10]
    if not sensed[5] or sensed[6] != 0:
        return sensed, 0, False, False, 0, 0.0
    refit = any_planted and tick % p.plane_interval == 0
    if refit:
        _fit_plane_kernel(sense_views(buffers)[0].touchdown, 1e-3, ground_next)
        if not math.isfinite(ground_next[0] + ground_next[1] + ground_next[2]):
            return sensed, 0, False, False, 0, 0.0  # the checked fit names the footholds
        ground = ground_next
    if step:
        rough_until = tick + p.rough_hold_ticks
    rough = tick < rough_until and hypot2(ux, uy) <= p.rough_speed_gate
    vx, vy = ux, uy
    if rough and hypot2(ground[1], ground[2]) > p.rough_speed_slope:
        v = hypot2(ux, uy)
        if p.rough_speed_max < v <= p.rough_speed_gate:
            vx, vy = ux * p.rough_speed_max / v, uy * p.rough_speed_max / v
    buf, sb = sense_views(buffers)
    used, age, dv = _mpc_tick_kernel(
        (filter_state, filter_params, ref, vx, vy, uw),
        record,
        (force_plan, plan_start, tick, rough),
        (control, stance, sb.liftoff, buf.p_rel, sb.foot_world),
        (q, qd),
        ground,
        residual,
        (gait[0], swing, dynamics),
        prm,
        leg_prm,
        out,
    )
    return sensed, 2 if used else 1, refit, rough, age, dv
