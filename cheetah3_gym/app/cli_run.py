"""``cheetah3 run``: the reference controller on flat ground (``--task flat``, the default) or
on a Gymnasium task, and what it measured.

    cheetah3 run [--task flat] [--controller mpc|qp] [--gait trot] [--speed 1.0] [--lateral V]
                 [--yaw-rate W] [--duration S] [--seed N] [--push NEWTONS --push-time S]
                 [--gait-switch 6:bound,12:trot] [--no-noise] [--video out.mp4] [--json]
    cheetah3 run --task stairs|treadmill|rope-pull [--episodes N] [--rise 0.15] [--set KEY=VALUE]

Every option either acts where it is given or is refused there (exit code 2): the flat-run
options (``--lateral``, ``--yaw-rate``, ``--push``, ``--push-time``, ``--gait-switch``,
``--mpc-solver``) on the tasks, the task options on the flat run. Commands beyond what the
controller follows (its command limits, ``controllers.command.CommandConfig``) are refused
rather than clipped in silence, so a run is always scored against what it was commanded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from cheetah3_gym.controllers.choices import CONTROLLERS, ESTIMATORS, KNEES
from cheetah3_gym.envs.options import (  # noqa: F401  (re-exported: cheetah3 run's options)
    GAIT_NAMES,
    READY_GAITS,
    TASK_OPTIONS,
    UNTUNED_GAITS,
    _flag,
    _int,
    _number,
    _numbers,
    _positive_int,
    add_task_options,
    task_keywords,
)
from cheetah3_gym.errors import CommandError
from cheetah3_gym.plant.params import LEG_NAMES

TASKS = ("flat", "treadmill", "stairs", "rope-pull")

PUSH_MAX_N = 1000.0
"""Largest ``--push``: about 2.3 m g; for its 0.2 s a change of trunk velocity of ≈ 4.4 m/s,
far past what any gait recovers from (a larger one only throws the robot)."""
PUSH_DURATION_S = 0.2

FLAT_ONLY = (
    "lateral",
    "yaw_rate",
    "push",
    "push_time",
    "gait_switch",
    "mpc_solver",
    "stance_height",
    "pose",
    "lift_leg",
    "log",
    "log_every",
    "lcm",
    "realtime",
)

#: s after the start of a flat run when ``--pose`` or ``--lift-leg`` begins.
MANOEUVRE_TIME_S = 2.5


def _positive_float(text: str) -> float:
    v = _number(text, "a positive number")
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive number")
    return v


def _non_negative_float(text: str) -> float:
    v = _number(text, "a number >= 0")
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number >= 0")
    return v


def _seed(text: str) -> int:
    return _int(text, 0, "a non-negative integer")


def _gait_switches(text: str) -> tuple[tuple[float, str], ...]:
    """``6:bound,12:trot`` → ((6.0, 'bound'), (12.0, 'trot'))."""
    out = []
    for item in text.split(","):
        parts = item.split(":")
        if len(parts) != 2:
            raise argparse.ArgumentTypeError(f"{item!r}: expected TIME:GAIT, e.g. 6:bound")
        t = _non_negative_float(parts[0])
        name = parts[1].strip()
        if name not in GAIT_NAMES:
            raise argparse.ArgumentTypeError(f"gait {name!r}: expected one of {sorted(GAIT_NAMES)}")
        out.append((t, name))
    return tuple(out)


def _gaits_epilog() -> str:
    lines = ["gaits ready to use (benchmarks/stack_cases.py):"]
    lines += [f"  {name:10s} {what}" for name, what in READY_GAITS.items()]
    if UNTUNED_GAITS:
        lines.append(
            "registered but not tuned on this plant (one 10 s run each, MPC, seed 0): "
            + "; ".join(f"{name} {what}" for name, what in UNTUNED_GAITS.items())
        )
    lines.append("")
    lines.append("`cheetah3 envs` lists the Gymnasium ids and every keyword (any of them: --set KEY=VALUE).")
    return "\n".join(lines)


def add_parser(subparsers) -> argparse.ArgumentParser:
    run = subparsers.add_parser(
        "run",
        help="simulate the reference controller (flat ground or a task) and report what happened",
        description=(
            "Simulate the blind reference controller on flat ground (--task flat, one episode "
            "of --duration s) or on a Gymnasium task (episodes of the task's length, seeds "
            "--seed, --seed+1, ...), and print what it measured. Options are refused where "
            "they do not apply."
        ),
        epilog=_gaits_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g = run.add_argument_group("common options")
    g.add_argument("--task", default="flat", choices=TASKS, help="flat ground or a task (default flat)")
    g.add_argument(
        "--controller",
        default="mpc",
        choices=CONTROLLERS,
        help="convex MPC (paper Sec. III-D) or balance QP (Sec. III-C) (default mpc)",
    )
    g.add_argument(
        "--gait",
        default="trot",
        choices=GAIT_NAMES,
        metavar="GAIT",
        help="one of " + ", ".join(GAIT_NAMES) + " (default trot; tuned ones below)",
    )
    g.add_argument(
        "--speed",
        type=_number,
        default=None,
        help="forward command, m/s (flat: default 1.0, within [-1, 3]; stairs and rope-pull: "
        "their default; the treadmill follows its belt, see --speeds)",
    )
    g.add_argument(
        "--duration",
        type=_positive_float,
        default=None,
        help="simulated seconds (flat: default 10; tasks: a time limit in place of the "
        "task's episode length)",
    )
    g.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="seed of everything random in a run (sensor noise and bias, the tasks' draws "
        "such as rope pulls); the same seed gives the same run bit for bit (default 0)",
    )
    g.add_argument(
        "--episodes",
        type=_positive_int,
        default=None,
        help="tasks: episodes on seeds --seed, --seed+1, ... (default 1; the flat run is one)",
    )
    g.add_argument(
        "--estimator",
        default="kalman",
        choices=ESTIMATORS,
        help="state estimator (Sec. III-H) or ground truth (ablation) (default kalman)",
    )
    g.add_argument("--knees", default="forward", choices=KNEES)
    g.add_argument(
        "--no-contact-detection",
        action="store_true",
        default=None,
        help="take the gait schedule as the contact state (ablation)",
    )
    g.add_argument("--no-noise", action="store_true", default=None, help="turn the IMU and encoder noise off")
    g.add_argument(
        "--video",
        default=None,
        metavar="OUT.mp4",
        help="write an mp4 of the run (tasks: of the first episode); the folder must exist. "
        "Renders offscreen with MUJOCO_GL=egl (Mesa's EGL, or a GPU's)",
    )
    g.add_argument("--json", action="store_true", help="print the result as JSON")

    f = run.add_argument_group("flat-run options (--task flat only)")
    f.add_argument("--lateral", type=_number, default=None, help="lateral velocity, m/s, within [-1, 1]")
    f.add_argument("--yaw-rate", type=_number, default=None, help="turning rate, rad/s, within [-pi, pi]")
    f.add_argument(
        "--push",
        type=_number,
        default=None,
        metavar="NEWTONS",
        help=f"a sideways push on the trunk for {PUSH_DURATION_S} s, N (+y: to the left), "
        f"|push| <= {PUSH_MAX_N:g}",
    )
    f.add_argument(
        "--push-time",
        type=_non_negative_float,
        default=None,
        metavar="S",
        help="when the push starts, s after the start of the run (default 5); it must end before --duration",
    )
    f.add_argument(
        "--gait-switch",
        type=_gait_switches,
        default=None,
        metavar="T:GAIT,...",
        help="gait changes while running, e.g. 6:bound,12:trot (times within --duration)",
    )
    f.add_argument(
        "--stance-height",
        type=_number,
        default=None,
        metavar="M",
        help="nominal trunk height, m, within [0.25, 0.6] (default 0.45, the tasks'; the report's "
        "stance-height sweep of the trot's power)",
    )
    f.add_argument(
        "--pose",
        type=_numbers(3),
        default=None,
        metavar="ROLL,PITCH,HEIGHT",
        help=f"--gait stand: a body pose (rad, rad, m offsets, |roll|, |pitch| <= 0.5, |height| <= "
        f"0.15) commanded {MANOEUVRE_TIME_S:g} s into the run (paper Fig. 6b)",
    )
    f.add_argument(
        "--lift-leg",
        default=None,
        choices=LEG_NAMES,
        help=f"--gait stand: turn this leg fully above the body on three legs and back, from "
        f"{MANOEUVRE_TIME_S:g} s into the run (paper Fig. 6c; about 10 s)",
    )
    f.add_argument(
        "--mpc-solver",
        default=None,
        choices=("active_set", "osqp"),
        help="QP solver of the convex MPC (default active_set)",
    )

    from cheetah3_gym.app.bus_cli import add_bus_options

    add_bus_options(run.add_argument_group("the robot's bus (LCM; --task flat only)"))

    add_task_options(
        run.add_argument_group(
            "task options (the task keywords; refused on the flat run and on tasks without the keyword)"
        )
    )
    run.set_defaults(handler=handle)
    return run


# ------------------------------------------------------------------------------------------
def _video_path(path: str) -> str:
    """Refuse a video path that cannot be written, before the run starts."""
    if os.path.isdir(path):
        raise CommandError(f"--video {path!r}: is a folder: expected a file name ending in .mp4")
    if not path.lower().endswith(".mp4"):
        raise CommandError(f"--video {path!r}: expected a file name ending in .mp4")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise CommandError(f"--video {path!r}: the folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise CommandError(f"--video {path!r}: the folder {folder!r} is not writable")
    return path


def _check_gl_backend(rendering: bool) -> None:
    """``import mujoco`` itself fails on some ``MUJOCO_GL`` values: say so in one line."""
    if rendering:
        # Offscreen rendering on the CPU; chosen before MuJoCo is imported.
        os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco  # noqa: F401
    except (RuntimeError, ImportError, OSError, AttributeError) as exc:
        backend = os.environ.get("MUJOCO_GL", "")
        raise CommandError(
            f"import mujoco failed with MUJOCO_GL={backend!r} ({' '.join(str(exc).split())}): "
            "unset it or set MUJOCO_GL=egl (needs Mesa's EGL or a GPU's)"
        ) from None
    if rendering:
        from cheetah3_gym.envs.rendering import check_offscreen_rendering

        check_offscreen_rendering()


def handle(args) -> int:
    given = {k for k, v in vars(args).items() if v is not None and k not in ("settings",)}
    if args.task == "flat":
        refused = [name for name in TASK_OPTIONS if getattr(args, name) is not None]
        if refused:
            raise CommandError(
                f"{_flag(refused[0])} is a task option: it does not apply to --task flat "
                "(choose --task stairs, treadmill or rope-pull)"
            )
        if args.settings:
            raise CommandError(
                f"--set {args.settings[0][0]}=...: --set does not apply to --task flat, "
                "whose options are the flags above (cheetah3 run --help)"
            )
        if args.episodes not in (None, 1):
            raise CommandError(f"--episodes {args.episodes}: the flat run is one episode (use --seed)")
    else:
        refused = [name for name in FLAT_ONLY if name in given]
        if refused:
            raise CommandError(
                f"{_flag(refused[0])} applies to --task flat only: the tasks give their own "
                f"command and disturbances (see cheetah3 run --help)"
            )
    if args.video is not None:
        _video_path(args.video)
    _check_gl_backend(args.video is not None)
    return _run_flat(args) if args.task == "flat" else _run_task(args)


def _run_flat(args) -> int:
    from cheetah3_gym.app.runner import RunSpec, run_flat
    from cheetah3_gym.controllers.command import CommandConfig

    speed = 1.0 if args.speed is None else args.speed
    lateral = args.lateral or 0.0
    yaw_rate = args.yaw_rate or 0.0
    duration = 10.0 if args.duration is None else args.duration
    c = CommandConfig()
    for flag, v, lo, hi, unit in (
        ("--speed", speed, -c.max_backward_speed, c.max_forward_speed, "m/s"),
        ("--lateral", lateral, -c.max_lateral_speed, c.max_lateral_speed, "m/s"),
        ("--yaw-rate", yaw_rate, -c.max_yaw_rate, c.max_yaw_rate, "rad/s"),
    ):
        if not lo <= v <= hi:
            raise CommandError(
                f"{flag} {v:g}: expected a value in [{lo:.4g}, {hi:.4g}] {unit} (the "
                "controller's command limits, controllers.command.CommandConfig)"
            )
    push = args.push or 0.0
    if abs(push) > PUSH_MAX_N:
        raise CommandError(f"--push {push:g}: expected at most {PUSH_MAX_N:g} N either way")
    if args.push_time is not None and args.push is None:
        raise CommandError("--push-time without --push: give the push's force with --push NEWTONS")
    push_time = 5.0 if args.push_time is None else args.push_time
    if push and push_time + PUSH_DURATION_S > duration:
        raise CommandError(
            f"--push-time {push_time:g}: the {PUSH_DURATION_S} s push must end within the "
            f"run (--duration {duration:g} s)"
        )
    switches = args.gait_switch or ()
    for t, name in switches:
        if t >= duration:
            raise CommandError(
                f"--gait-switch {t:g}:{name}: expected a time within the run (--duration {duration:g} s)"
            )
    if args.pose is not None or args.lift_leg is not None:
        from cheetah3_gym.controllers.gait import GAITS

        flag = "--pose" if args.pose is not None else "--lift-leg"
        if args.pose is not None and args.lift_leg is not None:
            raise CommandError("--pose and --lift-leg together: expected one standing manoeuvre per run")
        if not GAITS[args.gait].is_standing:
            raise CommandError(f"{flag} needs --gait stand (got --gait {args.gait})")
        if args.speed is None:
            speed = 0.0
        if speed or lateral or yaw_rate:
            raise CommandError(f"{flag} is a standing manoeuvre: expected --speed 0 (no walking command)")
        if args.lift_leg is not None:
            from cheetah3_gym.controllers.limb import leg_above_body

            need = MANOEUVRE_TIME_S + leg_above_body(args.lift_leg).duration
            if args.duration is None:
                duration = math.ceil(need + 1.0)
            elif duration < need:
                raise CommandError(
                    f"--duration {duration:g}: --lift-leg {args.lift_leg} runs from "
                    f"{MANOEUVRE_TIME_S:g} s to {need:.1f} s; expected --duration {math.ceil(need):g} or more"
                )
        elif duration <= MANOEUVRE_TIME_S:
            raise CommandError(
                f"--duration {duration:g}: --pose is commanded at {MANOEUVRE_TIME_S:g} s; "
                "expected a longer run"
            )
    if args.stance_height is not None:
        from cheetah3_gym.controllers.locomotion import LocomotionConfig

        try:
            LocomotionConfig(height=args.stance_height)
        except ValueError:
            raise CommandError(
                f"--stance-height {args.stance_height:g}: expected a trunk height within [0.25, 0.6] m"
            ) from None
    if args.pose is not None:
        from cheetah3_gym.controllers.limb import BodyPose

        try:
            BodyPose(*args.pose)
        except ValueError as exc:
            raise CommandError(f"--pose {','.join(f'{v:g}' for v in args.pose)}: {exc}") from None
    spec = RunSpec(
        controller=args.controller,
        gait=args.gait,
        speed=speed,
        lateral=lateral,
        yaw_rate=yaw_rate,
        duration=duration,
        seed=args.seed,
        estimator=args.estimator,
        knees=args.knees,
        contact_detection=not args.no_contact_detection,
        mpc_solver=args.mpc_solver or "active_set",
        push_n=push,
        push_time=push_time,
        gait_schedule=switches,
        sensor_noise=not args.no_noise,
        video=args.video,
        progress=not args.json and sys.stderr.isatty(),
        height=args.stance_height,
        body_pose=args.pose,
        lift_leg=args.lift_leg,
        manoeuvre_time=MANOEUVRE_TIME_S,
    )
    from cheetah3_gym.app.bus_cli import bus_hooks

    hooks, finish = bus_hooks(args, spec)
    t0 = time.perf_counter()
    try:
        result = run_flat(spec, hooks=hooks).as_dict()
    finally:
        finish()
    result.update(
        wall_s=time.perf_counter() - t0,
        task="flat",
        controller=args.controller,
        gait=args.gait,
        seed=args.seed,
        commanded_speed_mps=speed,
        commanded_lateral_mps=lateral,
        commanded_yaw_rate_radps=yaw_rate,
        settings=dict(
            estimator=args.estimator,
            knees=args.knees,
            duration_s=duration,
            contact_detection=spec.contact_detection,
            sensor_noise=spec.sensor_noise,
            mpc_solver=spec.mpc_solver,
            push_n=push,
            push_time_s=push_time,
            gait_switch=[list(s) for s in switches],
            stance_height_m=0.45 if args.stance_height is None else args.stance_height,
            pose=None if args.pose is None else list(args.pose),
            lift_leg=args.lift_leg,
        ),
    )
    if args.json:
        _print_json(result)
        return 0
    keys = (
        "fell",
        "duration_s",
        "distance_m",
        "mean_speed_mps",
        "velocity_rmse_mps",
        "yaw_rate_rmse_radps",
        "cot",
        "energy_j",
        "solver_failures",
        "realtime_factor",
    )
    print(
        f"cheetah3 run: task=flat {duration:g} s controller={args.controller} estimator={args.estimator} "
        f"noise={'on' if spec.sensor_noise else 'off'} gait={args.gait} speed={speed:g} seed={args.seed}"
    )
    notes = {
        "mean_speed_mps": f"distance / duration, the {spec.ramp_s:g} s stand and "
        f"{spec.ramp_s:g} s ramp included",
        "realtime_factor": f"of the stepping; {result['wall_s']:.1f} s of wall time in all",
    }
    for k in keys:
        note = f"  ({notes[k]})" if k in notes else ""
        print(f"  {k:22s} {_text(result[k]):8s}{note}".rstrip())
    perc = result.get("perception", {})
    shown = {
        k: perc[k]
        for k in (
            "velocity_rmse_mps",
            "height_rmse_m",
            "roll_rmse_deg",
            "pitch_rmse_deg",
            "contact_precision",
            "contact_recall",
            "touchdown_delay_ms",
        )
        if k in perc
    }
    print("  perception (estimate - truth): " + "  ".join(f"{k}={_text(v)}" for k, v in shown.items()))
    if _text(result["velocity_rmse_mps"]) == "n/a":
        print(
            f"  n/a: nothing to measure: tracking errors and perception count from {spec.settle_s:g} s "
            f"(the settling time), and this run ended at {result['duration_s']:g} s"
        )
    elif any(_text(v) == "n/a" for v in (*(result[k] for k in keys), *shown.values())):
        print("  n/a: nothing to measure (a CoT without motion, delays without contact events)")
    if args.video:
        print(f"  video written to {args.video}")
    return 0


def _run_task(args) -> int:
    from cheetah3_gym.app.runner import warm_up
    from cheetah3_gym.envs.runner import run_task

    kw: dict = {}
    if args.speed is not None:
        if args.task == "treadmill":
            raise CommandError(
                "--speed does not apply to --task treadmill: the robot follows the belt "
                "(give the belt speeds with --speeds)"
            )
        kw["speed"] = args.speed
    if args.no_noise:
        kw["sensor_noise"] = False
    if args.no_contact_detection:
        kw["contact_detection"] = False
    kw = task_keywords(args, kw)
    max_steps = None
    if args.duration is not None:
        rate = kw.get("policy_rate", 50.0)
        if isinstance(rate, (int, float)) and not isinstance(rate, bool) and rate > 0:
            max_steps = max(1, int(round(args.duration * rate)))
    episodes = args.episodes or 1
    try:
        result = run_task(
            args.task,
            episodes=episodes,
            seed=args.seed,
            controller=args.controller,
            gait=args.gait,
            estimator=args.estimator,
            knees=args.knees,
            video=args.video,
            max_episode_steps=max_steps,
            progress=not args.json and sys.stderr.isatty(),
            warm_up=warm_up,
            **kw,
        )
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        _print_json(result)
        return 0
    print(
        f"cheetah3 run: task={args.task} episodes={episodes} controller={args.controller} "
        f"estimator={args.estimator} noise={'off' if args.no_noise else 'on'} seed={args.seed} "
        f"success_rate={result['success_rate']:.2f} ({result['wall_s']:.1f} s of wall time)"
    )
    for rec in result["episodes"]:
        keys = [
            k
            for k in (
                "seed",
                "success",
                "fell",
                "termination",
                "duration_s",
                "distance_m",
                "velocity_rmse_mps",
                "cot",
            )
            if k in rec
        ]
        print("  " + "  ".join(f"{k}={_text(rec[k], 3)}" for k in keys))
    if args.video:
        print(f"  video written to {args.video}")
    return 0


def _text(value, digits: int = 4) -> str:
    """A metric for people: ``n/a`` where there was nothing to measure (NaN or None, e.g.
    tracking errors of a run shorter than the settling time)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


def _print_json(result: dict) -> None:
    """Strict JSON: NaN and infinities (a metric with nothing to measure) become null."""
    from cheetah3_gym.files import jsonable

    print(json.dumps(jsonable(result), indent=2, sort_keys=True, allow_nan=False))
