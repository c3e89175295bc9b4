"""Swing legs: trajectory, footholds (eq. 6), feedforward (eq. 7) and gains (eq. 9)."""

import math

import numpy as np
import pinocchio as pin
import pytest

from cheetah3_gym.controllers.swing import (
    LEG_MODEL_LAYOUT,
    LEG_WORK_LAYOUT,
    SWING_LAYOUT,
    LegDynamics,
    PinocchioLegDynamics,
    SwingConfig,
    SwingTrajectory,
    _dynamics_views,
    _swing_reference,
    raibert_foothold,
    swing_state,
    swing_views,
)
from cheetah3_gym.plant.params import nominal_joint_angles


def test_swing_trajectory_ends_apex_and_derivatives():
    traj = SwingTrajectory()
    start, end = np.array([0.0, 0.0, 0.02]), np.array([0.2, 0.05, 0.10])
    traj.set(start, end, 0.25, 0.1)
    p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
    traj.evaluate(0.0, p, v, a)
    np.testing.assert_allclose(p, start)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    traj.evaluate(1.0, p, v, a)
    np.testing.assert_allclose(p, end)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    traj.evaluate(0.5, p, v, a)
    assert p[2] == pytest.approx(0.10 + 0.1)  # apex above the higher end point
    # Finite differences in time: v = dp/dt, a = dv/dt (phase = t / T).
    T, h = 0.25, 1e-6
    for phase in (0.1, 0.3, 0.7, 0.9):
        p0, v0, a0 = np.zeros(3), np.zeros(3), np.zeros(3)
        p1, v1, a1 = np.zeros(3), np.zeros(3), np.zeros(3)
        traj.evaluate(phase, p0, v0, a0)
        traj.evaluate(phase + h / T, p1, v1, a1)
        np.testing.assert_allclose((p1 - p0) / h, v0, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose((v1 - v0) / h, a0, rtol=1e-3, atol=1e-2)
    # The kernel used by the controller is the same function.
    k_p, k_v, k_a = np.zeros(3), np.zeros(3), np.zeros(3)
    _swing_reference(start, end, 0.25, 0.1, 0.3, k_p, k_v, k_a)
    traj.evaluate(0.3, p, v, a)
    np.testing.assert_allclose(k_p, p)
    np.testing.assert_allclose(k_a, a)


def test_raibert_and_capture_point_terms_of_eq6():
    hip = np.array([0.3, -0.17, 0.0])
    xy = raibert_foothold(
        hip,
        v_world=np.array([1.0, 0.0, 0.0]),
        v_des_world=np.array([1.0, 0.0, 0.0]),
        stance_time=0.25,
        z0=0.45,
    )
    np.testing.assert_allclose(xy, [0.3 + 0.125, -0.17])  # T_c / 2 · v_d
    xy = raibert_foothold(
        hip, v_world=np.array([0.0, 0.5, 0.0]), v_des_world=np.zeros(3), stance_time=0.25, z0=0.45
    )
    np.testing.assert_allclose(xy, [0.3, -0.17 + math.sqrt(0.45 / 9.81) * 0.5])  # capture point
    xy = raibert_foothold(
        hip,
        v_world=np.array([5.0, 0.0, 0.0]),
        v_des_world=np.zeros(3),
        stance_time=0.25,
        z0=0.45,
        max_step=0.3,
    )
    assert np.hypot(*(xy - hip[:2])) == pytest.approx(0.3)


@pytest.fixture(scope="module")
def dyn():
    return LegDynamics()


@pytest.fixture(scope="module")
def ref():
    return PinocchioLegDynamics()


def test_the_compiled_tick_reads_the_flat_leg_model_as_the_robots_numbers():
    """The kernels' named view of the flat model (``_dynamics_views``) gives every part
    of ``LEG_MODEL_LAYOUT`` in its shape, equal to the robot's link data and leg
    kinematics, for two robots (a wrong span would mix up links or legs)."""
    from dataclasses import replace

    from cheetah3_gym.plant.kinematics import LegKinematics
    from cheetah3_gym.plant.params import Cheetah3Params

    for p in (Cheetah3Params(), replace(Cheetah3Params(), thigh_length=0.38, shank_mass=0.9)):
        d = LegDynamics(p)
        k = LegKinematics(p)
        views = _dynamics_views(d.kernel_state)
        expected = {
            "offsets": d._offsets,
            "masses": np.array([p.abad_link_mass, p.thigh_mass, p.shank_mass]),
            "coms": d._coms,
            "inertias": np.array([p.abad_link_inertia, p.thigh_inertia, p.shank_inertia], dtype=float),
            "armature": np.asarray(p.joint_armature, dtype=float),
            "hips": k.hips,
            "sides": k.sides,
            "d": k.d,
            "l1": k.l1,
            "l2": k.l2,
        }
        for name, shape in LEG_MODEL_LAYOUT:
            got = getattr(views, name)
            assert np.shape(got) == shape, name
            assert np.array_equal(got, expected[name]), name
        assert views.l1 == p.thigh_length
        assert np.shares_memory(views.jacobian, d.jacobian) and np.shares_memory(views.lambda_, d.lambda_)


def _assert_packed(views, raw, fields):
    """Each of ``fields`` (name, shape) is the view of ``views`` at its place in the flat
    array ``raw``: the same memory, in order, in its shape and dtype."""
    at = 0
    for name, shape in fields:
        got = getattr(views, name)
        assert got.shape == shape and got.dtype == raw.dtype, name
        assert got.ctypes.data == raw.ctypes.data + at * raw.itemsize, name
        at += int(np.prod(shape))
    assert at == raw.size


def test_the_compiled_tick_views_the_leg_dynamics_outputs_where_the_class_keeps_them():
    """``_dynamics_views`` of the flat work array gives every field of
    ``LEG_WORK_LAYOUT`` in its place, the same memory as ``LegDynamics``' outputs, and an
    update written through the kernel shows in them (a wrong span would feed the leg
    commands another leg's Jacobian)."""
    d = LegDynamics()
    work = d.kernel_state[2]
    views = _dynamics_views(d.kernel_state)
    _assert_packed(views, work, LEG_WORK_LAYOUT)
    rng = np.random.default_rng(3)
    d.update(rng.uniform(-0.5, 0.5, 12), rng.normal(0.0, 1.0, 12), np.array([0.0, 0.0, -9.81]))
    for name in ("mass", "nle", "jacobian", "jdot_qdot", "lambda_"):
        assert np.array_equal(getattr(views, name), getattr(d, name)), name
    assert np.abs(d.jacobian).max() > 0.0 and np.abs(d.lambda_).max() > 0.0


def test_the_compiled_tick_views_the_swing_state_where_the_controller_keeps_it():
    """``swing_views`` of ``swing_state``'s two flat arrays gives every field of
    ``SWING_LAYOUT`` in its place, zero but for the nominal feet copied in."""
    nominal = np.arange(12.0).reshape(4, 3)
    state, raw = swing_state(nominal)
    views = swing_views(raw)
    for fields, flat in zip(SWING_LAYOUT, raw, strict=True):
        _assert_packed(views, flat, fields)
        _assert_packed(state, flat, fields)
    assert np.array_equal(state.nominal_feet, nominal) and state.nominal_feet is not nominal
    assert not raw[1].any() and np.count_nonzero(raw[0]) == 11


def test_closed_form_leg_dynamics_equal_pinocchio(dyn, ref):
    """M (CRBA, rotor inertia included) and C q̇ + G (RNEA) in closed form equal
    Pinocchio's, at random poses, rates and trunk attitudes, for two robots."""
    from dataclasses import replace

    from cheetah3_gym.plant.params import Cheetah3Params

    rng = np.random.default_rng(1)
    other = replace(Cheetah3Params(), thigh_length=0.38, shank_mass=0.9)
    for d, r in ((dyn, ref), (LegDynamics(other), PinocchioLegDynamics(other))):
        for _ in range(20):
            q = nominal_joint_angles() + rng.normal(0, 0.6, 12)
            qd = rng.normal(0, 15.0, 12)
            g = rng.normal(0, 1, 3)
            g *= 9.81 / np.linalg.norm(g)
            d.update(q, qd, g)
            mass, nle = r.mass_and_nle(q, qd, g)
            np.testing.assert_allclose(np.triu(d.mass), np.triu(mass), rtol=0, atol=1e-12)
            np.testing.assert_allclose(d.nle, nle, rtol=0, atol=1e-10)
            assert np.abs(nle).max() > 1.0  # gravity and rates load the joints


def test_feedforward_of_eq7_produces_the_reference_acceleration(dyn, ref):
    """Apply τ_ff to the fixed-base legs (Pinocchio ABA): the foot accelerates at a_ref."""
    rng = np.random.default_rng(0)
    q = nominal_joint_angles() + rng.normal(0, 0.2, 12)
    qd = rng.normal(0, 2.0, 12)
    g_body = np.array([0.0, 0.0, -9.81])
    dyn.update(q, qd, g_body)
    a_ref = np.array([[3.0, -1.0, 5.0], [0.0, 2.0, -4.0], [-6.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
    tau = np.concatenate([dyn.feedforward(i, None, a_ref[i]) for i in range(4)])
    model, data = ref.model, ref.data
    model.gravity = pin.Motion(g_body, np.zeros(3))
    qdd = pin.aba(model, data, q, qd, tau)
    for i in range(4):
        acc = dyn.jacobian[i] @ qdd[3 * i : 3 * i + 3] + dyn.jdot_qdot[i]
        np.testing.assert_allclose(acc, a_ref[i], rtol=1e-4, atol=1e-4)


def test_operational_space_inertia_and_gains_of_eq9(dyn, ref):
    q = nominal_joint_angles()
    dyn.update(q, np.zeros(12), np.array([0.0, 0.0, -9.81]))
    mass = pin.crba(ref.model, ref.data, q)
    mass = np.triu(mass) + np.triu(mass, 1).T
    for i in range(4):
        jac = dyn.jacobian[i]
        lam = np.linalg.inv(jac @ np.linalg.inv(mass[3 * i : 3 * i + 3, 3 * i : 3 * i + 3]) @ jac.T)
        np.testing.assert_allclose(dyn.lambda_[i], lam, rtol=1e-4)
    cfg = SwingConfig()
    kp, kd = dyn.gains(0, cfg)
    lam = np.diag(dyn.lambda_[0])
    np.testing.assert_allclose(kp, cfg.omega_des**2 * lam)
    # Same natural frequency and damping ratio in every direction.
    np.testing.assert_allclose(np.sqrt(kp / lam), cfg.omega_des)
    np.testing.assert_allclose(kd / (2 * np.sqrt(kp * lam)), cfg.zeta)
    # Gravity compensation: at rest, τ_ff = G only (the legs are held up).
    tau = dyn.feedforward(0, None, np.zeros(3))
    assert np.abs(tau).max() > 0.5


def test_swing_config_validates():
    with pytest.raises(ValueError, match="apex"):
        SwingConfig(apex=-0.1)


def test_closed_form_jacobian_and_jdot_qdot_match_pinocchio(dyn, ref):
    rng = np.random.default_rng(5)
    q = nominal_joint_angles() + rng.normal(0, 0.3, 12)
    qd = rng.normal(0, 3.0, 12)
    dyn.update(q, qd, np.array([0.0, 0.0, -9.81]))
    model, data = ref.model, ref.data
    pin.forwardKinematics(model, data, q, qd, np.zeros(12))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for i, fid in enumerate(ref.frame_ids):
        jac = pin.getFrameJacobian(model, data, fid, frame)[:3, 3 * i : 3 * i + 3]
        np.testing.assert_allclose(dyn.jacobian[i], jac, atol=1e-12)
        acc = pin.getFrameClassicalAcceleration(model, data, fid, frame).linear
        np.testing.assert_allclose(dyn.jdot_qdot[i], acc, rtol=1e-6, atol=1e-6)


def test_obstacle_swing_lifts_before_it_moves():
    traj = SwingTrajectory()
    traj.set(np.array([0.0, 0.0, 0.02]), np.array([0.3, 0.0, 0.2]), 0.3, 0.26)
    p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
    traj.evaluate(0.2, p, v, a, lift_delay=0.25, up=0.4)
    assert p[0] == pytest.approx(0.0) and p[2] > 0.15  # rising, not moving forward yet
    traj.evaluate(0.4, p, v, a, lift_delay=0.25, up=0.4)
    assert p[2] == pytest.approx(0.2 + 0.26)  # apex above the step
    traj.evaluate(1.0, p, v, a, lift_delay=0.25, up=0.4)
    np.testing.assert_allclose(p, [0.3, 0.0, 0.2])
