"""``Cheetah3/Stairs-v0``: a blind climb up a staircase to a platform (paper Sec. IV-C).

The paper's staircase had the US-standard 7 in (17.8 cm) rise and 11 in (27.9 cm) run and
a platform at the top. The robot has no terrain information: it walks forward, its swing
feet strike the risers, the contact detector reports early touchdowns, the event-based
scheduler puts those legs in stance, and the posture plane through the latest footholds
tilts and raises the trunk (paper Sec. III-A, III-G). Nothing about the stairs enters the
observation or the controller.

Task arguments (with the common ones of ``envs.base``)
======================================================

==================  ========  ==============================================================
keyword             default   meaning
==================  ========  ==============================================================
``rise``            0.178     m per step, in (0, 0.25] (US standard, paper Sec. IV-C)
``run``             0.279     m per step, in [0.15, 1.0] (US standard)
``steps``           4         steps below the platform, 1–30 (our choice)
``stairs_width``    1.5       m (our choice)
``speed``           0.4       m/s forward command (our choice: a careful trot). Once
                              it detects the stairs the reference controller caps
                              its speed at 0.25 m/s (``LocomotionConfig.
                              rough_speed_max``)
``start_x``         0.8       m from the start to the first riser
==================  ========  ==============================================================

Difficulty
==========
Measured with ``benchmarks/calibrate_tasks.py --task stairs`` (reference controller:
``mpc``, ``trot``, Kalman estimator, contact detection, sensor noise; seeds 0, 1, …; the
rates move with the controller: measure again after changing it):

=========================  =====  ============  ==========================================
setting                    seeds  success       failures
=========================  =====  ============  ==========================================
defaults (4 steps)         40     39 (98 %)     1 fall (seed 0–9: 10 of 10)
``steps=6`` (harder)       20     18 (90 %)     2 falls
=========================  =====  ============  ==========================================

The default climb succeeds almost always; the headroom a learned policy has here is in the
time to the platform and the energy (rewards ``progress``, ``energy``), and in the harder
settings. Before the convex MPC was linearised about the trunk's roll and pitch
(``controllers.convex_mpc``), the defaults climbed 8 of seeds 0–9 and 36 of 0–39: at
the 33° stair pitch the small-angle model misjudges the roll dynamics. ``RopePull-v0``
with ``terrain="stairs"`` is this climb under rope pulls (77 %). Easier: a lower ``rise``,
fewer ``steps``; harder: a higher rise, more steps, ``contact_detection=False``.

Episode end and success
=======================
Success is standing on the platform: all four feet (ground truth) past its front edge by
5 cm and within 5 cm above its surface, trunk upright; the episode then terminates with
``termination = "success"`` and the ``success`` reward. A fall ends it too. The time limit
(``episode_duration_s``) is the time to walk to 1 m past the platform's edge at ``speed``
times 1.5, plus ``stand_s`` and ``ramp_s``, rounded up to a whole second (13 s at the
defaults, 19 s at ``speed=0.25``).

Rewards: the common terms, plus ``progress``: ``w ·`` the forward distance gained by the
trunk this step, counted between the start and the platform's front edge + 0.5 m.

Metrics added to ``info["metrics"]``: ``max_x_m`` (furthest trunk x), ``steps_climbed``
(risers the trunk origin has passed, capped at ``steps``), ``height_gained_m`` (highest
trunk z minus the start), ``time_to_success_s`` (NaN without success), ``platform_x_m``.

Score (``scores.scoring.score_stairs``, task ``stairs`` of the scoring protocols)
================================================================================
Per episode, in [0, 100], from ``info["metrics"]``: 60 for reaching the platform; then
progress (0.3: max_x_m / platform_x_m), the time to the platform (0.4: (platform_x_m /
time_to_success_s) / 0.5 m/s) and energy (0.3: 1 − cot / 10) share the other 40, scaled
by half the progress when the climb fails; a diverged simulation scores 0. The reference
scores about 85.

Version history
===============
* v0: initial version.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from cheetah3_gym.envs.base import Cheetah3Env
from cheetah3_gym.envs.terrain import StairsGeometry, add_stairs
from cheetah3_gym.envs.validation import check_number


def stairs_duration_s(geometry: StairsGeometry, speed: float, stand_s: float, ramp_s: float) -> float:
    """Nominal episode length of a climb (module docstring)."""
    return float(math.ceil(stand_s + ramp_s + 1.5 * (geometry.platform_x + 1.0) / max(speed, 0.05)))


class StairsProgress:
    """Progress and success bookkeeping of a climb (shared by Stairs-v0 and RopePull-v0)."""

    def __init__(self, geometry: StairsGeometry, foot_sites: np.ndarray, foot_radius: float):
        self.geometry = geometry
        self.foot_sites = foot_sites
        self.foot_radius = foot_radius
        self.progress_end = geometry.platform_x + 0.5

    def reset(self, data: mujoco.MjData) -> None:
        self.x0 = float(data.qpos[0])
        self.z0 = float(data.qpos[2])
        self.progress_prev = self.x0
        self.max_x = self.x0
        self.max_z = self.z0
        self.on_platform = False
        self.success_time = float("nan")

    def feet_on_platform(self, data: mujoco.MjData) -> bool:
        """All four feet past the platform's edge by 5 cm and within 5 cm above it."""
        g = self.geometry
        top = g.platform_z + self.foot_radius
        x_min, x_max, y_max = g.platform_x + 0.05, g.end_x, g.width / 2
        # Plain floats, foot by foot: the same comparisons as on the arrays, once a step.
        return all(
            x_min < x < x_max and abs(y) < y_max and abs(z - top) < 0.05
            for x, y, z in data.site_xpos[self.foot_sites].tolist()
        )

    def update(self, data: mujoco.MjData, time: float) -> bool:
        """Track the climb after an env step; True on reaching the platform."""
        self.max_x = max(self.max_x, float(data.qpos[0]))
        self.max_z = max(self.max_z, float(data.qpos[2]))
        if self.feet_on_platform(data):
            self.on_platform = True
            self.success_time = time
            return True
        return False

    def progress(self, data: mujoco.MjData) -> float:
        """Forward distance gained since the last call, between the start and the end of
        the counted stretch (m)."""
        x = min(max(float(data.qpos[0]), self.x0), self.progress_end)
        gained = x - self.progress_prev
        self.progress_prev = x
        return gained

    def metrics(self) -> dict[str, Any]:
        g = self.geometry
        passed = 0 if self.max_x < g.start_x else min(g.steps, int((self.max_x - g.start_x) // g.run) + 1)
        return {
            "max_x_m": self.max_x,
            "steps_climbed": passed,
            "height_gained_m": self.max_z - self.z0,
            "time_to_success_s": self.success_time,
            "platform_x_m": g.platform_x,
        }


def climb_rewards(env) -> dict[str, float]:
    """Reward terms of a climb (stairs, rope pulls on stairs): progress up the staircase
    and the bonus on reaching the platform."""
    w = env.reward_weights
    out = {}
    if not env.sim.diverged:
        out["progress"] = w.progress * env.climb.progress(env.data)
    if env._termination == "success":
        out["success"] = w.success
    return out


class StairsEnv(Cheetah3Env):
    """Blind stair climbing to a platform (module docstring)."""

    def __init__(
        self,
        *,
        rise: float = 0.178,
        run: float = 0.279,
        steps: int = 4,
        stairs_width: float = 1.5,
        speed: float = 0.4,
        start_x: float = 0.8,
        **kwargs: Any,
    ):
        self.geometry = StairsGeometry(rise=rise, run=run, steps=steps, width=stairs_width, start_x=start_x)
        self.speed = check_number("speed", speed, 0.05, 2.0)
        super().__init__(**kwargs)

    def _build_terrain(self, spec: mujoco.MjSpec) -> None:
        add_stairs(spec, self.geometry, self.params)

    def _setup_task(self) -> None:
        self.climb = StairsProgress(self.geometry, self.sim.foot_site_ids, self.params.foot_radius)

    @property
    def episode_duration_s(self) -> float:
        return stairs_duration_s(self.geometry, self.speed, self.stand_s, self.ramp_s)

    def _reset_task(self, rng: np.random.Generator) -> None:
        self.climb.reset(self.data)

    def _command(self, t: float) -> tuple[float, float, float]:
        return self._operator(self.speed * self._ramp(t))

    def _task_termination(self) -> str | None:
        return "success" if self.climb.update(self.data, self.sim.time) else None

    def _task_rewards(self) -> dict[str, float]:
        return climb_rewards(self)

    def _success(self) -> bool:
        return self.climb.on_platform and not self._fell and not self.sim.diverged

    def _task_metrics(self) -> dict[str, Any]:
        return self.climb.metrics()
