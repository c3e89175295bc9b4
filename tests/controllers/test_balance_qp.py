"""Tests of the balance controller (paper eq. 1–4): SO(3) maps, the eq. (1) matrix, the QP's
optimality and constraints, a closed loop on a rigid body, and failure handling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from cheetah3_gym.controllers.balance_qp import (
    BALANCE_TICK_LAYOUT,
    BALANCE_TICK_SIZE,
    SOLVERS,
    BalanceConfig,
    BalanceController,
    BalanceSolution,
    _layout_views,
    _tick_views,
    skew,
    so3_exp,
    so3_log,
    wrench_matrix,
)
from cheetah3_gym.controllers.locomotion_config import LocomotionConfig
from cheetah3_gym.controllers.qp.active_set_balance import ActiveSetBalance
from cheetah3_gym.controllers.qp.osqp_balance import OSQPBalance
from cheetah3_gym.controllers.support_polygon import SupportPolygon
from cheetah3_gym.plant.rotations import rotation_from_rpy

G = 9.81
# Feet below the hips of a standing robot, CoM 0.45 m above the ground (legs FR, FL, HR, HL).
FEET_XY = np.array([[0.3, -0.173], [0.3, 0.173], [-0.3, -0.173], [-0.3, 0.173]])
R_STAND = np.column_stack([FEET_XY, np.full(4, -0.45)])
ALL = np.ones(4, dtype=bool)


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# ------------------------------------------------------------------------------ SO(3) helpers
def test_so3_exp_known_answers():
    np.testing.assert_allclose(so3_exp([0.3, 0.0, 0.0]), rot_x(0.3), atol=1e-15)
    np.testing.assert_allclose(so3_exp([0.0, 0.0, -1.2]), rot_z(-1.2), atol=1e-15)
    np.testing.assert_array_equal(so3_exp(np.zeros(3)), np.eye(3))
    # Small angle: R ≈ I + [w]× to second order.
    w = np.array([1e-6, -2e-6, 3e-6])
    np.testing.assert_allclose(so3_exp(w), np.eye(3) + skew(w), atol=1e-11)


def test_so3_log_known_answers():
    np.testing.assert_allclose(so3_log(rot_z(0.3)), [0, 0, 0.3], atol=1e-15)
    np.testing.assert_allclose(so3_log(rot_x(-2.0)), [-2.0, 0, 0], atol=1e-14)
    np.testing.assert_array_equal(so3_log(np.eye(3)), np.zeros(3))
    # Small angle: log(I + [w]×) = w to first order, accurate to ~1e-16 relative.
    w = np.array([3e-9, -1e-9, 2e-9])
    np.testing.assert_allclose(so3_log(so3_exp(w)), w, rtol=1e-7, atol=0)
    # Exactly π about each axis: ±π e_k.
    for k in range(3):
        R = -np.eye(3)
        R[k, k] = 1.0
        w = so3_log(R)
        e = np.zeros(3)
        e[k] = math.pi
        assert np.allclose(np.abs(w), e, atol=1e-12), w


def test_so3_log_exp_round_trip_including_near_pi():
    rng = np.random.default_rng(0)
    angles = np.concatenate(
        [rng.uniform(0, math.pi, 200), math.pi - np.logspace(-12, -1, 60), np.logspace(-12, -1, 40)]
    )
    for theta in angles:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = theta * axis
        w_back = so3_log(so3_exp(w))
        if theta < math.pi - 1e-6:
            np.testing.assert_allclose(w_back, w, atol=1e-9)
        # At and very near π the logarithm is ill-conditioned (±π k); the rotation must agree.
        np.testing.assert_allclose(so3_exp(w_back), so3_exp(w), atol=1e-12)
    # Independent check against scipy's rotation vectors.
    for seed in range(20):
        rot = Rotation.random(random_state=seed)
        np.testing.assert_allclose(so3_log(rot.as_matrix()), rot.as_rotvec(), atol=1e-12)


def test_so3_log_of_slightly_non_orthonormal_matrix_is_finite():
    R = np.diag([1.0, -1.0, -1.0]) + 1e-7 * np.random.default_rng(1).normal(size=(3, 3))
    w = so3_log(R)
    assert np.all(np.isfinite(w))
    assert abs(np.linalg.norm(w) - math.pi) < 1e-5


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(2)
    v, w = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w), atol=1e-15)


# ------------------------------------------------------------------------------ eq. (1)
def test_wrench_matrix_matches_explicit_cross_products():
    rng = np.random.default_rng(3)
    r = rng.normal(size=(4, 3))
    F = rng.normal(size=(4, 3)) * 100
    A = wrench_matrix(r)
    expected = np.concatenate([F.sum(axis=0), np.cross(r, F).sum(axis=0)])
    np.testing.assert_allclose(A @ F.reshape(12), expected, atol=1e-12)
    for i in range(4):
        np.testing.assert_array_equal(A[:3, 3 * i : 3 * i + 3], np.eye(3))
        np.testing.assert_allclose(A[3:, 3 * i : 3 * i + 3], skew(r[i]), atol=0)


def test_desired_wrench_uses_world_frame_inertia():
    ctrl = BalanceController()
    R = so3_exp([0.2, -0.4, 1.1])
    acc = np.array([0.1, -0.2, 0.3, 1.0, 2.0, -3.0])
    b = ctrl.desired_wrench(acc, R)
    I_world = R @ np.diag([0.35, 2.1, 2.1]) @ R.T
    np.testing.assert_allclose(b[:3], 45.0 * (acc[:3] + [0, 0, G]), atol=1e-12)
    np.testing.assert_allclose(b[3:], I_world @ acc[3:], atol=1e-12)


# ------------------------------------------------------------------------------ eq. (2)
def test_desired_dynamics_pd_known_answers():
    ctrl = BalanceController()
    z = np.zeros(3)
    acc = ctrl.desired_dynamics(
        [0.0, 0.0, 0.44], [0.1, 0, 0], np.eye(3), z, [0.01, 0, 0.45], z, np.eye(3), [0, 0, 0.2]
    )
    np.testing.assert_allclose(acc[:3], [50 * 0.01 - 10 * 0.1, 0.0, 50 * 0.01], atol=1e-12)
    np.testing.assert_allclose(acc[3:], [0.0, 0.0, 10 * 0.2], atol=1e-12)
    # Feedforward: (3,) adds to the linear part, (6,) to both.
    acc_ff = ctrl.desired_dynamics(z, z, np.eye(3), z, z, z, np.eye(3), z, acc_ff=[1.0, 2.0, 3.0])
    np.testing.assert_allclose(acc_ff, [1, 2, 3, 0, 0, 0], atol=1e-15)
    acc_ff6 = ctrl.desired_dynamics(z, z, np.eye(3), z, z, z, np.eye(3), z, acc_ff=np.arange(6.0))
    np.testing.assert_allclose(acc_ff6, np.arange(6.0), atol=1e-15)


def test_orientation_gains_act_in_the_body_frame():
    """Heading 90°: a body roll error must use the roll gain (300) about the body x axis,
    which points along world y; a world-frame gain would use the pitch gain (200)."""
    ctrl = BalanceController()
    z = np.zeros(3)
    R = rot_z(math.pi / 2)
    R_des = R @ rot_x(0.01)  # 0.01 rad of roll in the body frame
    acc = ctrl.desired_dynamics(z, z, R, z, z, z, R_des, z)
    np.testing.assert_allclose(acc[3:], [0.0, 300 * 0.01, 0.0], atol=1e-12)
    # Damping: body-x rate error along world y uses kd_roll = 20.
    acc = ctrl.desired_dynamics(z, z, R, [0.0, -0.5, 0.0], z, z, R, z)
    np.testing.assert_allclose(acc[3:], [0.0, 20 * 0.5, 0.0], atol=1e-12)


# ------------------------------------------------------------------------------ eq. (4)
def _check_constraints(sol: BalanceSolution, contacts, cfg: BalanceConfig):
    F = sol.forces
    assert F.shape == (4, 3)
    for i in range(4):
        if contacts[i]:
            assert cfg.f_min <= F[i, 2] <= cfg.f_max
            assert abs(F[i, 0]) <= cfg.mu * F[i, 2]
            assert abs(F[i, 1]) <= cfg.mu * F[i, 2]
        else:
            assert np.all(F[i] == 0.0), F[i]


@pytest.mark.parametrize("solver", SOLVERS)
def test_standing_at_rest_supports_the_weight(solver):
    ctrl = BalanceController(BalanceConfig(solver=solver))
    for _ in range(5):
        sol = ctrl.solve(np.zeros(6), R_STAND, ALL, np.eye(3))
    assert sol.success and sol.status == "solved"
    assert isinstance(ctrl.backend, {"active_set": ActiveSetBalance, "osqp": OSQPBalance}[solver])
    total = sol.forces.sum(axis=0)
    # α shortens the vertical force by α / (S_z σ²) = 0.01 / 40 of the weight (0.11 N).
    assert abs(total[2] - 45.0 * G) < 0.3
    np.testing.assert_allclose(total[:2], 0.0, atol=1e-3)
    np.testing.assert_allclose(sol.forces[:, 2], 45.0 * G / 4, atol=0.2)
    assert np.all(np.abs(sol.wrench_residual[:3]) < 0.3)
    assert np.all(np.abs(sol.wrench_residual[3:]) < 0.05)
    np.testing.assert_allclose(
        sol.wrench_residual, wrench_matrix(R_STAND) @ sol.forces.reshape(12) - sol.wrench_des, atol=1e-9
    )


def _reference_qp(A, b, cfg: BalanceConfig, contacts, f_prev):
    """Eq. (4) solved by SLSQP, independently of the OSQP formulation."""
    S = np.asarray(cfg.S)

    def cost(F):
        e = A @ F - b
        return e @ (S * e) + cfg.alpha * F @ F + cfg.beta * (F - f_prev) @ (F - f_prev)

    def grad(F):
        e = A @ F - b
        return 2 * A.T @ (S * e) + 2 * cfg.alpha * F + 2 * cfg.beta * (F - f_prev)

    cons, bounds = [], []
    for i in range(4):
        x, y, z = 3 * i, 3 * i + 1, 3 * i + 2
        if contacts[i]:
            for k in (x, y):
                for sgn in (1.0, -1.0):
                    row = np.zeros(12)
                    row[z], row[k] = cfg.mu, -sgn
                    cons.append({"type": "ineq", "fun": lambda F, r=row: r @ F, "jac": lambda F, r=row: r})
            bounds += [(None, None), (None, None), (cfg.f_min, cfg.f_max)]
        else:
            bounds += [(0.0, 0.0)] * 3
    x0 = np.tile([0.0, 0.0, 100.0], 4) * np.repeat(np.asarray(contacts, float), 3)
    res = minimize(
        cost,
        x0,
        jac=grad,
        bounds=bounds,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    return res.x, cost(res.x), cost


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("contacts", [(1, 1, 1, 1), (1, 0, 0, 1), (0, 1, 1, 0), (1, 1, 1, 0)])
def test_qp_matches_an_independent_solver_and_meets_constraints(contacts, solver):
    cfg = BalanceConfig(solver=solver)
    ctrl = BalanceController(cfg)
    rng = np.random.default_rng(sum(contacts) + 10 * contacts[0])
    contacts = np.array(contacts, dtype=bool)
    for _trial in range(6):
        r = R_STAND + rng.normal(scale=0.03, size=(4, 3))
        acc = rng.normal(size=6) * np.array([1.0, 1.0, 2.0, 5.0, 5.0, 5.0])
        f_prev = ctrl.previous_forces.reshape(12)
        sol = ctrl.solve(acc, r, contacts, np.eye(3))
        assert sol.success, sol.status
        _check_constraints(sol, contacts, cfg)
        A = wrench_matrix(r)
        F_ref, cost_ref, cost = _reference_qp(A, sol.wrench_des, cfg, contacts, f_prev)
        # Same optimum: the cost agrees to well under 0.1 % and the forces to under 1 N.
        assert cost(sol.forces.reshape(12)) <= cost_ref * (1 + 1e-3) + 1e-3
        np.testing.assert_allclose(sol.forces.reshape(12), F_ref, atol=1.0)


def test_two_diagonal_feet_give_a_feasible_supporting_solution():
    cfg = BalanceConfig()
    ctrl = BalanceController(cfg)
    contacts = np.array([True, False, False, True])  # FR and HL, a trot pair
    for _ in range(3):
        sol = ctrl.solve(np.zeros(6), R_STAND, contacts, np.eye(3))
    assert sol.success, sol.status
    _check_constraints(sol, contacts, cfg)
    # The CoM lies on the FR–HL diagonal, so the weight can be carried exactly.
    assert abs(sol.forces[:, 2].sum() - 45.0 * G) < 0.5
    assert np.all(np.abs(sol.wrench_residual[3:]) < 0.05)


@pytest.mark.parametrize("solver", SOLVERS)
def test_contact_switching_updates_bounds_both_ways(solver):
    cfg = BalanceConfig(solver=solver)
    ctrl = BalanceController(cfg)
    sequence = [
        ALL,
        np.array([0, 1, 1, 0], bool),
        np.array([1, 0, 0, 1], bool),
        ALL,
        np.array([0, 0, 0, 0], bool),
        ALL,
    ]
    for contacts in sequence:
        sol = ctrl.solve(np.array([0.2, -0.1, 0.0, 0.5, -0.3, 0.2]), R_STAND, contacts, np.eye(3))
        assert sol.success, sol.status
        _check_constraints(sol, contacts, cfg)
    assert np.all(sol.forces[:, 2] > 50.0)


@pytest.mark.parametrize("solver", SOLVERS)
def test_friction_and_force_limits_bind_when_asked_for_too_much(solver):
    cfg = BalanceConfig(solver=solver)
    ctrl = BalanceController(cfg)
    # 3 g sideways: the pyramid must cap the tangential forces at μ f_z.
    sol = ctrl.solve(np.array([30.0, 0, 0, 0, 0, 0]), R_STAND, ALL, np.eye(3))
    assert sol.success
    _check_constraints(sol, ALL, cfg)
    np.testing.assert_allclose(np.abs(sol.forces[:, 0]), cfg.mu * sol.forces[:, 2], rtol=1e-3)
    # 5 g upwards: every foot at f_max.
    sol = ctrl.solve(np.array([0, 0, 50.0, 0, 0, 0]), R_STAND, ALL, np.eye(3))
    np.testing.assert_allclose(sol.forces[:, 2], cfg.f_max, atol=0.01)


@pytest.mark.parametrize("solver", SOLVERS)
def test_same_inputs_give_bitwise_identical_outputs(solver):
    rng = np.random.default_rng(7)
    inputs = [
        (
            rng.normal(size=6),
            R_STAND + rng.normal(scale=0.02, size=(4, 3)),
            rng.integers(0, 2, size=4).astype(bool),
        )
        for _ in range(50)
    ]
    runs = []
    for _ in range(2):
        ctrl = BalanceController(BalanceConfig(solver=solver))
        runs.append(np.array([ctrl.solve(a, r, c, np.eye(3)).forces for a, r, c in inputs]))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("solver", SOLVERS)
def test_reset_forgets_the_previous_solution(solver):
    ctrl = BalanceController(BalanceConfig(solver=solver))
    first = ctrl.solve(np.zeros(6), R_STAND, ALL, np.eye(3)).forces
    for _ in range(3):
        ctrl.solve(np.array([1.0, 0, 0, 0, 0, 0]), R_STAND, ALL, np.eye(3))
    assert np.any(ctrl.previous_forces != 0)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.previous_forces, 0.0)
    np.testing.assert_allclose(ctrl.solve(np.zeros(6), R_STAND, ALL, np.eye(3)).forces, first, atol=0.02)


# ------------------------------------------------------------------------------ closed loop
def _simulate(ctrl, p, R, p_des, R_des, steps, dt=1e-3, contacts=ALL):
    """Single rigid body (m = 45 kg, I = diag(0.35, 2.1, 2.1)), feet pinned at FEET_XY on
    z = 0, nonlinear Newton–Euler dynamics, semi-implicit Euler with the exponential map."""
    m, inertia = 45.0, np.diag([0.35, 2.1, 2.1])
    I_inv = np.linalg.inv(inertia)
    feet = np.column_stack([FEET_XY, np.zeros(4)])
    v, w_body = np.zeros(3), np.zeros(3)
    z = np.zeros(3)
    history = []
    for _ in range(steps):
        sol = ctrl.compute(p, v, R, R @ w_body, p_des, z, R_des, z, feet - p, contacts)
        assert sol.success, sol.status
        F = sol.forces
        a = F.sum(axis=0) / m - np.array([0, 0, G])
        tau_body = R.T @ np.cross(feet - p, F).sum(axis=0)
        w_dot = I_inv @ (tau_body - np.cross(w_body, inertia @ w_body))
        v = v + dt * a
        p = p + dt * v
        w_body = w_body + dt * w_dot
        R = R @ so3_exp(w_body * dt)
        history.append((p.copy(), so3_log(R_des.T @ R)))
    return p, R, v, w_body, history


@pytest.mark.parametrize("yaw", [0.0, 1.2])
def test_closed_loop_rigid_body_converges_to_target(yaw):
    ctrl = BalanceController()
    R_des = rot_z(yaw)
    p_des = np.array([0.0, 0.0, 0.45])
    p0 = p_des + np.array([0.0, 0.02, -0.03])  # 3 cm low, 2 cm sideways
    R0 = R_des @ rot_x(math.radians(5.0))  # 5° of roll
    p, R, v, w, hist = _simulate(ctrl, p0, R0, p_des, R_des, steps=2500)
    # Height sags by α's 0.05 mm at most; everything else converges to the target.
    assert np.linalg.norm(p - p_des) < 2e-4, p - p_des
    assert np.linalg.norm(so3_log(R_des.T @ R)) < math.radians(0.02)
    assert np.linalg.norm(v) < 1e-3 and np.linalg.norm(w) < 1e-3
    # Well damped: the roll never overshoots by more than 20 % of the initial 5°.
    rolls = np.array([h[1][0] for h in hist])
    assert rolls.min() > -math.radians(1.0)
    # Half a second in, most of the 3 cm height error is gone.
    assert abs(hist[500][0][2] - 0.45) < 0.005


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("solver", SOLVERS)
def test_nan_and_bad_shapes_raise_value_error(solver):
    ctrl = BalanceController(BalanceConfig(solver=solver))
    z = np.zeros(3)
    bad = np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="acc_des"):
        ctrl.solve(bad, R_STAND, ALL, np.eye(3))
    r_bad = R_STAND.copy()
    r_bad[2, 1] = np.inf
    with pytest.raises(ValueError, match="r_feet"):
        ctrl.solve(np.zeros(6), r_bad, ALL, np.eye(3))
    with pytest.raises(ValueError, match="r_feet has shape"):
        ctrl.solve(np.zeros(6), R_STAND[:3], ALL, np.eye(3))
    with pytest.raises(ValueError, match="contacts"):
        ctrl.solve(np.zeros(6), R_STAND, [1, 1, 1], np.eye(3))
    with pytest.raises(ValueError, match="contacts"):
        ctrl.solve(np.zeros(6), R_STAND, [1, 2, 1, 0], np.eye(3))
    with pytest.raises(ValueError, match="R = "):
        ctrl.solve(np.zeros(6), R_STAND, ALL, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="b_d"):
        ctrl.solve_wrench(bad, R_STAND, ALL)
    with pytest.raises(ValueError, match="omega_world"):
        ctrl.desired_dynamics(z, z, np.eye(3), [np.nan, 0, 0], z, z, np.eye(3), z)
    with pytest.raises(ValueError, match="R_des"):
        ctrl.desired_dynamics(z, z, np.eye(3), z, z, z, np.eye(2), z)
    with pytest.raises(ValueError, match="acc_ff"):
        ctrl.desired_dynamics(z, z, np.eye(3), z, z, z, np.eye(3), z, acc_ff=[1.0, 2.0])
    with pytest.raises(ValueError, match="p_c "):
        ctrl.compute([0, 0, np.nan], z, np.eye(3), z, z, z, np.eye(3), z, R_STAND, ALL)
    # The controller stays usable after rejected input.
    assert ctrl.solve(np.zeros(6), R_STAND, ALL, np.eye(3)).success


def test_config_validation():
    with pytest.raises(ValueError, match="f_min"):
        BalanceConfig(f_min=600.0)
    with pytest.raises(ValueError, match="BalanceConfig.S"):
        BalanceConfig(S=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="alpha"):
        BalanceConfig(alpha=0.0)
    with pytest.raises(ValueError, match="max_iter"):
        BalanceConfig(max_iter=0)
    with pytest.raises(ValueError, match="config"):
        BalanceController(config={"mass": 45.0})
    with pytest.raises(
        ValueError, match=r"BalanceConfig.solver = 'qpoases': expected one of \('active_set', 'osqp'\)"
    ):
        BalanceConfig(solver="qpoases")
    with pytest.raises(ValueError, match=r"balance_solver = 'gurobi': expected 'auto' or one of"):
        LocomotionConfig(balance_solver="gurobi")


def test_the_stack_picks_the_active_set_for_the_qp_controller_only():
    """``balance_solver="auto"``: the QP controller solves eq. (4) by the active set; the MPC
    keeps OSQP for its limb motions and fallbacks (its trajectories unchanged); an explicit
    choice applies to both, and a changed controller re-resolves "auto"."""
    assert BalanceConfig().solver == "active_set"
    assert LocomotionConfig().balance.solver == "osqp"
    qp = LocomotionConfig(controller="qp")
    assert qp.balance.solver == "active_set"
    assert qp.replace(controller="mpc").balance.solver == "osqp"
    assert LocomotionConfig(balance_solver="active_set").balance.solver == "active_set"
    assert LocomotionConfig(controller="qp", balance_solver="osqp").balance.solver == "osqp"
    # The other balance options pass through.
    cfg = LocomotionConfig(controller="qp", balance=BalanceConfig(mu=0.4, solver="osqp"))
    assert cfg.balance.mu == 0.4 and cfg.balance.solver == "active_set"


# ------------------------------------------------------------------------------ solver failure
def test_iteration_cap_gives_success_false_and_safe_forces():
    cfg = BalanceConfig(solver="osqp", max_iter=1, eps_abs=1e-12, eps_rel=0.0, check_termination=1)
    ctrl = BalanceController(cfg)
    contacts = np.array([1, 0, 0, 1], bool)
    sol = ctrl.solve(np.zeros(6), R_STAND, contacts, np.eye(3))
    assert not sol.success
    assert "maximum iterations" in sol.status
    assert np.all(np.isfinite(sol.forces))
    _check_constraints(sol, contacts, cfg)
    # Fallback: the desired net force split over the stance feet.
    np.testing.assert_allclose(sol.forces[[0, 3], 2], 45.0 * G / 2, rtol=1e-12)


def test_solver_exception_is_caught_and_the_controller_recovers(monkeypatch):
    ctrl = BalanceController(BalanceConfig(solver="osqp"))
    ok = ctrl.solve(np.zeros(6), R_STAND, ALL, np.eye(3))
    assert ok.success

    class Broken:
        def __getattr__(self, name):
            raise RuntimeError("injected failure")

    backend = ctrl.backend
    saved_raw, saved_osqp = backend._raw, backend._osqp
    monkeypatch.setattr(backend, "_raw", Broken())
    monkeypatch.setattr(backend, "_osqp", Broken())
    sol = ctrl.solve(np.zeros(6), R_STAND, ALL, np.eye(3))
    assert not sol.success and "injected failure" in sol.status
    assert np.all(np.isfinite(sol.forces))
    monkeypatch.setattr(backend, "_raw", saved_raw)
    monkeypatch.setattr(backend, "_osqp", saved_osqp)
    sol = ctrl.solve(np.zeros(6), R_STAND, np.array([1, 0, 0, 1], bool), np.eye(3))
    assert sol.success
    _check_constraints(sol, [1, 0, 0, 1], ctrl.config)


def test_public_osqp_path_gives_the_same_answer():
    """The fast path calls OSQP's extension object directly; the public API must agree."""
    a, b = (BalanceController(BalanceConfig(solver="osqp")) for _ in range(2))
    b.backend._raw = None
    rng = np.random.default_rng(5)
    for _ in range(10):
        acc = rng.normal(size=6)
        contacts = rng.integers(0, 2, size=4).astype(bool)
        fa = a.solve(acc, R_STAND, contacts, np.eye(3)).forces
        fb = b.solve(acc, R_STAND, contacts, np.eye(3)).forces
        np.testing.assert_array_equal(fa, fb)


