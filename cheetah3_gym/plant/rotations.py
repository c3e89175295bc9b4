"""Rotation helpers shared by the plant, the controllers and the environments (one copy
each). Conventions: body → world rotations, ZYX Euler angles (R = Rz(yaw) Ry(pitch)
Rx(roll)), quaternions (w, x, y, z)."""

from __future__ import annotations

import math

import numpy as np


def rot_z(yaw: float) -> np.ndarray:
    """Rotation about the world z axis by ``yaw``, rad."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rotation_from_up(up: np.ndarray) -> np.ndarray:
    """A body → world rotation with zero yaw whose body-frame world-up vector is ``up``
    (a unit vector, e.g. the accelerometer's direction at rest)."""
    ux, uy, uz = up
    pitch = math.atan2(-ux, math.hypot(uy, uz))
    roll = math.atan2(uy, uz)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


def skew_unchecked(v) -> np.ndarray:
    """The 3×3 skew-symmetric matrix ``[v]×`` with ``[v]× w = v × w`` (no input checks)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def roll_pitch_from_quaternion(q: np.ndarray) -> tuple[float, float]:
    """Roll and pitch (ZYX) of a (w, x, y, z) quaternion, rad."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch


def yaw_from_quaternion(q: np.ndarray) -> float:
    """Yaw (ZYX) of a (w, x, y, z) quaternion, rad."""
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
