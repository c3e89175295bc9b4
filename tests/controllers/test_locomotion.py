"""The reference stack in closed loop, on its own estimates with sensor noise on, and its
one boundary: ``step(reading, command, residual) -> StackOutput``. (What the controllers may
import: the contract of tests/architecture.)"""

from dataclasses import replace

import numpy as np
import pytest

from cheetah3_gym.app.runner import RunSpec, run_flat
from cheetah3_gym.controllers.balance_qp import BalanceController
from cheetah3_gym.controllers.convex_mpc import ConvexMPC, MPCConfig
from cheetah3_gym.controllers.interface import Residual, StackCommand, StackOutput
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController
from cheetah3_gym.plant.params import GRAVITY, Cheetah3Params
from cheetah3_gym.plant.simulator import Simulator


def test_bad_options_name_the_valid_choices():
    with pytest.raises(ValueError, match="controller = 'lqr'.*'mpc', 'qp'"):
        LocomotionConfig(controller="lqr")
    with pytest.raises(ValueError, match="estimator"):
        LocomotionConfig(estimator="vision")
    with pytest.raises(ValueError, match="gait = 'canter'"):
        LocomotionConfig(gait="canter")
    with pytest.raises(ValueError, match="knees"):
        LocomotionConfig(knees="up")
    sim = Simulator()
    ctrl = LocomotionController()
    reading = sim.reset(seed=0)
    ctrl.reset(reading)
    with pytest.raises(ValueError, match="vx = nan: expected a finite number"):
        ctrl.step(reading, StackCommand(float("nan")))
    with pytest.raises(ValueError, match="gait = 'canter'"):
        ctrl.step(reading, StackCommand(gait="canter"))
    with pytest.raises(ValueError, match="command = .*expected a StackCommand"):
        ctrl.step(reading, (1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="residual = .*expected a controllers.interface.Residual"):
        ctrl.step(reading, StackCommand(), np.zeros(12))
    with pytest.raises(ValueError, match=r"Residual.forces has shape \(12,\): expected \(4, 3\)"):
        Residual(forces=np.zeros(12))
    with pytest.raises(ValueError, match="Residual.torques .* NaN or infinite"):
        Residual(torques=np.full(12, np.inf))
    gt = LocomotionController(LocomotionConfig(estimator="ground-truth"))
    gt.reset(reading)
    with pytest.raises(RuntimeError, match="ground-truth.*truth="):
        gt.step(reading, StackCommand())


def test_the_output_carries_what_the_world_needs():
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller="mpc", gait="stand"))
    reading = sim.reset(seed=0)
    out = ctrl.reset(reading)
    assert isinstance(out, StackOutput) and out.ticks == 0
    # Before the first tick: the standing state, level by the accelerometer, at rest.
    assert out.estimate.rpy[2] == 0.0 and np.all(out.estimate.velocity == 0.0)
    assert abs(out.estimate.position[2] - sim.ground_truth().position[2]) < 0.02
    for k in range(600):
        out = ctrl.step(reading, StackCommand(0.5, gait="trot" if k >= 100 else None))
        reading = sim.step(out.command)
    assert out.ticks == 600
    truth = sim.ground_truth()
    assert np.abs(out.estimate.position[:2] - truth.position[:2]).max() < 0.05
    stance = out.control_contact
    assert 1 <= stance.sum() <= 3  # trotting
    assert np.all(out.planned_forces[~stance] == 0.0)
    assert out.planned_forces[stance, 2].sum() > 0.5 * 45.0 * GRAVITY
    d = out.diagnostics
    assert d.mpc_solves >= 600 // 33 and d.mpc_failures == 0 and len(d.mpc_solve_times_s) == d.mpc_solves
    assert d.force_source in ("mpc", "mpc_reused")
    assert set(d.counters()) == set(d.COUNTERS)


@pytest.mark.parametrize("controller", ["mpc", "qp"])
def test_every_part_plans_for_the_robot_it_is_given(controller):
    """A stack built for a 12 kg heavier robot carries that robot's weight (MPC and QP),
    standing on the simulator of the same robot."""
    heavy = replace(Cheetah3Params(), total_mass=57.0)
    assert ConvexMPC(MPCConfig(), heavy).config.mass == 57.0
    assert BalanceController(params=heavy).config.mass == 57.0
    weights = {}
    for params in (Cheetah3Params(), heavy):
        sim = Simulator(params)
        ctrl = LocomotionController(LocomotionConfig(controller=controller, gait="stand"), params)
        assert ctrl.mpc.config.mass == params.total_mass == ctrl.balance.config.mass
        reading = sim.reset(seed=0)
        ctrl.reset(reading)
        fz = []
        for k in range(800):
            out = ctrl.step(reading, StackCommand())
            reading = sim.step(out.command)
            if k >= 400:
                fz.append(out.planned_forces[:, 2].sum())
        weights[params.total_mass] = float(np.mean(fz))
        assert not sim.trunk_touches_ground()
    for mass, fz in weights.items():
        assert fz == pytest.approx(mass * GRAVITY, rel=0.03), (mass, fz)


