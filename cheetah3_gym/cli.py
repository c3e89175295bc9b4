"""The ``cheetah3`` command.

    cheetah3 run --task flat --controller mpc --gait trot --speed 1.0 [--lateral V]
                 [--yaw-rate W] [--duration S] [--seed N] [--estimator kalman|ground-truth]
                 [--knees forward|backward] [--push NEWTONS] [--video out.mp4] [--json]

Heavy imports happen inside the subcommands, so ``cheetah3 --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

TASKS = ("flat", "treadmill", "stairs", "rope-pull")
#: Task keywords reachable as options (``--rise 0.15``); anything else by ``--set k=v``.
TASK_FLOATS = ("rise", "run", "stairs_width", "start_x", "hold_s", "belt_acceleration",
               "belt_length", "belt_width", "pull_duration", "interval", "first_pull_s",
               "elevation_deg", "rope_length", "episode_s")
TASK_INTS = ("steps",)


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive number")
    return v


def _finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return v


def _gait_switches(text: str) -> tuple[tuple[float, str], ...]:
    """``6:bound,12:trot`` → ((6.0, 'bound'), (12.0, 'trot'))."""
    out = []
    for item in text.split(","):
        try:
            t, name = item.split(":")
            out.append((float(t), name.strip()))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: expected TIME:GAIT, e.g. 6:bound") from None
    return tuple(out)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cheetah3", description="MIT Cheetah 3 simulation and benchmark")
    sub = ap.add_subparsers(dest="command", required=False)
    run = sub.add_parser("run", help="simulate the reference controller and report what happened")
    run.add_argument("--task", default="flat", choices=TASKS)
    run.add_argument("--controller", default="mpc", choices=("mpc", "qp"))
    run.add_argument("--gait", default="trot")
    run.add_argument("--speed", type=_finite_float, default=None,
                     help="forward velocity, m/s (flat: default 1.0; tasks: their default)")
    run.add_argument("--lateral", type=_finite_float, default=0.0, help="lateral velocity, m/s")
    run.add_argument("--yaw-rate", type=_finite_float, default=0.0, help="turning rate, rad/s")
    run.add_argument("--duration", type=_positive_float, default=10.0, help="simulated seconds")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--estimator", default="kalman", choices=("kalman", "ground-truth"))
    run.add_argument("--knees", default="forward", choices=("forward", "backward"))
    run.add_argument("--mpc-solver", default="active_set", choices=("active_set", "osqp"),
                     help="QP solver of the convex MPC")
    run.add_argument("--no-contact-detection", action="store_true",
                     help="take the gait schedule as the contact state (ablation)")
    run.add_argument("--no-noise", action="store_true", help="turn sensor noise off")
    run.add_argument("--push", type=_finite_float, default=0.0,
                     help="lateral push on the trunk for 0.2 s at --push-time, N")
    run.add_argument("--push-time", type=_positive_float, default=5.0)
    run.add_argument("--gait-switch", type=_gait_switches, default=(),
                     help="gait changes while running, e.g. 6:bound,12:trot")
    run.add_argument("--episodes", type=int, default=1,
                     help="tasks: run seeds --seed, --seed+1, ... (flat: 1)")
    for name in TASK_FLOATS:
        run.add_argument("--" + name.replace("_", "-"), dest=name, type=_finite_float, default=None,
                         help=argparse.SUPPRESS)
    run.add_argument("--steps", dest="steps", type=int, default=None, help="stairs: number of steps")
    run.add_argument("--terrain", default=None, choices=("flat", "stairs"), help="rope-pull terrain")
    run.add_argument("--speeds", default=None, help="treadmill belt speeds, m/s, comma separated")
    run.add_argument("--strength", default=None, help="rope-pull tension range LOW,HIGH in N")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="any other task keyword (numbers parsed), e.g. --set rise=0.15")
    run.add_argument("--video", default=None, help="write an mp4 of the run here")
    run.add_argument("--json", action="store_true", help="print the result as JSON")
    from scores.cli import add_parser as add_score_parsers  # light: its handlers import lazily

    add_score_parsers(sub)
    return ap


def _cmd_run(args) -> int:
    from controllers.gait import GAITS

    if args.gait not in GAITS:
        print(f"cheetah3 run: --gait {args.gait!r}: expected one of {sorted(GAITS)}", file=sys.stderr)
        return 2
    for _, name in args.gait_switch:
        if name not in GAITS:
            print(f"cheetah3 run: --gait-switch gait {name!r}: expected one of {sorted(GAITS)}", file=sys.stderr)
            return 2
    if args.seed < 0:
        print(f"cheetah3 run: --seed {args.seed}: expected a non-negative integer", file=sys.stderr)
        return 2
    if args.task != "flat":
        return _cmd_task(args)
    from cheetah3_gym.runner import RunSpec, run_flat

    if args.speed is None:
        args.speed = 1.0
    spec = RunSpec(controller=args.controller, gait=args.gait, speed=args.speed, lateral=args.lateral,
                   yaw_rate=args.yaw_rate, duration=args.duration, seed=args.seed,
                   estimator=args.estimator, knees=args.knees,
                   contact_detection=not args.no_contact_detection, mpc_solver=args.mpc_solver,
                   push_n=args.push,
                   push_time=args.push_time, gait_schedule=args.gait_switch,
                   sensor_noise=not args.no_noise, video=args.video,
                   progress=not args.json and sys.stderr.isatty())
    result = run_flat(spec).as_dict()
    result.update(task=args.task, controller=args.controller, gait=args.gait, seed=args.seed,
                  commanded_speed_mps=args.speed)
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
    else:
        keys = ("fell", "duration_s", "distance_m", "mean_speed_mps", "velocity_rmse_mps",
                "yaw_rate_rmse_radps", "cot", "energy_j", "solver_failures", "realtime_factor")
        print(f"cheetah3 run: task={args.task} controller={args.controller} gait={args.gait} "
              f"speed={args.speed} seed={args.seed}")
        for k in keys:
            v = result[k]
            print(f"  {k:22s} {v:.4g}" if isinstance(v, float) else f"  {k:22s} {v}")
        if args.video:
            print(f"  video written to {args.video}")
    return 0


def _parse_value(text: str):
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        pass
    if "," in text:
        return tuple(_parse_value(t) for t in text.split(","))
    return text


def _cmd_task(args) -> int:
    """``cheetah3 run --task treadmill|stairs|rope-pull``: the reference policy on a task."""
    if args.episodes < 1:
        print(f"cheetah3 run: --episodes {args.episodes}: expected a positive integer", file=sys.stderr)
        return 2
    kw: dict = {}
    for name in TASK_FLOATS + TASK_INTS:
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    if args.terrain is not None:
        kw["terrain"] = args.terrain
    if args.speeds is not None:
        kw["speeds"] = tuple(float(v) for v in args.speeds.split(","))
    if args.strength is not None:
        kw["strength"] = tuple(float(v) for v in args.strength.split(","))
    if args.speed is not None:
        kw["speed"] = args.speed
    for item in args.set:
        if "=" not in item:
            print(f"cheetah3 run: --set {item!r}: expected KEY=VALUE", file=sys.stderr)
            return 2
        key, value = item.split("=", 1)
        kw[key.strip()] = _parse_value(value.strip())
    from envs.runner import run_task

    try:
        result = run_task(args.task, episodes=args.episodes, seed=args.seed, controller=args.controller,
                          gait=args.gait, estimator=args.estimator, knees=args.knees, video=args.video,
                          max_episode_steps=(int(round(args.duration * 50)) if args.duration_given else None),
                          progress=not args.json and sys.stderr.isatty(), **kw)
    except (ValueError, TypeError) as exc:
        print(f"cheetah3 run: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True, default=float))
    else:
        print(f"cheetah3 run: task={args.task} episodes={args.episodes} seed={args.seed} "
              f"success_rate={result['success_rate']:.2f}")
        for rec in result["episodes"]:
            keys = [k for k in ("seed", "success", "fell", "distance_m", "velocity_rmse_mps", "cot")
                    if k in rec]
            print("  " + "  ".join(f"{k}={rec[k]:.3g}" if isinstance(rec[k], float) else f"{k}={rec[k]}"
                                   for k in keys))
    return 0


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    ap = build_parser()
    args = ap.parse_args(argv)
    raw = sys.argv[1:] if argv is None else argv
    if args.command == "run":
        args.duration_given = any(a == "--duration" or a.startswith("--duration=") for a in raw)
    if args.command is None:
        # Built-in defaults: the README's main job.
        args = ap.parse_args(["run", "--duration", "10"])
        args.duration_given = True
    if args.command == "run":
        if args.video:
            # Offscreen rendering on the CPU; must be chosen before MuJoCo is imported.
            os.environ.setdefault("MUJOCO_GL", "egl")
        return _cmd_run(args)
    if getattr(args, "handler", None) is not None:
        return args.handler(args)
    ap.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
