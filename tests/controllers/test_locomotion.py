"""The reference stack in closed loop, on its own estimates with sensor noise on."""

import subprocess
import sys

import numpy as np
import pytest

from cheetah3_gym.runner import RunSpec, run_flat
from cheetah3_gym.simulator import Simulator
from controllers.locomotion import LocomotionConfig, LocomotionController


def test_controllers_import_neither_mujoco_nor_gymnasium():
    """No controllers module imports MuJoCo or Gymnasium; at run time, importing all of
    them loads no MuJoCo (``import cheetah3_gym`` itself registers the Gymnasium ids, so
    gymnasium's registry is the one thing the package brings along)."""
    import ast
    import pathlib

    import controllers

    for path in pathlib.Path(controllers.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in ("mujoco", "gymnasium"), (path.name, name)
    code = ("import sys, importlib, pkgutil, controllers\n"
            "for m in pkgutil.iter_modules(controllers.__path__):\n"
            "    importlib.import_module('controllers.' + m.name)\n"
            "print(','.join(n for n in ('mujoco', 'envs') if n in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_bad_options_name_the_valid_choices():
    with pytest.raises(ValueError, match="controller = 'lqr'.*'mpc', 'qp'"):
        LocomotionConfig(controller="lqr")
    with pytest.raises(ValueError, match="estimator"):
        LocomotionConfig(estimator="vision")
    with pytest.raises(ValueError, match="gait = 'canter'"):
        LocomotionConfig(gait="canter")
    with pytest.raises(ValueError, match="knees"):
        LocomotionConfig(knees="up")
    ctrl = LocomotionController()
    with pytest.raises(ValueError, match="vx"):
        ctrl.set_command(float("nan"))


def test_balance_qp_stands_on_its_estimates():
    m = run_flat(RunSpec(controller="qp", gait="stand", speed=0.0, duration=3.0, seed=1))
    assert not m.fell and not m.diverged
    assert m.max_tilt_deg < 3.0
    assert m.distance_m < 0.05
    assert m.solver_failures == 0


@pytest.mark.parametrize("controller,speed", [("mpc", 1.0), ("qp", 0.5)])
def test_trot_tracks_the_commanded_speed(controller, speed):
    m = run_flat(RunSpec(controller=controller, gait="trot", speed=speed, duration=6.0,
                         settle_s=3.5, seed=2))
    assert not m.fell
    assert m.velocity_rmse_mps < 0.2
    assert m.max_tilt_deg < 10.0
    assert m.distance_m > 0.5 * speed * (6.0 - 1.5)


def test_the_same_seed_gives_the_same_run():
    a = run_flat(RunSpec(duration=1.5, seed=4)).as_dict()
    b = run_flat(RunSpec(duration=1.5, seed=4)).as_dict()
    for key in ("distance_m", "energy_j", "velocity_rmse_mps"):
        assert a[key] == b[key] or (np.isnan(a[key]) and np.isnan(b[key]))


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

    for k in range(2500):
        if k == 500:
            ctrl.mpc.solve = broken
        reading = sim.step(ctrl.step(reading))
    c = ctrl.counters
    assert c["mpc_failures"] > 10
    assert c["qp_fallbacks"] > 1000
    assert not sim.trunk_touches_ground() and sim.ground_truth().position[2] > 0.35


def test_zero_residuals_change_nothing():
    runs = []
    for touch in (False, True):
        sim = Simulator()
        ctrl = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
        reading = sim.reset(seed=3)
        ctrl.reset(reading)
        ctrl.set_command(0.5)
        for _ in range(400):
            if touch:
                ctrl.residual_forces[:] = 0.0
                ctrl.residual_footholds[:] = 0.0
                ctrl.residual_apex[:] = 0.0
                ctrl.residual_torques[:] = 0.0
            reading = sim.step(ctrl.step(reading))
        runs.append(sim.data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_reset_leaks_nothing_from_the_previous_episode():
    """A reused controller reproduces a fresh one exactly after reset."""
    def run(ctrl, sim, ticks=600):
        reading = sim.reset(seed=6)
        ctrl.reset(reading)
        ctrl.set_command(0.8)
        out = []
        for _ in range(ticks):
            cmd = ctrl.step(reading)
            out.append(cmd.data.copy())
            reading = sim.step(cmd)
        return np.array(out)

    sim = Simulator()
    used = LocomotionController(LocomotionConfig(controller="mpc", gait="trot"))
    run(used, sim, 900)  # a first, different episode
    again = run(used, sim)
    fresh = run(LocomotionController(LocomotionConfig(controller="mpc", gait="trot")), sim)
    np.testing.assert_array_equal(again, fresh)
