"""Two-stage state estimator of the Cheetah 3, paper Sec. III-H, eq. (19)–(23).

Stage 1, :class:`OrientationFilter`: a complementary filter on SO(3) (paper eq. 19–20)::

    Ṙ = R [ω_b + κ ω_corr]×,     ω_corr = (a_b / ‖a_b‖) × Rᵀ e_z,
    κ  = κ_ref · max(min(1, 1 − |‖a_b‖ − g| / g), 0).

The gyro gives the fast orientation dynamics; the accelerometer's gravity bias pulls roll
and pitch back at the slow rate κ (time constant ≈ 1/κ; 10 s with the paper's κ_ref = 0.1).
Yaw is not observable and drifts with the gyro bias.

*Interpretation of eq. (20).* The paper writes ``‖a_b − g‖ / g``, subtracting a scalar from
a vector; we read it as the magnitude difference ``|‖a_b‖ − g| / g`` (the MIT code does the
same), so that κ = κ_ref when the accelerometer reads exactly one g and κ = 0 at 0 g or 2 g.

Stage 2, :class:`LinearKalmanFilter`: a linear Kalman filter on 18 states
``x = (p_b, v_b, p_1, …, p_4)`` (body position, body velocity and the four foot positions,
all in the world frame), process model eq. (21)–(23)::

    ṗ_b = v_b,    v̇_b = R a_b + a_g + w_v,    ṗ_i = w_pi,

with ``u = R a_b + a_g`` taken as the input, and per foot the residuals of Sec. III-H::

    e_p,i = (p_i − p_b) − R p_rel,i                       (leg kinematics, position)
    e_v,i = (−v_b) − R (ω_b × p_rel,i + ṗ_rel,i)          (stance foot does not move)
    e_h,i = p_i,z − h_i                                   (contact height)

Discretisation at ``dt`` (Bloesch et al. 2012, ref. [20]; MIT code): the mean uses the exact
zero-order hold of the constant input, ``p⁺ = p + dt v + dt²/2 u``, ``v⁺ = v + dt u`` (the MIT
code drops the dt²/2 term, a 5e-7·u m difference per tick). The covariance uses the MIT
code's diagonal process noise::

    Q_p = σ_p · dt / 20,   Q_v = σ_v · dt · 9.8 / 20,   Q_foot = σ_f · dt,

and its measurement noise ``R_p = σ_pos``, ``R_v = σ_vel``, ``R_h = σ_h``. The MIT
"noise" parameters are therefore used exactly as the MIT code uses them: as *variances*
(multiplied onto identity blocks, never squared), with the process noise scaled by dt and
the measurement noise not scaled. The numbers are those of REFERENCE.md (MIT code).

De-weighting (paper Sec. III-H, MIT code): each foot carries a trust ∈ [0, 1] (1 fully
trusted, 0 in swing). With ``f = 1 + (1 − trust) · k`` the foot's process noise and its
velocity and height measurement noises are multiplied by ``f``. As in the MIT code the
position residual is *not* inflated by default (``untrusted_position_inflation = 0``): with
its process noise inflated the swing foot's state then keeps tracking the kinematic foot
position, so a touchdown starts consistent, while the body learns almost nothing from that
foot. A velocity or height row whose weight is exactly 0 is left out of the update (the
limit of infinite inflation), so the measurement has up to 28 rows.

The covariance update ``P⁺ = P⁻ − Wᵀ W`` with ``W = L⁻¹ C P⁻`` (``S = L Lᵀ``, Cholesky) is the
standard Kalman update written in a form that is symmetric by construction. Unlike the MIT
code we do not zero the x–y position cross-covariances when they grow (that heuristic makes
the filter inconsistent); the absolute x, y position and the common x–y position of the feet
are unobservable and their variance grows slowly, which float64 handles for far longer
than any episode.

Non-finite numbers: bad *inputs* (NaN, inf, wrong shape, trust outside [0, 1]) raise
``ValueError`` before any state changes. A numerical failure inside the filter (Cholesky
failure, non-finite state) never raises: the filter re-initialises itself safely and counts
the event in ``numerical_resets`` (with the reason in ``last_failure``).

Hot paths are numba kernels (``njit(cache=True)``) working on preallocated buffers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numba import njit

from cheetah3_gym.controllers.linalg import cholesky_lower
from cheetah3_gym.plant.params import GRAVITY, Cheetah3Params

__all__ = [
    "EstimatorConfig",
    "StateEstimate",
    "OrientationFilter",
    "LinearKalmanFilter",
    "StateEstimator",
    "GroundTruthEstimator",
    "kappa_schedule",
    "rpy_from_quaternion",
    "quaternion_from_rpy",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
]


# ----------------------------------------------------------------------------------------
# Configuration and result records
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the two-stage estimator (paper Sec. III-H).

    Noise values are variances used exactly as the MIT code uses them (see the module
    docstring for the dt scaling of the process noise).
    """

    dt: float = 0.001
    """Estimator tick, s. Paper Sec. II-C: the locomotion computer runs at 1 kHz."""
    gravity: float = GRAVITY
    """g, m/s² (``cheetah3_gym.plant.params.GRAVITY``)."""
    kappa_ref: float = 0.1
    """Orientation-filter correction gain κ_ref, 1/s. Paper eq. (20): 0.1, a ~10 s
    de-drift time constant (slow: initial roll/pitch errors decay slowly, which is why
    the filter initialises roll and pitch from the first accelerometer reading)."""
    imu_process_noise_position: float = 0.02
    """σ_p of the MIT code (REFERENCE.md); Q_p = σ_p · dt / 20."""
    imu_process_noise_velocity: float = 0.02
    """σ_v of the MIT code (REFERENCE.md); Q_v = σ_v · dt · 9.8 / 20."""
    foot_process_noise_position: float = 0.002
    """σ_f of the MIT code (REFERENCE.md); Q_foot = σ_f · dt."""
    foot_sensor_noise_position: float = 0.001
    """Variance of the kinematic position residual e_p (MIT code, REFERENCE.md)."""
    foot_sensor_noise_velocity: float = 0.1
    """Variance of the kinematic velocity residual e_v (MIT code, REFERENCE.md)."""
    foot_height_sensor_noise: float = 0.001
    """Variance of the contact-height residual e_h (MIT code, REFERENCE.md)."""
    initial_covariance: float = 100.0
    """P₀ = 100 · I (MIT code, REFERENCE.md)."""
    untrusted_process_inflation: float = 1000.0
    """k in the foot process-noise factor 1 + (1 − trust) k. The MIT code uses 100; 1000
    (our choice) lets a swing foot's state follow foot speeds of several m/s closely."""
    untrusted_velocity_inflation: float = 1000.0
    """k for the velocity residual's noise (MIT code 100; 1000 our choice, so that a foot
    at the ends of its stance ramp barely moves the velocity). Rows with trust 0 are
    dropped."""
    untrusted_height_inflation: float = 1000.0
    """k for the contact-height residual's noise (as above). Rows with weight 0 are
    dropped."""
    untrusted_position_inflation: float = 0.0
    """k for the position residual's noise. 0 as in the MIT code (the position residual is
    never inflated there): the swing foot's state keeps tracking the kinematics."""
    foot_radius: float | None = None
    """Foot sphere radius, m; ``None``: the robot's (``Cheetah3Params.foot_radius``). Foot
    kinematics refer to the sphere's centre, so on flat ground at z = 0 the default contact
    height is h_i = r."""

    def for_robot(self, params: Cheetah3Params) -> EstimatorConfig:
        """This config with the robot's foot radius where it is ``None``."""
        if self.foot_radius is not None:
            return self
        from dataclasses import replace

        return replace(self, foot_radius=float(params.foot_radius))

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "foot_radius" and value is None:
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"EstimatorConfig.{f.name} must be a finite number, got {value!r}")
        positive = (
            "dt",
            "gravity",
            "imu_process_noise_position",
            "imu_process_noise_velocity",
            "foot_process_noise_position",
            "foot_sensor_noise_position",
            "foot_sensor_noise_velocity",
            "foot_height_sensor_noise",
            "initial_covariance",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"EstimatorConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in (
            "kappa_ref",
            "untrusted_process_inflation",
            "untrusted_velocity_inflation",
            "untrusted_height_inflation",
            "untrusted_position_inflation",
            "foot_radius",
        ):
            if getattr(self, name) is not None and getattr(self, name) < 0.0:
                raise ValueError(f"EstimatorConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.kappa_ref * self.dt >= 1.0:
            raise ValueError(f"EstimatorConfig.kappa_ref * dt must be < 1, got {self.kappa_ref * self.dt!r}")


@dataclass
class StateEstimate:
    """The estimator's output at one tick (all arrays are fresh copies)."""

    position: np.ndarray
    """(3,) body position in the world frame, m."""
    velocity: np.ndarray
    """(3,) body velocity in the world frame, m/s."""
    rotation: np.ndarray
    """(3, 3) body → world rotation."""
    quaternion: np.ndarray
    """(4,) body → world quaternion, (w, x, y, z)."""
    rpy: np.ndarray
    """(3,) roll, pitch, yaw (ZYX: R = Rz(yaw) Ry(pitch) Rx(roll)), rad."""
    omega_world: np.ndarray
    """(3,) body angular velocity in the world frame, R ω_b, rad/s."""
    omega_body: np.ndarray
    """(3,) body angular velocity in the body frame (the gyro reading), rad/s."""
    foot_positions: np.ndarray
    """(4, 3) foot positions (sphere centres) in the world frame, legs FR, FL, HR, HL."""
    acceleration_world: np.ndarray
    """(3,) body linear acceleration in the world frame, R a_b + a_g, m/s²."""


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


# ----------------------------------------------------------------------------------------
# Input checks
# ----------------------------------------------------------------------------------------


def _as_array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a float array of shape {shape}, got {value!r}") from exc
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}")
    return arr


