"""``cheetah3 reproduce``: the paper's experiments re-run in simulation, written as a report.

    cheetah3 reproduce [--out DIR] [--quick] [--workers N]

Runs the experiments of the Cheetah 3 paper (Bledt et al., IROS 2018, Sec. II-B, III-A,
III-H, IV) and of its companion MPC paper (Di Carlo et al., IROS 2018) on the simulated
robot with the blind reference controller (Kalman estimator, contact detection, sensor
noise), and writes ``DIR/report.md``, ``DIR/report.html`` (static, the same content),
``DIR/results.json`` (every number) and ``DIR/figures/*.png``. Every simulated figure
stands beside the paper's, with the ratio simulated / paper.

Experiments (``Settings`` gives their sizes; ``--quick`` uses fewer points and seeds):

* **Fig. 5**: battery power and CoT against speed for the trot (balance QP and convex MPC),
  the bound and the pace, as 1 s averages of steady-state running, with a linear fit of
  power to speed per gait. The paper ran on a treadmill; a belt at constant speed is an
  inertial frame, so the runs here are on flat ground at the commanded speed (the same
  physics, without the belt's edges).
* **Sec. II-B**: vertical force capability of one leg against leg extension, the foot
  straight below the hip: the largest |f_z| with every joint torque ``|Jᵀ f| ≤ τ_max``
  (``Cheetah3Params.joint_max_torque``), from the closed-form leg kinematics.
* **Power budget**: where the battery power goes (copper loss per joint kind, mechanical
  power) standing and trotting, for the CoT comparison.
* **Gaits** (MPC paper): each registered gait over a speed ladder; the top speed is the
  highest rung held for ``hold_s`` without a fall, on every seed, at a steady speed
  within 15 % of the command; lateral trot and turning in place; kick recovery.
* **Sec. IV-C, Fig. 7**: blind stairs (``Cheetah3/Stairs-v0`` defaults) over seeds with a
  strip of frames; rope pulls on the stairs (``Cheetah3/RopePull-v0``, ``terrain="stairs"``).
* **Fig. 6**: postures with the same controllers: knees backward while trotting, an
  exaggerated yaw of the trunk over planted feet, commanded roll and pitch poses, and a
  leg turned fully above the body while the other three balance (``controllers.limb``).
* **Sec. III-A, III-H**: perception, per gait and on the stairs
  (``cheetah3_gym.plant.perception``).

The package, one module per concern:

* ``settings``: the papers' numbers and how much of each experiment a report runs;
* ``experiments``: the experiments, run in worker processes;
* ``plan``: every job of a report and the pool that runs them;
* ``analysis``: the results to the report's numbers;
* ``figures``, ``report`` (the Markdown, one function per section), ``html_page``;
* ``output``: the report folder (:func:`reproduce`, :func:`rerender`);
* ``cli``: the command line (``add_parser``, ``main``).

It belongs to the application layer: it imports ``envs`` and ``controllers`` (lazily, inside
the experiment functions) and matplotlib (``pip install matplotlib``).
"""

from cheetah3_gym.app.reproduce.analysis import analyse, gait_table
from cheetah3_gym.app.reproduce.cli import add_parser, main
from cheetah3_gym.app.reproduce.experiments import (
    EXPERIMENTS,
    exp_flat,
    exp_stand,
    exp_task,
    force_capability,
)
from cheetah3_gym.app.reproduce.figures import FIGURES, write_figures
from cheetah3_gym.app.reproduce.html_page import to_html
from cheetah3_gym.app.reproduce.output import reproduce, rerender
from cheetah3_gym.app.reproduce.plan import ladder_jobs, plan, run_all, run_job
from cheetah3_gym.app.reproduce.report import markdown
from cheetah3_gym.app.reproduce.settings import (
    FIG6B_POSES,
    FULL,
    GAIT_NAMES_PAPER,
    GAIT_SPEED_RANGE,
    KICK_TRACK_SPEED,
    PAPER,
    QUICK,
    RAMP_END_S,
    SETTINGS,
    SMOKE,
    Settings,
    transition_speed,
)

__all__ = [
    "EXPERIMENTS",
    "FIG6B_POSES",
    "FIGURES",
    "FULL",
    "GAIT_NAMES_PAPER",
    "GAIT_SPEED_RANGE",
    "KICK_TRACK_SPEED",
    "PAPER",
    "QUICK",
    "RAMP_END_S",
    "SETTINGS",
    "SMOKE",
    "Settings",
    "add_parser",
    "analyse",
    "exp_flat",
    "exp_stand",
    "exp_task",
    "force_capability",
    "gait_table",
    "ladder_jobs",
    "main",
    "markdown",
    "plan",
    "rerender",
    "reproduce",
    "run_all",
    "run_job",
    "to_html",
    "transition_speed",
    "write_figures",
]
