"""cheetah3-gym: the MIT Cheetah 3 and its blind control stack as a Gymnasium benchmark.

Importing the package registers the Gymnasium ids (``Cheetah3/Treadmill-v0``, ...) with
Gymnasium's registry: at once when Gymnasium is already loaded, else as soon as it is
imported. Neither MuJoCo nor Gymnasium is loaded by the package itself, so that
``controllers`` (which needs the parameters, records and leg kinematics of the plant)
imports neither; the MuJoCo model builders are loaded on first use.
"""

import importlib.abc
import importlib.util
import sys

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


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Runs ``cheetah3_gym.registration`` right after ``gymnasium`` itself is imported."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _RegisteringLoader(spec.loader)
        return spec


class _RegisteringLoader(importlib.abc.Loader):
    def __init__(self, inner):
        self._inner = inner

    def create_module(self, spec):
        return self._inner.create_module(spec)

    def exec_module(self, module):
        self._inner.exec_module(module)
        importlib.import_module("cheetah3_gym.registration")

    def __getattr__(self, name):  # resource readers and the like
        return getattr(self._inner, name)


if "gymnasium" in sys.modules:
    # Registers the Gymnasium ids (imports only gymnasium's registry, not the environments).
    from cheetah3_gym import registration as _registration  # noqa: E402,F401
elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