@njit(cache=True)
def _first_bad(gyro, accel, p_rel, v_rel, trust, height, htrust):
    """0 when every input is finite and the weights lie in [0, 1]; else the culprit's code."""
    for k in range(3):
        if not math.isfinite(gyro[k]):
            return 1
    for k in range(3):
        if not math.isfinite(accel[k]):
            return 2
    for i in range(4):
        for k in range(3):
            if not math.isfinite(p_rel[i, k]):
                return 3
    for i in range(4):
        for k in range(3):
            if not math.isfinite(v_rel[i, k]):
                return 4
    for i in range(4):
        if not (trust[i] >= 0.0 and trust[i] <= 1.0):
            return 5
    for i in range(4):
        if not math.isfinite(height[i]):
            return 6
    for i in range(4):
        if not (htrust[i] >= 0.0 and htrust[i] <= 1.0):
            return 7
    return 0


@njit(cache=True)
def _finite3(v):
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


_BAD_NAMES = {
    1: ("gyro", "finite"),
    2: ("accel", "finite"),
    3: ("p_rel_body", "finite"),
    4: ("v_rel_body", "finite"),
    5: ("trust", "in [0, 1]"),
    6: ("contact_height", "finite"),
    7: ("height_trust", "in [0, 1]"),
}


def _raise_bad(code: int, values: dict) -> None:
    name, what = _BAD_NAMES[code]
    raise ValueError(f"{name} must be {what}, got {values[name]!r}")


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


