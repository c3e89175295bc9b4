"""``cheetah3_gym.app.compile_cache``: the compile notice names only kernels that exist, are
cached on disk, and that the run compiles (the run's own kernels, per controller)."""

import dataclasses
import importlib
import subprocess
import sys

import pytest

from cheetah3_gym.app import compile_cache as cc
from cheetah3_gym.controllers.locomotion import LocomotionConfig


@pytest.mark.parametrize(
    "module, name",
    cc.KERNELS
    + cc.MPC_KERNELS
    + cc.MPC_WALKING_KERNELS
    + cc.ACTIVE_SET_KERNELS
    + cc.QP_KERNELS
    + cc.BALANCE_ACTIVE_SET_KERNELS,
)
def test_every_listed_kernel_is_a_disk_cached_numba_kernel(module, name):
    """A renamed or moved kernel left in the list would be "cold" forever, and every run
    would say that it is compiling."""
    fn = getattr(importlib.import_module(module), name, None)
    assert fn is not None, f"{module}.{name} does not exist"
    assert getattr(getattr(fn, "_cache", None), "_cache_file", None) is not None, "not cache=True"


def test_the_active_set_kernel_counts_only_for_the_mpc_on_its_own_solver():
    mpc = LocomotionConfig()
    osqp = dataclasses.replace(mpc, mpc=dataclasses.replace(mpc.mpc, solver="osqp"))
    qp = dataclasses.replace(mpc, controller="qp")
    assert set(cc.ACTIVE_SET_KERNELS) <= set(cc.run_kernels(mpc)) == set(cc.run_kernels(None))
    for config in (qp, osqp):
        assert not set(cc.ACTIVE_SET_KERNELS) & set(cc.run_kernels(config))
        assert set(cc.KERNELS) <= set(cc.run_kernels(config))


def test_the_balance_qps_kernels_count_only_for_the_qp_controller_and_its_own_solver():
    mpc = LocomotionConfig()
    qp = dataclasses.replace(mpc, controller="qp")
    qp_osqp = LocomotionConfig(controller="qp", balance_solver="osqp")
    assert qp.balance.solver == "active_set"
    assert set(cc.QP_KERNELS + cc.BALANCE_ACTIVE_SET_KERNELS) <= set(cc.run_kernels(qp))
    assert set(cc.QP_KERNELS) <= set(cc.run_kernels(qp_osqp))
    assert not set(cc.BALANCE_ACTIVE_SET_KERNELS) & set(cc.run_kernels(qp_osqp))
    assert not set(cc.QP_KERNELS + cc.BALANCE_ACTIVE_SET_KERNELS) & set(cc.run_kernels(mpc))
    for config in (qp, qp_osqp):
        assert not set(cc.MPC_KERNELS) & set(cc.run_kernels(config))


def test_the_mpc_tick_kernel_counts_only_for_the_mpc_in_a_walking_gait():
    """A standing gait's MPC ticks and the balance QP's take the Python steps: naming the
    kernel for them would make their every run say that it is compiling."""
    walking = set(cc.MPC_WALKING_KERNELS)
    assert walking <= set(cc.run_kernels(LocomotionConfig(gait="trot")))
    assert walking <= set(cc.run_kernels(LocomotionConfig(gait="bound")))
    assert not walking & set(cc.run_kernels(LocomotionConfig(gait="stand")))
    assert not walking & set(cc.run_kernels(LocomotionConfig(controller="qp", gait="trot")))


_FIRST_TICKS = """
import gc, sys
from numba.core.registry import CPUDispatcher
from cheetah3_gym.controllers.interface import StackCommand
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController
from cheetah3_gym.plant.simulator import Simulator
sim = Simulator()
ctrl = LocomotionController(LocomotionConfig(controller=sys.argv[1], gait="trot"))
reading = sim.reset(seed=0)
ctrl.reset(reading)
for _ in range(3):
    reading = sim.step(ctrl.step(reading, StackCommand(0.5)).command)
compiled = [o for o in gc.get_objects() if isinstance(o, CPUDispatcher) and o.overloads]
# A kernel called from another kernel compiles with its caller when the caller's cache is
# cold, and not at all when it loads from disk: leave such callees out, so that the answer
# does not depend on the cache's state.
callees = set()
for caller in compiled:
    names, scope = caller.py_func.__code__.co_names, caller.py_func.__globals__
    for name in names:
        obj = scope.get(name)
        for target in [obj] + [getattr(obj, n, None) for n in names if isinstance(obj, type(sys))]:
            if isinstance(target, CPUDispatcher) and target is not caller:
                callees.add(id(target))
for o in compiled:
    if id(o) not in callees:
        print(o.py_func.__module__)
"""


@pytest.mark.parametrize("controller", ["mpc", "qp"])
def test_the_listed_kernels_are_those_a_runs_first_ticks_compile(controller):
    """Every numba kernel that a run's first ticks call from Python (in a fresh process)
    is listed, by itself or by another kernel of its module, whose cache goes stale with
    it. Holds with the on-disk cache cold or warm (CI starts cold)."""
    out = subprocess.run(
        [sys.executable, "-c", _FIRST_TICKS, controller], capture_output=True, text=True, check=True
    ).stdout
    called = {m for m in out.split() if m.startswith("cheetah3_gym.")}
    listed = {module for module, _ in cc.run_kernels(LocomotionConfig(controller=controller))}
    assert called and called <= listed
