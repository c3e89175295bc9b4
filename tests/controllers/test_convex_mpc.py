"""Convex MPC force planner (paper Sec. III-D, eq. 5): model, QP, constraints, closed loops."""

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from cheetah3_gym.controllers.convex_mpc import ConvexMPC, MPCConfig
from cheetah3_gym.controllers.qp.active_set import ActiveSetQP
from cheetah3_gym.plant.params import Cheetah3Params

N = 10
HIPS = Cheetah3Params().hip_positions
HEIGHT = 0.45
G = 9.81
# MIT code gait tables in 10 segments (offsets, stance length), legs FR, FL, HR, HL.
TROT = ((0, 5, 5, 0), 5)
BOUND = ((5, 5, 0, 0), 4)
STAND = ((0, 0, 0, 0), 10)


def table(gait, seg0, n=N):
    off, stance = gait
    t = np.zeros((n, 4))
    for k in range(n):
        for f in range(4):
            t[k, f] = float((seg0 + k - off[f]) % 10 < stance)
    return t


def standing_feet():
    r = HIPS.copy()
    r[:, 2] = -HEIGHT
    return r


def random_problem(rng, noise=1.0, gait=TROT, phase=0):
    x0 = np.zeros(13)
    x0[0:3] = rng.normal(0.0, np.radians(3.0) * noise, 3)
    x0[5] = HEIGHT + rng.normal(0.0, 0.02 * noise)
    x0[6:9] = rng.normal(0.0, 0.3 * noise, 3)
    x0[9:12] = rng.normal(0.0, 0.3 * noise, 3)
    x0[12] = G
    x_ref = np.zeros((N, 12))
    x_ref[:, 2] = x0[2] + rng.normal(0.0, 0.2) * np.arange(1, N + 1) * 0.033
    x_ref[:, 5] = HEIGHT
    x_ref[:, 9] = rng.normal(0.0, 1.0)
    x_ref[:, 3] = x_ref[:, 9] * 0.033 * np.arange(1, N + 1)
    r = standing_feet() + rng.normal(0.0, 0.05, (N, 4, 3))
    return x0, x_ref, r, table(gait, phase)


# ------------------------------------------------------------------------------ model ---


def test_discretisation_is_exact_zoh():
    mpc = ConvexMPC()
    rng = np.random.default_rng(0)
    for _ in range(3):
        yaw = rng.uniform(-math.pi, math.pi)
        r = standing_feet() + rng.normal(0.0, 0.1, (4, 3))
        A, B = mpc.continuous_dynamics(yaw, r)
        assert np.allclose(np.linalg.matrix_power(A, 3), 0.0)
        Ad, Bd = mpc.discrete_dynamics(yaw, r)
        aug = np.zeros((25, 25))
        aug[:13, :13] = A
        aug[:13, 13:] = B
        E = scipy.linalg.expm(aug * mpc.config.dt)
        np.testing.assert_allclose(Ad, E[:13, :13], atol=1e-13)
        np.testing.assert_allclose(Bd, E[:13, 13:], atol=1e-13)
    # Known answers: gravity lowers z by g dt²/2, a 1 N vertical force lifts by dt²/(2m).
    x = np.zeros(13)
    x[12] = G
    dt = mpc.config.dt
    assert (Ad @ x)[5] == pytest.approx(-G * dt * dt / 2)
    assert (Ad @ x)[11] == pytest.approx(-G * dt)
    assert Bd[5, 2] == pytest.approx(dt * dt / (2 * mpc.config.mass))