# ----------------------------------------------------------------------------------------
# Stage 2: linear Kalman filter, eq. (21)–(23)
# ----------------------------------------------------------------------------------------

_NX = 18
_NZ = 28


def _measurement_structure() -> tuple[np.ndarray, np.ndarray]:
    """Rows of the measurement model h(x) = x[ia] − x[ib] (ib = −1: no second term).

    Rows 0–11: foot i position relative to the body, p_i − p_b (3 per foot).
    Rows 12–23: body velocity v_b (3 per foot: −v_b = foot velocity relative to body).
    Rows 24–27: foot height p_i,z.
    """
    ia = np.empty(_NZ, dtype=np.int64)
    ib = np.full(_NZ, -1, dtype=np.int64)
    for i in range(4):
        for k in range(3):
            ia[3 * i + k] = 6 + 3 * i + k
            ib[3 * i + k] = k
            ia[12 + 3 * i + k] = 3 + k
        ia[24 + i] = 6 + 3 * i + 2
    return ia, ib


ESTIMATOR_PARAMS = np.dtype(
    [
        ("dt", np.float64),
        ("kappa_ref", np.float64),
        ("gravity", np.float64),
        ("q_position", np.float64),
        ("q_velocity", np.float64),
        ("q_foot", np.float64),
        ("r_position", np.float64),
        ("r_velocity", np.float64),
        ("r_height", np.float64),
        ("k_process", np.float64),
        ("k_position", np.float64),
        ("k_velocity", np.float64),
        ("k_height", np.float64),
    ],
    align=True,
)
"""Both stages' constants as the compiled step reads them (a record with named fields,
built once by :func:`estimator_params`): the tick ``dt`` (s), κ_ref and g of eq. (20);
the KF's process noise per tick (body position, velocity, feet), its measurement noise
(foot position, velocity, height) and the inflation factors of untrusted feet."""


def estimator_params(config: EstimatorConfig) -> np.ndarray:
    """The (1,) :data:`ESTIMATOR_PARAMS` record of ``config`` (a ``for_robot`` config)."""
    c = config
    prm = np.zeros(1, dtype=ESTIMATOR_PARAMS)
    r = prm[0]
    r["dt"] = c.dt
    r["kappa_ref"] = c.kappa_ref
    r["gravity"] = c.gravity
    r["q_position"] = c.imu_process_noise_position * c.dt / 20.0
    r["q_velocity"] = c.imu_process_noise_velocity * c.dt * 9.8 / 20.0
    r["q_foot"] = c.foot_process_noise_position * c.dt
    r["r_position"] = c.foot_sensor_noise_position
    r["r_velocity"] = c.foot_sensor_noise_velocity
    r["r_height"] = c.foot_height_sensor_noise
    r["k_process"] = c.untrusted_process_inflation
    r["k_position"] = c.untrusted_position_inflation
    r["k_velocity"] = c.untrusted_velocity_inflation
    r["k_height"] = c.untrusted_height_inflation
    return prm


class OrientationState(NamedTuple):
    """Stage 1's state, updated in place by :func:`estimator_step`."""

    quaternion: np.ndarray
    """(4,) body → world (w, x, y, z)."""
    rotation: np.ndarray
    """(3, 3) R of ``quaternion``."""


class KalmanState(NamedTuple):
    """Stage 2's state and work arrays (preallocated), updated in place by
    :func:`estimator_step`."""

    x: np.ndarray
    """(18,) body position, body velocity, foot positions FR, FL, HR, HL (world frame)."""
    P: np.ndarray
    """(18, 18) covariance."""
    u: np.ndarray
    """(3,) the input R a_b + a_g of the last tick (eq. 22)."""
    ia: np.ndarray
    """(28,) int64: h(x) = x[ia] − x[ib] per measurement row (constant)."""
    ib: np.ndarray
    """(28,) int64 (−1: no second term; constant)."""
    xp: np.ndarray
    """(18,) work: the predicted, then updated state."""
    Pp: np.ndarray
    """(18, 18) work: the predicted, then updated covariance."""
    rows: np.ndarray
    """(28,) int64 work: the measurement rows used this tick."""
    z: np.ndarray
    """(28,) work: the measurements."""
    r: np.ndarray
    """(28,) work: their noise variances."""
    CP: np.ndarray
    """(28, 18) work: C P⁻, then L⁻¹ C P⁻."""
    S: np.ndarray
    """(28, 28) work: the innovation covariance, then its Cholesky factor."""
    e: np.ndarray
    """(28,) work: the innovation, then L⁻¹ e."""


