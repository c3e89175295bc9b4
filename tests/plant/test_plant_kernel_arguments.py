"""The plant's compiled kernels take a few tuples built once, not dozens of loose arrays
(DESIGN.md; issue 18: at most about a dozen arguments a kernel)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

from numba.core.registry import CPUDispatcher

import cheetah3_gym.plant as plant

MAX_ARGUMENTS = 12


def _kernels():
    """(module.name, argument count) of every numba kernel defined in cheetah3_gym.plant."""
    found = []
    for info in pkgutil.walk_packages(plant.__path__, "cheetah3_gym.plant."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == module.__name__:
                found.append((f"{module.__name__}.{name}", len(inspect.signature(obj.py_func).parameters)))
    return found


def test_every_plant_kernel_takes_at_most_a_dozen_arguments():
    kernels = _kernels()
    names = {name for name, _ in kernels}
    # The walk finds the tick's kernels (so an empty or broken walk cannot pass).
    assert "cheetah3_gym.plant.simulator._physics_steps" in names
    assert "cheetah3_gym.plant.actuators.leg_kernel" in names
    assert "cheetah3_gym.plant.metrics._record_kernel" in names
    too_many = sorted((n, name) for name, n in kernels if n > MAX_ARGUMENTS)
    assert not too_many, f"kernels with more than {MAX_ARGUMENTS} arguments: {too_many}"