def test_condensed_prediction_equals_step_by_step_rollout():
    mpc = ConvexMPC()
    rng = np.random.default_rng(1)
    x0 = np.r_[rng.normal(size=12), G]
    yaws = rng.uniform(-3, 3, N)
    r = rng.normal(0.0, 0.3, (N, 4, 3))
    U = rng.normal(0.0, 100.0, (N, 4, 3))
    Aqp, Bqp = mpc.condensed_dynamics(yaws, r)
    stacked = (Aqp @ x0 + Bqp @ U.reshape(-1)).reshape(N, 13)
    x = x0.copy()
    for k in range(N):
        Ad, Bd = mpc.discrete_dynamics(yaws[k], r[k])
        x = Ad @ x + Bd @ U[k].reshape(-1)
        np.testing.assert_allclose(stacked[k], x, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(mpc.predict(x0, U, r, yaws), stacked, rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("roll_pitch", [True, False])
@pytest.mark.parametrize("mode", ["reference", "initial"])
def test_structured_qp_equals_dense_condensed_qp(mode, roll_pitch):
    """H = B̄ᵀQ̄B̄ + αI and g = B̄ᵀQ̄(Ā x0 − X_ref) over the stance columns (eq. 5), with the
    steps linearised about their full attitudes or (MPC paper) about yaw only."""
    mpc = ConvexMPC(MPCConfig(yaw_linearization=mode, linearize_roll_pitch=roll_pitch))
    rng = np.random.default_rng(2)
    x0 = np.r_[rng.normal(0.0, 0.5, 12), G]
    x0[2] = 3.0
    x_ref = rng.normal(0.0, 0.5, (N, 12))
    x_ref[:, 2] = np.angle(np.exp(1j * (3.0 + 0.15 * np.arange(1, N + 1))))  # wraps past π
    r = rng.normal(0.0, 0.3, (N, 4, 3))
    contacts = (rng.random((N, 4)) > 0.4).astype(float)
    H, g, step, foot = mpc.condensed_qp(x0, x_ref, r, contacts)
    stance = np.stack([step, foot], axis=1)
    att, yaw_ref = mpc.linearization_attitudes(x0, x_ref)
    yaw_lin = att[:, 2]
    assert np.all(np.abs(np.diff(np.r_[x0[2], yaw_ref])) < 0.2)  # unwrapped
    if mode == "initial":
        assert np.all(yaw_lin == x0[2])
    else:
        np.testing.assert_allclose(yaw_lin, np.r_[x0[2], yaw_ref[:-1]])
    if not roll_pitch:
        assert np.all(att[:, :2] == 0.0)
    elif mode == "initial":
        assert np.all(att[:, :2] == x0[:2])
    else:
        np.testing.assert_array_equal(att[:, :2], np.vstack([x0[:2], x_ref[:-1, :2]]))
    Aqp, Bqp = mpc.condensed_dynamics(att, r)
    assert [tuple(s) for s in stance] == [tuple(s) for s in np.argwhere(contacts)]
    cols = np.concatenate([np.arange(12 * k + 3 * f, 12 * k + 3 * f + 3) for k, f in stance])
    B = Bqp[:, cols]
    Qbar = np.diag(np.tile(np.r_[mpc.config.q_weights, 0.0], N))
    X = np.hstack([x_ref, np.zeros((N, 1))])
    X[:, 2] = yaw_ref
    H_ref = B.T @ Qbar @ B + mpc.config.alpha * np.eye(cols.size)
    g_ref = B.T @ Qbar @ (Aqp @ x0 - X.reshape(-1))
    np.testing.assert_allclose(H, H_ref, rtol=1e-10, atol=1e-12 * np.abs(H_ref).max())
    np.testing.assert_allclose(g, g_ref, rtol=1e-10, atol=1e-12 * np.abs(g_ref).max())


# ------------------------------------------------------------------------------- QP -----


def constraint_rows(mu, f_min, f_max):
    """Rows n with nᵀf + c >= 0 for one foot, matching eq. (5)'s constraints."""
    n = np.array([[0, 0, 1], [0, 0, -1], [-1, 0, mu], [1, 0, mu], [0, -1, mu], [0, 1, mu]], float)
    c = np.array([-f_min, f_max, 0, 0, 0, 0], float)
    return n, c


def assert_admissible(sol, contacts, cfg, tol):
    plan = sol.force_plan
    assert plan.shape == (N, 4, 3)
    assert np.all(plan[contacts == 0] == 0.0)
    st = plan[contacts == 1]
    assert np.all(st[:, 2] >= cfg.f_min - tol) and np.all(st[:, 2] <= cfg.f_max + tol)
    assert np.all(np.abs(st[:, 0]) <= cfg.mu * st[:, 2] + tol)
    assert np.all(np.abs(st[:, 1]) <= cfg.mu * st[:, 2] + tol)
    np.testing.assert_array_equal(sol.forces, plan[0])


def test_standing_forces_carry_the_weight_symmetrically():
    mpc = ConvexMPC()
    cfg = mpc.config
    x0 = np.zeros(13)
    x0[5] = HEIGHT
    x0[12] = G
    x_ref = np.tile(x0[:12], (N, 1))
    sol = mpc.solve(x0, x_ref, standing_feet(), np.ones((N, 4)))
    assert sol.success and sol.status == "solved" and sol.n_variables == 120
    f = sol.forces
    assert f[:, 2].sum() == pytest.approx(cfg.mass * G, rel=0.03)
    np.testing.assert_allclose(f[:, 2], f[:, 2].mean(), rtol=1e-6)  # all four alike
    assert np.abs(f[:, :2]).max() < 1e-6 * cfg.mass * G
    # Mirror symmetry in the plan, e.g. left/right feet at every step.
    plan = sol.force_plan
    np.testing.assert_allclose(plan[:, [1, 3], 2], plan[:, [0, 2], 2], rtol=1e-6)


@pytest.mark.parametrize("solver", ["active_set", "osqp"])
def test_constraints_hold_for_gaits_and_pushes(solver):
    cfg = MPCConfig(solver=solver)
    mpc = ConvexMPC(cfg)
    rng = np.random.default_rng(3)
    tol = 1e-6 if solver == "active_set" else 1e-2
    binding = 0
    for i in range(30):
        gait = (TROT, BOUND, STAND)[i % 3]
        x0, x_ref, r, contacts = random_problem(rng, noise=4.0, gait=gait, phase=i)
        sol = mpc.solve(x0, x_ref, r, contacts)
        assert sol.success, sol.status
        assert_admissible(sol, contacts, cfg, tol)
        st = sol.force_plan[contacts == 1]
        binding += np.any(np.abs(np.abs(st[:, :2]) - cfg.mu * st[:, 2:]) < 1e-3) or np.any(
            np.abs(st[:, 2] - cfg.f_min) < 1e-3
        )
    assert binding >= 10  # the pushes make the constraints matter


def test_active_set_solution_satisfies_kkt_conditions():
    """Optimality certificate: ∇ = H U + g equals Σ λ_i n_i over the active rows, λ >= 0."""
    mpc = ConvexMPC()
    cfg = mpc.config
    rng = np.random.default_rng(4)
    rows, offs = constraint_rows(cfg.mu, cfg.f_min, cfg.f_max)
    checked_active = 0
    for i in range(10):
        x0, x_ref, r, contacts = random_problem(rng, noise=5.0, phase=i)
        sol = mpc.solve(x0, x_ref, r, contacts)
        H, g, step, foot = mpc.condensed_qp(x0, x_ref, r, contacts)
        stance = np.stack([step, foot], axis=1)
        U = np.concatenate([sol.force_plan[k, f] for k, f in stance])
        grad = H @ U + g
        normals = []
        for b, _ in enumerate(stance):
            slack = rows @ U[3 * b : 3 * b + 3] + offs
            for t in np.flatnonzero(np.abs(slack) < 1e-6):
                col = np.zeros(U.size)
                col[3 * b : 3 * b + 3] = rows[t]
                normals.append(col)
        checked_active += len(normals)
        if normals:
            lam, res = scipy.optimize.nnls(np.array(normals).T, grad)
        else:
            res = np.linalg.norm(grad)
        assert res <= 1e-8 * np.linalg.norm(g)
    assert checked_active > 20


def test_active_set_and_osqp_agree():
    a = ConvexMPC()
    o = ConvexMPC(MPCConfig(solver="osqp", eps_abs=1e-8, eps_rel=1e-8, max_iter=50000))
    rng = np.random.default_rng(5)
    for i in range(12):
        args = random_problem(rng, noise=3.0, gait=(TROT, BOUND)[i % 2], phase=i)
        sa, so = a.solve(*args), o.solve(*args)
        assert sa.success and so.success
        np.testing.assert_allclose(sa.force_plan, so.force_plan, atol=0.05)


def test_backends_report_their_solve_of_the_condensed_qp():
    """Both backends take the formulation's PyramidQP and return a QPResult: the same
    optimum, found, with iterations and time; a Hessian that is not positive definite is
    refused, not solved."""
    mpc = ConvexMPC()
    c = mpc.config
    qp = mpc.condensed_qp(*random_problem(np.random.default_rng(14), noise=4.0))
    exact = ActiveSetQP(c.mu, c.f_min, c.f_max, c.max_iter).solve(qp._replace(H=qp.H.copy(), g=qp.g.copy()))
    approx = ConvexMPC(MPCConfig(solver="osqp", eps_abs=1e-9, eps_rel=1e-9, max_iter=50000)).backend.solve(qp)
    for res in (exact, approx):
        assert res.found and res.status == "solved" and res.iterations > 0 and res.solve_time_s > 0
    np.testing.assert_allclose(approx.x, exact.x, atol=0.05)
    indefinite = qp.H.copy()
    indefinite[0, 0] = -1.0  # the trace stays positive: the factorisation finds it
    for H in (-qp.H, indefinite):
        bad = ActiveSetQP(c.mu, c.f_min, c.f_max, c.max_iter).solve(qp._replace(H=H))
        assert not bad.found and bad.status == "Hessian not positive definite"
        assert np.all(np.isnan(bad.x))


@pytest.mark.parametrize("solver", ["active_set", "osqp"])
def test_flight_has_no_variables_and_zero_forces(solver):
    mpc = ConvexMPC(MPCConfig(solver=solver))
    x0, x_ref, r, _ = random_problem(np.random.default_rng(6))
    sol = mpc.solve(x0, x_ref, r, np.zeros((N, 4)))
    assert sol.success and sol.n_variables == 0 and sol.iterations == 0
    assert sol.status == "no foot in contact"
    assert np.all(sol.force_plan == 0.0)
    # A bound: the flight step gives zero now, forces follow at the next stance.
    contacts = table(BOUND, 4)
    assert contacts[0].sum() == 0 and contacts[1].sum() == 2
    sol = mpc.solve(x0, x_ref, r, contacts)
    assert sol.success and np.all(sol.forces == 0.0) and sol.force_plan[1, :, 2].sum() > 0


def test_wrapped_reference_yaw_gives_the_same_plan():
    mpc = ConvexMPC()
    x0, x_ref, r, contacts = random_problem(np.random.default_rng(7))
    x0[2] = math.pi - 0.02
    x_ref[:, 2] = x0[2] + 0.01 * np.arange(1, N + 1)  # crosses π
    wrapped = x_ref.copy()
    wrapped[:, 2] = np.angle(np.exp(1j * x_ref[:, 2]))
    assert np.any(wrapped[:, 2] < 0)
    a = mpc.solve(x0, x_ref, r, contacts)
    b = mpc.solve(x0, wrapped, r, contacts)
    np.testing.assert_allclose(a.force_plan, b.force_plan, atol=1e-9)


def test_accepts_reduced_and_broadcast_inputs():
    mpc = ConvexMPC()
    x0, x_ref, _, contacts = random_problem(np.random.default_rng(8))
    r = standing_feet()
    full = mpc.solve(x0, np.hstack([x_ref, np.full((N, 1), G)]), np.tile(r, (N, 1, 1)), contacts)
    short = mpc.solve(x0[:12].tolist(), x_ref, r, contacts.astype(bool))
    np.testing.assert_allclose(full.force_plan, short.force_plan, atol=1e-12)


# --------------------------------------------------------------------- bad input, failure ---


@pytest.mark.parametrize("solver", ["active_set", "osqp"])
def test_bad_inputs_raise_value_error(solver):
    mpc = ConvexMPC(MPCConfig(solver=solver))
    x0, x_ref, r, contacts = random_problem(np.random.default_rng(9))
    bad = x0.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="x0 .*finite"):
        mpc.solve(bad, x_ref, r, contacts)
    bad_ref = x_ref.copy()
    bad_ref[3, 5] = np.inf
    with pytest.raises(ValueError, match="x_ref.*finite"):
        mpc.solve(x0, bad_ref, r, contacts)
    with pytest.raises(ValueError, match="r_feet.*finite"):
        mpc.solve(x0, x_ref, np.full((4, 3), np.nan), contacts)
    with pytest.raises(ValueError, match=r"x_ref has shape \(9, 12\)"):
        mpc.solve(x0, x_ref[:9], r, contacts)
    with pytest.raises(ValueError, match=r"r_feet has shape \(4, 2\)"):
        mpc.solve(x0, x_ref, np.zeros((4, 2)), contacts)
    with pytest.raises(ValueError, match=r"contacts has shape \(10, 3\)"):
        mpc.solve(x0, x_ref, r, contacts[:, :3])
    with pytest.raises(ValueError, match="contacts contain.*0.5.*expected 0 or 1"):
        mpc.solve(x0, x_ref, r, np.full((N, 4), 0.5))
    minus_g = x0.copy()
    minus_g[12] = -G
    with pytest.raises(ValueError, match=r"x0\[12\].*gravity"):
        mpc.solve(minus_g, x_ref, r, contacts)
    with pytest.raises(ValueError, match="x0 = 'abc'"):
        mpc.solve("abc", x_ref, r, contacts)
    # Still usable afterwards.
    assert mpc.solve(x0, x_ref, r, contacts).success


@pytest.mark.parametrize(
    "change, match",
    [
        ({"horizon": 0}, "horizon"),
        ({"q_weights": (1.0,) * 11}, "q_weights"),
        ({"f_min": 700.0}, "f_min"),
        ({"solver": "qpoases"}, "solver"),
        ({"yaw_linearization": "mean"}, "yaw_linearization"),
        ({"dt": float("nan")}, "dt"),
        ({"inertia": (0.35, 0.0, 2.1)}, "inertia"),
        ({"max_iter": 0}, "max_iter"),
    ],
)
def test_bad_config_raises(change, match):
    with pytest.raises(ValueError, match=match):
        MPCConfig(**change)


@pytest.mark.parametrize("solver", ["active_set", "osqp"])
def test_solver_failure_returns_admissible_fallback(solver):
    mpc = ConvexMPC(MPCConfig(solver=solver, max_iter=1))
    cfg = mpc.config
    x0, x_ref, r, contacts = random_problem(np.random.default_rng(10), noise=5.0)
    for _ in range(2):  # and the planner stays usable
        sol = mpc.solve(x0, x_ref, r, contacts)
        assert not sol.success
        assert "maximum iterations" in sol.status
        assert np.all(np.isfinite(sol.force_plan))
        assert_admissible(sol, contacts, cfg, 1e-9)
    assert ConvexMPC(MPCConfig(solver=solver)).solve(x0, x_ref, r, contacts).success


def test_osqp_warm_start_and_reset():
    mpc = ConvexMPC(MPCConfig(solver="osqp"))
    rng = np.random.default_rng(11)
    seq = [random_problem(rng, noise=0.5, phase=i) for i in range(6)]
    cold = [mpc.solve(*a) for a in seq]
    mpc.reset()
    again = [mpc.solve(*a) for a in seq]
    fresh = ConvexMPC(MPCConfig(solver="osqp"))
    for a, b, i in zip(cold, again, range(len(seq)), strict=False):
        assert a.success and b.success
        # reset makes the planner behave exactly like a fresh one
        np.testing.assert_array_equal(a.force_plan, b.force_plan)
        assert a.iterations == b.iterations
        np.testing.assert_array_equal(fresh.solve(*seq[i]).force_plan, a.force_plan)
    # The shifted warm start pays on a steady trot (same state, contact table shifting).
    x0, x_ref, r, _ = seq[0]
    warm = [mpc.solve(x0, x_ref, r, table(TROT, i)).iterations for i in range(20)]
    cold = []
    for i in range(20):
        mpc.reset()
        cold.append(mpc.solve(x0, x_ref, r, table(TROT, i)).iterations)
    assert sum(warm[10:]) < 0.7 * sum(cold[10:])


# ---------------------------------------------------------------------- closed loops ----


def _rotation_rpy(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return (
        np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    )


def _rpy(R):
    return np.array(
        [math.atan2(R[2, 1], R[2, 2]), -math.asin(np.clip(R[2, 0], -1, 1)), math.atan2(R[1, 0], R[0, 0])]
    )


def simulate(mpc, gait, seconds, v_cmd=0.0, yaw_rate=0.0, z0=HEIGHT, rpy0=(0.0, 0.0, 0.0)):
    """Nonlinear single rigid body (full rotation, gyroscopic term, world-fixed feet) at 1 ms,
    the MPC re-planned every dt with its first-step forces held (zero-order hold). Footholds:
    below the hip at touchdown plus the Raibert and capture-point terms of paper eq. (6)."""
    cfg = mpc.config
    dt = cfg.dt
    ticks = round(dt / 0.001)
    h = dt / ticks
    Ib = np.diag(cfg.inertia)
    p, v, w = np.array([0.0, 0.0, z0]), np.zeros(3), np.zeros(3)
    R = _rotation_rpy(*rpy0)
    feet = p + HIPS @ R.T
    feet[:, 2] = 0.0
    stance_time = gait[1] * dt
    prev = table(gait, -1, 1)[0]
    log = []
    for seg in range(round(seconds / dt)):
        contacts = table(gait, seg)
        rpy = _rpy(R)
        c, s = math.cos(rpy[2]), math.sin(rpy[2])
        v_des = np.array([c * v_cmd, s * v_cmd, 0.0])
        steps = np.arange(1, N + 1)
        x_ref = np.zeros((N, 12))
        x_ref[:, 2] = rpy[2] + yaw_rate * dt * steps
        x_ref[:, 3:5] = p[:2] + np.outer(dt * steps, v_des[:2])
        x_ref[:, 5] = HEIGHT
        x_ref[:, 8] = yaw_rate
        x_ref[:, 9:11] = v_des[:2]
        for f in np.flatnonzero((contacts[0] == 1) & (prev == 0)):
            feet[f] = p + R @ HIPS[f] + v_des * stance_time / 2 + math.sqrt(HEIGHT / G) * (v - v_des)
            feet[f, 2] = 0.0
        prev = contacts[0].copy()
        r = np.empty((N, 4, 3))
        planned = feet.copy()
        for k in range(N):
            com = p + v_des * dt * k
            if k:
                com[2] = HEIGHT
            for f in range(4):
                if k and contacts[k, f] and not contacts[k - 1, f]:
                    planned[f] = (
                        com + _rotation_rpy(0, 0, x_ref[k - 1, 2]) @ HIPS[f] + v_des * stance_time / 2
                    )
                    planned[f, 2] = 0.0
                r[k, f] = planned[f] - com
        sol = mpc.solve(np.r_[rpy, p, w, v, G], x_ref, r, contacts)
        assert sol.success, sol.status
        F = sol.forces
        for _ in range(ticks):
            tau = np.cross(feet - p, F).sum(axis=0)
            Iw = R @ Ib @ R.T
            w_dot = np.linalg.solve(Iw, tau - np.cross(w, Iw @ w))
            v = v + (F.sum(axis=0) / cfg.mass - [0.0, 0.0, G]) * h
            p = p + v * h
            w = w + w_dot * h
            angle = np.linalg.norm(w) * h
            if angle > 0:
                K = np.cross(np.eye(3), w / np.linalg.norm(w))
                R = (np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K) @ R
        log.append(np.r_[(seg + 1) * dt, _rpy(R), p, w, v])
    return np.array(log)


def test_closed_loop_recovers_from_offset():
    log = simulate(ConvexMPC(), STAND, 1.5, z0=HEIGHT - 0.05, rpy0=(math.radians(5), 0, 0))
    late = log[log[:, 0] > 1.0]
    assert np.abs(late[:, 6] - HEIGHT).max() < 0.003
    assert np.degrees(np.abs(late[:, 1:3]).max()) < 0.3
    assert np.abs(late[:, 7:13]).max() < 0.02
    assert log[:, 6].max() < HEIGHT + 0.01  # little overshoot


def test_closed_loop_trot_tracks_velocity():
    log = simulate(ConvexMPC(), TROT, 3.0, v_cmd=1.0)
    late = log[log[:, 0] > 2.0]
    assert late[:, 10].mean() == pytest.approx(1.0, abs=0.03)
    assert np.abs(late[:, 11]).max() < 0.1
    assert np.degrees(np.abs(late[:, 1:3]).max()) < 3.0
    assert np.abs(late[:, 6] - HEIGHT).max() < 0.01


def test_closed_loop_turning_trot_and_bound():
    mpc = ConvexMPC()
    turn = simulate(mpc, TROT, 3.0, v_cmd=0.5, yaw_rate=1.0)
    late = turn[turn[:, 0] > 2.0]
    assert late[:, 9].mean() == pytest.approx(1.0, abs=0.05)
    assert np.degrees(np.abs(late[:, 1:3]).max()) < 5.0
    bound = simulate(mpc, BOUND, 3.0, v_cmd=1.0)
    late = bound[bound[:, 0] > 2.0]
    assert late[:, 10].mean() == pytest.approx(1.0, abs=0.05)
    assert np.degrees(np.abs(late[:, 2]).max()) < 15.0
    assert np.abs(late[:, 6] - HEIGHT).max() < 0.04


def _rotate(R, w, dt):
    angle = np.linalg.norm(w) * dt
    K = np.cross(np.eye(3), w / np.linalg.norm(w))
    return (np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K) @ R


def _nonlinear_attitudes(Ib, rpy0, w0, r, force_plan):
    """Roll, pitch, yaw (N, 3) at the end of each MPC step of a free rigid body with body
    inertia ``Ib`` under the torques of ``force_plan`` about lever arms ``r`` (3 ms Euler
    steps of the full Euler equations, 11 per 33 ms MPC step)."""
    R, w = _rotation_rpy(*rpy0), np.array(w0, dtype=float)
    out = np.empty((N, 3))
    for k in range(N):
        tau = np.cross(r[k], force_plan[k]).sum(axis=0)
        for _ in range(11):
            Iw = R @ Ib @ R.T
            w = w + np.linalg.solve(Iw, tau - np.cross(w, Iw @ w)) * 0.003
            R = _rotate(R, w, 0.003)
        out[k] = _rpy(R)
    return out


def test_reference_yaw_linearisation_predicts_turns_better():
    """At 3 rad/s yaw rate, the plan's predicted roll/pitch vs a nonlinear rotation under the
    same forces: per-step reference yaws beat one constant yaw (the MIT choice)."""
    rng = np.random.default_rng(12)
    err = {}
    for mode in ("reference", "initial"):
        mpc = ConvexMPC(MPCConfig(yaw_linearization=mode))
        Ib = np.diag(mpc.config.inertia)
        worst = []
        for trial in range(6):
            yaw0, rate = rng.uniform(-3, 3), 3.0
            rpy0 = np.r_[rng.normal(0, 0.03, 2), yaw0]
            w0 = np.r_[rng.normal(0, 0.3, 2), rate]
            x0 = np.r_[rpy0, 0, 0, HEIGHT, w0, 0.5 * math.cos(yaw0), 0.5 * math.sin(yaw0), 0, G]
            x_ref = np.zeros((N, 12))
            x_ref[:, 2] = yaw0 + rate * 0.033 * np.arange(1, N + 1)
            x_ref[:, 5] = HEIGHT
            x_ref[:, 8] = rate
            r = np.array([HIPS @ _rotation_rpy(0, 0, yaw0 + rate * 0.033 * k).T for k in range(N)])
            r[:, :, 2] = -HEIGHT
            sol = mpc.solve(x0, x_ref, r, table(TROT, trial))
            pred = mpc.predict(x0, sol.force_plan, r, mpc.linearization_attitudes(x0, x_ref)[0][:, 2])
            true = _nonlinear_attitudes(Ib, rpy0, w0, r, sol.force_plan)
            worst.append(np.abs(pred[:, :2] - true[:, :2]).max())
        err[mode] = np.mean(worst)
    assert err["reference"] < 0.5 * err["initial"]
    assert np.degrees(err["reference"]) < 3.0


def test_roll_pitch_linearisation_predicts_a_pitched_trunk_better():
    """Trunk pitched 33° nose-up (the posture on US stairs, eq. 16–18) and rolling: the
    plan's predicted attitude vs a nonlinear rotation under the same forces. Linearising
    about the reference roll and pitch (our default) beats the MPC paper's yaw-only model,
    which takes the world inertia about x as the body's 0.35 kg·m² and drops the roll
    rate's yaw component (sin 33° = 0.54)."""
    rng = np.random.default_rng(13)
    err = {}
    pitch0 = -0.58
    for roll_pitch in (True, False):
        mpc = ConvexMPC(MPCConfig(linearize_roll_pitch=roll_pitch))
        Ib = np.diag(mpc.config.inertia)
        worst = []
        for trial in range(6):
            yaw0 = rng.uniform(-3, 3)
            rpy0 = np.r_[rng.normal(0, 0.05), pitch0, yaw0]
            w0 = _rotation_rpy(*rpy0) @ np.r_[rng.normal(0, 1.0), rng.normal(0, 0.3, 2)]
            x0 = np.r_[rpy0, 0, 0, HEIGHT, w0, 0, 0, 0, G]
            x_ref = np.zeros((N, 12))
            x_ref[:, 1] = pitch0
            x_ref[:, 2] = yaw0
            x_ref[:, 5] = HEIGHT
            r = np.array([HIPS @ _rotation_rpy(0, pitch0, yaw0).T for _ in range(N)])
            r[:, :, 2] -= HEIGHT
            sol = mpc.solve(x0, x_ref, r, table(TROT, trial))
            assert sol.success
            pred = mpc.predict(x0, sol.force_plan, r, mpc.linearization_attitudes(x0, x_ref)[0])
            d = pred[:, :3] - _nonlinear_attitudes(Ib, rpy0, w0, r, sol.force_plan)
            d[:, 2] = (d[:, 2] + math.pi) % (2 * math.pi) - math.pi
            worst.append(np.abs(d).max())
        err[roll_pitch] = np.mean(worst)
    assert err[True] < 0.2 * err[False]  # measured: 0.13° against 13°
    assert np.degrees(err[True]) < 1.0


def test_roll_pitch_maps_at_a_pitched_attitude():
    """The model's Euler-rate map inverts ω = E(θ, ψ) Θ̇ and its world inertia is R I Rᵀ."""
    mpc = ConvexMPC()
    roll, pitch, yaw = 0.1, -0.58, 0.7
    A, B = mpc.continuous_dynamics(yaw, standing_feet(), roll, pitch)
    cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    E = np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])
    np.testing.assert_allclose(A[0:3, 6:9] @ E, np.eye(3), atol=1e-12)
    R = _rotation_rpy(roll, pitch, yaw)
    Iw = R @ np.diag(mpc.config.inertia) @ R.T
    r0 = standing_feet()[0]
    skew = np.array([[0, -r0[2], r0[1]], [r0[2], 0, -r0[0]], [-r0[1], r0[0], 0]])
    np.testing.assert_allclose(B[6:9, 0:3], np.linalg.solve(Iw, skew), atol=1e-12)
    # The MPC paper's model is the same at zero roll and pitch.
    A0, B0 = mpc.continuous_dynamics(yaw, standing_feet())
    flat = ConvexMPC(MPCConfig(linearize_roll_pitch=False))
    np.testing.assert_allclose(A0, flat.continuous_dynamics(yaw, standing_feet())[0])
    with pytest.raises(ValueError, match="linearize_roll_pitch"):
        MPCConfig(linearize_roll_pitch="yes")