@njit(cache=True)
def _kf_step(kf, prm, rot, omega, p_rel, v_rel, trust, htrust, height):
    """One predict + update tick of the linear KF (eq. 21–23 and the residuals e_p, e_v, e_h)
    on ``kf`` (a :class:`KalmanState` whose ``u`` holds this tick's input), with ``prm`` a
    (1,) :data:`ESTIMATOR_PARAMS` record.

    Writes the new state into ``x`` and ``P`` only on success. Returns
    0 on success, 1 if the prediction is not finite, 2 if S is not positive definite,
    3 if the updated state or covariance is not finite or P lost a positive diagonal.
    Returns the number of measurement rows used as well (second value).
    """
    x, P, u, ia, ib = kf.x, kf.P, kf.u, kf.ia, kf.ib
    xp, Pp, act, z, r, CP, S, e = kf.xp, kf.Pp, kf.rows, kf.z, kf.r, kf.CP, kf.S, kf.e
    p = prm[0]
    dt = p.dt
    qp, qv, qf = p.q_position, p.q_velocity, p.q_foot
    rp, rv, rh = p.r_position, p.r_velocity, p.r_height
    kproc, kpos, kvel, kh = p.k_process, p.k_position, p.k_velocity, p.k_height
    n = 18
    # ---- predict: x⁻ = A x + B u, P⁻ = A P Aᵀ + Q (A = I + dt E, E: v → p) -------------
    for k in range(3):
        xp[k] = x[k] + dt * x[3 + k] + 0.5 * dt * dt * u[k]
        xp[3 + k] = x[3 + k] + dt * u[k]
    for j in range(6, n):
        xp[j] = x[j]
    for i in range(n):
        for j in range(n):
            Pp[i, j] = P[i, j]
    for k in range(3):  # rows: (A P)
        for j in range(n):
            Pp[k, j] += dt * P[3 + k, j]
    for k in range(3):  # columns: (A P) Aᵀ
        for i in range(n):
            Pp[i, k] += dt * Pp[i, 3 + k]
    for k in range(3):
        Pp[k, k] += qp
        Pp[3 + k, 3 + k] += qv
    for i in range(4):
        f = qf * (1.0 + (1.0 - trust[i]) * kproc)
        for k in range(3):
            Pp[6 + 3 * i + k, 6 + 3 * i + k] += f
    for j in range(n):
        if not math.isfinite(xp[j]):
            return 1, 0
    # ---- measurements ------------------------------------------------------------------
    m = 0
    for i in range(4):
        px, py, pz = p_rel[i, 0], p_rel[i, 1], p_rel[i, 2]
        # body-frame relative foot velocity ω × p_rel + ṗ_rel
        vx = omega[1] * pz - omega[2] * py + v_rel[i, 0]
        vy = omega[2] * px - omega[0] * pz + v_rel[i, 1]
        vz = omega[0] * py - omega[1] * px + v_rel[i, 2]
        fp = rp * (1.0 + (1.0 - trust[i]) * kpos)
        for k in range(3):
            act[m] = 3 * i + k
            z[m] = rot[k, 0] * px + rot[k, 1] * py + rot[k, 2] * pz
            r[m] = fp
            m += 1
        if trust[i] > 0.0:
            fv = rv * (1.0 + (1.0 - trust[i]) * kvel)
            for k in range(3):
                act[m] = 12 + 3 * i + k
                z[m] = -(rot[k, 0] * vx + rot[k, 1] * vy + rot[k, 2] * vz)
                r[m] = fv
                m += 1
        if htrust[i] > 0.0:
            act[m] = 24 + i
            z[m] = height[i]
            r[m] = rh * (1.0 + (1.0 - htrust[i]) * kh)
            m += 1
    # ---- C P⁻ (m × n), S = C P⁻ Cᵀ + R, innovation e = z − C x⁻ ---------------------------
    for a in range(m):
        ra = act[a]
        i0 = ia[ra]
        i1 = ib[ra]
        if i1 >= 0:
            for j in range(n):
                CP[a, j] = Pp[i0, j] - Pp[i1, j]
            e[a] = z[a] - (xp[i0] - xp[i1])
        else:
            for j in range(n):
                CP[a, j] = Pp[i0, j]
            e[a] = z[a] - xp[i0]
    for a in range(m):
        for b in range(a + 1):
            rb = act[b]
            j0 = ia[rb]
            j1 = ib[rb]
            s = CP[a, j0]
            if j1 >= 0:
                s -= CP[a, j1]
            S[a, b] = s
        S[a, a] += r[a]
    # ---- Cholesky S = L Lᵀ (lower triangle, in place) -------------------------------------
    if not cholesky_lower(S, S, m):
        return 2, m
    # ---- W = L⁻¹ C P⁻ (in place in CP), e ← L⁻¹ e ------------------------------------------
    for a in range(m):
        inv = 1.0 / S[a, a]
        for b in range(a):
            l_ab = S[a, b]
            for j in range(n):
                CP[a, j] -= l_ab * CP[b, j]
            e[a] -= l_ab * e[b]
        for j in range(n):
            CP[a, j] *= inv
        e[a] *= inv
    # ---- x⁺ = x⁻ + Wᵀ e, P⁺ = P⁻ − Wᵀ W (symmetric by construction) ------------------------
    for j in range(n):
        s = xp[j]
        for a in range(m):
            s += CP[a, j] * e[a]
        xp[j] = s
    for i in range(n):
        for j in range(i, n):
            s = Pp[i, j]
            for a in range(m):
                s -= CP[a, i] * CP[a, j]
            Pp[i, j] = s
            Pp[j, i] = s
    for i in range(n):
        if not math.isfinite(xp[i]) or not Pp[i, i] > 0.0 or not math.isfinite(Pp[i, i]):
            return 3, m
        for j in range(n):
            if not math.isfinite(Pp[i, j]):
                return 3, m
    for i in range(n):
        x[i] = xp[i]
        for j in range(n):
            P[i, j] = Pp[i, j]
    return 0, m


