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
from numba import njit

from cheetah3_gym.controllers.records import param_record
from cheetah3_gym.plant.fmath import hypot2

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


# Flat filter state (one float64 array, so that the 1 kHz update is one compiled call):
# initialised, filtered body velocity (2), yaw rate, yaw, desired xy (2), clipped command (3).
_INIT, _VX, _VY, _W, _YAW, _PX, _PY, _CX, _CY, _CW = range(10)

COMMAND_PARAMS = np.dtype(
    [
        ("smoothing_time_constant", np.float64),
        ("max_acceleration", np.float64),
        ("max_lateral_acceleration", np.float64),
        ("max_yaw_acceleration", np.float64),
        ("max_forward_speed", np.float64),
        ("max_backward_speed", np.float64),
        ("max_lateral_speed", np.float64),
        ("max_yaw_rate", np.float64),
        ("max_position_error", np.float64),
        ("max_yaw_error", np.float64),
    ],
    align=True,
)
"""The filter's constants as the compiled update reads them: a record with the
:class:`CommandConfig` fields of the same names (built by :func:`command_params`)."""


def command_params(config: CommandConfig) -> np.ndarray:
    """The (1,) :data:`COMMAND_PARAMS` record of ``config``."""
    return param_record(COMMAND_PARAMS, config)


@njit(cache=True)
def _filter_step(v0, v1, w, c0, c1, c2, dt, prm):
    """One filter step from (v, w) toward the command (c0, c1, c2) over dt: the
    first-order lag (exact discretisation), each change limited by ``a_max · dt``;
    ``prm``: a (1,) :data:`COMMAND_PARAMS` record."""
    cfg = prm[0]
    tau = cfg.smoothing_time_constant
    alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
    out0 = v0
    out1 = v1
    out2 = w
    for k in range(3):
        if k == 0:
            cur, target, amax = v0, c0, cfg.max_acceleration
        elif k == 1:
            cur, target, amax = v1, c1, cfg.max_lateral_acceleration
        else:
            cur, target, amax = w, c2, cfg.max_yaw_acceleration
        step = alpha * (target - cur)
        lim = amax * dt
        if step > lim:
            step = lim
        elif step < -lim:
            step = -lim
        if k == 0:
            out0 = cur + step
        elif k == 1:
            out1 = cur + step
        else:
            out2 = cur + step
    return out0, out1, out2


@njit(cache=True)
def _update_kernel(st, prm, vx, vy, wz, dt, yaw_est, px, py, out):
    """One tick of :meth:`CommandFilter.update` on the flat state ``st`` (inputs checked).
    ``out`` (10,): filtered body velocity (2), world velocity (3, z = 0), yaw, yaw rate,
    desired xy (2), and nothing at index 9; the clipped command is left in ``st``.
    ``prm``: a (1,) :data:`COMMAND_PARAMS` record."""
    cfg = prm[0]
    if st[_INIT] == 0.0:
        st[_INIT] = 1.0
        st[_VX] = 0.0
        st[_VY] = 0.0
        st[_W] = 0.0
        st[_YAW] = yaw_est
        st[_PX] = px
        st[_PY] = py
    c0 = min(max(vx, -cfg.max_backward_speed), cfg.max_forward_speed)
    c1 = min(max(vy, -cfg.max_lateral_speed), cfg.max_lateral_speed)
    c2 = min(max(wz, -cfg.max_yaw_rate), cfg.max_yaw_rate)
    st[_CX] = c0
    st[_CY] = c1
    st[_CW] = c2
    yaw0 = st[_YAW]
    v0 = st[_VX]
    v1 = st[_VY]
    cy0, sy0 = math.cos(yaw0), math.sin(yaw0)
    v0wx = cy0 * v0 - sy0 * v1
    v0wy = sy0 * v0 + cy0 * v1
    w0 = st[_W]
    nvx, nvy, nw = _filter_step(v0, v1, w0, c0, c1, c2, dt, prm)
    yaw = yaw0 + 0.5 * dt * (w0 + nw)
    # keep ψ_d near the estimate, expressed next to it
    a = yaw - yaw_est
    err = a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))
    err = min(max(err, -cfg.max_yaw_error), cfg.max_yaw_error)
    yaw = yaw_est + err
    cy, sy = math.cos(yaw), math.sin(yaw)
    vwx = cy * nvx - sy * nvy
    vwy = sy * nvx + cy * nvy
    x = st[_PX] + 0.5 * dt * (v0wx + vwx)
    y = st[_PY] + 0.5 * dt * (v0wy + vwy)
    ex, ey = x - px, y - py
    dist = hypot2(ex, ey)  # Python's math.hypot to the bit
    if dist > cfg.max_position_error:
        k = cfg.max_position_error / dist
        x = px + ex * k
        y = py + ey * k
    st[_VX] = nvx
    st[_VY] = nvy
    st[_W] = nw
    st[_YAW] = yaw
    st[_PX] = x
    st[_PY] = y
    out[0] = nvx
    out[1] = nvy
    out[2] = vwx
    out[3] = vwy
    out[4] = 0.0
    out[5] = yaw
    out[6] = nw
    out[7] = x
    out[8] = y


