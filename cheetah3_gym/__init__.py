"""cheetah3-gym: the MIT Cheetah 3 and its blind control stack as a Gymnasium benchmark.

Importing the package registers the Gymnasium ids (``Cheetah3/Treadmill-v0``, ...) with
Gymnasium's registry (``cheetah3_gym.registration``), as other environment packages do, so
that both ``gym.make("cheetah3_gym:Cheetah3/Treadmill-v0")`` and ``import cheetah3_gym;
gym.make("Cheetah3/Treadmill-v0")`` work. The ids' entry points are strings: no environment,
and no MuJoCo, is loaded until ``gym.make``; the plant's MuJoCo model builders load on first
use. Which layer may import what (the plant and the controllers no Gymnasium, the controllers
no MuJoCo) is the import contract of ``pyproject.toml``, checked by ``tests/architecture``.
"""

# The Gymnasium ids: string entry points, so this loads Gymnasium's registry but none of the
# environments, MuJoCo or the controllers.
from cheetah3_gym import registration as _registration  # noqa: F401
from cheetah3_gym.plant.params import GRAVITY, JOINT_NAMES, LEG_NAMES, Cheetah3Params, nominal_joint_angles

__version__ = "0.1.0"

_LAZY = {
    "mujoco_model": "cheetah3_gym.plant.models",
    "robot_spec": "cheetah3_gym.plant.models",
    "pinocchio_model": "cheetah3_gym.plant.pin_model",
    "Simulator": "cheetah3_gym.plant.simulator",
    "SimConfig": "cheetah3_gym.plant.simulator",
    "LegCommand": "cheetah3_gym.plant.records",
    "SensorReading": "cheetah3_gym.plant.records",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'cheetah3_gym' has no attribute {name!r}")


__all__ = [
    "Cheetah3Params",
    "LEG_NAMES",
    "JOINT_NAMES",
    "GRAVITY",
    "nominal_joint_angles",
    "__version__",
    *_LAZY,
]
