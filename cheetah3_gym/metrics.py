"""Episode metrics computed from ground truth (for scoring; never seen by a controller).

* ``fell``: the trunk touched the ground, or |roll| or |pitch| exceeded 60°.
* ``velocity_rmse_mps``: RMSE between the commanded horizontal velocity (body frame: forward,
  lateral) and the true horizontal trunk velocity in the heading frame, over the steady
  state (after ``settle_s``), sampled at 1 kHz after a moving average over
  ``smoothing_s`` (the runner uses one period of the gait: the surge within a stride is
  not a tracking error).
* ``yaw_rate_rmse_radps``: the same for the yaw rate.
* ``distance_m``: horizontal path length of the trunk (``displacement_m``: start to end).
* ``cot``: cost of transport E / (m g d): battery energy of the motors (computer's 85 W
  excluded, paper Sec. IV-A) over the distance travelled, equal to mean P / (m g v).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from cheetah3_gym.params import GRAVITY
from cheetah3_gym.rotations import roll_pitch_from_quaternion, yaw_from_quaternion  # noqa: F401

FALL_TILT_RAD = math.radians(60.0)


@dataclass
class EpisodeMetrics:
    fell: bool = False
    duration_s: float = 0.0
    distance_m: float = 0.0
    mean_speed_mps: float = 0.0
    velocity_rmse_mps: float = float("nan")
    yaw_rate_rmse_radps: float = float("nan")
    cot: float = float("nan")
    energy_j: float = 0.0
    solver_failures: int = 0
    fallbacks: int = 0
    estimator_resets: int = 0
    diverged: bool = False
    realtime_factor: float = 0.0
    max_tilt_deg: float = 0.0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        out = asdict(self)
        extra = out.pop("extra")
        out.update(extra)
        return out


class MetricsRecorder:
    """Accumulates per-tick ground truth into ``EpisodeMetrics``."""

    def __init__(
        self, mass: float, settle_s: float = 3.0, smoothing_s: float = 0.25, control_dt: float = 0.001
    ):
        self.mass = mass
        self.settle_s = settle_s
        self.control_dt = control_dt
        self.window = max(1, int(round(smoothing_s / control_dt)))
        self.reset()

    def reset(self) -> None:
        self._t: list[float] = []
        self._v: list[tuple[float, float, float]] = []  # vx, vy heading frame, yaw rate
        self._cmd: list[tuple[float, float, float]] = []
        self._start = None
        self._last = None
        self._path = 0.0
        self.fell = False
        self.max_tilt = 0.0

    def record(
        self,
        time: float,
        position: np.ndarray,
        quaternion: np.ndarray,
        velocity_world: np.ndarray,
        omega_body: np.ndarray,
        command: tuple[float, float, float],
        trunk_contact: bool,
        reference_velocity: np.ndarray | None = None,
    ) -> bool:
        """Record one tick; returns True when this tick is a fall."""
        if self._start is None:
            self._start = position.copy()
            self._last = position.copy()
        self._path += math.hypot(position[0] - self._last[0], position[1] - self._last[1])
        self._last = position.copy()
        roll, pitch = roll_pitch_from_quaternion(quaternion)
        tilt = max(abs(roll), abs(pitch))
        self.max_tilt = max(self.max_tilt, tilt)
        yaw = yaw_from_quaternion(quaternion)
        c, s = math.cos(yaw), math.sin(yaw)
        vx = c * velocity_world[0] + s * velocity_world[1]
        vy = -s * velocity_world[0] + c * velocity_world[1]
        # World yaw rate from the body rates: ψ̇ = (sin φ ω_y + cos φ ω_z) / cos θ.
        yaw_rate = (math.sin(roll) * omega_body[1] + math.cos(roll) * omega_body[2]) / max(
            math.cos(pitch), 1e-3
        )
        self._t.append(time)
        self._v.append((vx, vy, yaw_rate))
        self._cmd.append(tuple(command))
        fall = trunk_contact or tilt > FALL_TILT_RAD
        if fall:
            self.fell = True
        return fall

    def finish(self, energy_j: float, wall_s: float, **counts) -> EpisodeMetrics:
        m = EpisodeMetrics()
        if not self._t:
            return m
        t = np.asarray(self._t)
        v = np.asarray(self._v)
        cmd = np.asarray(self._cmd)
        m.fell = self.fell
        m.duration_s = float(t[-1])
        m.distance_m = float(self._path)
        m.extra["displacement_m"] = float(np.hypot(*(self._last[:2] - self._start[:2])))
        m.mean_speed_mps = m.distance_m / max(m.duration_s, 1e-9)
        steady = t >= self.settle_s
        if steady.sum() > self.window:
            kernel = np.ones(self.window) / self.window
            vs = np.stack([np.convolve(v[:, k], kernel, mode="valid") for k in range(3)], axis=1)
            cs = cmd[self.window - 1 :]
            mask = steady[self.window - 1 :]
            err = vs[mask, :2] - cs[mask, :2]
            m.velocity_rmse_mps = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
            m.yaw_rate_rmse_radps = float(np.sqrt(np.mean((vs[mask, 2] - cs[mask, 2]) ** 2)))
        m.energy_j = float(energy_j)
        if self._path > 0.05:
            m.cot = float(energy_j / (self.mass * GRAVITY * self._path))
        m.realtime_factor = m.duration_s / max(wall_s, 1e-9)
        m.max_tilt_deg = math.degrees(self.max_tilt)
        for key, value in counts.items():
            if hasattr(m, key):
                setattr(m, key, value)
            else:
                m.extra[key] = value
        return m
