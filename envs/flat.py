"""``Cheetah3/Flat-v0``: walk on flat ground at a constant command (the ``cheetah3 run`` job).

The reference stack's own acceptance runs (``benchmarks/stack_cases.py``): stand for
``stand_s``, ramp the command up over ``ramp_s``, then hold it to the time limit; a lateral
push on the trunk and gait switches can be scheduled. ``cheetah3_gym.app.runner.run_flat``
runs this task with the reference policy.

Task arguments (with the common ones of ``envs.base``)
======================================================

======================  ===========  ======================================================
keyword                 default      meaning
======================  ===========  ======================================================
``speed``               1.0          forward command, m/s (body frame), in [-1, 3]
``lateral``             0.0          lateral command, m/s, in [-1, 1]
``yaw_rate``            0.0          turning rate, rad/s, in [-π, π] (the three bounds are the
                                     controller's command limits, ``locomotion_config.
                                     command``: beyond them it would clip in silence)
``duration_s``          10.0         episode length (the registered time limit: 10 s)
``push_n``              0.0          lateral push on the trunk (world y), N, in [-1000, 1000]
``push_time``           5.0          s, start of the push; the push must end within
                                     ``duration_s``
``push_duration``       0.2          s
``gait_schedule``       ()           ((time s, gait), ...): gait switches after ``stand_s``,
                                     times within ``duration_s``
``settle_s``            3.0          s before the tracking errors count (``velocity_rmse_mps``,
                                     ``yaw_rate_rmse_radps``, stride-averaged over one
                                     period of ``gait``)
======================  ===========  ======================================================

Episode end: a fall or a divergence; the time limit. Success: upright at the time limit.
Metrics added to ``info["metrics"]``: ``mpc_solve_ms_median``, ``mpc_solve_ms_p99``,
``qp_solve_ms_median`` (wall time of the stack's solves, NaN when none ran).

Version history
===============
* v0: initial version.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cheetah3_gym.envs.base import Cheetah3Env
from cheetah3_gym.envs.validation import check_number, is_real


class FlatEnv(Cheetah3Env):
    """Flat ground, a constant command, optional push and gait switches (module docstring)."""

    def __init__(
        self,
        *,
        speed: float = 1.0,
        lateral: float = 0.0,
        yaw_rate: float = 0.0,
        duration_s: float = 10.0,
        push_n: float = 0.0,
        push_time: float = 5.0,
        push_duration: float = 0.2,
        gait_schedule=(),
        settle_s: float = 3.0,
        **kwargs: Any,
    ):
        from cheetah3_gym.controllers.gait import GAITS
        from cheetah3_gym.controllers.locomotion import LocomotionConfig

        # Commands within what the controller follows (its command filter clips the rest, and
        # the run would be scored against a command it never got).
        config = kwargs.get("locomotion_config")
        c = (config if isinstance(config, LocomotionConfig) else LocomotionConfig()).command
        self.speed = check_number("speed", speed, -c.max_backward_speed, c.max_forward_speed)
        self.lateral = check_number("lateral", lateral, -c.max_lateral_speed, c.max_lateral_speed)
        self.yaw_rate_command = check_number("yaw_rate", yaw_rate, -c.max_yaw_rate, c.max_yaw_rate)
        self.duration_s = check_number("duration_s", duration_s, 0.0, 3600.0, lo_open=True)
        self.push_n = check_number("push_n", push_n, -1000.0, 1000.0)
        self.push_time = check_number("push_time", push_time, 0.0)
        self.push_duration = check_number("push_duration", push_duration, 0.0, 10.0)
        if self.push_n and self.push_time + self.push_duration > self.duration_s:
            raise ValueError(
                f"push_time = {push_time!r}: the {self.push_duration:g} s push must end within "
                f"the episode (duration_s = {self.duration_s:g})"
            )
        self.settle_s = check_number("settle_s", settle_s, 0.0, 3600.0)
        bad = ValueError(
            f"gait_schedule = {gait_schedule!r}: expected ((time s, gait), ...) with times "
            f"in [0, duration_s) and gaits from {sorted(GAITS)}"
        )
        if isinstance(gait_schedule, (str, bytes)):
            raise bad
        try:
            items = [tuple(item) for item in gait_schedule]
        except TypeError:
            raise bad from None
        for item in items:
            if (
                len(item) != 2
                or not is_real(item[0])
                or not isinstance(item[1], str)
                or item[1] not in GAITS
                or not 0.0 <= float(item[0]) < self.duration_s
            ):
                raise bad
        self.gait_schedule = tuple(sorted((float(t), g) for t, g in items))
        gait = kwargs.get("gait", "trot")
        self._smoothing_s = GAITS[gait].period if gait in GAITS else 0.25  # (a bad gait raises below)
        super().__init__(**kwargs)

    @property
    def episode_duration_s(self) -> float:
        return self.duration_s

    def _setup_task(self) -> None:
        self._full_command = (self.speed * 1.0, self.lateral * 1.0, self.yaw_rate_command * 1.0)
        dt = self.sim.control_dt
        self._push_ticks = (
            int(round(self.push_time / dt)),
            int(round(self.push_time / dt)) + int(round(self.push_duration / dt)),
        )

    def _make_recorder(self):
        from cheetah3_gym.plant.metrics import MetricsRecorder

        # Velocity is compared stride-averaged: over one period of the commanded gait.
        return MetricsRecorder(
            self._mass, settle_s=self.settle_s, smoothing_s=self._smoothing_s, control_dt=self.sim.control_dt
        )

    def _command(self, t: float) -> tuple[float, float, float]:
        s = self._ramp(t)
        if s == 1.0:  # the ramp is done: the same tuple every tick (the base class reuses its command)
            return self._full_command
        return (self.speed * s, self.lateral * s, self.yaw_rate_command * s)

    def _gait_command(self, t: float) -> str | None:
        if not self._walking:
            return None
        gait = self.gait_name
        for t_switch, g in self.gait_schedule:
            if t >= t_switch:
                gait = g
        return gait

    def _pre_tick(self, t: float) -> None:
        if not self.push_n:
            return
        k = int(round(t / self.sim.control_dt))
        start, end = self._push_ticks
        self.data.xfrc_applied[self._trunk_id, 1] = self.push_n if start <= k < end else 0.0

    def _extra_metrics(self, diagnostics) -> dict[str, Any]:
        return {
            "mpc_solve_ms_median": _pct(diagnostics.mpc_solve_times_s, 50),
            "mpc_solve_ms_p99": _pct(diagnostics.mpc_solve_times_s, 99),
            "qp_solve_ms_median": _pct(diagnostics.qp_solve_times_s, 50),
        }


def _pct(samples, q) -> float:
    return float(np.percentile(samples, q) * 1e3) if samples else float("nan")
