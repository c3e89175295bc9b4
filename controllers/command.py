"""Operator command → smooth, bounded CoM and yaw reference, paper Sec. III (intro).

"The operator provides high-level commands by giving a desired translational velocity,
ṗ_d, and turning rate, ψ̇_d. These commands are used to plan a smooth and controllable CoM
reference trajectory that is relayed to the body and leg controllers."

:class:`CommandFilter` turns a body-frame velocity command (forward ``vx``, lateral ``vy``)
and a yaw-rate command into

* a filtered body-frame velocity and yaw rate: clipped to the speed limits, then
  smoothed by a first-order lag (time constant ``smoothing_time_constant``, exact
  discretisation) whose change per update is limited by the acceleration limits;
* a desired yaw ψ_d integrated from the filtered yaw rate, kept within
  ``max_yaw_error`` of the estimate and expressed next to it (so a wrapped or unwrapped
  estimator yaw both work);
* a world-frame desired velocity ṗ_d = R_z(ψ_d) (vx, vy, 0);
* a desired xy position integrated from ṗ_d (trapezoidal rule) and kept within
  ``max_position_error`` of the estimate, so that a blocked robot does not wind up a large
  position error (the MIT code clamps its desired position the same way, by 0.1 m).

:meth:`CommandFilter.trajectory` extends the reference over an MPC horizon (eq. 5's
``x_ref``) by running the same filter forward with the last command held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["CommandConfig", "Reference", "CommandFilter"]


@dataclass(frozen=True)
class CommandConfig:
    """Limits and smoothing of the command filter."""

    max_forward_speed: float = 3.0
    """m/s: the MPC paper's fastest gait on Cheetah 3 (gallop, 3.0 m/s; REFERENCE.md)."""
    max_backward_speed: float = 1.0
    """m/s, own choice: the same 1 m/s the MPC paper shows sideways."""
    max_lateral_speed: float = 1.0
    """m/s: MPC paper, 1 m/s lateral (REFERENCE.md)."""
    max_yaw_rate: float = math.pi
    """rad/s: MPC paper, 180°/s (REFERENCE.md)."""
    max_acceleration: float = 1.5
    """m/s², forward: own choice, about 0.15 g, which the trot follows without large
    pitch."""
    max_lateral_acceleration: float = 1.5
    """m/s², sideways: same as forward."""
    max_yaw_acceleration: float = 3.0
    """rad/s², own choice: 0 → 180°/s in about 1 s."""
    smoothing_time_constant: float = 0.05
    """s, first-order lag in front of the rate limit (0: rate limit only). Own choice:
    rounds off the corners of the acceleration ramps (the rate limit dominates until
    within ~7 cm/s of the command)."""
    max_position_error: float = 0.1
    """m, xy distance the desired position may lead or lag the estimate (MIT code's
    clamp, 0.1 m)."""
    max_yaw_error: float = 0.2
    """rad the desired yaw may lead or lag the estimate (own choice, ~11°: the same idea
    as the position clamp, for a robot that cannot turn)."""

    def __post_init__(self) -> None:
        for name in (
            "max_forward_speed",
            "max_backward_speed",
            "max_lateral_speed",
            "max_yaw_rate",
            "max_acceleration",
            "max_lateral_acceleration",
            "max_yaw_acceleration",
            "smoothing_time_constant",
            "max_position_error",
            "max_yaw_error",
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0.0:
                raise ValueError(f"CommandConfig.{name} = {v!r}: expected a finite number >= 0")
        for name in ("max_acceleration", "max_lateral_acceleration", "max_yaw_acceleration"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"CommandConfig.{name} = {getattr(self, name)!r}: expected > 0")


class Reference(NamedTuple):
    """The CoM and yaw reference after one :meth:`CommandFilter.update` (fresh arrays)."""

    velocity_body: np.ndarray
    """(2,) filtered (vx, vy) command, body (yaw) frame, m/s."""
    velocity_world: np.ndarray
    """(3,) desired CoM velocity ṗ_d, world frame (z component 0), m/s."""
    yaw: float
    """ψ_d, rad, within ``max_yaw_error`` of the estimate."""
    yaw_rate: float
    """ψ̇_d, rad/s."""
    position_xy: np.ndarray
    """(2,) desired CoM xy, world frame, m, within ``max_position_error`` of the estimate."""
    command: np.ndarray
    """(3,) the command after clipping to the limits: vx, vy (m/s), yaw rate (rad/s)."""


def _finite(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {value!r}: expected a finite number") from None
    if not math.isfinite(v):
        raise ValueError(f"{what} = {value!r}: expected a finite number")
    return v


def _wrap_pi(a: float) -> float:
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


class CommandFilter:
    """Velocity and turning command → smooth, bounded reference (paper Sec. III).

    Call :meth:`update` every locomotion tick; the first call (and the first after
    :meth:`reset`) anchors the desired position and yaw at the estimate with zero
    velocity.
    """

    def __init__(self, config: CommandConfig | None = None):
        self.config = config or CommandConfig()
        if not isinstance(self.config, CommandConfig):
            raise ValueError(f"config = {config!r}: expected a CommandConfig")
        self.reset()

    def reset(self) -> None:
        """Zero the filtered velocities; the next update re-anchors at the estimate."""
        self._initialised = False
        self._v = [0.0, 0.0]
        self._w = 0.0
        self._cmd = [0.0, 0.0, 0.0]
        self._yaw = 0.0
        self._p = [0.0, 0.0]

    def track(self, velocity_world, yaw: float, position) -> None:
        """Re-anchor the reference at the robot's current motion: filtered velocity = the
        given world velocity (in the heading frame), yaw and position as given. The next
        updates then ramp from there to the command within the acceleration limits (used
        after a push: the reference does not demand an instant stop)."""
        vx, vy = float(velocity_world[0]), float(velocity_world[1])
        yaw = _finite(yaw, "yaw")
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ValueError(f"velocity_world = {velocity_world!r}: expected finite values")
        c, s = math.cos(yaw), math.sin(yaw)
        self._initialised = True
        self._v = [c * vx + s * vy, -s * vx + c * vy]
        self._yaw = yaw
        self._p = [float(position[0]), float(position[1])]

    # --- the filter law, shared by update and trajectory ----------------------------------
    def _filter(self, v, w, cmd, dt):
        """One filter step from (v, w) toward cmd over dt; returns new (vx, vy, w)."""
        c = self.config
        tau = c.smoothing_time_constant
        alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
        out = []
        for cur, target, amax in (
            (v[0], cmd[0], c.max_acceleration),
            (v[1], cmd[1], c.max_lateral_acceleration),
            (w, cmd[2], c.max_yaw_acceleration),
        ):
            step = alpha * (target - cur)
            lim = amax * dt
            if step > lim:
                step = lim
            elif step < -lim:
                step = -lim
            out.append(cur + step)
        return out

    def _clip_command(self, vx, vy, wz):
        c = self.config
        return [
            min(max(vx, -c.max_backward_speed), c.max_forward_speed),
            min(max(vy, -c.max_lateral_speed), c.max_lateral_speed),
            min(max(wz, -c.max_yaw_rate), c.max_yaw_rate),
        ]

    def update(
        self, cmd_vx: float, cmd_vy: float, cmd_yaw_rate: float, dt: float, yaw_est: float, p_est: np.ndarray
    ) -> Reference:
        """One tick: command (body frame vx, vy in m/s; yaw rate in rad/s), tick ``dt`` s,
        estimated yaw (rad) and CoM position (world, (2,) or (3,), m)."""
        if (
            isinstance(cmd_vx, float)
            and isinstance(cmd_vy, float)
            and isinstance(cmd_yaw_rate, float)
            and isinstance(dt, float)
            and isinstance(yaw_est, float)
            and math.isfinite(cmd_vx + cmd_vy + cmd_yaw_rate + dt + yaw_est)
        ):
            # The controller's tick: finite floats (np.float64 included).
            vx, vy, wz, dt, yaw_est = (
                float(cmd_vx),
                float(cmd_vy),
                float(cmd_yaw_rate),
                float(dt),
                float(yaw_est),
            )
        else:
            vx = _finite(cmd_vx, "cmd_vx")
            vy = _finite(cmd_vy, "cmd_vy")
            wz = _finite(cmd_yaw_rate, "cmd_yaw_rate")
            dt = _finite(dt, "dt")
            yaw_est = _finite(yaw_est, "yaw_est")
        if dt <= 0.0:
            raise ValueError(f"dt = {dt!r}: expected > 0 s")
        try:
            if type(p_est) is np.ndarray:
                if p_est.ndim != 1 or p_est.shape[0] not in (2, 3):
                    raise ValueError
            elif len(p_est) not in (2, 3) or np.ndim(p_est) != 1:
                raise ValueError
            px, py = float(p_est[0]), float(p_est[1])
            pz = float(p_est[-1])
        except (TypeError, ValueError):
            px = py = pz = math.nan
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            raise ValueError(f"p_est = {p_est!r}: expected a finite (2,) or (3,) world position")
        c = self.config
        if not self._initialised:
            self._initialised = True
            self._v = [0.0, 0.0]
            self._w = 0.0
            self._yaw = yaw_est
            self._p = [px, py]
        cmd = self._clip_command(vx, vy, wz)
        self._cmd = cmd
        yaw0 = self._yaw
        cy0, sy0 = math.cos(yaw0), math.sin(yaw0)
        v0w = (cy0 * self._v[0] - sy0 * self._v[1], sy0 * self._v[0] + cy0 * self._v[1])
        w0 = self._w
        nvx, nvy, nw = self._filter(self._v, self._w, cmd, dt)
        yaw = yaw0 + 0.5 * dt * (w0 + nw)
        # keep ψ_d near the estimate, expressed next to it
        err = _wrap_pi(yaw - yaw_est)
        err = min(max(err, -c.max_yaw_error), c.max_yaw_error)
        yaw = yaw_est + err
        cy, sy = math.cos(yaw), math.sin(yaw)
        vwx = cy * nvx - sy * nvy
        vwy = sy * nvx + cy * nvy
        x = self._p[0] + 0.5 * dt * (v0w[0] + vwx)
        y = self._p[1] + 0.5 * dt * (v0w[1] + vwy)
        ex, ey = x - px, y - py
        dist = math.hypot(ex, ey)
        if dist > c.max_position_error:
            k = c.max_position_error / dist
            x = px + ex * k
            y = py + ey * k
        self._v = [nvx, nvy]
        self._w = nw
        self._yaw = yaw
        self._p = [x, y]
        return Reference(
            np.array([nvx, nvy]), np.array([vwx, vwy, 0.0]), yaw, nw, np.array([x, y]), np.array(cmd)
        )

    def trajectory(
        self,
        horizon: int,
        dt_mpc: float,
        height: float,
        roll: float = 0.0,
        pitch: float = 0.0,
        first_step: int = 1,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """MPC reference states (horizon, 12): rows (roll, pitch, yaw, x, y, z, ω_x, ω_y,
        ω_z, v_x, v_y, v_z), world frame, the order of paper eq. (5)'s state (MPC paper).

        Row k is the reference ``(k + first_step) · dt_mpc`` s ahead of the last update
        (first_step = 1: the states x_1 … x_N that the MPC predicts from x_0). It runs
        the filter forward with the last (clipped) command held, at ``dt_mpc``
        resolution: yaw and xy are integrated with the trapezoidal rule, which is what a
        zero-order-hold double integrator does under the reference's piecewise-constant
        accelerations. ``height`` (m, world z), ``roll`` and ``pitch`` (rad) come from
        posture adjustment (Sec. III-G) and are held constant; roll and pitch rates and
        v_z are 0.
        """
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon = {horizon!r}: expected an integer >= 1")
        if isinstance(first_step, bool) or not isinstance(first_step, (int, np.integer)) or first_step < 0:
            raise ValueError(f"first_step = {first_step!r}: expected an integer >= 0")
        dt = _finite(dt_mpc, "dt_mpc")
        if dt <= 0.0:
            raise ValueError(f"dt_mpc = {dt_mpc!r}: expected > 0 s")
        z = _finite(height, "height")
        roll = _finite(roll, "roll")
        pitch = _finite(pitch, "pitch")
        if out is None:
            out = np.zeros((horizon, 12))
        elif out.shape != (horizon, 12) or out.dtype != np.float64:
            raise ValueError(f"out: shape {out.shape} dtype {out.dtype}: expected ({horizon}, 12) float64")
        v = list(self._v)
        w = self._w
        yaw = self._yaw
        x, y = self._p
        cy, sy = math.cos(yaw), math.sin(yaw)
        vw = (cy * v[0] - sy * v[1], sy * v[0] + cy * v[1])
        for j in range(horizon + first_step):
            k = j - first_step
            if k >= 0:
                out[k] = (roll, pitch, yaw, x, y, z, 0.0, 0.0, w, vw[0], vw[1], 0.0)
            if k == horizon - 1:
                break
            nvx, nvy, nw = self._filter(v, w, self._cmd, dt)
            nyaw = yaw + 0.5 * dt * (w + nw)
            cy, sy = math.cos(nyaw), math.sin(nyaw)
            nvw = (cy * nvx - sy * nvy, sy * nvx + cy * nvy)
            x += 0.5 * dt * (vw[0] + nvw[0])
            y += 0.5 * dt * (vw[1] + nvw[1])
            v, w, yaw, vw = [nvx, nvy], nw, nyaw, nvw
        return out

    # --- state ---------------------------------------------------------------------------
    @property
    def velocity_body(self) -> np.ndarray:
        """(2,) current filtered body-frame velocity command, m/s."""
        return np.array(self._v)

    @property
    def yaw_rate(self) -> float:
        return self._w

    @property
    def yaw(self) -> float:
        return self._yaw

    @property
    def position_xy(self) -> np.ndarray:
        return np.array(self._p)