_KF_FAILURES = {
    1: "prediction not finite",
    2: "innovation covariance not positive definite",
    3: "updated state or covariance not finite / not positive",
}


@njit(cache=True)
def estimator_step(orientation, kf, prm, gyro, accel, p_rel, v_rel, trust, htrust, height, rpy, omega_world):
    """Both stages of one tick in one call (the orientation filter of eq. 19–20 on
    ``orientation``, an :class:`OrientationState`, then the KF of eq. 21–23 on ``kf``, a
    :class:`KalmanState`), for inputs already checked; ``prm`` a (1,)
    :data:`ESTIMATOR_PARAMS` record. Returns (stage, code, rows, κ): stage 0 when the
    orientation went non-finite (nothing else done: the caller re-initialises it and runs
    the KF itself), else 1 with the KF's (code, rows) of ``_kf_step``; ``rpy`` and
    ``omega_world`` = R ω_b are written on success."""
    q, rot, u = orientation.quaternion, orientation.rotation, kf.u
    p = prm[0]
    g = p.gravity
    kappa = _orientation_step(q, gyro, accel, p.dt, p.kappa_ref, g, rot)
    if not math.isfinite(q[0] + q[1] + q[2] + q[3]):
        return 0, 0, 0, kappa
    for i in range(3):
        u[i] = rot[i, 0] * accel[0] + rot[i, 1] * accel[1] + rot[i, 2] * accel[2]
    u[2] -= g
    code, m = _kf_step(kf, prm, rot, gyro, p_rel, v_rel, trust, htrust, height)
    _quat_to_rpy(q, rpy)
    for i in range(3):
        omega_world[i] = rot[i, 0] * gyro[0] + rot[i, 1] * gyro[1] + rot[i, 2] * gyro[2]
    return 1, code, m, kappa


