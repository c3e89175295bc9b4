"""cheetah3-gym: the MIT Cheetah 3 and its blind control stack as a Gymnasium benchmark.

Importing the package registers the Gymnasium ids (``Cheetah3/Treadmill-v0``, ...). The
MuJoCo model builders are loaded on first use, so that ``controllers`` (which needs only
the parameters) never imports MuJoCo.
"""

from cheetah3_gym.params import (GRAVITY, JOINT_NAMES, LEG_NAMES, Cheetah3Params,
                                 nominal_joint_angles)

__version__ = "0.1.0"

_LAZY = {"mujoco_model": "cheetah3_gym.models", "robot_spec": "cheetah3_gym.models",
         "pinocchio_model": "cheetah3_gym.pin_model", "Simulator": "cheetah3_gym.simulator",
         "SimConfig": "cheetah3_gym.simulator", "LegCommand": "cheetah3_gym.records",
         "SensorReading": "cheetah3_gym.records"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'cheetah3_gym' has no attribute {name!r}")


__all__ = ["Cheetah3Params", "LEG_NAMES", "JOINT_NAMES", "GRAVITY", "nominal_joint_angles",
           "__version__", *_LAZY]

# Registers the Gymnasium ids (imports only gymnasium's registry, not the environments).
from cheetah3_gym import registration as _registration  # noqa: E402,F401
