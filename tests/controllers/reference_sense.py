"""Stages 2-4 of the locomotion tick in checked Python form, one component call at a time:
the reference that the controller's compiled call (``_sense_contact_kernel``; ``_sense_kernel``
and ``_contact_kernel`` with Python between them for the ground-truth estimator and the
estimator's recoveries) is tested against, bit for bit (``test_compiled_tick.py``).

``reference_sense(ctrl, reading)`` does what ``LocomotionController._sense`` does, through
the components' Python methods (leg kinematics, ``StateEstimator.update_trusted`` or the
ground-truth estimator, ``estimate_foot_forces``, ``ContactDetector.update_trusted``,
``GaitScheduler.step``) and the small kernels of ``controllers.locomotion``, and returns the
same (estimate, None for its record: the estimate's arrays are the estimator's, so that the
tick's later stages run in Python too, new early touchdowns, new late touchdowns, step
detected, any foot planted, None: the tick's later stages not run), with the controller's
buffers and contact detector written as the compiled tick writes them.
"""

from __future__ import annotations

import numpy as np

from cheetah3_gym.controllers import locomotion_kernels as loc
from cheetah3_gym.controllers.contact import estimate_foot_forces, foot_forces_kernel
from cheetah3_gym.plant.kinematics import contact_point_measurements


def _foot_trust(ctrl) -> np.ndarray:
    """KF trust per foot: 1 in mid-stance, ramped over the first and last 20 % of the
    stance (MIT code), 0 in swing."""
    g = ctrl.gait
    trust = ctrl._trust
    control = g.control_contact if ctrl.limb is None else g.control_contact & ctrl._limb_control
    loc._foot_trust_kernel(g.gait.is_standing, g.scheduled_contact, control, g.phase, trust)
    return trust


def reference_sense(ctrl, reading):
    gait = ctrl.gait
    cfg = ctrl.config
    p = ctrl.params
    q, qd = reading.q, reading.qd
    p_rel, jac = ctrl.kin.forward(q)
    ctrl._p_rel[:] = p_rel
    ctrl._jac[:] = jac
    p_rel, jac = ctrl._p_rel, ctrl._jac

    # --- 2. state estimation ------------------------------------------------------------
    if not ctrl._kalman:
        ctrl._load_truth()
    trust = _foot_trust(ctrl)
    contact_height = np.zeros(4)  # the blind robot's flat-ground assumption, eq. (23)
    # The kinematic measurements refer to the foot's material contact point (at rest in
    # rolling contact), using the previous tick's orientation.
    contact_point_measurements(
        q, qd, p_rel, jac, ctrl._R_prev[2], p.foot_radius, ctrl._p_contact, ctrl._v_rel, ctrl._v_contact
    )
    if ctrl.estimate is not None:  # slip guard
        loc._slip_guard(
            ctrl.estimate.velocity,
            reading.gyro,
            ctrl._p_contact,
            ctrl._v_contact,
            ctrl._R_prev,
            cfg.slip_speed,
            trust,
        )
    if ctrl._rough():
        # Over steps: the contact height is the ground plane through the footholds,
        # weakly trusted.
        a0, a1, a2 = ctrl.plane
        fw = ctrl.touchdown_positions
        contact_height = a0 + a1 * fw[:, 0] + a2 * fw[:, 1]
        height_trust = trust * cfg.rough_height_trust
    else:
        height_trust = trust
    est = ctrl.estimator.update_trusted(
        reading.gyro, reading.accel, ctrl._p_contact, ctrl._v_contact, trust, contact_height, height_trust
    )
    R = est.rotation

    # --- 3. contact detection --------------------------------------------------------
    foot_world, heights = ctrl._foot_world, ctrl._heights
    loc._feet_in_world(est.position, R, p_rel, ctrl.plane, p.foot_radius, foot_world, heights)
    grf = ctrl._grf
    if foot_forces_kernel(jac, reading.tau, R, loc._FORCE_DAMPING2, grf) != 0:
        grf = estimate_foot_forces(jac, reading.tau, R, out=grf)  # raises on bad torques
    ce = ctrl.contact.update_trusted(gait, heights, grf[:, 2])

    # --- 4. gait scheduler and contact events ---------------------------------------------
    gait.step(ce.contact if ctrl._use_events() else None)
    buffers = loc.SenseBuffers(
        foot_world,
        heights,
        grf,
        ctrl._early_prev,
        ctrl._late_prev,
        ctrl._planted_prev,
        ctrl._prev_swing,
        ctrl.touchdown_positions,
        ctrl._liftoff,
    )
    n_early, n_late, step, any_planted = loc._contact_events(
        gait.control_contact,
        ce.contact,
        ce.early_touchdown,
        ce.late_touchdown,
        buffers,
        ctrl.plane,
        ctrl._tick_params,
    )
    return est, None, n_early, n_late, step, any_planted, None
