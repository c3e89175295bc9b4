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
from numba import njit

from cheetah3_gym.plant.fmath import hypot2
from cheetah3_gym.plant.mjc import address_table, f64_at
from cheetah3_gym.plant.params import GRAVITY
from cheetah3_gym.plant.rotations import roll_pitch_from_quaternion, yaw_from_quaternion  # noqa: F401

FALL_TILT_RAD = math.radians(60.0)


_BLOCK = 4096
_ROW = 7  # per tick: t, vx, vy, yaw rate, command (3)
_START, _LAST, _PATH, _TILT, _FELL, _STARTED = 0, 3, 6, 7, 8, 9
_ST_SIZE = 10

# ``_record_kernel``'s table (``MetricsRecorder.bind``): the flags and the trunk's geom id,
# then (address, size) of each array.
_T_SHIFT_POSITION, _T_SHIFT_VELOCITY, _T_TRUNK_GEOM = range(3)
_A_STATE, _A_ROWS, _A_POSITION, _A_QUATERNION = range(3, 11, 2)
_A_VELOCITY, _A_OMEGA, _A_OFFSET, _A_V_FRAME = range(11, 19, 2)


@njit(cache=True)
def _record_kernel(table, n, time, command, contact_pairs):
    """One tick of :meth:`MetricsRecorder.record` into row ``n``: path length, largest
    tilt, the heading-frame velocity and world yaw rate ψ̇ = (sin φ ω_y + cos φ ω_z) / cos θ,
    the command (a tuple of three floats: vx, vy, yaw rate), and whether this tick is a
    fall (the trunk touches the ground, or the tilt exceeds ``FALL_TILT_RAD``).

    ``table``: :meth:`MetricsRecorder.bind`'s (the recorder's accumulators and per-tick
    rows; the trunk's position, quaternion w x y z, world velocity and body angular rate;
    the walking surface's offset and velocity, and whether to add the offset to the
    position and subtract the velocity from the trunk's: each element as NumPy's ``+`` and
    ``-`` would give it; the trunk's geom id); ``contact_pairs``: the geom ids of the
    simulator's contacts (ncon, 2), the trunk touching the ground is a pair holding it."""
    st, buf = f64_at(table, _A_STATE), f64_at(table, _A_ROWS)
    position, quaternion = f64_at(table, _A_POSITION), f64_at(table, _A_QUATERNION)
    velocity_world, omega_body = f64_at(table, _A_VELOCITY), f64_at(table, _A_OMEGA)
    trunk_geom = table[_T_TRUNK_GEOM]
    if table[_T_SHIFT_POSITION]:
        offset = f64_at(table, _A_OFFSET)
        p0, p1, p2 = position[0] + offset[0], position[1] + offset[1], position[2] + offset[2]
    else:
        p0, p1, p2 = position[0], position[1], position[2]
    if table[_T_SHIFT_VELOCITY]:
        v_frame = f64_at(table, _A_V_FRAME)
        v0, v1 = velocity_world[0] - v_frame[0], velocity_world[1] - v_frame[1]
    else:
        v0, v1 = velocity_world[0], velocity_world[1]
    if st[_STARTED] == 0.0:
        st[_STARTED] = 1.0
        st[_START], st[_START + 1], st[_START + 2] = p0, p1, p2
        st[_LAST], st[_LAST + 1], st[_LAST + 2] = p0, p1, p2
    st[_PATH] += hypot2(p0 - st[_LAST], p1 - st[_LAST + 1])
    st[_LAST], st[_LAST + 1], st[_LAST + 2] = p0, p1, p2
    w, x, y, z = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    tilt = max(abs(roll), abs(pitch))
    st[_TILT] = max(st[_TILT], tilt)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    c, s = math.cos(yaw), math.sin(yaw)
    row = _ROW * n
    buf[row] = time
    buf[row + 1] = c * v0 + s * v1
    buf[row + 2] = -s * v0 + c * v1
    yaw_rate = math.sin(roll) * omega_body[1] + math.cos(roll) * omega_body[2]
    buf[row + 3] = yaw_rate / max(math.cos(pitch), 1e-3)
    c0, c1, c2 = command
    buf[row + 4] = c0
    buf[row + 5] = c1
    buf[row + 6] = c2
    touches = False
    for i in range(contact_pairs.shape[0]):
        if contact_pairs[i, 0] == trunk_geom or contact_pairs[i, 1] == trunk_geom:
            touches = True
            break
    fall = touches or tilt > FALL_TILT_RAD
    if fall:
        st[_FELL] = 1.0
    return fall