def test_balance_qp_stands_on_its_estimates():
    m = run_flat(RunSpec(controller="qp", gait="stand", speed=0.0, duration=3.0, seed=1))
    assert not m.fell and not m.diverged
    assert m.max_tilt_deg < 3.0
    assert m.distance_m < 0.05
    assert m.solver_failures == 0


@pytest.mark.parametrize(
    "controller,speed",
    [
        # Slow: test_gaits_closed_loop.py::test_gait_holds_its_speed_on_the_blind_stack[trot]
        # holds the MPC trot at 1 m/s to the same speed and tilt bounds.
        pytest.param("mpc", 1.0, marks=pytest.mark.slow),
        ("qp", 0.5),
    ],
)
def test_trot_tracks_the_commanded_speed(controller, speed):
    m = run_flat(RunSpec(controller=controller, gait="trot", speed=speed, duration=6.0, settle_s=3.5, seed=2))
    assert not m.fell
    assert m.velocity_rmse_mps < 0.2
    assert m.max_tilt_deg < 10.0
    assert m.distance_m > 0.5 * speed * (6.0 - 1.5)


def test_the_same_seed_gives_the_same_run():
    """Past the settling time (so that the tracking errors are numbers), the same seed
    repeats every metric exactly, and another seed does not."""
    spec = RunSpec(duration=3.0, settle_s=2.2, seed=4)
    a = run_flat(spec).as_dict()
    b = run_flat(spec).as_dict()
    c = run_flat(replace(spec, seed=5)).as_dict()
    for key in ("distance_m", "energy_j", "velocity_rmse_mps", "yaw_rate_rmse_radps"):
        assert np.isfinite(a[key]), key
        assert a[key] == b[key], key
        assert a[key] != c[key], key


def test_mpc_failure_falls_back_and_is_counted():
    """A broken MPC must not crash or drop the robot: previous plan, then the balance QP."""
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    reading = sim.reset(seed=0)
    ctrl.reset(reading)
    real_solve = ctrl.mpc.solve

    def broken(*args, **kwargs):
        sol = real_solve(*args, **kwargs)
        sol.success = False
        sol.force_plan[:] = np.nan
        return sol

    sources = set()
    for k in range(2500):
        if k == 500:
            ctrl.mpc.solve = broken
        out = ctrl.step(reading)
        sources.add(out.diagnostics.force_source)
        reading = sim.step(out.command)
    d = out.diagnostics
    assert d.mpc_failures > 10 and d.solver_failures == d.mpc_failures + d.qp_failures
    assert d.qp_fallbacks > 1000 and d.fallbacks >= d.qp_fallbacks
    assert {"mpc", "mpc_reused", "qp_fallback"} <= sources
    assert not sim.trunk_touches_ground() and sim.ground_truth().position[2] > 0.35


def _trot(residual_fn, ticks=400, seed=3):
    sim = Simulator()
    ctrl = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    reading = sim.reset(seed=seed)
    ctrl.reset(reading)
    for k in range(ticks):
        reading = sim.step(ctrl.step(reading, StackCommand(0.5), residual_fn(k)).command)
    return sim.data.qpos.copy()


@pytest.fixture(scope="module")
def trot_without_residual():
    """The trot with no residual, once for every residual field below."""
    return _trot(lambda k: None)


@pytest.mark.parametrize(
    "name, shape", [("forces", (4, 3)), ("footholds", (4, 2)), ("apex", (4,)), ("torques", (12,))]
)
def test_a_zero_residual_changes_nothing_and_a_tiny_one_does(name, shape, trot_without_residual):
    """A zero residual (fresh zero arrays every tick) reproduces no residual bit for bit,
    while a residual of 1e-6 in the same place changes the motion: the residual is used."""
    ref = trot_without_residual
    zero = _trot(lambda k: Residual(**{name: np.zeros(shape)}))
    tiny = _trot(lambda k: Residual(**{name: np.full(shape, 1e-6)}))
    np.testing.assert_array_equal(zero, ref)
    assert not np.array_equal(tiny, ref)


def test_reset_leaks_nothing_from_the_previous_episode():
    """A reused controller reproduces a fresh one exactly after reset."""

    def run(ctrl, sim, ticks=600):
        reading = sim.reset(seed=6)
        ctrl.reset(reading)
        out = []
        for _ in range(ticks):
            cmd = ctrl.step(reading, StackCommand(0.8)).command
            out.append(cmd.data.copy())
            reading = sim.step(cmd)
        return np.array(out)

    sim = Simulator()
    used = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    run(used, sim, 900)  # a first, different episode
    again = run(used, sim)
    fresh = run(LocomotionController(LocomotionConfig(controller="mpc", gait="trot")), sim)
    np.testing.assert_array_equal(again, fresh)
