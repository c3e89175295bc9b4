"""Tests of the two-stage state estimator (paper Sec. III-H, eq. 19–23), on synthetic data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from cheetah3_gym.controllers.estimation import (
    EstimatorConfig,
    GroundTruthEstimator,
    KalmanState,
    LinearKalmanFilter,
    OrientationFilter,
    StateEstimate,
    StateEstimator,
    kappa_schedule,
    quaternion_from_rotation,
    quaternion_from_rpy,
    rotation_from_quaternion,
    rpy_from_quaternion,
)
from cheetah3_gym.controllers.estimation.fused import ESTIMATE_RECORD_SIZE, estimate_from_record
from cheetah3_gym.plant.params import GRAVITY

DT = 0.001
G_UP = np.array([0.0, 0.0, GRAVITY])
# Foot centres relative to the body in a nominal stance (body frame), legs FR, FL, HR, HL.
P_REL_NOMINAL = np.array(
    [[0.30, -0.173, -0.43], [0.30, 0.173, -0.43], [-0.30, -0.173, -0.43], [-0.30, 0.173, -0.43]]
)
BODY_HEIGHT = 0.45


def skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def rot_rpy(roll, pitch, yaw):
    return rotation_from_quaternion(quaternion_from_rpy(roll, pitch, yaw))


def angle_between(u, v):
    return math.atan2(np.linalg.norm(np.cross(u, v)), float(np.dot(u, v)))


def kinematics(rot, p_body, v_body, omega_body, feet_world, feet_vel_world=None):
    """Consistent leg kinematics: p_rel = Rᵀ (p_i − p_b), ṗ_rel = Rᵀ (ṗ_i − v_b) − ω × p_rel."""
    p_rel = (feet_world - p_body) @ rot
    fv = np.zeros((4, 3)) if feet_vel_world is None else feet_vel_world
    v_rel = (fv - v_body) @ rot - np.cross(omega_body, p_rel)
    return p_rel, v_rel


# ------------------------------------------------------------------------------------------
# Configuration and helpers
# ------------------------------------------------------------------------------------------


def test_config_defaults_and_validation():
    c = EstimatorConfig()
    assert (c.dt, c.kappa_ref, c.foot_radius, c.initial_covariance) == (0.001, 0.1, None, 100.0)
    # The foot radius is the robot's unless given.
    from dataclasses import replace

    from cheetah3_gym.plant.params import Cheetah3Params

    assert StateEstimator().config.foot_radius == 0.02
    assert StateEstimator(params=replace(Cheetah3Params(), foot_radius=0.03)).config.foot_radius == 0.03
    assert StateEstimator(EstimatorConfig(foot_radius=0.025)).config.foot_radius == 0.025
    assert (c.imu_process_noise_position, c.imu_process_noise_velocity) == (0.02, 0.02)
    assert (c.foot_process_noise_position, c.foot_sensor_noise_position) == (0.002, 0.001)
    assert (c.foot_sensor_noise_velocity, c.foot_height_sensor_noise) == (0.1, 0.001)
    with pytest.raises(ValueError, match="dt must be > 0"):
        EstimatorConfig(dt=0.0)
    with pytest.raises(ValueError, match="kappa_ref must be >= 0"):
        EstimatorConfig(kappa_ref=-0.1)
    with pytest.raises(ValueError, match="foot_sensor_noise_velocity must be a finite number"):
        EstimatorConfig(foot_sensor_noise_velocity=float("nan"))
    with pytest.raises(TypeError):
        EstimatorConfig(unknown_key=1.0)


def test_rotation_helpers_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        q = quaternion_from_rpy(*rpy)
        np.testing.assert_allclose(rpy_from_quaternion(q), rpy, atol=1e-12)
        r = rotation_from_quaternion(q)
        np.testing.assert_allclose(
            r,
            expm(skew([0, 0, rpy[2]])) @ expm(skew([0, rpy[1], 0])) @ expm(skew([rpy[0], 0, 0])),
            atol=1e-12,
        )
        q2 = quaternion_from_rotation(r)
        np.testing.assert_allclose(q2, q * np.sign(q[0]), atol=1e-12)


# ------------------------------------------------------------------------------------------
# Stage 1: orientation filter, eq. (19)–(20)
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "norm_in_g, expected",
    [(1.0, 0.1), (2.0, 0.0), (0.0, 0.0), (1.5, 0.05), (0.5, 0.05), (3.0, 0.0), (0.9, 0.09)],
)
def test_kappa_schedule_known_answers(norm_in_g, expected):
    assert kappa_schedule(norm_in_g * GRAVITY, 0.1, GRAVITY) == pytest.approx(expected, abs=1e-12)
    # the filter uses the same schedule
    f = OrientationFilter()
    f.reset(quaternion=[1, 0, 0, 0])
    direction = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    f.update(np.zeros(3), norm_in_g * GRAVITY * direction)
    assert f.kappa == pytest.approx(expected, abs=1e-12)


def test_reset_from_accelerometer_sets_roll_pitch_and_yaw():
    roll, pitch, yaw = 0.2, -0.3, 1.1
    r = rot_rpy(roll, pitch, 0.7)
    f = OrientationFilter()
    f.reset(accel=r.T @ G_UP, yaw=yaw)
    np.testing.assert_allclose(f.rpy, [roll, pitch, yaw], atol=1e-12)
    # deferred: with accel=None the first update's reading initialises roll and pitch
    f.reset(yaw=-0.4)
    f.update(np.zeros(3), r.T @ G_UP)
    np.testing.assert_allclose(f.rpy, [roll, pitch, -0.4], atol=1e-9)


@pytest.mark.parametrize("omega", [[0.3, -0.5, 0.8], [0.0, 0.0, 6.0], [4.0, 0.0, 0.0]])
def test_constant_gyro_rate_matches_exact_rotation(omega):
    omega = np.array(omega)
    r0 = rot_rpy(0.1, -0.2, 0.3)
    f = OrientationFilter(EstimatorConfig(kappa_ref=0.0))
    f.reset(quaternion=quaternion_from_rotation(r0))
    n = 1000
    for _ in range(n):
        f.update(omega, G_UP)
    exact = r0 @ expm(skew(omega) * n * DT)
    np.testing.assert_allclose(f.rotation, exact, atol=1e-11)
    np.testing.assert_allclose(f.rotation @ f.rotation.T, np.eye(3), atol=1e-13)
    np.testing.assert_allclose(rotation_from_quaternion(f.quaternion), f.rotation, atol=1e-14)


@pytest.mark.parametrize("kappa_ref", [0.1, 1.0])
def test_tilted_body_at_rest_converges_with_time_constant_one_over_kappa(kappa_ref):
    """At rest tilted 10° in roll, from a level start: tan(θ/2) decays as exp(−κ t)."""
    true_r = rot_rpy(math.radians(10.0), 0.0, 0.0)
    accel = true_r.T @ G_UP
    f = OrientationFilter(EstimatorConfig(kappa_ref=kappa_ref))
    f.reset(quaternion=[1, 0, 0, 0])
    up_true = true_r.T @ np.array([0, 0, 1.0])
    theta0 = angle_between(f.rotation.T @ np.array([0, 0, 1.0]), up_true)
    t_end = 5.0 / kappa_ref * 0.5
    n = int(round(t_end / DT))
    for _ in range(n):
        f.update(np.zeros(3), accel)
    theta = angle_between(f.rotation.T @ np.array([0, 0, 1.0]), up_true)
    tau = t_end / math.log(math.tan(theta0 / 2) / math.tan(theta / 2))
    assert tau == pytest.approx(1.0 / kappa_ref, rel=0.01)
    assert f.kappa == pytest.approx(kappa_ref)
    # the estimate converges to the true roll, not elsewhere
    assert abs(f.rpy[0] - math.radians(10.0)) < math.radians(10.0) * math.exp(-2.4)
    assert abs(f.rpy[1]) < 1e-9


def test_imu_noise_and_bias_keep_roll_pitch_error_small():
    """Rocking body with simulator-like IMU errors: white noise (uniform ±0.005 plus gaussian
    0.01) and a 0.002 rad/s gyro bias on each axis. The tilt error stays under 2°; it is set
    by the bias, |b_xy| / κ_ref at steady state."""
    rng = np.random.default_rng(1)
    bias = np.array([0.002, -0.002, 0.002])
    f = OrientationFilter()
    true_q = quaternion_from_rpy(0.05, -0.03, 0.2)
    truth = OrientationFilter(EstimatorConfig(kappa_ref=0.0))  # exact integrator for the truth
    truth.reset(quaternion=true_q)
    f.reset()
    n = 30000
    worst = 0.0
    for k in range(n):
        t = k * DT
        omega = np.array([0.4 * math.sin(2.1 * t), 0.3 * math.cos(1.3 * t), 0.2 * math.sin(0.7 * t)])
        r = truth._rot
        accel = r.T @ G_UP + rng.uniform(-0.005, 0.005, 3) + rng.normal(0.0, 0.01, 3)
        gyro = omega + bias + rng.uniform(-0.005, 0.005, 3) + rng.normal(0.0, 0.01, 3)
        f.update(gyro, accel)
        truth.update(omega, np.zeros(3))
        if k % 10 == 0:
            # tilt error = angle between estimated and true "up" directions in the body frame
            err = angle_between(f._rot[2], truth._rot[2])
            worst = max(worst, err)
    assert math.degrees(worst) < 2.0
    # the bias's steady-state tilt error is |b_xy| / κ_ref (1.62° here); after 3 τ ≈ 95 % of it
    final = math.degrees(angle_between(f._rot[2], truth._rot[2]))
    expected = math.degrees(np.linalg.norm(bias[:2]) / 0.1) * (1.0 - math.exp(-3.0))
    assert final == pytest.approx(expected, abs=0.25)


def test_orientation_bad_input_raises_and_keeps_state():
    f = OrientationFilter()
    f.reset(accel=G_UP)
    q = f.quaternion
    with pytest.raises(ValueError, match="gyro must be finite"):
        f.update([np.nan, 0, 0], G_UP)
    with pytest.raises(ValueError, match="accel must have shape"):
        f.update(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="accel must be finite"):
        f.update(np.zeros(3), [0, np.inf, 9.81])
    np.testing.assert_array_equal(f.quaternion, q)


# ------------------------------------------------------------------------------------------
# Stage 2: linear Kalman filter, eq. (21)–(23)
# ------------------------------------------------------------------------------------------


def _reference_kf_step(x, P, rot, accel, omega, p_rel, v_rel, trust, height, c):
    """Textbook dense KF (eq. 21–23 with the residuals e_p, e_v, e_h), Joseph-form update."""
    dt = c.dt
    A = np.eye(18)
    A[0:3, 3:6] = dt * np.eye(3)
    B = np.zeros((18, 3))
    B[0:3] = 0.5 * dt**2 * np.eye(3)
    B[3:6] = dt * np.eye(3)
    q = np.concatenate(
        [
            np.full(3, c.imu_process_noise_position * dt / 20),
            np.full(3, c.imu_process_noise_velocity * dt * 9.8 / 20),
            np.repeat(
                c.foot_process_noise_position * dt * (1 + (1 - trust) * c.untrusted_process_inflation), 3
            ),
        ]
    )
    u = rot @ accel - np.array([0, 0, c.gravity])
    xm = A @ x + B @ u
    Pm = A @ P @ A.T + np.diag(q)
    C = np.zeros((28, 18))
    z = np.zeros(28)
    r = np.zeros(28)
    for i in range(4):
        C[3 * i : 3 * i + 3, 6 + 3 * i : 9 + 3 * i] = np.eye(3)
        C[3 * i : 3 * i + 3, 0:3] = -np.eye(3)
        z[3 * i : 3 * i + 3] = rot @ p_rel[i]
        r[3 * i : 3 * i + 3] = c.foot_sensor_noise_position
        C[12 + 3 * i : 15 + 3 * i, 3:6] = -np.eye(3)
        z[12 + 3 * i : 15 + 3 * i] = rot @ (np.cross(omega, p_rel[i]) + v_rel[i])
        r[12 + 3 * i : 15 + 3 * i] = c.foot_sensor_noise_velocity * (
            1 + (1 - trust[i]) * c.untrusted_velocity_inflation
        )
        C[24 + i, 8 + 3 * i] = 1.0
        z[24 + i] = height[i]
        r[24 + i] = c.foot_height_sensor_noise * (1 + (1 - trust[i]) * c.untrusted_height_inflation)
    keep = np.ones(28, bool)
    for i in range(4):
        if trust[i] == 0.0:
            keep[12 + 3 * i : 15 + 3 * i] = False
            keep[24 + i] = False
    C, z, r = C[keep], z[keep], r[keep]
    S = C @ Pm @ C.T + np.diag(r)
    K = Pm @ C.T @ np.linalg.inv(S)
    xp = xm + K @ (z - C @ xm)
    IKC = np.eye(18) - K @ C
    Pp = IKC @ Pm @ IKC.T + K @ np.diag(r) @ K.T
    return xp, Pp


def test_kf_step_matches_textbook_dense_kalman_filter():
    rng = np.random.default_rng(7)
    c = EstimatorConfig()
    kf = LinearKalmanFilter(c)
    rot = rot_rpy(0.1, -0.2, 0.9)
    x = np.concatenate(
        [[0.1, 0.2, 0.45], [0.3, -0.1, 0.05], (np.array([0.1, 0.2, 0.45]) + P_REL_NOMINAL @ rot.T).ravel()]
    )
    kf.reset(position=x[0:3], velocity=x[3:6], foot_positions=x[6:].reshape(4, 3))
    P = kf.covariance
    for trust in ([1, 1, 1, 1], [1, 0, 0, 1], [0.3, 0.0, 0.8, 1.0], [0, 0, 0, 0], [1, 1, 1, 1]):
        trust = np.array(trust, float)
        accel = rot.T @ G_UP + rng.normal(0, 0.3, 3)
        omega = rng.normal(0, 0.5, 3)
        p_rel = P_REL_NOMINAL + rng.normal(0, 0.01, (4, 3))
        v_rel = rng.normal(0, 0.2, (4, 3))
        h = rng.uniform(0.0, 0.05, 4)
        kf.update(rot, accel, omega, p_rel, v_rel, trust, h)
        x, P = _reference_kf_step(x, P, rot, accel, omega, p_rel, v_rel, trust, h, c)
        np.testing.assert_allclose(kf.state, x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(kf.covariance, P, rtol=1e-6, atol=1e-9)


def test_the_compiled_tick_views_the_kf_state_where_the_filter_keeps_it():
    """``kalman_views`` of the filter's two flat arrays gives every field of its
    ``KalmanState`` as the same memory in the same shape (a wrong span would have the
    tick step one array while the filter reads another)."""
    from cheetah3_gym.controllers.estimation.kalman import kalman_views

    kf = LinearKalmanFilter(EstimatorConfig())
    views = kalman_views(kf.kernel_state)
    for name in KalmanState._fields:
        mine, theirs = getattr(kf.filter_state, name), getattr(views, name)
        assert theirs.shape == mine.shape and theirs.dtype == mine.dtype, name
        assert theirs.ctypes.data == mine.ctypes.data, name
    assert np.array_equal(views.P, np.eye(18) * EstimatorConfig().initial_covariance)
    assert views.ib[0] == 0 and views.ib[24] == -1


def test_kf_constant_velocity_over_fixed_feet_converges():
    """Body moving at constant velocity over four fixed feet, tilted and yawed; noisy
    kinematics and accelerometer. The KF starts at v = 0 and must find the velocity."""
    rng = np.random.default_rng(2)
    rot = rot_rpy(0.05, -0.04, 0.6)
    v_true = np.array([0.5, -0.2, 0.05])
    p0 = np.array([0.1, 0.2, BODY_HEIGHT])
    feet = p0 + P_REL_NOMINAL @ rot.T
    feet[:, 2] = 0.02
    kf = LinearKalmanFilter()
    kf.reset(position=p0, foot_positions=feet)
    errs_v, errs_p = [], []
    n = 600
    for k in range(1, n + 1):
        p = p0 + v_true * k * DT
        p_rel, v_rel = kinematics(rot, p, v_true, np.zeros(3), feet)
        p_rel = p_rel + rng.normal(0.0, 0.002, (4, 3))
        v_rel = v_rel + rng.normal(0.0, 0.05, (4, 3))
        accel = rot.T @ G_UP + rng.normal(0.0, 0.01, 3)
        kf.update(rot, accel, np.zeros(3), p_rel, v_rel, np.ones(4), np.full(4, 0.02))
        if k > 100:
            errs_v.append(kf.velocity - v_true)
            errs_p.append(kf.position - p)
    errs_v = np.array(errs_v)
    errs_p = np.array(errs_p)
    assert np.max(np.abs(errs_v)) < 0.02
    assert np.sqrt(np.mean(errs_v**2)) < 0.01
    assert np.max(np.abs(errs_p)) < 0.003
    np.testing.assert_allclose(kf.foot_positions, feet, atol=0.003)
    assert kf.measurement_rows == 28


def _flight(trust):
    """0.5 s of consistent stance at 0.2 m/s, then 0.3 s in which the body accelerates but
    the legs claim that the feet keep still relative to the body (inconsistent)."""
    rot = rot_rpy(0.1, 0.05, -0.3)
    kf = LinearKalmanFilter()
    p = np.array([0.0, 0.0, BODY_HEIGHT])
    v = np.array([0.2, 0.0, 0.0])
    feet = p + P_REL_NOMINAL @ rot.T
    feet[:, 2] = 0.02
    kf.reset(position=p, velocity=v)
    for _ in range(500):
        p = p + v * DT
        p_rel, v_rel = kinematics(rot, p, v, np.zeros(3), feet)
        kf.update(rot, rot.T @ G_UP, np.zeros(3), p_rel, v_rel, np.ones(4))
    p_offset = kf.position - p
    for k in range(300):
        a_world = np.array([1.0 * math.sin(5 * k * DT), -0.5, 0.3 * math.cos(3 * k * DT)])
        p = p + v * DT + 0.5 * a_world * DT**2
        v = v + a_world * DT
        kf.update(rot, rot.T @ (a_world + G_UP), np.zeros(3), p_rel, np.zeros((4, 3)), np.full(4, trust))
    return kf, v, p + p_offset


def test_kf_untrusted_feet_follow_integrated_accelerometer():
    """All feet at trust 0 (a flight phase) with kinematics inconsistent with the motion: the
    velocity follows the integrated accelerometer, not the legs."""
    kf, v, p = _flight(trust=0.0)
    assert kf.measurement_rows == 12  # only position rows; velocity and height rows dropped
    np.testing.assert_allclose(kf.velocity, v, atol=2e-3)
    np.testing.assert_allclose(kf.position, p, atol=2e-3)
    # control: the same data with the feet trusted pulls the velocity towards the legs' claim
    kf1, v1, _ = _flight(trust=1.0)
    assert np.linalg.norm(kf1.velocity - v1) > 0.1


def _trot(seed, slip_leg=None, slip_trust=0.0, n=1500, v_body=(0.6, 0.1, 0.0), accel_noise=0.01):
    """Synthetic trot at constant body velocity: diagonal pairs alternate 0.3 s stances;
    swing feet move to their next footholds along an arc (trust 0); stance trust ramps over
    the first and last 20 % of stance. Returns the errors and the filter."""
    rng = np.random.default_rng(seed)
    rot = rot_rpy(0.02, -0.03, 0.4)
    v_body = np.array(v_body)
    p0 = np.array([0.0, 0.0, BODY_HEIGHT])
    hips_world = P_REL_NOMINAL @ rot.T
    hips_world[:, 2] = 0.02 - BODY_HEIGHT
    period = 0.6
    stance = 0.3
    offsets = np.array([0.0, 0.3, 0.3, 0.0])
    feet = p0 + hips_world
    lift = feet.copy()
    kf = LinearKalmanFilter()
    kf.reset(position=p0, foot_positions=feet)
    errs = []
    foot_errs = []
    for k in range(1, n + 1):
        t = k * DT
        p = p0 + v_body * t
        trust = np.zeros(4)
        fvel = np.zeros((4, 3))
        for i in range(4):
            ph = ((t - offsets[i]) % period) / stance  # in [0, 2): < 1 stance, ≥ 1 swing
            if ph < 1.0:
                trust[i] = min(1.0, ph / 0.2, (1.0 - ph) / 0.2)
                lift[i] = feet[i]
            else:
                s = ph - 1.0  # swing progress 0 → 1
                target = p + v_body * (stance / 2 + (1.0 - s) * stance) + hips_world[i]
                target[2] = 0.02
                start = lift[i]
                new = start + (target - start) * (3 * s * s - 2 * s**3)
                new[2] = 0.02 + 0.1 * math.sin(math.pi * s)
                fvel[i] = (new - feet[i]) / DT
                feet[i] = new
            if i == slip_leg and ph < 1.0:
                fvel[i] = np.array([1.0, 0.0, 0.0])
                feet[i] = feet[i] + fvel[i] * DT
                trust[i] = slip_trust
        p_rel, v_rel = kinematics(rot, p, v_body, np.zeros(3), feet, fvel)
        p_rel += rng.normal(0.0, 0.002, (4, 3))
        v_rel += rng.normal(0.0, 0.05, (4, 3))
        accel = rot.T @ G_UP + rng.normal(0.0, accel_noise, 3)
        kf.update(rot, accel, np.zeros(3), p_rel, v_rel, trust)
        if k > 300:
            errs.append(np.concatenate([kf.velocity - v_body, kf.position - p]))
            foot_errs.append(np.linalg.norm(kf.foot_positions - feet, axis=1))
    return np.array(errs), np.array(foot_errs), kf


def test_kf_trot_tracks_velocity_and_swing_feet():
    errs, foot_errs, kf = _trot(seed=3)
    vel_rms = np.sqrt(np.mean(errs[:, :3] ** 2, axis=0))
    assert np.all(vel_rms < 0.015)
    assert np.max(np.abs(errs[:, 3:])) < 0.01
    # swing feet keep tracking the kinematics (the position residual is not inflated; with
    # the MIT code's inflation of 100 instead of 1000 the worst error is ~1.8 cm)
    assert np.max(foot_errs) < 0.015
    assert kf.numerical_resets == 0


def test_kf_covariance_stays_symmetric_positive_definite():
    _, _, kf = _trot(seed=4, n=2000)
    p = kf.covariance
    np.testing.assert_array_equal(p, p.T)
    eig = np.linalg.eigvalsh(p)
    assert eig[0] > 0.0
    np.linalg.cholesky(p)
    # relative (foot − body) uncertainty is small, the absolute x–y position is not observed
    assert p[3, 3] < 1e-3 and p[5, 5] < 1e-3


def test_kf_untrusted_slipping_foot_does_not_corrupt_body():
    """FR slips forward at 1 m/s during its whole stance. Trusted 0 it must not move the body
    estimate; trusted 1 (control) it visibly does."""
    errs0, foot_errs0, _ = _trot(seed=5, slip_leg=0, slip_trust=0.0)
    errs1, _, _ = _trot(seed=5, slip_leg=0, slip_trust=1.0)
    rms0 = np.sqrt(np.mean(errs0[:, 0] ** 2))
    rms1 = np.sqrt(np.mean(errs1[:, 0] ** 2))
    assert rms0 < 0.03
    assert rms1 > 3 * rms0 and rms1 > 0.05
    # the slipping foot's estimate follows it
    assert np.max(foot_errs0[:, 0]) < 0.015


def test_kf_contact_height_per_call_and_height_trust():
    """Front feet on a 0.2 m step. With the right contact heights the body height converges
    from a 5 cm error; assuming flat ground biases it; height_trust 0 leaves it alone."""
    rot = np.eye(3)
    p_true = np.array([0.0, 0.0, 0.6])
    feet = p_true + P_REL_NOMINAL
    feet[:2, 2] = 0.22
    feet[2:, 2] = 0.02
    p_rel, v_rel = kinematics(rot, p_true, np.zeros(3), np.zeros(3), feet)
    heights = feet[:, 2].copy()
    start = p_true + np.array([0.0, 0.0, 0.05])

    def run(contact_height, height_trust=None):
        kf = LinearKalmanFilter()
        kf.reset(position=start)
        for _ in range(200):
            kf.update(rot, G_UP, np.zeros(3), p_rel, v_rel, np.ones(4), contact_height, height_trust)
        return kf

    kf = run(heights)
    assert abs(kf.position[2] - p_true[2]) < 1e-3
    np.testing.assert_allclose(kf.foot_positions, feet, atol=2e-3)
    kf_flat = run(None)
    assert abs(kf_flat.position[2] - p_true[2]) > 0.05
    kf_free = run(heights, np.zeros(4))
    assert kf_free.measurement_rows == 24
    assert abs(kf_free.position[2] - start[2]) < 1e-3


def test_kf_bad_input_raises_and_keeps_state():
    kf = LinearKalmanFilter()
    kf.reset(position=[0, 0, BODY_HEIGHT])
    args = dict(
        R=np.eye(3),
        accel_body=G_UP,
        omega_body=np.zeros(3),
        p_rel_body=P_REL_NOMINAL,
        v_rel_body=np.zeros((4, 3)),
        trust=np.ones(4),
    )
    kf.update(**args)
    x = kf.state
    bad_p = P_REL_NOMINAL.copy()
    bad_p[2, 1] = np.nan
    cases = [
        (dict(p_rel_body=bad_p), "p_rel_body must be finite"),
        (dict(v_rel_body=np.full((4, 3), np.inf)), "v_rel_body must be finite"),
        (dict(accel_body=[0, np.nan, 9.8]), "accel_body must be finite"),
        (dict(omega_body=[0, np.nan, 0]), "omega_body must be finite"),
        (dict(R=np.full((3, 3), np.nan)), "R must be finite"),
        (dict(trust=[1, 1, 1.5, 1]), r"trust must be in \[0, 1\]"),
        (dict(trust=[1, 1, np.nan, 1]), r"trust must be in \[0, 1\]"),
        (dict(p_rel_body=np.zeros((3, 4))), r"p_rel_body must have shape \(4, 3\)"),
        (dict(R=np.eye(4)), r"R must have shape \(3, 3\)"),
    ]
    for change, msg in cases:
        with pytest.raises(ValueError, match=msg):
            kf.update(**{**args, **change})
    with pytest.raises(ValueError, match="contact_height must be finite"):
        kf.update(**args, contact_height=[0.02, np.nan, 0.02, 0.02])
    with pytest.raises(ValueError, match=r"height_trust must be in \[0, 1\]"):
        kf.update(**args, height_trust=[0, 0, -1, 0])
    np.testing.assert_array_equal(kf.state, x)


def test_kf_numerical_failure_resets_safely_and_is_counted():
    kf = LinearKalmanFilter()
    p0 = np.array([0.3, -0.1, BODY_HEIGHT])
    kf.reset(position=p0)
    args = (np.eye(3), G_UP, np.zeros(3), P_REL_NOMINAL, np.zeros((4, 3)), np.ones(4))
    for _ in range(50):
        kf.update(*args)
    kf._P[4, 7] = np.nan  # corrupt the covariance
    kf.update(*args)  # must not raise
    assert kf.numerical_resets == 1
    assert kf.last_failure
    assert np.all(np.isfinite(kf.state)) and np.all(np.isfinite(kf.covariance))
    np.testing.assert_allclose(kf.position, p0, atol=1e-6)
    kf._x[3] = np.inf  # corrupt the state
    kf.update(*args)
    assert kf.numerical_resets == 2
    for _ in range(50):
        kf.update(*args)
    assert kf.numerical_resets == 2
    np.testing.assert_allclose(kf.position, p0, atol=1e-3)
    np.testing.assert_allclose(kf.velocity, 0.0, atol=1e-3)


# ------------------------------------------------------------------------------------------
# Both stages and the ground-truth stand-in
# ------------------------------------------------------------------------------------------


def test_state_estimator_standing_tilted_end_to_end():
    rot = rot_rpy(0.08, -0.05, 0.0)
    p_true = np.array([0.0, 0.0, BODY_HEIGHT])
    feet = p_true + P_REL_NOMINAL @ rot.T
    feet[:, 2] = 0.02
    p_rel, v_rel = kinematics(rot, p_true, np.zeros(3), np.zeros(3), feet)
    est = StateEstimator()
    est.reset(position=[0.0, 0.0, 0.5])  # orientation and feet from the first update
    omega = np.array([0.01, -0.02, 0.03])
    out = None
    for _ in range(300):
        out = est.update(np.zeros(3), rot.T @ G_UP, p_rel, v_rel, np.ones(4))
    out = est.update(omega, rot.T @ G_UP, p_rel, v_rel, np.ones(4), np.full(4, 0.02))
    assert isinstance(out, StateEstimate)
    np.testing.assert_allclose(out.rpy[:2], [0.08, -0.05], atol=1e-4)
    np.testing.assert_allclose(out.rotation, rot, atol=2e-4)
    np.testing.assert_allclose(out.position, p_true, atol=2e-3)
    np.testing.assert_allclose(out.velocity, 0.0, atol=0.01)
    np.testing.assert_allclose(out.foot_positions, feet, atol=3e-3)
    np.testing.assert_allclose(out.omega_body, omega)
    np.testing.assert_allclose(out.omega_world, out.rotation @ omega)
    np.testing.assert_allclose(out.acceleration_world, 0.0, atol=1e-3)
    np.testing.assert_allclose(rotation_from_quaternion(out.quaternion), out.rotation, atol=1e-12)
    assert est.numerical_resets == 0
    # outputs are copies
    out.position[:] = 99.0
    assert np.all(est.kf.position < 10.0)


def test_state_estimator_nan_sensor_input_raises_value_error():
    est = StateEstimator()
    est.reset(accel=G_UP, position=[0, 0, BODY_HEIGHT], p_rel_body=P_REL_NOMINAL)
    est.update(np.zeros(3), G_UP, P_REL_NOMINAL, np.zeros((4, 3)), np.ones(4))
    q = est.orientation.quaternion
    x = est.kf.state
    with pytest.raises(ValueError, match="gyro must be finite"):
        est.update([0, 0, np.nan], G_UP, P_REL_NOMINAL, np.zeros((4, 3)), np.ones(4))
    with pytest.raises(ValueError, match="accel must be finite"):
        est.update(np.zeros(3), [np.nan, 0, 9.81], P_REL_NOMINAL, np.zeros((4, 3)), np.ones(4))
    bad = np.zeros((4, 3))
    bad[1, 1] = np.nan
    with pytest.raises(ValueError, match="v_rel_body must be finite"):
        est.update(np.zeros(3), G_UP, P_REL_NOMINAL, bad, np.ones(4))
    with pytest.raises(ValueError, match=r"trust must have shape \(4,\)"):
        est.update(np.zeros(3), G_UP, P_REL_NOMINAL, np.zeros((4, 3)), np.ones(3))
    # nothing changed in either stage
    np.testing.assert_array_equal(est.orientation.quaternion, q)
    np.testing.assert_array_equal(est.kf.state, x)


def test_ground_truth_estimator_returns_what_it_was_given():
    gt = GroundTruthEstimator()
    args = (np.zeros(3), G_UP, P_REL_NOMINAL, np.zeros((4, 3)), np.ones(4))
    with pytest.raises(RuntimeError, match="set_truth"):
        gt.update(*args)
    q = quaternion_from_rpy(0.1, -0.2, 0.7)
    r = rotation_from_quaternion(q)
    p = np.array([1.0, 2.0, 0.45])
    w = np.array([0.1, 0.2, -0.3])
    gt.set_truth(p, [0.5, 0.0, 0.0], q, w)
    gt.set_truth(p, [0.5, 0.01, 0.0], q, w)
    out = gt.update(
        np.array([5.0, 5.0, 5.0]), np.array([1.0, 2.0, 3.0]), P_REL_NOMINAL, np.ones((4, 3)), np.zeros(4)
    )
    np.testing.assert_array_equal(out.position, p)
    np.testing.assert_array_equal(out.velocity, [0.5, 0.01, 0.0])
    np.testing.assert_allclose(out.quaternion, q)
    np.testing.assert_allclose(out.rotation, r, atol=1e-14)
    np.testing.assert_allclose(out.rpy, [0.1, -0.2, 0.7], atol=1e-12)
    np.testing.assert_array_equal(out.omega_body, w)
    np.testing.assert_allclose(out.omega_world, r @ w)
    np.testing.assert_allclose(out.foot_positions, p + P_REL_NOMINAL @ r.T)
    np.testing.assert_allclose(out.acceleration_world, [0.0, 10.0, 0.0])
    feet = np.arange(12.0).reshape(4, 3)
    gt.set_truth(p, [0, 0, 0], q, w, foot_positions=feet, acceleration_world=[0, 0, 1.0])
    out = gt.update(*args)
    np.testing.assert_array_equal(out.foot_positions, feet)
    np.testing.assert_array_equal(out.acceleration_world, [0, 0, 1.0])
    with pytest.raises(ValueError, match="quaternion must be finite"):
        gt.set_truth(p, [0, 0, 0], [np.nan, 0, 0, 0], w)
    with pytest.raises(ValueError, match="p_rel_body must be finite"):
        gt.update(np.zeros(3), G_UP, np.full((4, 3), np.nan), np.zeros((4, 3)), np.ones(4))
    gt.reset()
    with pytest.raises(RuntimeError, match="set_truth"):
        gt.update(*args)


def test_the_estimate_of_a_record_names_its_slices_as_the_record_is_written():
    """Each field a view of its slice of the record (write_estimate_record's layout)."""
    record = np.arange(float(ESTIMATE_RECORD_SIZE))
    e = estimate_from_record(record)
    expected = {
        "position": record[0:3],
        "velocity": record[3:6],
        "rotation": record[6:15].reshape(3, 3),
        "quaternion": record[15:19],
        "rpy": record[19:22],
        "omega_world": record[22:25],
        "omega_body": record[25:28],
        "foot_positions": record[28:40].reshape(4, 3),
        "acceleration_world": record[40:43],
    }
    assert list(vars(e)) == list(expected)
    for name, value in expected.items():
        field = getattr(e, name)
        assert field.shape == value.shape and np.array_equal(field, value), name
        assert np.shares_memory(field, record), name
