"""``Cheetah3/RopePull-v0``: a rope pulls the robot at random times, directions and
strengths while it stands, walks or climbs (paper Sec. IV-C and its video: "pulled with a
rope off of the steps").

The rope is a MuJoCo spatial tendon from a mocap anchor to the trunk's ``rope_attach``
site (on top of the trunk), pulled by a tendon actuator (``envs.terrain.add_rope``): the
force acts along the rope, at the attachment point, and the rope is drawn in renders
while it pulls (hidden while slack). At each pull the anchor is placed ``rope_length``
from the attachment point in the pull's direction; the tension rises with a raised cosine
over ``min(0.1 s, pull_duration / 3)``, holds, and falls the same way.

Pull schedule (drawn from the episode's generator, so a seed fixes it): the first pull
starts at ``first_pull_s``; each next pull starts ``interval`` after the previous one
ended; strength (peak tension, N), duration (s), azimuth (uniform over the circle, world
frame) and elevation (above the horizontal) are uniform in their ranges.

Task arguments (with the common ones of ``envs.base``)
======================================================

====================  ===============  ===================================================
keyword               default          meaning
====================  ===============  ===================================================
``terrain``           ``"flat"``       ``flat`` or ``stairs`` (the Stairs-v0 staircase)
``speed``             0.5 / 0.4        m/s forward command (flat / stairs); 0 on flat:
                                       the gait steps in place (``gait="stand"``: stands)
``strength``          (105, 205) /     N, peak tension range (flat / stairs)
                      (40, 120)
``pull_duration``     (0.2, 0.6)       s, pull length range
``interval``          (1.5, 3.0) /     s, from the end of one pull to the next (flat /
                      (2.5, 4.0)       stairs)
``operator_gain``     0 / 0.5          1/s, the joystick operator (``envs.base``; flat /
                                       stairs): on the stairs it steers the robot back to
                                       the staircase's centre line and heading
``first_pull_s``      2.5              s, start of the first pull
``elevation_deg``     (0, 30)          degrees above the horizontal
``rope_length``       1.5              m, drawn rope length at the pull's start
``rise``, ``run``,    stairs defaults  the staircase (``terrain="stairs"`` only: refused
``steps``                              on flat ground)
``episode_s``         15.0 (flat)      s, nominal episode length (flat only, refused on
                                       stairs: there the climb's time limit plus 3 s)
====================  ===============  ===================================================

Difficulty
==========
On flat ground the default strength was chosen so that the reference controller (``mpc``,
``trot``, Kalman estimator, contact detection, sensor noise, 0.5 m/s) survives most but
not all episodes: about 0.25–0.45 mg of pull (m g ≈ 440 N) for 0.2–0.6 s, about five
pulls in 15 s. Measured with ``benchmarks/calibrate_tasks.py --task rope-pull`` (seeds 0,
1, …; other keywords at their defaults; the rates move with the controller: measure again
after changing it):

=====================  =====  ============  ===============================================
``strength``, N        seeds  success       failures
=====================  =====  ============  ===============================================
(105, 205) (default)   40     34 (85 %)     falls, 0.7–1.1 s after a pull's start
(60, 160) (easier)     10     10 (100 %)    —
(100, 200)             40     37 (93 %)     falls
(110, 210)             20     12 (60 %)     falls
(150, 250) (harder)    10     6 (60 %)      falls, 0.5–0.8 s after a pull's start
=====================  =====  ============  ===============================================

(The default row was measured with the current controller; the others before the MPC
was linearised about roll and pitch, when the default gave 35 of 40.)

The fatal pulls are mostly long (0.4–0.6 s), in the upper half of the range and within
±70° of the robot's heading (pulled forward or forward and sideways while it walks
forward); the robot falls 0.15–0.5 s after the pull ends. The rate is steep in strength:
every episode has about five pulls, so the strongest one decides. Longer pulls weigh as
much: ``pull_duration=(0.2, 0.7)`` with (100, 200) N gave 12 of 20.

On the stairs the climb itself is what pulls put at risk, more than their strength: a pull
shifts where the feet land against the nosings, and a front shank that catches the next
riser stalls the climb (falls come 0.5–2 s after a pull, 1–3 steps up). Weak pulls
already cost episodes, so the default pulls are weaker and rarer than on flat ground, and
the operator keeps the robot on the staircase (without it, pulls push some episodes off
its 1.5 m wide side). Measured on seeds 0, 1, … (Kalman estimator, noise on):

===========================  ==============  =====  ============  ==========================
``strength``, N              ``interval``, s seeds  success       failures
===========================  ==============  =====  ============  ==========================
(40, 120) (default)          (2.5, 4.0)      30     23 (77 %)     falls on steps 1–3
(40, 120)                    (1.5, 3.0)      30     20 (67 %)     falls
(60, 160) (harder)           (1.5, 3.0)      30     15 (50 %)     falls
(20, 60)                     (1.5, 3.0)      10     7 (70 %)      falls
(0, 1) (no pull)             (1.5, 3.0)      10     10 (100 %)    —
===========================  ==============  =====  ============  ==========================

Easier: weaker or shorter pulls, a longer ``interval``; harder: stronger, longer, more
frequent pulls, ``operator_gain=0``.

Episode end and success
=======================
A fall ends the episode. Flat: success is not falling before the time limit. Stairs:
success is standing on the platform without a fall (the episode ends there, as in
Stairs-v0).

Metrics added to ``info["metrics"]``: ``pulls`` (pulls started), ``pulls_completed`` (pulls
that ended before a fall), ``max_tension_n``, ``impulse_ns`` (total rope impulse), and on
stairs the Stairs-v0 metrics.

Score (``scores.scoring``: tasks ``rope_pull`` and ``rope_pull_stairs``)
======================================================================
Per episode, in [0, 100], from ``info["metrics"]``. Flat (``score_rope_pull``): 50 for not
falling; tracking of the commanded walk (0.4: exp(−(velocity_rmse_mps / 0.3 m/s)²)), the
course's straightness (0.3: displacement_m / distance_m, 0 under 1 m of path) and energy
(0.3: 1 − cot / 6) share the other 50, scaled by half the fraction of pulls withstood on a
fall. Stairs (``score_rope_pull_stairs``): the ``Stairs-v0`` score of the climb. A
diverged simulation scores 0. The reference scores about 85 on both.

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
from cheetah3_gym.envs.stairs import StairsProgress, climb_rewards, stairs_duration_s
from cheetah3_gym.envs.terrain import (
    ROPE_ACTUATOR,
    ROPE_ANCHOR_BODY,
    ROPE_ATTACH_SITE,
    ROPE_GROUP,
    ROPE_TENDON,
    StairsGeometry,
    add_rope,
    add_stairs,
)
from cheetah3_gym.envs.validation import check_choice, check_number, check_range

TERRAINS = ("flat", "stairs")
DEFAULT_STRENGTH = {"flat": (105.0, 205.0), "stairs": (40.0, 120.0)}
"""N, peak tension range per terrain (calibrated: module docstring)."""
DEFAULT_INTERVAL = {"flat": (1.5, 3.0), "stairs": (2.5, 4.0)}
"""s, from the end of one pull to the next, per terrain (calibrated: module docstring)."""
MAX_TENSION_N = 2000.0
DEFAULT_OPERATOR_GAIN_STAIRS = 0.5
"""1/s: on the stairs the operator steers the robot back to the staircase's centre line
and heading after pulls (module docstring)."""


class RopePullEnv(Cheetah3Env):
    """Random rope pulls on flat ground or on the stairs (module docstring)."""

    def __init__(
        self,
        *,
        terrain: str = "flat",
        speed: float | None = None,
        strength=None,
        pull_duration=(0.2, 0.6),
        interval=None,
        first_pull_s: float = 2.5,
        elevation_deg=(0.0, 30.0),
        rope_length: float = 1.5,
        rise: float | None = None,
        run: float | None = None,
        steps: int | None = None,
        episode_s: float | None = None,
        **kwargs: Any,
    ):
        check_choice("terrain", terrain, TERRAINS)
        # Keywords of one terrain are refused on the other (none is ignored in silence).
        stair_kw = {k: v for k, v in (("rise", rise), ("run", run), ("steps", steps)) if v is not None}
        if terrain == "flat" and stair_kw:
            k = next(iter(stair_kw))
            raise ValueError(
                f"{k} = {stair_kw[k]!r}: applies to terrain='stairs' only (the staircase); "
                "this rope pull is on flat ground"
            )
        if terrain == "stairs" and episode_s is not None:
            raise ValueError(
                f"episode_s = {episode_s!r}: applies to terrain='flat' only (on the stairs "
                "the episode length follows the climb)"
            )
        self.terrain = terrain
        if speed is None:
            speed = 0.5 if terrain == "flat" else 0.4
        self.speed = check_number("speed", speed, 0.0 if terrain == "flat" else 0.05, 2.0)
        if strength is None:
            strength = DEFAULT_STRENGTH[terrain]
        self.strength = check_range("strength", strength, 0.0, MAX_TENSION_N)
        self.pull_duration = check_range("pull_duration", pull_duration, 0.01, 10.0)
        if interval is None:
            interval = DEFAULT_INTERVAL[terrain]
        self.interval = check_range("interval", interval, 0.0, 100.0)
        self.first_pull_s = check_number("first_pull_s", first_pull_s, 0.0, 1000.0)
        el = check_range("elevation_deg", elevation_deg, -60.0, 89.0)
        self.elevation = (math.radians(el[0]), math.radians(el[1]))
        self.rope_length = check_number("rope_length", rope_length, 0.3, 10.0)
        self.episode_s = (
            check_number("episode_s", 15.0 if episode_s is None else episode_s, 0.0, 3600.0, lo_open=True)
            if terrain == "flat"
            else None
        )
        self.geometry = StairsGeometry(**stair_kw) if terrain == "stairs" else None
        kwargs.setdefault("operator_gain", 0.0 if terrain == "flat" else DEFAULT_OPERATOR_GAIN_STAIRS)
        try:
            super().__init__(**kwargs)
        except ValueError as e:
            if "broadcast" not in str(e):
                raise
            # The rope adds a 13th actuator; a simulator that randomises every actuator's
            # gain with 12 values cannot build this model.
            raise ValueError(
                "randomization.torque_gain is not supported with the rope yet: the "
                "simulator draws 12 gains for all 13 actuators (the rope's is the "
                "13th); leave torque_gain=None"
            ) from e

    # ------------------------------------------------------------------------------------
    def _build_terrain(self, spec: mujoco.MjSpec) -> None:
        if self.geometry is not None:
            add_stairs(spec, self.geometry, self.params)
        add_rope(spec, MAX_TENSION_N)

    def _setup_task(self) -> None:
        m = self.model
        self._act_id = m.actuator(ROPE_ACTUATOR).id
        self._tendon_id = m.tendon(ROPE_TENDON).id
        self._anchor_mocap = m.body_mocapid[m.body(ROPE_ANCHOR_BODY).id]
        self._attach_site = m.site(ROPE_ATTACH_SITE).id
        self._rope_visible = False
        self.climb = (
            StairsProgress(self.geometry, self.sim.foot_site_ids, self.params.foot_radius)
            if self.geometry is not None
            else None
        )

    @property
    def episode_duration_s(self) -> float:
        if self.geometry is None:
            return self.episode_s
        return stairs_duration_s(self.geometry, self.speed, self.stand_s, self.ramp_s) + 3.0

    def _show_rope(self, visible: bool) -> None:
        self._rope_visible = visible

    def _render_option(self, option: mujoco.MjvOption) -> None:
        option.tendongroup[ROPE_GROUP] = self._rope_visible
        option.geomgroup[ROPE_GROUP] = self._rope_visible

    def _draw_pull(self, start: float) -> None:
        rng = self._rng
        self._pull = (
            start,
            float(rng.uniform(*self.pull_duration)),
            float(rng.uniform(*self.strength)),
            float(rng.uniform(-math.pi, math.pi)),
            float(rng.uniform(*self.elevation)),
        )
        self._pull_active = False

    def _reset_task(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._draw_pull(self.first_pull_s)
        self._pulls = 0
        self._pulls_completed = 0
        self._max_tension = 0.0
        self._impulse = 0.0
        self._tension = 0.0
        self._show_rope(False)
        self.data.ctrl[self._act_id] = 0.0
        self.data.mocap_pos[self._anchor_mocap] = self.model.body_pos[self.model.body(ROPE_ANCHOR_BODY).id]
        if self.climb is not None:
            self.climb.reset(self.data)

    def tension_profile(self, t: float) -> float:
        """Rope tension (N) of the current pull at time t."""
        start, dur, peak, _, _ = self._pull
        s = t - start
        if s < 0.0 or s >= dur:
            return 0.0
        r = min(0.1, dur / 3.0)
        if s < r:
            return peak * 0.5 * (1.0 - math.cos(math.pi * s / r))
        if s > dur - r:
            return peak * 0.5 * (1.0 - math.cos(math.pi * (dur - s) / r))
        return peak

    def _pre_tick(self, t: float) -> None:
        start, dur, peak, az, el = self._pull
        if not self._pull_active and t >= start:
            # Place the anchor along the pull's direction and show the rope.
            self._pull_active = True
            self._pulls += 1
            mujoco.mj_kinematics(self.model, self.data)
            p = self.data.site_xpos[self._attach_site]
            ce = math.cos(el)
            self.data.mocap_pos[self._anchor_mocap] = p + self.rope_length * np.array(
                [ce * math.cos(az), ce * math.sin(az), math.sin(el)]
            )
            self._show_rope(True)
        if self._pull_active:
            tension = self.tension_profile(t)
            self.data.ctrl[self._act_id] = tension
            self._tension = tension
            self._max_tension = max(self._max_tension, tension)
            self._impulse += tension * self.sim.control_dt
            if t >= start + dur:
                self.data.ctrl[self._act_id] = 0.0
                self._tension = 0.0
                self._pulls_completed += 1
                self._show_rope(False)
                self._draw_pull(start + dur + float(self._rng.uniform(*self.interval)))

    def _command(self, t: float) -> tuple[float, float, float]:
        return self._operator(self.speed * self._ramp(t))

    def _task_termination(self) -> str | None:
        if self.climb is not None and self.climb.update(self.data, self.sim.time):
            return "success"
        return None

    def _task_rewards(self) -> dict[str, float]:
        return {} if self.climb is None else climb_rewards(self)

    def _success(self) -> bool:
        ok = not (self._fell or self.sim.diverged)
        return ok and (self.climb is None or self.climb.on_platform)

    def _task_metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "pulls": self._pulls,
            "pulls_completed": self._pulls_completed,
            "max_tension_n": self._max_tension,
            "impulse_ns": self._impulse,
        }
        if self.climb is not None:
            out.update(self.climb.metrics())
        return out
