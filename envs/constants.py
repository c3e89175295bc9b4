"""Names and numbers shared by the Cheetah 3 environments, in one place (as MuJoCo
Playground's ``locomotion/go1/constants.py``): the residual modes and their bounds, the
observation layout and the reward terms. The tables that explain them are in the modules
that use them (``envs.residuals``, ``envs.observations``, ``envs.rewards``).
"""

from __future__ import annotations

import numpy as np

from cheetah3_gym.controllers.choices import CONTROLLERS, ESTIMATORS, KNEES

__all__ = [
    "APEX_SCALE_M",
    "CONTROLLERS",
    "ESTIMATORS",
    "FOOTHOLD_SCALE_M",
    "FORCE_SCALE_N",
    "GAIT_OFFSET_SCALE",
    "JOINT_TORQUE_FRACTION",
    "KNEES",
    "MAX_POLICY_RATE_HZ",
    "OBSERVATION_BLOCKS",
    "RENDER_MODES",
    "RESIDUAL_ACTION_SIZE",
    "RESIDUAL_MODES",
    "REWARD_TERMS",
    "SWING_SCALE_FRACTION",
    "UNIT_BLOCKS",
    "ZERO_COMMAND",
]

RESIDUAL_MODES: tuple[str | None, ...] = (None, "forces", "footholds", "joint_torques", "gait_timing")
"""The ``residual`` keyword's choices (``envs.residuals``); ``None``: the reference policy."""
RESIDUAL_ACTION_SIZE = 12
"""Action size of every residual mode (``None`` takes an empty action)."""

FORCE_SCALE_N = np.array([30.0, 30.0, 60.0])
"""Residual force bound per leg (x, y, z), heading frame, N."""
FOOTHOLD_SCALE_M = 0.08
"""Residual foothold bound per leg and axis (x, y), heading frame, m."""
APEX_SCALE_M = 0.05
"""Residual swing-apex bound per leg, m."""
JOINT_TORQUE_FRACTION = 0.1
"""Residual joint torque bound as a fraction of the peak joint torque."""
GAIT_OFFSET_SCALE = 0.05
"""Residual touchdown-offset bound per leg, cycles of the gait period (25 ms of a trot)."""
SWING_SCALE_FRACTION = 0.1
"""Residual swing-duration bound per leg, as a fraction of the nominal swing."""

MAX_POLICY_RATE_HZ = 1000.0
"""The policy rate's upper bound: one locomotion tick a step."""

#: (name, size, bound) of every observation block, in order (``envs.observations``' table).
OBSERVATION_BLOCKS: tuple[tuple[str, int, float], ...] = (
    ("gyro", 3, 50.0),
    ("accel", 3, 300.0),
    ("joint_angle", 12, 20.0),
    ("joint_velocity", 12, 300.0),
    ("joint_torque", 12, 400.0),
    ("est_height", 1, 50.0),
    ("est_velocity_body", 3, 20.0),
    ("est_gravity_body", 3, 1.0),
    ("est_omega_body", 3, 50.0),
    ("gait_phase", 4, 1.0),
    ("scheduled_contact", 4, 1.0),
    ("control_contact", 4, 1.0),
    ("contact_probability", 4, 1.0),
    ("command", 3, 10.0),
    ("planned_force", 12, 2000.0),
    ("planned_foothold", 12, 5.0),
)
UNIT_BLOCKS = ("gait_phase", "scheduled_contact", "control_contact", "contact_probability")
"""Observation blocks bounded below by 0 (the others by −bound)."""

REWARD_TERMS = ("tracking", "yaw_tracking", "survival", "energy", "progress", "fall", "success")
"""Named reward terms, in the order the reward sums them (``envs.rewards``)."""

ZERO_COMMAND = (0.0, 0.0, 0.0)
"""The operator's command while standing: vx, vy (m/s), yaw rate (rad/s)."""

RENDER_MODES = ("human", "rgb_array")