class LinearKalmanFilter:
    """Linear Kalman filter for body position, velocity and foot positions, eq. (21)–(23).

    State (18): body position (3), body velocity (3), foot positions FR, FL, HR, HL (4 × 3),
    all in the world frame. See the module docstring for the model, the noise and the
    de-weighting of untrusted feet.
    """

    def __init__(self, config: EstimatorConfig | None = None, params: Cheetah3Params | None = None):
        self.config = c = (config or EstimatorConfig()).for_robot(params or Cheetah3Params())
        self.params = estimator_params(c)
        """The (1,) :data:`ESTIMATOR_PARAMS` record the compiled step reads."""
        ia, ib = _measurement_structure()
        self.filter_state = KalmanState(
            x=np.zeros(_NX),
            P=np.eye(_NX) * c.initial_covariance,
            u=np.zeros(3),
            ia=ia,
            ib=ib,
            xp=np.zeros(_NX),
            Pp=np.zeros((_NX, _NX)),
            rows=np.zeros(_NZ, dtype=np.int64),
            z=np.zeros(_NZ),
            r=np.zeros(_NZ),
            CP=np.zeros((_NZ, _NX)),
            S=np.zeros((_NZ, _NZ)),
            e=np.zeros(_NZ),
        )
        """The :class:`KalmanState` that the compiled step updates."""
        fs = self.filter_state
        self._x, self._P, self._u = fs.x, fs.P, fs.u
        self._default_height = np.full(4, c.foot_radius)
        self._feet_pending = True
        self.numerical_resets = 0
        """Times a numerical failure was caught and the filter re-initialised."""
        self.last_failure = ""
        """Why the last numerical reset happened ('' if never)."""
        self.measurement_rows = 0
        """Rows of the measurement used at the last tick (12 to 28)."""
        self.reset()

    def reset(self, position=None, foot_positions=None, velocity=None) -> None:
        """Re-initialise: state to the given values, covariance to P₀ = ``initial_covariance``·I.

        ``position`` (3,) defaults to the origin, ``velocity`` (3,) to zero. With
        ``foot_positions=None`` the feet are placed from the first update's kinematics,
        p_i = p_b + R p_rel,i, so that the first update does not move the body.
        """
        p = np.zeros(3) if position is None else _as_array(position, (3,), "position")
        v = np.zeros(3) if velocity is None else _as_array(velocity, (3,), "velocity")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"position must be finite, got {position!r}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity must be finite, got {velocity!r}")
        self._x[:] = 0.0
        self._x[0:3] = p
        self._x[3:6] = v
        if foot_positions is None:
            self._feet_pending = True
        else:
            f = _as_array(foot_positions, (4, 3), "foot_positions")
            if not np.all(np.isfinite(f)):
                raise ValueError(f"foot_positions must be finite, got {foot_positions!r}")
            self._x[6:] = f.ravel()
            self._feet_pending = False
        self._P[:] = 0.0
        self._P[np.diag_indices(_NX)] = self.config.initial_covariance

    def update(
        self, R, accel_body, omega_body, p_rel_body, v_rel_body, trust, contact_height=None, height_trust=None
    ) -> None:
        """Predict with the accelerometer and update with the leg kinematics, one tick.

        Args:
            R: (3, 3) body → world rotation from the orientation filter.
            accel_body: (3,) accelerometer specific force, body frame, m/s².
            omega_body: (3,) gyro, body frame, rad/s.
            p_rel_body: (4, 3) foot positions relative to the body, body frame (kinematics).
            v_rel_body: (4, 3) foot velocities relative to the body, body frame (J q̇).
            trust: (4,) per-foot trust in [0, 1] (1 stance, 0 swing).
            contact_height: (4,) world z of each foot's centre when in contact; ``None``:
                flat ground at z = 0, h_i = foot_radius.
            height_trust: (4,) weight in [0, 1] of each contact-height residual; ``None``:
                the same as ``trust``. Pass 0 for a foot whose ground height is unknown.
        """
        rot = _as_array(R, (3, 3), "R")
        a = _as_array(accel_body, (3,), "accel_body")
        w = _as_array(omega_body, (3,), "omega_body")
        pr = _as_array(p_rel_body, (4, 3), "p_rel_body")
        vr = _as_array(v_rel_body, (4, 3), "v_rel_body")
        tr = _as_array(trust, (4,), "trust")
        h = (
            self._default_height
            if contact_height is None
            else _as_array(contact_height, (4,), "contact_height")
        )
        ht = tr if height_trust is None else _as_array(height_trust, (4,), "height_trust")
        if not np.all(np.isfinite(rot)):
            raise ValueError(f"R must be finite, got {R!r}")
        code = _first_bad(w, a, pr, vr, tr, h, ht)
        if code:
            names = {
                "gyro": omega_body,
                "accel": accel_body,
                "p_rel_body": p_rel_body,
                "v_rel_body": v_rel_body,
                "trust": trust,
                "contact_height": contact_height,
                "height_trust": height_trust,
            }
            if code == 1:
                raise ValueError(f"omega_body must be finite, got {omega_body!r}")
            if code == 2:
                raise ValueError(f"accel_body must be finite, got {accel_body!r}")
            _raise_bad(code, names)
        self._update_unchecked(rot, a, w, pr, vr, tr, h, ht)

    def _update_unchecked(self, rot, accel, omega, p_rel, v_rel, trust, height, htrust) -> None:
        u = self._u
        g = self.config.gravity
        # u = R a_b + a_g (the KF input, eq. 22)
        np.dot(rot, accel, out=u)
        u[2] -= g
        if self._feet_pending:
            self._place_feet(rot, p_rel)
        code, m = _kf_step(self.filter_state, self.params, rot, omega, p_rel, v_rel, trust, htrust, height)
        self.measurement_rows = m
        if code:
            self._recover(_KF_FAILURES[code], rot, p_rel)

    def _place_feet(self, rot: np.ndarray, p_rel: np.ndarray) -> None:
        self._x[6:] = (self._x[0:3] + p_rel @ rot.T).ravel()
        self._feet_pending = False

    def _recover(self, reason: str, rot: np.ndarray, p_rel: np.ndarray) -> None:
        """Safe re-initialisation after a numerical failure (never raises)."""
        self.numerical_resets += 1
        self.last_failure = reason
        p = self._x[0:3].copy()
        v = self._x[3:6].copy()
        if not np.all(np.isfinite(p)):
            p[:] = 0.0
        if not np.all(np.isfinite(v)):
            v[:] = 0.0
        self._x[:] = 0.0
        self._x[0:3] = p
        self._x[3:6] = v
        self._P[:] = 0.0
        self._P[np.diag_indices(_NX)] = self.config.initial_covariance
        self._place_feet(rot, p_rel)

    @property
    def position(self) -> np.ndarray:
        """(3,) body position, world frame (a copy)."""
        return self._x[0:3].copy()

    @property
    def velocity(self) -> np.ndarray:
        """(3,) body velocity, world frame (a copy)."""
        return self._x[3:6].copy()

    @property
    def foot_positions(self) -> np.ndarray:
        """(4, 3) foot positions, world frame (a copy)."""
        return self._x[6:].reshape(4, 3).copy()

    @property
    def state(self) -> np.ndarray:
        """(18,) full state (a copy)."""
        return self._x.copy()

    @property
    def covariance(self) -> np.ndarray:
        """(18, 18) state covariance (a copy)."""
        return self._P.copy()


# ----------------------------------------------------------------------------------------
# The two stages together
# ----------------------------------------------------------------------------------------


def _check_all(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust, default_height):
    g = _as_array(gyro, (3,), "gyro")
    a = _as_array(accel, (3,), "accel")
    pr = _as_array(p_rel_body, (4, 3), "p_rel_body")
    vr = _as_array(v_rel_body, (4, 3), "v_rel_body")
    tr = _as_array(trust, (4,), "trust")
    h = default_height if contact_height is None else _as_array(contact_height, (4,), "contact_height")
    ht = tr if height_trust is None else _as_array(height_trust, (4,), "height_trust")
    code = _first_bad(g, a, pr, vr, tr, h, ht)
    if code:
        _raise_bad(
            code,
            {
                "gyro": gyro,
                "accel": accel,
                "p_rel_body": p_rel_body,
                "v_rel_body": v_rel_body,
                "trust": trust,
                "contact_height": contact_height,
                "height_trust": height_trust,
            },
        )
    return g, a, pr, vr, tr, h, ht


