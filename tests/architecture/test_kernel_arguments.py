"""Every compiled kernel of the plant, the controllers, the envs and the application takes a
few tuples or records built once by its owner, not dozens of loose arrays (issue 18: at most
about a dozen arguments; docs/architecture.md)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest
from numba.core.registry import CPUDispatcher

MAX_ARGUMENTS = 12

#: Package → kernels the walk must find (so that an empty or broken walk cannot pass).
PACKAGES = {
    "cheetah3_gym.plant": ("simulator._physics_steps", "actuators.leg_kernel", "metrics._record_kernel"),
    "cheetah3_gym.controllers": ("swing.tick_commands_kernel", "locomotion_kernels._sense_kernel"),
    "cheetah3_gym.envs": (),
    "cheetah3_gym.app": ("fastlog.encode_tick",),
}


def _kernels(package: str) -> dict[str, int]:
    """{module-relative name: argument count} of every numba kernel defined in ``package``."""
    pkg = importlib.import_module(package)
    found = {}
    for info in pkgutil.walk_packages(pkg.__path__, f"{package}."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == module.__name__:
                key = f"{module.__name__.removeprefix(package + '.')}.{name}"
                found[key] = len(inspect.signature(obj.py_func).parameters)
    return found


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_every_kernel_takes_at_most_a_dozen_arguments(package):
    kernels = _kernels(package)
    assert set(PACKAGES[package]) <= set(kernels)
    too_many = sorted((n, name) for name, n in kernels.items() if n > MAX_ARGUMENTS)
    assert not too_many, f"{package}: kernels with more than {MAX_ARGUMENTS} arguments: {too_many}"
