"""The observation space and the observation of one step (proprioceptive only, as on
the robot).

Observation (float64, clipped to the bounds given)
==================================================

=========  ==========================  =====  =========================================  ===========
index      name                        size   meaning                                    bound
=========  ==========================  =====  =========================================  ===========
0–2        ``gyro``                     3     IMU angular rate, body frame, rad/s         ±50
3–5        ``accel``                    3     IMU specific force, body frame, m/s²        ±300
6–17       ``joint_angle``              12    encoders, rad (FR, FL, HR, HL × ab/ad,      ±20
                                              hip, knee)
18–29      ``joint_velocity``           12    leg-filtered joint velocities, rad/s        ±300
30–41      ``joint_torque``             12    drives' torque estimate from current, N·m   ±400
42         ``est_height``               1     estimated trunk height (world z), m         ±50
43–45      ``est_velocity_body``        3     estimated trunk velocity, body frame, m/s   ±20
46–48      ``est_gravity_body``         3     estimated unit gravity direction, body      ±1
                                              frame (roll and pitch)
49–51      ``est_omega_body``           3     estimator's angular rate, body frame, rad/s ±50
52–55      ``gait_phase``               4     phase within the current segment, [0, 1]   0–1
56–59      ``scheduled_contact``        4     gait schedule s_φ (1 = stance)              0–1
60–63      ``control_contact``          4     legs the controller treats as stance        0–1
64–67      ``contact_probability``      4     fused contact probability (Sec. III-A)      0–1
68–70      ``command``                  3     vx, vy (m/s, body/heading frame), yaw rate  ±10
                                              (rad/s) given to the controller
71–82      ``planned_force``            12    planned ground reaction forces, heading     ±2000
                                              frame, N (zero for swing legs)
83–94      ``planned_foothold``         12    swing legs: planned touchdown point;        ±5
                                              stance legs: the estimated foot position;
                                              relative to the estimated trunk position,
                                              heading frame, m
95–        ``last_action``              A     the previous action (A = 0 without a        ±1
                                              residual, else 12)
=========  ==========================  =====  =========================================  ===========

The heading frame is the world frame turned by the *estimated* yaw. Nothing in the
observation comes from ground truth; ground truth goes to ``info``. The layout is
``envs.constants.OBSERVATION_BLOCKS``.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from numba import njit

from cheetah3_gym.envs.constants import OBSERVATION_BLOCKS, UNIT_BLOCKS

__all__ = ["ObservationWriter", "observation_bounds", "observation_slices"]

_KERNEL_BLOCKS_SIZE = 95
"""The values before ``last_action`` in the layout :func:`_observation_kernel` writes."""


def observation_slices(action_size: int = 0) -> dict[str, slice]:
    """Name → slice of the observation vector (``last_action`` last)."""
    out, i = {}, 0
    for name, n, _ in OBSERVATION_BLOCKS:
        out[name] = slice(i, i + n)
        i += n
    out["last_action"] = slice(i, i + action_size)
    return out


def observation_bounds(action_size: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of the observation (the module docstring's bounds)."""
    high = np.concatenate([np.full(n, b) for _, n, b in OBSERVATION_BLOCKS] + [np.ones(action_size)])
    low = -high
    sl = observation_slices(action_size)
    for name in UNIT_BLOCKS:
        low[sl[name]] = 0.0
    return low, high


