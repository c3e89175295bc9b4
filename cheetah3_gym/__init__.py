"""cheetah3-gym: the MIT Cheetah 3 and its blind control stack as a Gymnasium benchmark."""

from cheetah3_gym.params import (GRAVITY, JOINT_NAMES, LEG_NAMES, Cheetah3Params,
                                 nominal_joint_angles)
from cheetah3_gym.models import mujoco_model, pinocchio_model, robot_spec

__version__ = "0.1.0"

__all__ = ["Cheetah3Params", "LEG_NAMES", "JOINT_NAMES", "GRAVITY", "nominal_joint_angles",
           "mujoco_model", "pinocchio_model", "robot_spec", "__version__"]