# ------------------------------------------------------------------------------ active set
def _random_balance_qps(seed: int, count: int):
    """Eq. (4) problems as the controller assembles them: random lever arms, wrenches from
    gentle to beyond the constraints, previous forces, and every contact pattern in turn.
    Yields (Px, q, mask, A, b, f_prev) with the controller's own ``Px``, ``q``."""
    rng = np.random.default_rng(seed)
    spread = np.array([150.0, 150.0, 300.0, 40.0, 40.0, 20.0])  # N, N·m
    osqp_ctrl = BalanceController(BalanceConfig(solver="osqp"))
    for k in range(count):
        mask = k % 16
        r = R_STAND + rng.normal(scale=0.05, size=(4, 3))
        scale = rng.choice([0.3, 1.0, 4.0])  # the largest ones hit the pyramid and f_max
        b = np.array([0.0, 0.0, 45.0 * G, 0.0, 0.0, 0.0]) + scale * rng.normal(size=6) * spread
        f_prev = rng.uniform(0.0, 150.0, size=12)
        osqp_ctrl._f_prev[:] = f_prev
        osqp_ctrl.solve_wrench(b, r, [mask >> i & 1 for i in range(4)])  # assembles Px, q
        yield osqp_ctrl._Px.copy(), osqp_ctrl._q.copy(), mask, wrench_matrix(r), b, f_prev