class StateEstimator:
    """Two-stage estimator of paper Sec. III-H: orientation filter, then the linear KF."""

    def __init__(self, config: EstimatorConfig | None = None, params: Cheetah3Params | None = None):
        self.config = (config or EstimatorConfig()).for_robot(params or Cheetah3Params())
        self.orientation = OrientationFilter(self.config)
        self.kf = LinearKalmanFilter(self.config)
        self._default_height = np.full(4, self.config.foot_radius)
        self._kernel_state = (
            tuple(self.orientation.filter_state),
            tuple(self.kf.filter_state),
            self.kf.params,
        )

    def reset(
        self, accel=None, position=None, p_rel_body=None, yaw: float = 0.0, quaternion=None, velocity=None
    ) -> None:
        """Re-initialise both stages.

        Orientation: ``quaternion`` if given, else roll/pitch from ``accel`` and ``yaw``
        (``accel=None``: from the first update's reading). Position: ``position`` (default
        origin); velocity: ``velocity`` (default zero). Feet: p_b + R p_rel_body when both
        the orientation and ``p_rel_body`` are known now, else from the first update.
        """
        self.orientation.reset(accel=accel, yaw=yaw, quaternion=quaternion)
        feet = None
        if p_rel_body is not None and self.orientation._initialised:
            pr = _as_array(p_rel_body, (4, 3), "p_rel_body")
            if not np.all(np.isfinite(pr)):
                raise ValueError(f"p_rel_body must be finite, got {p_rel_body!r}")
            p0 = np.zeros(3) if position is None else _as_array(position, (3,), "position")
            feet = p0 + pr @ self.orientation._rot.T
        self.kf.reset(position=position, foot_positions=feet, velocity=velocity)

    def update(
        self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height=None, height_trust=None
    ) -> StateEstimate:
        """One 1 kHz tick: gyro (3,) rad/s, accel (3,) m/s² (body-frame specific force),
        leg kinematics p_rel_body / v_rel_body (4, 3) body frame, trust (4,) in [0, 1],
        contact_height (4,) world z of the foot centres (None: flat ground), height_trust
        (4,) (None: = trust). Returns the new :class:`StateEstimate`."""
        g, a, pr, vr, tr, h, ht = _check_all(
            gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust, self._default_height
        )
        return self._update_arrays(g, a, pr, vr, tr, h, ht)

    def update_trusted(self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust):
        """:meth:`update` for callers that pass C-contiguous float64 arrays of the right
        shapes (the controller's own tick): only the values are checked (non-finite ones
        raise the same errors), in the compiled call, not the types and shapes."""
        code = _first_bad(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)
        if code:
            return self.update(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)
        return self._update_arrays(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)

    def _update_arrays(self, g, a, pr, vr, tr, h, ht) -> StateEstimate:
        o, kf = self.orientation, self.kf
        rpy = np.empty(3)
        omega_world = np.empty(3)
        if o._initialised and not kf._feet_pending:
            # Both stages in one compiled call (the common tick).
            stage, code, rows, kappa = estimator_step(
                o.filter_state, kf.filter_state, kf.params, g, a, pr, vr, tr, ht, h, rpy, omega_world
            )
            return self.finish_fused(stage, code, rows, kappa, g, a, pr, vr, tr, h, ht, rpy, omega_world)
        o._update_unchecked(g, a)
        kf._update_unchecked(o._rot, a, g, pr, vr, tr, h, ht)
        _quat_to_rpy(o._q, rpy)
        np.dot(o._rot, g, out=omega_world)
        return self._estimate(g, rpy, omega_world)

    @property
    def fused_ready(self) -> bool:
        """Both stages can run as one compiled call (:func:`estimator_step`) this tick: the
        orientation is initialised and the KF's feet are placed."""
        return self.orientation._initialised and not self.kf._feet_pending

    @property
    def kernel_state(self) -> tuple:
        """(orientation, KF) states as plain tuples, and the parameter record: what a
        compiled caller passes to :func:`estimator_step` (numba unboxes plain tuples of
        arrays faster than NamedTuples)."""
        return self._kernel_state

    def finish_fused(
        self, stage, code, rows, kappa, g, a, pr, vr, tr, h, ht, rpy, omega_world
    ) -> StateEstimate:
        """After :func:`estimator_step` (here or inside the controller's compiled tick),
        with its results (stage, code, rows, κ): the rare recoveries, then the estimate.
        ``stage`` −1: the caller did not step (the stages run here); 0: the orientation went non-finite
        (only with absurd rates): re-initialise it and run the KF alone, never raising
        inside a run; a KF failure ``code``: the KF's own recovery."""
        if stage == -1:  # the caller's kernel did not step the estimator (not fused_ready)
            return self._update_arrays(g, a, pr, vr, tr, h, ht)
        o, kf = self.orientation, self.kf
        o.kappa = kappa
        if stage == 0:
            o.numerical_resets += 1
            o._initialise_from(a)
            kf._update_unchecked(o._rot, a, g, pr, vr, tr, h, ht)
            _quat_to_rpy(o._q, rpy)
            np.dot(o._rot, g, out=omega_world)
        else:
            kf.measurement_rows = rows
            if code:
                kf._recover(_KF_FAILURES[code], o._rot, pr)
        return self._estimate(g, rpy, omega_world)

    def _estimate(self, g, rpy, omega_world) -> StateEstimate:
        x = self.kf._x
        return StateEstimate(
            position=x[0:3].copy(),
            velocity=x[3:6].copy(),
            rotation=self.orientation._rot.copy(),
            quaternion=self.orientation._q.copy(),
            rpy=rpy,
            omega_world=omega_world,
            omega_body=g.copy(),
            foot_positions=x[6:].reshape(4, 3).copy(),
            acceleration_world=self.kf._u.copy(),
        )

    @property
    def numerical_resets(self) -> int:
        """Numerical failures caught by either stage."""
        return self.orientation.numerical_resets + self.kf.numerical_resets


