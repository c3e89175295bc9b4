"""Options of the reference locomotion controller (``controllers.locomotion``), its
ablations included: one frozen dataclass, validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from dataclasses import replace as _replace

from cheetah3_gym.controllers.balance_qp import SOLVERS, BalanceConfig
from cheetah3_gym.controllers.choices import CONTROLLERS, ESTIMATORS, KNEES
from cheetah3_gym.controllers.command import CommandConfig
from cheetah3_gym.controllers.contact import ContactDetectorConfig
from cheetah3_gym.controllers.convex_mpc import MPCConfig
from cheetah3_gym.controllers.estimation import EstimatorConfig
from cheetah3_gym.controllers.gait import GAITS
from cheetah3_gym.controllers.support_polygon import SupportPolygonConfig
from cheetah3_gym.controllers.swing import SwingConfig

__all__ = ["LocomotionConfig"]


@dataclass(frozen=True)
class LocomotionConfig:
    """Options of the reference controller (ablations included)."""

    controller: str = "mpc"
    """``mpc`` (convex MPC, Sec. III-D) or ``qp`` (balance controller, Sec. III-C)."""
    estimator: str = "kalman"
    """``kalman`` (two-stage estimator, Sec. III-H) or ``ground-truth`` (ablation)."""
    contact_detection: bool = True
    """Probabilistic contact detection (Sec. III-A); off: the schedule is taken as truth."""
    schedule_only_gaits: tuple = ("bound",)
    """Gaits run as with ``contact_detection`` off (the schedule taken as truth): the
    bound's hard touchdowns read as early contacts at speed (57-104 in 14 s at 2.5 m/s) and
    re-phase its legs, which tripped it on 3 of 4 seeds at 2.5 m/s (roll or pitch past 60°),
    against 0 of 4 on its schedule alone (largest tilt 20°; 2.55 m/s steady in the report's
    gait table). The trot keeps the events: blind stair climbing needs them (v1 stairs
    success 86 % with, 64 % without)."""
    knees: str = "forward"
    """Knee direction (paper Fig. 6a): the same controllers either way."""
    gait: str = "trot"
    height: float = 0.45
    """Nominal trunk height z0 above the ground, m."""
    mpc_interval: int = 33
    mpc_gait_q_weights: tuple = (
        ("bound", (5.0, 5.0, 10.0, 5.0, 5.0, 100.0, 0.01, 0.01, 0.3, 3.0, 3.0, 0.5)),
    )
    """Per-gait MPC state weights replacing ``mpc.q_weights``: the bound's surge within a
    stride needs 3× the velocity weight (stride-averaged velocity RMSE 0.23 → 0.08 m/s at
    1.5 m/s in ``benchmarks/stack_cases.py``)."""
    mpc_dt_max: float = 0.04
    """Longest MPC step: the horizon covers about one gait cycle (bound: 10 × 0.04 s)."""
    """Ticks between MPC solves: 33 at 1 kHz ≈ 30 Hz (paper Sec. III-D)."""
    replan_on_contact_change: bool = True
    """Also re-plan when the set of stance legs changes (touchdown, lift-off)."""
    stance_kd: float = 10.0
    """Cartesian damping of stance legs about the planted-foot velocity, N·s/m."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    balance_solver: str = "auto"
    """The balance QP's backend in this stack; it sets ``balance.solver`` on construction
    (``controllers.balance_qp.SOLVERS``). ``"auto"``: ``"active_set"`` with
    ``controller="qp"``, whose every tick it solves (exact, and about 5× faster than OSQP
    per tick, benchmarks/bench_balance_qp.py), and ``"osqp"`` with the MPC, whose limb
    motions and fallbacks it solves: the reference controller's trajectories stay those
    its cards were measured with."""
    swing: SwingConfig = field(default_factory=SwingConfig)
    estimation: EstimatorConfig = field(default_factory=EstimatorConfig)
    contact: ContactDetectorConfig = field(default_factory=ContactDetectorConfig)
    command: CommandConfig = field(default_factory=CommandConfig)
    support_polygon: SupportPolygonConfig = field(default_factory=SupportPolygonConfig)
    stand_kp: float = 400.0
    """Joint PD of the safe stand (last fallback), N·m/rad."""
    stand_kd: float = 10.0
    step_to_recover: bool = True
    """In a standing gait, a push that sets the body moving faster than ``recover_speed``
    (estimated, relative to the command) or tilts it past ``recover_tilt`` starts stepping
    (``recover_gait``) with capture-point footholds (eq. 6) until the body has been slow for
    ``recover_settle`` s: four planted feet cannot resist a push whose tipping moment
    exceeds m g times half the stance width (300 N at the trunk: 135 N·m against 76 N·m)."""
    recover_speed: float = 0.25
    recover_tilt: float = 0.17
    recover_gait: str = "trot"
    recover_settle: float = 1.0
    walking_push_speed: float = 0.0
    """While walking (any gait but a standing one): a velocity error (estimate against the
    reference) above this many m/s re-anchors the reference at the robot's motion, as a
    standing robot's push recovery does, so that the plan goes with a kick and decelerates
    within the command filter's limits instead of demanding an instant stop (which, on two
    stance feet, trips the robot over its outer legs). 0 (the default): off, the reference
    the tasks are calibrated with."""
    recover_with_mpc: bool = True
    """Plan the recovery steps with the convex MPC even when ``controller='qp'``: stepping
    out of a push needs the prediction of the coming flight and stance phases (the paper:
    gaits other than a slow trot need the MPC)."""
    posture_gain: float = 1.0
    """Fraction of the fitted plane's tilt (eq. 16–18) taken as the desired roll and pitch.
    The paper follows the plane fully. With the raised trunk over steps
    (``rough_height``) the hind legs keep their reach at the full 32° of US stairs, and
    pitching with the stairs lifts the front knees clear of the next riser: on
    Stairs-v0 at 0.25 m/s a gain of 0.6 (cap 0.35 rad) climbed 17 of 24 seeds, 0.9
    (0.55 rad) 21 of 24, 1.0 (0.6 rad) 44 of 48."""
    posture_max: float = 0.6
    """Largest posture pitch, rad (34°: above the 32.5° of US stairs)."""
    posture_roll_max: float = 0.05
    """Largest posture roll, rad (3°). The plane of eq. (16)–(18) through four footholds
    on different steps (a foot on a tread, one still below the riser, a shank resting on
    an edge) tilts sideways by 15–20° although stairs have no cross slope, and a desired
    roll that large tips the trot over its diagonal support line: on Stairs-v0 a 0.35 rad
    cap climbed 4 of 8 seeds, 0.05 rad 8 of 8 (with the other stair settings)."""
    rough_height: float = 0.60
    """Trunk height above the ground plane while a step is detected (``rough_hold``), m
    (nominal ``height`` elsewhere). With forward-pointing knees the shank leans about
    50° forward of the foot at 0.45 m, so at 17.8 cm above the foot it is 0.23 m ahead:
    a foot anywhere in the front 0.23 m of a 0.279 m tread has its shank on the next
    step's edge, and a raised foot drives the knee into the next riser. Straighter legs
    shrink that (0.6 m: about 0.1 m): on Stairs-v0 at 0.25 m/s 0.45 m climbed 1 of 8
    seeds, 0.57 m 7 of 8, 0.60 m 7–8 of 8."""
    step_detect_height: float = 0.03
    """A foot planted this far off the ground plane (or touching down early) reveals a
    step: the swing apex rises to ``swing.rough_apex`` and the contact-height residual of
    eq. (23) is switched off for ``rough_hold`` s."""
    slip_speed: float = 0.25
    """m/s: stance feet moving faster than this are left out of the state estimate."""
    rough_speed_max: float = 0.25
    """m/s: largest commanded speed while a step is detected and the ground plane of
    eq. (16) slopes by more than ``rough_speed_slope`` (a careful stair trot, Sec.
    IV-C): at 0.4 m/s the feet reach the risers too fast to clear them. Blind
    Stairs-v0 at its 0.4 m/s command: 5 of seeds 0–9 climbed without the cap, 8 of 0–9
    and 36 of 0–39 with it (a 0.2 m/s cap: 7 of 0–9)."""
    rough_speed_gate: float = 0.6
    """m/s: the stair mode (cap, raised trunk, obstacle swing, weak height trust) applies
    only to commands up to this speed (a walk that meets stairs); faster commands are left
    alone: a 1.5 m/s bound on flat ground sets the rough mode
    too and its plane through the footholds tilts by up to 0.46 (estimator drift), and
    capping it there doubled its velocity error."""
    rough_speed_slope: float = 0.05
    """Gradient |∇z| of the fitted ground plane above which ``rough_speed_max`` applies:
    above the ≤ 0.035 the plane shows on flat ground in a trot without steps, below
    the first footholds on a step (US stairs are 0.64); 0.15 let the robot reach the
    first riser at full speed (7 of 10 seeds)."""
    rough_hold: float = 3.0
    rough_height_trust: float = 0.02
    plane_interval: int = 10
    """Ticks between refits of the ground plane through the planted feet (eq. 17)."""
    max_plan_age: int = 100
    """Ticks an old MPC plan may be reused after failures before falling back to the QP."""

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller = {self.controller!r}: expected one of {CONTROLLERS}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator = {self.estimator!r}: expected one of {ESTIMATORS}")
        if self.knees not in KNEES:
            raise ValueError(f"knees = {self.knees!r}: expected one of {KNEES}")
        if self.gait not in GAITS:
            raise ValueError(f"gait = {self.gait!r}: expected one of {sorted(GAITS)}")
        if not 0.25 <= self.height <= 0.6:
            raise ValueError(f"height = {self.height!r}: expected 0.25–0.6 m")
        if not (isinstance(self.mpc_interval, int) and self.mpc_interval >= 1):
            raise ValueError(f"mpc_interval = {self.mpc_interval!r}: expected an int >= 1")
        sog = self.schedule_only_gaits
        if not isinstance(sog, tuple) or any(g not in GAITS for g in sog):
            raise ValueError(f"schedule_only_gaits = {sog!r}: expected a tuple of gaits from {sorted(GAITS)}")
        w = self.walking_push_speed
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0.0):
            raise ValueError(f"walking_push_speed = {w!r}: expected a finite number >= 0 m/s (0: off)")
        solver = self.balance_solver
        if solver == "auto":
            solver = "active_set" if self.controller == "qp" else "osqp"
        elif solver not in SOLVERS:
            raise ValueError(f"balance_solver = {solver!r}: expected 'auto' or one of {SOLVERS}")
        if isinstance(self.balance, BalanceConfig) and self.balance.solver != solver:
            object.__setattr__(self, "balance", _replace(self.balance, solver=solver))

    def replace(self, **changes) -> LocomotionConfig:
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(
                f"unknown LocomotionConfig options {unknown}: expected names from {sorted(names)}"
            )
        from dataclasses import replace

        return replace(self, **changes)
