"""``Cheetah3/Treadmill-v0``: walk on a moving belt at the speeds of a schedule (paper Sec. IV-A).

The paper's steady-state trials ran the robot on a treadmill at several speeds per gait
and measured the cost of transport, CoT = P / (m g v) with P the battery power of the
motors (the computer's 85 W excluded). Here a belt (a static box with a MuJoCo surface
velocity, ``envs.terrain.add_treadmill``) moves toward −x at the scheduled speed; the
robot is commanded to walk forward at the belt speed, so that it stays in place, and must
stay on the belt. Like any robot on a treadmill it senses nothing of the belt: its leg
odometry measures its velocity relative to the belt surface.

Belt schedule
=============
The belt stands still while the robot stands (``stand_s``), then accelerates at
``belt_acceleration`` to each speed of ``speeds`` in turn and holds it for ``hold_s``.
The command is the belt speed at every tick (the ramps replace the base class's command
ramp, so ``ramp_s`` is not used), plus the operator's corrections. Defaults: a sweep
0.5 → 2.5 m/s in 0.5 m/s steps, 4 s each, like the paper's trials across speeds (Fig. 5),
extended to the speeds where the reference trot starts to fall.

The operator (``operator_gain``, default 0.5 1/s; ``envs.operator``)
does what the person with the joystick at a treadmill does: corrects the command toward
the belt's centre (fore-aft and sideways) and heading 0, from the true pose, clipped to
±0.3 m/s and ±0.3 rad/s. Without it the robot cannot stay on the belt for long, and not
for a reason a policy could learn: the estimator's yaw integrates the gyro's per-episode
bias (``cheetah3_gym.plant.simulator``, σ = 0.002 rad/s), so the true heading turns by 2–4° over
the sweep while the estimated one holds still, and walking at the belt speed with that
heading error carries the robot sideways; nothing in the (proprioceptive) observation
shows it.

Task arguments (with the common ones of ``envs.base``)
======================================================

======================  ================================  ==========================================
keyword                 default                           meaning
======================  ================================  ==========================================
``speeds``              (0.5, 1.0, 1.5, 2.0, 2.5)         belt speeds, m/s, each in [0, 3]
``hold_s``              4.0                               s at each speed
``belt_acceleration``   0.5                               m/s² between speeds
``belt_length``         4.0                               m (the robot starts at the centre)
``belt_width``          2.0                               m
``operator_gain``       0.5                               1/s, steering toward the centre (0: off)
======================  ================================  ==========================================

Difficulty
==========
The default sweep's top speed was chosen so that the reference controller (``mpc``,
``trot``, Kalman estimator, contact detection, sensor noise) succeeds on most but not all
episodes; its failures are falls in the fastest hold, which a residual policy can learn
to avoid. Measured with ``benchmarks/calibrate_tasks.py --task treadmill`` (seeds 0, 1,
…; the rates move with the controller: measure again after changing it):

==========================================  =====  ============  ================================
setting                                     seeds  success       failures
==========================================  =====  ============  ================================
defaults (0.5 → 2.5 m/s, operator 0.5)      20     16 (80 %)     3 falls at 2.5 m/s (21.9–22.9 s),
                                                                 1 off the belt at 2.5 m/s
``speeds=(0.5, 1.0, 1.5, 2.0)`` (easier)    10     10 (100 %)    —
``operator_gain=0`` (harder)                10     4 (40 %)      4 off the belt sideways, 2 falls
==========================================  =====  ============  ================================

Easier: lower or fewer ``speeds``, a shorter ``hold_s``, a wider belt; harder: faster
speeds (the trot falls within seconds at 3 m/s on flat ground), ``bound`` or ``pace``,
``operator_gain=0``, a narrower belt.

Renders draw marks across the belt every 0.25 m that move with its surface (the belt geom
itself is static).

Episode end: a fall, a divergence, or the trunk leaving the belt (``termination =
"off_belt"``) ends it; the time limit is the schedule's length
(``episode_duration_s``). Success: on the belt and upright at the time limit.

Metrics added to ``info["metrics"]``: ``belt_distance_m`` (distance walked relative to the
belt), per speed held ``cot_at_<v>`` (CoT over that hold) and ``speed_error_at_<v>``
(mean forward velocity relative to the belt minus the belt speed, m/s), ``max_offset_m``
(largest horizontal distance of the trunk from its start). CoT and ``velocity_rmse_mps``
are relative to the belt.

Score (``scores.scoring.score_treadmill``, task ``treadmill`` of the scoring protocols)
======================================================================================
Per episode, in [0, 100], from ``info["metrics"]``: 50 for success; then tracking (0.5:
exp(−(velocity_rmse_mps / 0.3 m/s)²)), centring (0.2: 1 − max_offset_m / 1 m) and energy
(0.3: 1 − cot / 3) share the other 50, scaled by half the fraction of speed holds reached
when the episode fails; a diverged simulation scores 0. The reference scores about 80.

Version history
===============
* v0: initial version.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import Any

import mujoco
import numpy as np

from cheetah3_gym.envs.base import Cheetah3Env
from cheetah3_gym.envs.terrain import BELT_GEOM, TreadmillGeometry, add_treadmill
from cheetah3_gym.envs.validation import check_number, is_real
from cheetah3_gym.plant.params import GRAVITY

DEFAULT_SPEEDS = (0.5, 1.0, 1.5, 2.0, 2.5)
DEFAULT_BELT_WIDTH = 2.0
"""m: 1 m each side of the centre line the operator steers the robot back to (our choice)."""
DEFAULT_OPERATOR_GAIN = 0.5
"""1/s: the operator keeps the robot on the belt's centre (module docstring)."""
BELT_MARK_SPACING_M = 0.25
"""Spacing of the marks drawn across the belt in renders (they move with its surface)."""
_RGBA_BELT_MARK = (0.55, 0.57, 0.6, 1.0)