class GroundTruthEstimator:
    """Drop-in replacement that returns the simulator's true state (ablation
    ``estimator=ground-truth``). Same ``reset``/``update`` signatures as
    :class:`StateEstimator`; the sensor inputs are checked but ignored, except that foot
    positions are p_b + R p_rel_body unless the truth gives them."""

    def __init__(self, config: EstimatorConfig | None = None, params: Cheetah3Params | None = None):
        self.config = (config or EstimatorConfig()).for_robot(params or Cheetah3Params())
        self._default_height = np.full(4, self.config.foot_radius)
        self.numerical_resets = 0
        idle = LinearKalmanFilter(self.config)
        self._kernel_state = (
            tuple(OrientationState(np.array([1.0, 0.0, 0.0, 0.0]), np.eye(3))),
            tuple(idle.filter_state),
            idle.params,
        )
        self._clear()

    def _clear(self) -> None:
        self._has_truth = False
        self._p = np.zeros(3)
        self._v = np.zeros(3)
        self._v_prev = None
        self._q = np.array([1.0, 0.0, 0.0, 0.0])
        self._rot = np.eye(3)
        self._w = np.zeros(3)
        self._feet = None
        self._acc = np.zeros(3)

    def reset(
        self, accel=None, position=None, p_rel_body=None, yaw: float = 0.0, quaternion=None, velocity=None
    ) -> None:
        """Forget the truth; ``set_truth`` must be called before the next ``update``."""
        self._clear()

    def set_truth(
        self, position, velocity, quaternion, omega_body, foot_positions=None, acceleration_world=None
    ) -> None:
        """Set the true state: position (3,) world, velocity (3,) world, quaternion (4,)
        (w, x, y, z) body → world, omega_body (3,) body frame; optionally foot_positions
        (4, 3) world and acceleration_world (3,) (default: the difference of successive
        velocities over ``config.dt``, so call this once per tick)."""
        p = _as_array(position, (3,), "position")
        v = _as_array(velocity, (3,), "velocity")
        q = _as_array(quaternion, (4,), "quaternion")
        w = _as_array(omega_body, (3,), "omega_body")
        for name, arr, raw in (
            ("position", p, position),
            ("velocity", v, velocity),
            ("quaternion", q, quaternion),
            ("omega_body", w, omega_body),
        ):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite, got {raw!r}")
        n = float(np.linalg.norm(q))
        if n < 1e-9:
            raise ValueError(f"quaternion must be non-zero, got {quaternion!r}")
        self._p = p.copy()
        self._q = q / n
        _quat_to_rot(self._q, self._rot)
        self._w = w.copy()
        if foot_positions is not None:
            f = _as_array(foot_positions, (4, 3), "foot_positions")
            if not np.all(np.isfinite(f)):
                raise ValueError(f"foot_positions must be finite, got {foot_positions!r}")
            self._feet = f.copy()
        else:
            self._feet = None
        if acceleration_world is not None:
            acc = _as_array(acceleration_world, (3,), "acceleration_world")
            if not np.all(np.isfinite(acc)):
                raise ValueError(f"acceleration_world must be finite, got {acceleration_world!r}")
            self._acc = acc.copy()
        elif self._v_prev is not None:
            self._acc = (v - self._v_prev) / self.config.dt
        else:
            self._acc = np.zeros(3)
        self._v = v.copy()
        self._v_prev = v.copy()
        self._has_truth = True

    fused_ready = False
    """The compiled tick never steps this estimator: :meth:`finish_fused` reads the truth."""

    @property
    def kernel_state(self) -> tuple:
        """Placeholder states of :class:`StateEstimator`'s types, so that the controller's
        compiled tick takes either estimator (it never steps these)."""
        return self._kernel_state

    def finish_fused(
        self, stage, code, rows, kappa, g, a, pr, vr, tr, h, ht, rpy, omega_world
    ) -> StateEstimate:
        """The controller tick's estimate (the interface of :meth:`StateEstimator.finish_fused`):
        the truth last given to :meth:`set_truth`, the inputs checked."""
        return self.update(g, a, pr, vr, tr, h, ht)

    def update_trusted(self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust):
        """:meth:`update` (the same checks: this estimator is not on the hot path)."""
        return self.update(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)

    def update(
        self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height=None, height_trust=None
    ) -> StateEstimate:
        """Return the true state last given to ``set_truth`` (inputs checked, then ignored)."""
        _, _, pr, _, _, _, _ = _check_all(
            gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust, self._default_height
        )
        if not self._has_truth:
            raise RuntimeError("GroundTruthEstimator.set_truth must be called before update")
        feet = self._feet if self._feet is not None else self._p + pr @ self._rot.T
        rpy = np.empty(3)
        _quat_to_rpy(self._q, rpy)
        return StateEstimate(
            position=self._p.copy(),
            velocity=self._v.copy(),
            rotation=self._rot.copy(),
            quaternion=self._q.copy(),
            rpy=rpy,
            omega_world=self._rot @ self._w,
            omega_body=self._w.copy(),
            foot_positions=np.array(feet, dtype=float),
            acceleration_world=self._acc.copy(),
        )
