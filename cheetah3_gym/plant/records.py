"""Small typed records that cross the plant/controller boundary.

The controllers see the plant only through these: ``SensorReading`` (what the robot's
sensors report at each 1 kHz locomotion tick) in, ``LegCommand`` (what the locomotion
computer sends to the four leg controllers) out. ``GroundTruth`` is for scoring and
ablations only; the reference controller never reads it unless asked to
(``estimator="ground-truth"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Fields of a ``LegCommand``, in the order of its packed (11, 4, 3) array. All per leg,
#: per axis (x, y, z) or per joint (abad, hip, knee). Cartesian quantities are in the body
#: frame, relative to the trunk origin.
COMMAND_FIELDS: tuple[str, ...] = (
    "p_des",  # desired foot position, body frame, m
    "v_des",  # desired foot velocity relative to the body, body frame, m/s
    "kp_cart",  # Cartesian stiffness, diagonal, N/m
    "kd_cart",  # Cartesian damping, diagonal, N·s/m
    "f_ff",  # feedforward force the foot applies to the world, body frame, N
    "q_des",  # desired joint angles, rad
    "qd_des",  # desired joint velocities, rad/s
    "kp_joint",  # joint stiffness, N·m/rad
    "kd_joint",  # joint damping, N·m·s/rad
    "tau_ff",  # feedforward joint torque, N·m
    "tau_residual",  # extra joint torque added at the leg level (residual policies), N·m
)
_FIELD_INDEX = {name: i for i, name in enumerate(COMMAND_FIELDS)}


class LegCommand:
    """Commands for the four leg controllers, held until the next locomotion tick.

    The leg-level law (paper eq. 8, plus joint PD; runs at 4.5 kHz on the leg controller) is

        τ = Jᵀ [K_p (p_des − p) + K_d (v_des − v) + f_ff] + K_pj (q_des − q) + K_dj (q̇_des − q̇)
            + τ_ff + τ_residual

    so the Cartesian mode (swing legs), the force mode (stance legs: ``f_ff`` only) and the
    joint-PD mode (``kp_joint``, ``kd_joint``) are all special cases. Fields are (4, 3)
    arrays (legs FR, FL, HR, HL), views into one packed (11, 4, 3) array ``data``.
    """

    __slots__ = ("data",)

    def __init__(self, **fields: np.ndarray):
        self.data = np.zeros((len(COMMAND_FIELDS), 4, 3))
        for name, value in fields.items():
            self[name] = value

    # Named access -----------------------------------------------------------------------
    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[_FIELD_INDEX[name]]
        except KeyError:
            raise KeyError(f"unknown LegCommand field {name!r}: expected one of {COMMAND_FIELDS}") from None

    def __setitem__(self, name: str, value) -> None:
        if name not in _FIELD_INDEX:
            raise KeyError(f"unknown LegCommand field {name!r}: expected one of {COMMAND_FIELDS}")
        arr = np.asarray(value, dtype=float)
        if arr.shape not in ((4, 3), (12,), (3,), ()):
            raise ValueError(
                f"LegCommand.{name} has shape {arr.shape}: expected (4, 3), (12,), "
                "(3,) (same for every leg) or a scalar"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"LegCommand.{name} = {arr!r}: expected finite values")
        self.data[_FIELD_INDEX[name]] = arr.reshape(4, 3) if arr.shape == (12,) else arr

    def __getattr__(self, name: str) -> np.ndarray:
        if name in _FIELD_INDEX:
            return self.data[_FIELD_INDEX[name]]
        raise AttributeError(name)

    def copy(self) -> LegCommand:
        out = LegCommand()
        out.data[:] = self.data
        return out

    def clear(self) -> None:
        self.data[:] = 0.0

    @classmethod
    def from_dict(cls, fields: dict) -> LegCommand:
        unknown = sorted(set(fields) - set(COMMAND_FIELDS))
        if unknown:
            raise KeyError(f"unknown LegCommand fields {unknown}: expected names from {COMMAND_FIELDS}")
        return cls(**fields)

    @classmethod
    def joint_pd(cls, q_des, kp: float = 300.0, kd: float = 8.0, qd_des=0.0, tau_ff=0.0) -> LegCommand:
        """Joint PD on all twelve joints (the leg controllers' joint-PD mode)."""
        return cls(q_des=q_des, qd_des=qd_des, kp_joint=kp, kd_joint=kd, tau_ff=tau_ff)

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first non-finite field."""
        if not np.isfinite(self.data).all():
            bad = [
                COMMAND_FIELDS[i] for i in range(len(COMMAND_FIELDS)) if not np.isfinite(self.data[i]).all()
            ]
            raise ValueError(f"LegCommand fields {bad} hold NaN or infinite values: expected finite")

    def __repr__(self) -> str:
        nonzero = [n for i, n in enumerate(COMMAND_FIELDS) if np.any(self.data[i])]
        return f"LegCommand(nonzero fields: {nonzero})"


@dataclass
class SensorReading:
    """What the robot's sensors report at one locomotion tick (the controller's only input).

    ``gyro`` body-frame angular velocity (rad/s) and ``accel`` body-frame specific force
    (m/s²; +9.81 along body z when level and at rest), both with white noise and bias;
    ``q`` encoder angles (rad, quantised), ``qd`` joint velocities filtered by the leg
    controllers at 4.5 kHz (rad/s), ``tau`` joint torques the drives report from motor
    current (N·m; the true torque differs by the actuator's torque error and friction).
    """

    time: float
    gyro: np.ndarray
    accel: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray

    def copy(self) -> SensorReading:
        return SensorReading(
            self.time, self.gyro.copy(), self.accel.copy(), self.q.copy(), self.qd.copy(), self.tau.copy()
        )


@dataclass
class GroundTruth:
    """Simulator state for scoring and ablations; never part of a policy's observation."""

    time: float
    position: np.ndarray  # trunk origin, world, m
    quaternion: np.ndarray  # trunk orientation (w, x, y, z)
    rotation: np.ndarray  # body → world (3, 3)
    velocity_world: np.ndarray  # trunk origin velocity, world, m/s
    omega_body: np.ndarray  # trunk angular velocity, body frame, rad/s
    q: np.ndarray  # true joint angles
    qd: np.ndarray  # true joint velocities
    foot_positions_world: np.ndarray  # (4, 3) foot sphere centres
    foot_forces_world: np.ndarray  # (4, 3) contact forces on the feet
    foot_contact: np.ndarray  # (4,) bool
    tau: np.ndarray  # true joint torques from the actuators
