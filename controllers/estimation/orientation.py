"""Stage 1 of the estimator: the complementary orientation filter on SO(3), paper
eq. (19)–(20) (its typed state and compiled step)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from cheetah3_gym.controllers.estimation.checks import _as_array, _finite3
from cheetah3_gym.controllers.estimation.records import EstimatorConfig
from cheetah3_gym.controllers.estimation.rotations import (
    _quat_to_rot,
    _quat_to_rpy,
    _quaternion_from_accel,
    quaternion_from_rpy,
)

# ----------------------------------------------------------------------------------------
# Stage 1: orientation filter, eq. (19)–(20)
# ----------------------------------------------------------------------------------------


@njit(cache=True)
def _orientation_step(q, gyro, accel, dt, kappa_ref, g, rot):
    """One tick of eq. (19): q ← q ⊗ exp(½ (ω_b + κ ω_corr) dt); writes R(q) into ``rot``.

    Returns κ. ``rot`` must hold R of the incoming ``q`` (the correction uses it).
    """
    ax, ay, az = accel[0], accel[1], accel[2]
    an = math.sqrt(ax * ax + ay * ay + az * az)
    kappa = 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    if an > 1e-9 * g:
        kappa = 1.0 - abs(an - g) / g
        if kappa > 1.0:
            kappa = 1.0
        if kappa < 0.0:
            kappa = 0.0
        kappa *= kappa_ref
        # Rᵀ e_z is R's third row.
        ux, uy, uz = rot[2, 0], rot[2, 1], rot[2, 2]
        ax /= an
        ay /= an
        az /= an
        cx = ay * uz - az * uy
        cy = az * ux - ax * uz
        cz = ax * uy - ay * ux
    wx = gyro[0] + kappa * cx
    wy = gyro[1] + kappa * cy
    wz = gyro[2] + kappa * cz
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    half = 0.5 * wn * dt
    if wn > 1e-300:
        s = math.sin(half) / wn
    else:
        s = 0.5 * dt
    dw = math.cos(half)
    dx, dy, dz = s * wx, s * wy, s * wz
    w0, x0, y0, z0 = q[0], q[1], q[2], q[3]
    w1 = w0 * dw - x0 * dx - y0 * dy - z0 * dz
    x1 = w0 * dx + x0 * dw + y0 * dz - z0 * dy
    y1 = w0 * dy - x0 * dz + y0 * dw + z0 * dx
    z1 = w0 * dz + x0 * dy - y0 * dx + z0 * dw
    n = math.sqrt(w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1)
    q[0] = w1 / n
    q[1] = x1 / n
    q[2] = y1 / n
    q[3] = z1 / n
    _quat_to_rot(q, rot)
    return kappa


class OrientationFilter:
    """Complementary orientation filter on SO(3), paper eq. (19)–(20).

    Integrates ``Ṙ = R [ω_b + κ ω_corr]×`` with the exact exponential map over each tick
    (a unit quaternion, renormalised every tick). ``gyro`` is the body angular velocity
    (rad/s); ``accel`` the specific force in the body frame (at rest and level it reads
    (0, 0, +g)).
    """

    def __init__(self, config: EstimatorConfig | None = None):
        self.config = config or EstimatorConfig()
        self.filter_state = OrientationState(np.array([1.0, 0.0, 0.0, 0.0]), np.eye(3))
        """The :class:`OrientationState` that the compiled step updates."""
        self._q, self._rot = self.filter_state
        self._rpy = np.zeros(3)
        self._pending_yaw = 0.0
        self._initialised = False
        self.kappa = 0.0
        """κ used at the last tick (eq. 20)."""
        self.numerical_resets = 0
        """Times a non-finite orientation was caught and the filter re-initialised."""
        self.reset()

    def reset(self, accel=None, yaw: float = 0.0, quaternion=None) -> None:
        """Re-initialise the orientation.

        ``quaternion`` (w, x, y, z) sets it outright. Otherwise roll and pitch come from
        ``accel`` (a body-frame specific-force reading) and yaw from ``yaw``; with
        ``accel=None`` they come from the first ``update``'s accelerometer reading.
        """
        if not math.isfinite(float(yaw)):
            raise ValueError(f"yaw must be finite, got {yaw!r}")
        self.kappa = 0.0
        if quaternion is not None:
            q = _as_array(quaternion, (4,), "quaternion")
            n = float(np.linalg.norm(q))
            if not (math.isfinite(n) and n > 1e-9):
                raise ValueError(f"quaternion must be finite and non-zero, got {quaternion!r}")
            self._set(q / n)
            return
        if accel is not None:
            a = _as_array(accel, (3,), "accel")
            if not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
                raise ValueError(
                    f"accel must be finite and non-zero to initialise roll and pitch, got {accel!r}"
                )
            self._set(_quaternion_from_accel(a, float(yaw)))
            return
        self._set(quaternion_from_rpy(0.0, 0.0, float(yaw)))
        self._pending_yaw = float(yaw)
        self._initialised = False

    def _set(self, q: np.ndarray) -> None:
        self._q[:] = q
        _quat_to_rot(self._q, self._rot)
        self._initialised = True

    def update(self, gyro, accel) -> None:
        """Advance one tick with a gyro (3,) rad/s and accelerometer (3,) m/s² reading."""
        g = _as_array(gyro, (3,), "gyro")
        a = _as_array(accel, (3,), "accel")
        if not _finite3(g):
            raise ValueError(f"gyro must be finite, got {gyro!r}")
        if not _finite3(a):
            raise ValueError(f"accel must be finite, got {accel!r}")
        self._update_unchecked(g, a)

    def _update_unchecked(self, gyro: np.ndarray, accel: np.ndarray) -> None:
        if not self._initialised:
            self._initialise_from(accel)
        c = self.config
        self.kappa = _orientation_step(self._q, gyro, accel, c.dt, c.kappa_ref, c.gravity, self._rot)
        if not math.isfinite(self._q[0] + self._q[1] + self._q[2] + self._q[3]):
            # Only reachable with absurd rates; never raise inside a run.
            self.numerical_resets += 1
            self._initialise_from(accel)

    def _initialise_from(self, accel: np.ndarray) -> None:
        if np.linalg.norm(accel) > 1e-9:
            self._set(_quaternion_from_accel(accel, self._pending_yaw))
        else:
            self._set(quaternion_from_rpy(0.0, 0.0, self._pending_yaw))

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) body → world rotation (a copy)."""
        return self._rot.copy()

    @property
    def quaternion(self) -> np.ndarray:
        """(4,) body → world quaternion (w, x, y, z) (a copy)."""
        return self._q.copy()

    @property
    def rpy(self) -> np.ndarray:
        """(3,) roll, pitch, yaw (ZYX), rad."""
        _quat_to_rpy(self._q, self._rpy)
        return self._rpy.copy()


class OrientationState(NamedTuple):
    """Stage 1's state, updated in place by :func:`estimator_step`."""

    quaternion: np.ndarray
    """(4,) body → world (w, x, y, z)."""
    rotation: np.ndarray
    """(3, 3) R of ``quaternion``."""