def _cost(F, A, b, cfg, f_prev):
    """Eq. (4)'s objective."""
    e = A @ F - b
    return e @ (np.asarray(cfg.S) * e) + cfg.alpha * F @ F + cfg.beta * (F - f_prev) @ (F - f_prev)


def test_active_set_gives_osqps_optimum_on_random_problems_with_exact_constraints():
    """A seeded sweep over all 16 contact patterns: the active set's forces are OSQP's
    (solved to 1e-8) within OSQP's tolerance, never costlier, the friction pyramid and the
    normal-force bounds hold to the kernel's 5e-7 N tolerance before any projection, and
    swing feet get exactly 0."""
    cfg = BalanceConfig()
    act = ActiveSetBalance(mu=cfg.mu, f_min=cfg.f_min, f_max=cfg.f_max, max_iter=cfg.max_iter)
    bound = binding = 0
    for Px, q, mask, A, b, f_prev in _random_balance_qps(seed=11, count=160):
        tight = OSQPBalance(
            mu=cfg.mu,
            f_min=cfg.f_min,
            f_max=cfg.f_max,
            eps_abs=1e-8,
            eps_rel=1e-8,
            max_iter=100000,
            check_termination=10,
        )
        ref = tight.solve(Px, q, mask)
        res = act.solve(Px, q, mask)
        assert ref.found and res.found, (ref.status, res.status)
        assert res.status == "solved"
        x = res.x
        stance = np.array([mask >> i & 1 for i in range(4)], bool)
        F = x.reshape(4, 3)
        assert np.all(F[~stance] == 0.0)
        tol = 5e-7
        fz = F[stance, 2]
        assert np.all(fz >= cfg.f_min - tol) and np.all(fz <= cfg.f_max + tol)
        assert np.all(np.abs(F[stance, :2]) <= cfg.mu * fz[:, None] + tol)
        # OSQP's forces agree to within its tolerance (scaled by the force magnitude).
        np.testing.assert_allclose(x, ref.x, rtol=0, atol=1e-5 * max(1.0, np.abs(ref.x).max()))
        c_ref = _cost(ref.x, A, b, cfg, f_prev)
        assert _cost(x, A, b, cfg, f_prev) <= c_ref + 1e-6 * abs(c_ref)
        bound += res.iterations > 0
        binding += stance.any() and np.any(
            (np.abs(np.abs(F[stance, :2]) - cfg.mu * fz[:, None]) < 1e-6)
            | (np.abs(fz - cfg.f_max) < 1e-6)[:, None]
            | (np.abs(fz - cfg.f_min) < 1e-6)[:, None]
        )
    # The sweep exercises the constraints, not only unconstrained optima.
    assert bound >= 40 and binding >= 40, (bound, binding)


