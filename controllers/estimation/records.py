"""The estimator's configuration, its compiled parameter record and its result record
(paper Sec. III-H; the model and the noise: ``controllers.estimation``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from cheetah3_gym.plant.params import GRAVITY, Cheetah3Params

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
