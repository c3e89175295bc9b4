"""The papers' numbers beside which the report sets its own, and how much of each experiment
a report runs (:class:`Settings`: ``FULL``, ``QUICK`` for ``--quick``, ``SMOKE`` for tests)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

PAPER = {
    "lowest_cot_trot": (0.45, "Paper Sec. IV-A and abstract: lowest CoT 0.45, trotting"),
    "force_min_extension_n": (700.0, "Paper Sec. II-B: over 700 N per leg, leg minimally extended"),
    "force_70pct_extension_n": (1000.0, "Paper Sec. II-B: over 1000 N per leg at 70 % extension"),
    "trot": (1.2, "MPC paper: trot to 1.2 m/s"),
    "trot-run": (1.7, "MPC paper: flying trot 1.7 m/s"),
    "bound": (2.5, "MPC paper: bound 2.5 m/s"),
    "gallop": (3.0, "MPC paper: rotary gallop 3.0 m/s"),
    "lateral_mps": (1.0, "MPC paper: 1 m/s lateral"),
    "yaw_rate_radps": (math.pi, "MPC paper: 180°/s yaw"),
    "kick_mps": (1.0, "MPC paper: recovers from kicks over 1 m/s sideways"),
    "kick_tilt_deg": (10.0, "MPC paper: within about 10° of roll and pitch"),
}

#: Gaits whose hardware speed the MPC paper gives (the others have no paper number).
GAIT_NAMES_PAPER = {
    "trot": "trot",
    "trot-run": "flying trot",
    "bound": "bound",
    "gallop": "rotary gallop",
    "pace": "pace",
    "pronk": "pronk",
    "walk": "walk",
}


KICK_TRACK_SPEED = 0.5
"""m/s: ``walking_push_speed`` of the *tracked* kick cases (own choice: a 300 N kick raises
the velocity error past it within about 0.1 s; the tasks' rope pulls raise 1-1.8 m/s, which
is why the tasks' reference leaves the option off)."""


#: Speeds (m/s) that each moving gait holds on the blind stack with margin: the closed-loop
#: tests' speeds and the gait table's held rungs (``tests/controllers/
#: test_gaits_closed_loop.py``, this report). A transition runs at the middle of the two
#: gaits' common range; pairs without one (the walk and the gallop) get none.
GAIT_SPEED_RANGE = {
    "walk": (0.2, 0.5),
    "trot": (0.3, 2.0),
    "trot-run": (1.2, 2.5),
    "pace": (0.5, 1.25),
    "pronk": (0.5, 1.0),
    "bound": (1.0, 2.0),
    "gallop": (1.8, 3.0),
}


def transition_speed(g1: str, g2: str) -> float | None:
    """The speed of the g1 → g2 transition run (the middle of the common range), or None."""
    lo = max(GAIT_SPEED_RANGE[g1][0], GAIT_SPEED_RANGE[g2][0])
    hi = min(GAIT_SPEED_RANGE[g1][1], GAIT_SPEED_RANGE[g2][1])
    return round(0.5 * (lo + hi), 2) if lo <= hi else None


#: Fig. 6b: commanded standing poses, (roll rad, pitch rad, height offset m).
FIG6B_POSES = {"roll": (0.4, 0.0, 0.0), "pitch-down": (0.0, 0.35, -0.08)}

#: s: the runner stands 1 s, then ramps the command over 1 s.
RAMP_END_S = 2.0


@dataclass(frozen=True)
class Settings:
    """How much of each experiment to run."""

    name: str
    fig5: dict = field(default_factory=dict)
    """(gait, controller) label → commanded speeds, m/s."""
    fig5_points_s: float = 8.0
    """Seconds of 1 s points per run, after ``settle_s``."""
    settle_s: float = 3.0
    ladders: dict = field(default_factory=dict)
    """Gait → speed ladder, m/s."""
    hold_s: float = 10.0
    seeds: int = 3
    transition_gaits: tuple = ()
    """Gaits of the transition matrix: every ordered pair at a speed both hold."""
    transition_s: float = 4.0
    """Seconds in each gait of a transition run."""
    stairs_seeds: int = 10
    rope_seeds: int = 10
    task_max_steps: int | None = None
    """Cap on a task episode's policy steps (50 Hz), for tests; None: the task's own limit."""
    frames: bool = True
    stance_heights: tuple = (0.45, 0.50, 0.55, 0.58)
    """Trunk heights, m, of the stance-height sweep of the MPC trot's power (the first is
    the tasks' ``LocomotionConfig.height``)."""
    stance_speeds: tuple = (1.0, 1.5, 2.0)
    """Commanded speeds, m/s, of the stance-height sweep."""


FULL = Settings(
    name="full",
    fig5={
        "trot-qp": (0.25, 0.5, 0.75, 1.0, 1.25),
        "trot-mpc": (0.5, 0.75, 1.0, 1.25, 1.5, 2.0),
        "bound-mpc": (1.0, 1.5, 2.0),
        "pace-mpc": (0.5, 0.75, 1.0, 1.25),
    },
    ladders={
        "trot": (1.0, 1.5, 2.0, 2.5),
        "trot-run": (1.5, 2.0, 2.5, 3.0),
        "bound": (1.5, 2.0, 2.5),
        "gallop": (2.0, 2.5, 3.0),
        "pace": (1.0, 1.5, 2.0),
        "pronk": (0.5, 1.0, 1.5),
        "walk": (0.3, 0.5, 0.8),
    },
    hold_s=10.0,
    seeds=3,
    transition_gaits=("walk", "trot", "trot-run", "pace", "pronk", "bound", "gallop"),
    stairs_seeds=10,
    rope_seeds=10,
)

QUICK = Settings(
    name="quick",
    fig5={"trot-qp": (0.5, 1.0), "trot-mpc": (0.5, 1.0, 1.5), "bound-mpc": (1.5,), "pace-mpc": (0.75,)},
    fig5_points_s=4.0,
    ladders={
        "trot": (1.5, 2.5),
        "trot-run": (2.0, 3.0),
        "bound": (2.0, 2.5),
        "gallop": (2.5, 3.0),
        "pace": (1.0, 1.5),
        "pronk": (0.5, 1.0),
        "walk": (0.5,),
    },
    hold_s=5.0,
    seeds=1,
    transition_gaits=("trot", "pace", "bound"),
    transition_s=3.0,
    stairs_seeds=2,
    rope_seeds=2,
    stance_heights=(0.45, 0.58),
    stance_speeds=(1.5, 2.0),
)

#: Smallest setting: every experiment, figure and table, seconds of simulation each, on one
#: gait where the others repeat the same experiment (two for the transitions, one each way;
#: tests; ``QUICK`` runs every gait).
SMOKE = Settings(
    name="smoke",
    fig5={"trot-qp": (0.5,), "trot-mpc": (1.0,)},
    fig5_points_s=1.0,
    settle_s=2.2,
    ladders={"trot": (1.0,)},
    hold_s=1.0,
    seeds=1,
    transition_gaits=("trot", "pace"),
    transition_s=0.5,
    stairs_seeds=1,
    rope_seeds=1,
    task_max_steps=100,
    stance_heights=(0.45, 0.55),
    stance_speeds=(1.0,),
)

SETTINGS = {"full": FULL, "quick": QUICK, "smoke": SMOKE}