def test_controllers_compiled_tick_equals_the_backends_solve():
    """``BalanceController``'s active-set tick (assembly, solve and projection in one
    compiled call) gives the forces of ``ActiveSetBalance.solve`` on the same ``Px``, ``q``,
    bit for bit, and ``compute_trusted`` those of ``compute``."""
    ctrl = BalanceController()
    cfg = ctrl.config
    act = ActiveSetBalance(mu=cfg.mu, f_min=cfg.f_min, f_max=cfg.f_max, max_iter=cfg.max_iter)
    twin = BalanceController()
    rng = np.random.default_rng(3)
    for k in range(40):
        contacts = (
            np.array([k >> i & 1 for i in range(4)], bool) if k < 16 else rng.integers(0, 2, 4).astype(bool)
        )
        acc = rng.normal(size=6) * [2, 2, 4, 10, 10, 10]
        sol = ctrl.solve(acc, R_STAND, contacts, np.eye(3))
        res = act.solve(ctrl._Px, ctrl._q, int(np.dot(contacts, [1, 2, 4, 8])))
        assert sol.success and res.found and sol.status == res.status == "solved"
        assert sol.iterations == res.iterations
        # The solve is inside the constraints to 5e-7 N; the projection moves it that far at most.
        np.testing.assert_allclose(sol.forces.reshape(12), res.x, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(ctrl.previous_forces, sol.forces)
        p, v, w = rng.normal(size=3) * 0.02 + [0, 0, 0.45], rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.2
        R = so3_exp(rng.normal(size=3) * 0.1)
        args = (p, v, R, w, np.array([0, 0, 0.45]), np.zeros(3), np.eye(3), np.zeros(3), R_STAND, contacts)
        a = twin.compute_trusted(*args)
        twin._f_prev[:] = 0.0
        b = twin.compute(*args)
        twin._f_prev[:] = 0.0
        np.testing.assert_array_equal(a.forces, b.forces)
        np.testing.assert_array_equal(a.wrench_residual, b.wrench_residual)


def test_the_compiled_tick_gives_the_python_stages_forces_bit_for_bit():
    """``tick_forces`` (support polygon, targets, eq. 2-4 in one compiled call) gives, tick
    after tick (F_prev carried), the forces, F_prev and polygon of the Python stages it
    replaces: ``SupportPolygon.update``, the desired CoM (the polygon's, or its mean with
    the reference when moving), ``rotation_from_rpy`` and ``compute_trusted``; with a
    constraint binding, a capped solve's fallback, and a non-finite input refused (None,
    nothing changed)."""
    rng = np.random.default_rng(11)
    for cfg in (BalanceConfig(), BalanceConfig(max_iter=1)):
        fast, slow = BalanceController(cfg), BalanceController(cfg)
        poly_fast, poly_slow = SupportPolygon(), SupportPolygon()
        statuses = set()
        for k in range(60):
            position = rng.normal(size=3) * 0.02 + [0.0, 0.0, 0.45]
            feet = np.column_stack([FEET_XY, np.zeros(4)]) + rng.normal(size=(4, 3)) * 0.02
            polygon_feet = feet + rng.normal(size=(4, 3)) * 1e-3  # the MPC fallback's case
            phase, scheduled = rng.uniform(0, 1, 4), rng.integers(0, 2, 4).astype(bool)
            stance = scheduled if k % 3 else np.array([1, 0, 0, 1], bool)
            state = (
                position,
                rng.normal(size=3) * 0.1,
                so3_exp(rng.normal(size=3) * 0.1),
                rng.normal(size=3),
            )
            v_d = rng.normal(size=3) * [0.5, 0.5, 0.0] * (k % 2)
            xy = position[:2] + rng.normal(size=2) * 0.01
            roll, pitch, yaw, yaw_rate, z_des = *(rng.normal(size=3) * 0.1), float(rng.normal()), 0.45
            scale = 8.0 if k % 5 == 0 else 1.0  # far targets: the pyramid binds
            xy = position[:2] + (xy - position[:2]) * scale
            moving = bool(np.hypot(v_d[0], v_d[1]) > 1e-3)
            target = (xy, v_d, yaw, yaw_rate, float(roll), float(pitch), z_des, moving)
            forces, status, text, _ = fast.tick_forces(
                (polygon_feet, feet), (phase, scheduled, stance), state, target, poly_fast.kernel_args
            )
            com = poly_slow.update(polygon_feet, phase, scheduled)
            p_des = np.array([xy[0], xy[1], z_des])
            p_des[:2] = 0.5 * (p_des[:2] + com) if moving else com
            sol = slow.compute_trusted(
                *state,
                p_des,
                v_d,
                rotation_from_rpy(float(roll), float(pitch), yaw),
                np.array([0.0, 0.0, yaw_rate]),
                feet - position,
                stance,
            )
            np.testing.assert_array_equal(forces, sol.forces)
            np.testing.assert_array_equal(fast.previous_forces, slow.previous_forces)
            np.testing.assert_array_equal(poly_fast.vertices, poly_slow.vertices)
            np.testing.assert_array_equal(poly_fast.com_xy, poly_slow.com_xy)
            assert (status == 0) == sol.success and text == sol.status
            statuses.add(text)
        assert statuses == ({"solved"} if cfg.max_iter > 1 else {"solved", "maximum iterations reached"})
        before = fast.previous_forces
        bad = (state[0], np.array([0.0, np.nan, 0.0]), state[2], state[3])
        assert (
            fast.tick_forces((feet, feet), (phase, scheduled, stance), bad, target, poly_fast.kernel_args)
            is None
        )
        np.testing.assert_array_equal(fast.previous_forces, before)


def test_the_tick_layout_views_tile_the_flat_array_alike_in_python_and_compiled():
    """The controller's Python views of ``BALANCE_TICK_LAYOUT`` and the compiled tick's
    (``_tick_views``) are the same memory, shapes and order, covering the array once."""
    flat = np.zeros(BALANCE_TICK_SIZE)
    py, jit = _layout_views(flat), _tick_views(flat)
    assert len(py) == len(jit) == len(BALANCE_TICK_LAYOUT)
    base = flat.ctypes.data
    start = 0
    for (name, shape), a, b in zip(BALANCE_TICK_LAYOUT, py, jit, strict=True):
        assert a.shape == b.shape == shape, name
        assert a.ctypes.data == b.ctypes.data == base + 8 * start, name
        start += math.prod(shape)
    assert start == flat.size


def test_active_set_degrades_safely_on_nan_and_infeasible_problems():
    """The backend never raises: NaN data, a Hessian that is not positive definite and an
    infeasible constraint set (f_min > f_max, which the config refuses but the backend may
    be built with) give ``found`` False, a status saying why and NaN stance forces."""
    cfg = BalanceConfig()
    act = ActiveSetBalance(mu=cfg.mu, f_min=cfg.f_min, f_max=cfg.f_max, max_iter=cfg.max_iter)
    Px, q, mask = list(_random_balance_qps(seed=2, count=16))[15][:3]  # mask 15: all four feet
    q_nan = q.copy()
    q_nan[4] = np.nan
    Px_inf = Px.copy()
    Px_inf[7] = np.inf
    infeasible = ActiveSetBalance(mu=cfg.mu, f_min=100.0, f_max=50.0, max_iter=cfg.max_iter)
    cases = [
        (act.solve(Px, q_nan, mask), "non-finite"),
        (act.solve(Px_inf, q, mask), "non-finite"),
        (act.solve(-Px, q, mask), "not positive definite"),
        (infeasible.solve(Px, q, mask), "infeasible"),
        (
            ActiveSetBalance(mu=cfg.mu, f_min=0.0, f_max=cfg.f_max, max_iter=1).solve(Px, 1e3 * q, mask),
            "maximum",
        ),
    ]
    for res, why in cases:
        assert not res.found and why in res.status, res.status
        assert np.all(np.isnan(res.x))
    # Swing feet stay exactly 0 even then.
    res = act.solve(Px, q_nan, 0b1001)
    assert not res.found and np.all(res.x.reshape(4, 3)[[1, 2]] == 0.0)


def test_active_set_failure_in_the_controller_gives_the_fallback_forces():
    """A failed solve (here the iteration cap on a problem whose constraints bind) keeps the
    controller's fallback: the desired net force split over the stance feet, projected
    onto the constraints, ``success`` False with the backend's status (counted as a QP
    failure by the stack, ``controllers.ground_forces``); the next solve succeeds."""
    cfg = BalanceConfig(max_iter=1)
    ctrl = BalanceController(cfg)
    contacts = np.array([1, 0, 0, 1], bool)
    acc = np.array([30.0, 0, 0, 0, 0, 0])  # 3 g sideways: the pyramid binds
    sol = ctrl.solve(acc, R_STAND, contacts, np.eye(3))
    assert not sol.success and sol.status == "maximum iterations reached"
    _check_constraints(sol, contacts, cfg)
    np.testing.assert_allclose(sol.forces[[0, 3], 2], 45.0 * G / 2, rtol=1e-12)
    np.testing.assert_allclose(np.abs(sol.forces[[0, 3], 0]), cfg.mu * 45.0 * G / 2, rtol=1e-12)
    np.testing.assert_array_equal(ctrl.previous_forces, sol.forces)
    sol = ctrl.solve(np.zeros(6), R_STAND, contacts, np.eye(3))
    assert sol.success
    # The compiled tick reports non-finite input as the checked path does.
    z = np.zeros(3)
    with pytest.raises(ValueError, match="v_c"):
        ctrl.compute_trusted(z, np.array([0, np.nan, 0]), np.eye(3), z, z, z, np.eye(3), z, R_STAND, contacts)
