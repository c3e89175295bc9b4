"""Rotation helpers of the estimator: quaternions (w, x, y, z, body → world), rotation
matrices and ZYX roll-pitch-yaw, and the accelerometer gain κ of eq. (20)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cheetah3_gym.plant.params import GRAVITY

# ----------------------------------------------------------------------------------------
# Small rotation helpers (public, pure functions)
# ----------------------------------------------------------------------------------------


def kappa_schedule(accel_norm: float, kappa_ref: float = 0.1, gravity: float = GRAVITY) -> float:
    """κ of paper eq. (20): κ_ref · max(min(1, 1 − |‖a_b‖ − g| / g), 0)."""
    return kappa_ref * max(min(1.0, 1.0 - abs(accel_norm - gravity) / gravity), 0.0)


@njit(cache=True)
def _quat_to_rot(q, out):
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def _quat_to_rpy(q, out):
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    out[1] = math.asin(s)
    out[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotation_from_quaternion(quaternion) -> np.ndarray:
    """(3, 3) rotation of a (w, x, y, z) quaternion (normalised first)."""
    q = np.asarray(quaternion, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise ValueError(f"quaternion must be a finite non-zero (4,) array (w, x, y, z), got {quaternion!r}")
    q = q / np.linalg.norm(q)
    out = np.empty((3, 3))
    _quat_to_rot(q, out)
    return out


def rpy_from_quaternion(quaternion) -> np.ndarray:
    """Roll, pitch, yaw (ZYX) of a (w, x, y, z) quaternion."""
    q = np.asarray(quaternion, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        raise ValueError(f"quaternion must be a finite non-zero (4,) array (w, x, y, z), got {quaternion!r}")
    q = q / np.linalg.norm(q)
    out = np.empty(3)
    _quat_to_rpy(q, out)
    return out


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(w, x, y, z) quaternion of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quaternion_from_rotation(rotation) -> np.ndarray:
    """(w, x, y, z) quaternion (w ≥ 0) of a (3, 3) rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"rotation must be a finite (3, 3) array, got {rotation!r}")
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    if q[0] < 0.0:
        q = -q
    n = np.linalg.norm(q)
    if not n > 1e-9:
        raise ValueError(f"rotation is not a rotation matrix, got {rotation!r}")
    return q / n


def _quaternion_from_accel(accel: np.ndarray, yaw: float) -> np.ndarray:
    """Roll and pitch that make the body-frame specific force ``accel`` point up.

    At rest the accelerometer reads Rᵀ (0, 0, g) = g (−sin θ, cos θ sin φ, cos θ cos φ)
    for R = Rz(ψ) Ry(θ) Rx(φ); hence φ = atan2(a_y, a_z), θ = atan2(−a_x, √(a_y² + a_z²)).
    """
    roll = math.atan2(accel[1], accel[2])
    pitch = math.atan2(-accel[0], math.hypot(accel[1], accel[2]))
    return quaternion_from_rpy(roll, pitch, yaw)
