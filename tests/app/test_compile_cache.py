"""``cheetah3_gym.app.compile_cache``: the compile notice names only kernels that exist, are
cached on disk, and that the run compiles (the run's own kernels, per controller)."""

import dataclasses
import importlib

import pytest

from cheetah3_gym.app import compile_cache as cc
from cheetah3_gym.controllers.locomotion import LocomotionConfig


@pytest.mark.parametrize("module, name", cc.KERNELS + cc.ACTIVE_SET_KERNELS)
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