class ObservationWriter:
    """The observation of a step from the last sensor reading, the stack's output, the
    command and the last action: the slices and bounds computed once."""

    def __init__(self, action_size: int):
        self.slices = observation_slices(action_size)
        self.low, self.high = observation_bounds(action_size)
        self.space = spaces.Box(self.low, self.high, dtype=np.float64)
        self.size = self.high.shape[0]
        if self.slices["last_action"].start != _KERNEL_BLOCKS_SIZE:
            raise ValueError(
                f"OBSERVATION_BLOCKS hold {self.slices['last_action'].start} values before the action: "
                f"expected {_KERNEL_BLOCKS_SIZE}, the layout _observation_kernel writes"
            )
        self._bounds = (self.low, self.high)
        self._rz = np.eye(3)  # rot_z of the estimated yaw, refilled every step

    def write(self, reading, out, command, action: np.ndarray) -> np.ndarray:
        """A new observation vector (module docstring). Before the first tick the
        controller's output holds the standing state the estimator starts from. The three
        small products with the rotations stay NumPy's (their bits are its BLAS's); the
        blocks, the non-finite values' zeros and the bounds are one compiled call
        (:func:`_observation_kernel`) into the new vector."""
        est = out.estimate
        R = est.rotation
        pos = est.position
        stance = np.asarray(out.control_contact, dtype=bool)
        yaw = float(est.rpy[2])
        c, s = math.cos(yaw), math.sin(yaw)
        Rz = self._rz  # plant.rotations.rot_z(yaw), in place
        Rz[0, 0], Rz[0, 1], Rz[1, 0], Rz[1, 1] = c, -s, s, c
        target = np.where(stance[:, None], est.foot_positions, out.footholds)
        obs = np.empty(self.size)
        _observation_kernel(
            obs,
            (reading.gyro, reading.accel, reading.q, reading.qd, reading.tau),
            (pos, R.T @ est.velocity, R, est.omega_body),
            (out.gait_phase, out.scheduled_contact, stance, out.contact_probability),
            command,
            (np.asarray(out.planned_forces) @ Rz, (target - pos) @ Rz),
            action,
            self._bounds,
        )
        return obs


@njit(cache=True)
def _observation_kernel(obs, sensors, estimate, gait, command, heading, action, bounds):
    """The observation's blocks in ``OBSERVATION_BLOCKS`` order into ``obs``, then
    non-finite values to 0 and every value into [low, high], as NumPy's ``isfinite``,
    ``copyto`` and ``clip`` (``min(max(x, low), high)`` with its comparisons, so signed
    zeros come out alike). ``sensors``: the reading's (gyro, accel, q, q̇, τ);
    ``estimate``: (position, velocity in the body frame, rotation, ω body); ``gait``:
    (phase, scheduled contact, control contact, contact probability); ``command``: (vx,
    vy, yaw rate); ``heading``: the planned forces and the footholds relative to the
    trunk, (4, 3) each in the heading frame; ``bounds``: (low, high)."""
    gyro, accel, q, qd, tau = sensors
    i = _put(obs, 0, gyro)
    i = _put(obs, i, accel)
    i = _put(obs, i, q)
    i = _put(obs, i, qd)
    i = _put(obs, i, tau)
    position, velocity_body, rotation, omega_body = estimate
    obs[i] = position[2]
    i += 1
    for k in range(3):
        obs[i + k] = velocity_body[k]
        obs[i + 3 + k] = -rotation[2, k]
        obs[i + 6 + k] = omega_body[k]
    i += 9
    phase, scheduled, stance, probability = gait
    for leg in range(4):
        obs[i + leg] = phase[leg]
        obs[i + 4 + leg] = scheduled[leg]
        obs[i + 8 + leg] = stance[leg]
        obs[i + 12 + leg] = probability[leg]
    i += 16
    vx, vy, yaw_rate = command
    obs[i], obs[i + 1], obs[i + 2] = vx, vy, yaw_rate
    i += 3
    forces, footholds = heading
    for leg in range(4):
        for k in range(3):
            obs[i + 3 * leg + k] = forces[leg, k]
            obs[i + 12 + 3 * leg + k] = footholds[leg, k]
    _put(obs, i + 24, action)
    low, high = bounds
    for k in range(obs.shape[0]):
        x = obs[k]
        if not math.isfinite(x):
            x = 0.0
        x = x if x > low[k] else low[k]
        obs[k] = x if x < high[k] else high[k]


@njit(cache=True)
def _put(obs, i, block):
    """``block`` (1-D) into ``obs`` from index ``i``; returns the index after it."""
    for k in range(block.shape[0]):
        obs[i + k] = block[k]
    return i + block.shape[0]
