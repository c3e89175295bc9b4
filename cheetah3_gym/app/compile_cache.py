"""Whether the numba kernels of the tick are compiled and cached on this machine yet.

The kernels use numba's on-disk cache (``cache=True``): the first run after an install
(or a change to a kernel) compiles them, about half a minute, and every later process
loads them in milliseconds. ``cold_kernels()`` names those without a cache entry, so that
runs can say that they are compiling and warm up before they time anything.
"""

from __future__ import annotations

import importlib
import os

#: (module, kernel) of a representative set: one per compiled module of the tick.
KERNELS = (
    ("cheetah3_gym.plant.actuators", "leg_kernel"),
    ("cheetah3_gym.plant.simulator", "_physics_steps"),
    ("cheetah3_gym.plant.kinematics", "leg_fk_jacobian"),
    ("cheetah3_gym.controllers.estimation", "_estimator_tick"),
    ("cheetah3_gym.controllers.contact", "_forces_kernel"),
    ("cheetah3_gym.controllers.swing", "leg_commands_kernel"),
    ("cheetah3_gym.controllers.swing", "leg_dynamics_kernel"),
    ("cheetah3_gym.controllers.convex_mpc", "_plan_active_set"),
    ("cheetah3_gym.controllers.locomotion", "_feet_in_world"),
    ("cheetah3_gym.controllers.locomotion", "_sense_kernel"),
    ("cheetah3_gym.controllers.locomotion", "_contact_kernel"),
    ("cheetah3_gym.controllers.swing", "tick_commands_kernel"),
    ("cheetah3_gym.controllers.command", "_update_kernel"),
    ("cheetah3_gym.controllers.support_polygon", "_polygon_kernel"),
)


def cold_kernels() -> list[str]:
    """``module.kernel`` names of ``KERNELS`` that have no on-disk cache index yet."""
    cold = []
    for module, name in KERNELS:
        fn = getattr(importlib.import_module(module), name, None)
        cache_file = getattr(getattr(fn, "_cache", None), "_cache_file", None)
        path = getattr(cache_file, "_index_path", None)
        if path is None or not os.path.exists(path):
            cold.append(f"{module}.{name}")
    return cold