def _same(a, b) -> bool:
    return a is b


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
        self._buf = np.zeros((_BLOCK, _ROW))  # per tick: t, vx, vy, yaw rate, command (3)
        self._n = 0
        self._st = np.zeros(_ST_SIZE)
        self._arrays: tuple = ()
        self._flags = (0, 0, -1)
        self._table: np.ndarray | None = None

    @property
    def fell(self) -> bool:
        return bool(self._st[_FELL])

    @property
    def max_tilt(self) -> float:
        return float(self._st[_TILT])

    @property
    def _path(self) -> float:
        return float(self._st[_PATH])

    def bind(
        self,
        trunk: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        frame: tuple[np.ndarray, np.ndarray],
        shift: tuple[bool, bool],
        trunk_geom: int,
    ) -> None:
        """What :meth:`record` reads every tick (in place: the arrays are read at each
        tick, and must live as long as the recorder records from them). ``trunk``: the
        trunk's position (world, m), quaternion (w, x, y, z), velocity (world, m/s) and
        angular rate (body, rad/s), 1-D float64 views; ``frame``: the offset (m) and
        velocity (m/s) of the surface the robot walks on, added to the position and
        subtracted from the velocity where ``shift`` says so (the treadmill's belt); the
        trunk touching the ground is a contact pair holding ``trunk_geom``. Binding the
        same objects again does nothing."""
        if len(trunk) != 4 or len(frame) != 2 or len(shift) != 2:
            raise ValueError(
                f"bind(trunk of {len(trunk)}, frame of {len(frame)}, shift of {len(shift)}): expected "
                "4 trunk arrays (position, quaternion, velocity, angular rate), 2 frame arrays and 2 flags"
            )
        arrays = (*trunk, *frame)
        flags = (int(bool(shift[0])), int(bool(shift[1])), int(trunk_geom))
        if self._table is not None and flags == self._flags and all(map(_same, arrays, self._arrays)):
            return
        self._arrays, self._flags = arrays, flags
        self._build_table()

    def _build_table(self) -> None:
        """``_record_kernel``'s table (the rows' address moves when they grow)."""
        arrays = (self._st, self._buf.reshape(-1), *self._arrays)
        self._table = np.concatenate((np.array(self._flags, dtype=np.int64), address_table(arrays)))

    def record(self, time: float, command: tuple[float, float, float], contact_pairs: np.ndarray) -> bool:
        """Record one tick (one compiled call) from the arrays of :meth:`bind`; returns
        True when this tick is a fall. ``command``: three floats; ``contact_pairs``: the
        simulator's contact geom pairs (``MjData.contact.geom``)."""
        n = self._n
        if n == self._buf.shape[0] or self._table is None:
            if self._table is None:
                raise RuntimeError("record() before bind(): bind the trunk's and the surface's arrays first")
            self._buf = np.concatenate([self._buf, np.zeros_like(self._buf)])
            self._build_table()
        fall = _record_kernel(self._table, n, time, command, contact_pairs)
        self._n = n + 1
        return fall

    def finish(self, energy_j: float, wall_s: float, **counts) -> EpisodeMetrics:
        m = EpisodeMetrics()
        if not self._n:
            return m
        rows = self._buf[: self._n]
        t = rows[:, 0]
        v = rows[:, 1:4]
        cmd = rows[:, 4:7]
        start, last = self._st[_START : _START + 3], self._st[_LAST : _LAST + 3]
        m.fell = self.fell
        m.duration_s = float(t[-1])
        m.distance_m = float(self._path)
        m.extra["displacement_m"] = float(np.hypot(*(last[:2] - start[:2])))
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