@njit(cache=True)
def _trajectory_kernel(st, prm, horizon, dt, z, roll, pitch, first_step, out):
    """:meth:`CommandFilter.trajectory` on the flat state (inputs checked)."""
    v0 = st[_VX]
    v1 = st[_VY]
    w = st[_W]
    yaw = st[_YAW]
    x = st[_PX]
    y = st[_PY]
    c0, c1, c2 = st[_CX], st[_CY], st[_CW]
    cy, sy = math.cos(yaw), math.sin(yaw)
    vwx = cy * v0 - sy * v1
    vwy = sy * v0 + cy * v1
    for j in range(horizon + first_step):
        k = j - first_step
        if k >= 0:
            row = out[k]
            row[0] = roll
            row[1] = pitch
            row[2] = yaw
            row[3] = x
            row[4] = y
            row[5] = z
            row[6] = 0.0
            row[7] = 0.0
            row[8] = w
            row[9] = vwx
            row[10] = vwy
            row[11] = 0.0
        if k == horizon - 1:
            break
        nvx, nvy, nw = _filter_step(v0, v1, w, c0, c1, c2, dt, prm)
        nyaw = yaw + 0.5 * dt * (w + nw)
        cy, sy = math.cos(nyaw), math.sin(nyaw)
        nvwx = cy * nvx - sy * nvy
        nvwy = sy * nvx + cy * nvy
        x += 0.5 * dt * (vwx + nvwx)
        y += 0.5 * dt * (vwy + nvwy)
        v0, v1, w, yaw, vwx, vwy = nvx, nvy, nw, nyaw, nvwx, nvwy


class CommandFilter:
    """Velocity and turning command → smooth, bounded reference (paper Sec. III).

    Call :meth:`update` every locomotion tick; the first call (and the first after
    :meth:`reset`) anchors the desired position and yaw at the estimate with zero
    velocity. The filter's state is one flat array and each update one compiled call.
    """

    def __init__(self, config: CommandConfig | None = None):
        self.config = config or CommandConfig()
        if not isinstance(self.config, CommandConfig):
            raise ValueError(f"config = {config!r}: expected a CommandConfig")
        self.params = command_params(self.config)
        """The (1,) :data:`COMMAND_PARAMS` record the compiled update reads."""
        self._s = np.zeros(10)
        self._out = np.zeros(10)
        self._views = (self._out[0:2], self._out[2:5], self._out[7:9], self._s[7:10])
        """The output's fields as :meth:`update_tick` hands them out."""
        self.kernel_state = (self._s, self.params, self._out)
        """(state (10,), the (1,) :data:`COMMAND_PARAMS` record, output (10,)): what a
        compiled caller hands to ``_update_kernel`` (the controller's MPC tick, which
        updates the filter inside its own call; :meth:`reference_views` reads the result)."""
        self.reset()

    def reset(self) -> None:
        """Zero the filtered velocities; the next update re-anchors at the estimate."""
        self._s[:] = 0.0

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
        st = self._s
        st[_INIT] = 1.0
        st[_VX] = c * vx + s * vy
        st[_VY] = -s * vx + c * vy
        st[_YAW] = yaw
        st[_PX] = float(position[0])
        st[_PY] = float(position[1])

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
            vx, vy, wz, dt, yaw_est = cmd_vx, cmd_vy, cmd_yaw_rate, dt, yaw_est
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
        o = self._out
        _update_kernel(
            self._s, self.params, float(vx), float(vy), float(wz), float(dt), float(yaw_est), px, py, o
        )
        return Reference(
            o[0:2].copy(), o[2:5].copy(), float(o[5]), float(o[6]), o[7:9].copy(), self._s[7:10].copy()
        )

    def update_trusted(self, cmd_vx, cmd_vy, cmd_yaw_rate, dt, yaw_est, p_est) -> Reference:
        """:meth:`update` for the controller's own tick, whose inputs are finite floats and
        a finite (3,) float64 position by construction: no checks."""
        o = self._out
        _update_kernel(self._s, self.params, cmd_vx, cmd_vy, cmd_yaw_rate, dt, yaw_est, p_est[0], p_est[1], o)
        r = o.copy()  # one fresh array per tick, its fields views into it
        return Reference(r[0:2], r[2:5], float(o[5]), float(o[6]), r[7:9], self._s[7:10].copy())

    def update_tick(self, cmd_vx, cmd_vy, cmd_yaw_rate, dt, yaw_est, px, py) -> Reference:
        """:meth:`update_trusted` for the estimated position's x and y as Python floats
        (``px``, ``py``; numba takes those faster than numpy scalars), whose arrays are
        views into the filter's own memory, overwritten by the next update (the
        controller's tick, which copies them only for a caller who asks for its
        ``reference``)."""
        _update_kernel(self._s, self.params, cmd_vx, cmd_vy, cmd_yaw_rate, dt, yaw_est, px, py, self._out)
        return self.reference_views()

    def reference_views(self) -> Reference:
        """The last update's :class:`Reference` (by :meth:`update_tick`, or by a compiled
        caller on :attr:`kernel_state`), its arrays views into the filter's own memory,
        overwritten by the next update."""
        o = self._out
        vb, vw, pxy, cmd = self._views
        return Reference(vb, vw, float(o[5]), float(o[6]), pxy, cmd)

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
        elif out.shape != (horizon, 12) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out: shape {out.shape} dtype {out.dtype}: expected ({horizon}, 12) float64")
        _trajectory_kernel(self._s, self.params, int(horizon), dt, z, roll, pitch, int(first_step), out)
        return out

    # --- state ---------------------------------------------------------------------------
    @property
    def velocity_body(self) -> np.ndarray:
        """(2,) current filtered body-frame velocity command, m/s."""
        return self._s[_VX : _VY + 1].copy()

    @property
    def yaw_rate(self) -> float:
        return float(self._s[_W])

    @property
    def yaw(self) -> float:
        return float(self._s[_YAW])

    @property
    def position_xy(self) -> np.ndarray:
        return self._s[_PX : _PY + 1].copy()