def piecewise_linear(x: float, xs: list[float], ys: list[float]) -> float:
    """``float(np.interp(x, xs, ys))`` bit for bit, in plain Python floats, for one ``x``
    (breakpoints ``xs`` non-decreasing, at least two): the same search (the last breakpoint
    at or below ``x``) and the same operations in the same order, NaN handling included.
    ``np.interp`` of one scalar cost about a fifth of the env's own time per tick."""
    if x != x:
        return x
    j = bisect_right(xs, x) - 1
    if j < 0:
        return ys[0]
    if j >= len(xs) - 1:
        return ys[-1]
    if xs[j] == x:
        return ys[j]
    slope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    y = slope * (x - xs[j]) + ys[j]
    if y != y:  # NaN: np.interp tries from the other end
        y = slope * (x - xs[j + 1]) + ys[j + 1]
        if y != y and ys[j] == ys[j + 1]:
            y = ys[j]
    return y


class TreadmillEnv(Cheetah3Env):
    """The robot walks on a moving belt at the speeds of a schedule (module docstring)."""

    def __init__(
        self,
        *,
        speeds=DEFAULT_SPEEDS,
        hold_s: float = 4.0,
        belt_acceleration: float = 0.5,
        belt_length: float = 4.0,
        belt_width: float = DEFAULT_BELT_WIDTH,
        **kwargs: Any,
    ):
        given = speeds
        if is_real(speeds):
            speeds = (speeds,)
        expected = f"speeds = {given!r}: expected a non-empty sequence of belt speeds in [0, 3] m/s"
        if isinstance(speeds, (str, bytes)):
            raise ValueError(expected)
        try:
            items = list(speeds)
        except TypeError:
            raise ValueError(expected) from None
        if not items or not all(is_real(v) and math.isfinite(v) and 0.0 <= v <= 3.0 for v in items):
            raise ValueError(expected)
        self.speeds = tuple(float(v) for v in items)
        self.hold_s = check_number("hold_s", hold_s, 0.0, 600.0, lo_open=True)
        self.belt_acceleration = check_number("belt_acceleration", belt_acceleration, 0.0, 10.0, lo_open=True)
        self.geometry = TreadmillGeometry(
            length=check_number("belt_length", belt_length, 1.0, 100.0),
            width=check_number("belt_width", belt_width, 0.6, 20.0),
        )
        kwargs.setdefault("operator_gain", DEFAULT_OPERATOR_GAIN)
        super().__init__(**kwargs)
        self._build_schedule()

    # ------------------------------------------------------------------------------------
    def _build_terrain(self, spec: mujoco.MjSpec) -> None:
        add_treadmill(spec, self.geometry, self.params)

    def _setup_task(self) -> None:
        self._belt_id = self.model.geom(BELT_GEOM).id
        # A view of the belt's surface velocity in the model, taken once (no look-up a tick).
        self._belt_surfacevel = self.model.geom_surfacevel[self._belt_id]
        self._belt_velocity = np.zeros(3)
        self._belt_offset = np.zeros(3)
        self._control_dt = self.sim.control_dt
        self._qvel = self.data.qvel

    def _build_schedule(self) -> None:
        """Piecewise-linear belt speed: breakpoints (t, v) and the hold windows."""
        t, v = self.stand_s, 0.0
        times, values, holds = [0.0, t], [0.0, 0.0], []
        for s in self.speeds:
            t += abs(s - v) / self.belt_acceleration
            times.append(t)
            values.append(s)
            holds.append((t, t + self.hold_s, s))
            t += self.hold_s
            times.append(t)
            values.append(s)
            v = s
        self._sched_t = np.array(times)
        self._sched_v = np.array(values)
        self._sched_tl, self._sched_vl = self._sched_t.tolist(), self._sched_v.tolist()
        self._holds = holds
        self._duration = t

    @property
    def episode_duration_s(self) -> float:
        return self._duration

    def belt_speed(self, t: float) -> float:
        """Scheduled belt speed at time t, m/s (the last speed after the schedule)."""
        return piecewise_linear(t, self._sched_tl, self._sched_vl)

    def _before_sim_reset(self) -> None:
        # The belt is at rest while the simulator places and settles the robot.
        self.model.geom_surfacevel[self._belt_id, :] = 0.0

    def _reset_task(self, rng: np.random.Generator) -> None:
        self._belt_velocity[:] = 0.0
        self._belt_offset[:] = 0.0
        self.model.geom_surfacevel[self._belt_id, :] = 0.0
        # MuJoCo enables surface velocities only when a geom had a non-zero one at compile
        # time or at mj_setConst (which Simulator.reset calls); ours changes at run time.
        self.model.flg_surfacevel = True
        self._speed_now = 0.0
        self._hold_index = -1
        # Per speed held: energy, distance relative to the belt, sum of speed errors, ticks.
        self._hold_acc = {v: [0.0, 0.0, 0.0, 0] for _, _, v in self._holds}
        self._hold_e0 = 0.0
        # The hold being accounted: its accumulators and end, and the next hold's start.
        self._acc, self._hold_end, self._next_hold_start = None, -math.inf, self._holds[0][0]
        self._start_xy = self.data.qpos[0:2].copy()
        self._start_x, self._start_y = float(self._start_xy[0]), float(self._start_xy[1])
        self._max_offset = 0.0

    def _pre_tick(self, t: float) -> None:
        # The belt speed of this tick, once: the command (``_command``, after this) reuses it.
        v = piecewise_linear(t, self._sched_tl, self._sched_vl)
        dt = self._control_dt
        self._speed_now = v
        self._belt_surfacevel[0] = -v
        self._belt_velocity[0] = -v
        self._belt_offset[0] += v * dt
        # Per-speed accounting over each hold window (one hold further at most a tick).
        if t >= self._next_hold_start:
            holds = self._holds
            self._hold_index = k = self._hold_index + 1
            self._hold_end, speed = holds[k][1], holds[k][2]
            self._acc = self._hold_acc[speed]
            self._next_hold_start = holds[k + 1][0] if k + 1 < len(holds) else math.inf
            self._hold_e0 = self.sim.energy_j
        if t < self._hold_end:
            acc = self._acc
            v_rel = float(self._qvel[0]) + v
            e = self.sim.energy_j
            acc[0] += e - self._hold_e0
            self._hold_e0 = e
            acc[1] += v_rel * dt
            acc[2] += v_rel - v
            acc[3] += 1

    def _frame_velocity(self) -> np.ndarray:
        return self._belt_velocity

    def _decorate_scene(self, scene: mujoco.MjvScene) -> None:
        # The belt geom is static (only its surface velocity moves the feet), so renders
        # draw marks across it that travel with the belt surface.
        from cheetah3_gym.envs.rendering import add_box

        g = self.geometry
        n = max(1, round(g.length / BELT_MARK_SPACING_M))
        spacing = g.length / n
        x_min = g.center_x - g.length / 2
        half = (0.015, g.width / 2 - 0.03, 0.0015)
        shift = float(self._belt_offset[0]) % g.length
        for i in range(n):
            x = x_min + (i * spacing - shift) % g.length
            if x - half[0] < x_min or x + half[0] > x_min + g.length:
                continue
            if not add_box(scene, (x, 0.0, half[2]), half, _RGBA_BELT_MARK):
                break

    def _frame_offset(self) -> np.ndarray:
        return self._belt_offset

    def _command(self, t: float) -> tuple[float, float, float]:
        # The belt speed at t, as ``_pre_tick(t)`` (called first each tick) computed it.
        return self._operator(self._speed_now, self._start_x, self._start_y)

    def _task_termination(self) -> str | None:
        x, y = float(self.data.qpos[0]), float(self.data.qpos[1])
        self._max_offset = max(self._max_offset, math.hypot(x - self._start_xy[0], y - self._start_xy[1]))
        if not self.geometry.contains(x, y):
            return "off_belt"
        return None

    def _task_metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "belt_distance_m": float(self._belt_offset[0]),
            "max_offset_m": float(self._max_offset),
        }
        for v, (energy, dist, err, n) in self._hold_acc.items():
            key = f"{v:g}"
            cot = energy / (self._mass * GRAVITY * dist) if dist > 0.05 and n else math.nan
            out[f"cot_at_{key}"] = float(cot)
            out[f"speed_error_at_{key}"] = float(err / n) if n else float("nan")
        return out
