"""``cheetah3 train`` and ``cheetah3 export`` (registered by ``cheetah3_gym.app.cli``).

    cheetah3 train --task treadmill|stairs|rope-pull [task options as for cheetah3 run]
                   --residual forces|footholds|joint_torques --algo ppo|sac --timesteps N
                   [--n-envs K] [--envs-per-worker M] [--backend subproc|ray [--address ADDR]]
                   [--seed S] [--config FILE] [--override SECTION.KEY=VALUE]
                   [--out DIR] [--no-progress]
    cheetah3 train --resume DIR [--timesteps N]
    cheetah3 export RUN_DIR --out POLICY.onnx [--which best|latest] [--author A]
                   [--description D]

Nothing heavy is imported until a subcommand runs (torch and stable-baselines3 come with
the ``train`` extra).
"""

from __future__ import annotations

import argparse
import sys
import time

# One list of each: the configuration's (standard library only, cheap to import).
from cheetah3_gym.training.config import ALGORITHMS as ALGOS
from cheetah3_gym.training.config import BACKENDS, RESIDUALS
from cheetah3_gym.training.config import TASKS as TRAIN_TASKS


def _positive_int(text: str) -> int:
    try:
        v = int(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer")
    return v


def _check_local_workers(run: dict) -> None:
    """Envs stepped on this machine: at most one worker process (``n_envs / envs_per_worker``)
    per CPU this process may use. A Ray cluster (``address``) places its actors itself."""
    import os

    from cheetah3_gym.training.config import ConfigError

    if (run["backend"] == "ray" and run["address"]) or run["backend"] == "inprocess":
        return
    try:
        cap = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cap = os.cpu_count() or 1
    workers = run["n_envs"] // run["envs_per_worker"]
    if workers > cap:
        raise ConfigError(
            f"--n-envs {run['n_envs']} with {run['envs_per_worker']} env(s) per worker: {workers} worker "
            f"processes, expected at most {cap} (the CPUs this process may use; raise --envs-per-worker)"
        )


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a non-negative integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a non-negative integer")
    return v


def add_parser(subparsers) -> None:
    tr = subparsers.add_parser("train", help="train a residual policy on a task (stable-baselines3)")
    tr.add_argument("--task", choices=TRAIN_TASKS, default=None)
    tr.add_argument(
        "--residual", choices=RESIDUALS, default=None, help="residual mode (default: the config's)"
    )
    tr.add_argument("--algo", choices=ALGOS, default=None)
    tr.add_argument("--timesteps", type=_positive_int, default=None, help="environment steps in all")
    tr.add_argument(
        "--n-envs", type=_positive_int, default=None, help="training envs (one worker each: at most the CPUs)"
    )
    tr.add_argument(
        "--envs-per-worker",
        type=_positive_int,
        default=None,
        metavar="M",
        help="envs each worker steps in sequence (n-envs a multiple of it; default 1)",
    )
    tr.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="env workers: processes here (subproc, default), Ray actors (ray), or every env in this "
        "process (inprocess)",
    )
    tr.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="Ray cluster to run the actors on (default: a local Ray instance)",
    )
    tr.add_argument("--seed", type=_seed, default=None)
    tr.add_argument("--config", default=None, help="TOML file on top of the packaged config")
    tr.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="config value, e.g. algo.learning_rate=1e-4 (repeatable)",
    )
    tr.add_argument("--out", default=None, help="run directory (default runs/<task>_<algo>_<time>)")
    tr.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR exactly")
    tr.add_argument(
        "--reference-from",
        default=None,
        metavar="DIR",
        help="the step-0 reference evaluation is the run in DIR's (same evaluation settings, versions)",
    )
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.add_argument("--verbose", action="store_true", help="print SB3's training tables")
    # Controller and task options as for ``cheetah3 run`` (default: the config's / the task's).
    from cheetah3_gym.envs.options import GAIT_NAMES, add_task_options

    g = tr.add_argument_group("controller and task options (as for cheetah3 run; default: the config's)")
    g.add_argument("--controller", default=None, choices=("mpc", "qp"))
    g.add_argument("--gait", default=None, choices=GAIT_NAMES, metavar="GAIT")
    g.add_argument("--estimator", default=None, choices=("kalman", "ground-truth"))
    g.add_argument("--knees", default=None, choices=("forward", "backward"))
    g.add_argument("--speed", type=float, default=None, help="forward command, m/s (stairs, rope-pull)")
    add_task_options(g)
    tr.set_defaults(handler=cmd_train)

    ex = subparsers.add_parser("export", help="export a trained run as ONNX + JSON sidecar")
    ex.add_argument("run_dir")
    ex.add_argument("--out", required=True, help="POLICY.onnx (the sidecar POLICY.json goes beside it)")
    ex.add_argument(
        "--which",
        default="best",
        choices=("best", "latest"),
        help="best evaluation model (default) or the latest checkpoint",
    )
    ex.add_argument("--author", default="")
    ex.add_argument("--description", default="")
    ex.set_defaults(handler=cmd_export)


def _env_overrides(args) -> dict:
    """The [env] keywords given on the command line (TOML-ready: tuples as lists)."""
    from cheetah3_gym.envs.options import task_keywords

    kw: dict = {}
    for name in ("controller", "gait", "estimator", "knees", "speed", "residual"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    task_keywords(args, kw)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in kw.items()}


def cmd_train(args) -> int:
    from cheetah3_gym.errors import CommandError
    from cheetah3_gym.training.config import ConfigError, load_config, parse_override, read_toml

    argv = ["cheetah3", *getattr(args, "argv", sys.argv[1:])]
    try:
        if args.resume is not None:
            given = [
                o
                for o, v in (
                    ("--task", args.task),
                    ("--algo", args.algo),
                    ("--config", args.config),
                    ("--residual", args.residual),
                    ("--out", args.out),
                    ("--seed", args.seed),
                    ("--n-envs", args.n_envs),
                    ("--envs-per-worker", args.envs_per_worker),
                    ("--backend", args.backend),
                    ("--address", args.address),
                    ("--reference-from", args.reference_from),
                )
                if v is not None
            ]
            if given or args.override or _env_overrides(args):
                raise ConfigError(
                    f"--resume continues a run with its own config.toml: drop {given or 'the env options'}"
                    " (only --timesteps may change its length)"
                )
            from cheetah3_gym.training.trainer import resume

            out = resume(
                args.resume,
                timesteps=args.timesteps,
                argv=argv,
                progress=not args.no_progress,
                verbose=int(args.verbose),
            )
        else:
            if args.config is not None and (args.task is None or args.algo is None):
                # a config file that names its task and algorithm needs neither flag
                user = read_toml(args.config)
                args.task = args.task or user.get("task")
                args.algo = args.algo or user.get("algorithm")
            missing = [o for o, v in (("--task", args.task), ("--algo", args.algo)) if v is None]
            if missing:
                where = " (the config file names neither)" if args.config is not None else ""
                raise ConfigError(f"{' and '.join(missing)} required{where} (or --resume DIR)")
            over = [parse_override(o) for o in args.override]
            run: dict = {}
            for key, v in (
                ("timesteps", args.timesteps),
                ("n_envs", args.n_envs),
                ("envs_per_worker", args.envs_per_worker),
                ("backend", args.backend),
                ("address", args.address),
                ("seed", args.seed),
            ):
                if v is not None:
                    run[key] = v
            flags = {"run": run, "env": _env_overrides(args)}
            cfg = load_config(args.task, args.algo, args.config, [flags] + over)
            if args.n_envs is not None or args.envs_per_worker is not None:
                _check_local_workers(cfg["run"])
            out_dir = args.out or f"runs/{args.task}_{args.algo}_{time.strftime('%Y%m%d-%H%M%S')}"
            from cheetah3_gym.training.trainer import train

            out = train(
                cfg,
                out_dir,
                argv=argv,
                progress=not args.no_progress,
                verbose=int(args.verbose),
                reference_from=args.reference_from,
            )
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    from cheetah3_gym.training.trainer import run_summary

    print(run_summary(out))
    return 0


def cmd_export(args) -> int:
    from cheetah3_gym.errors import CommandError
    from cheetah3_gym.training.config import ConfigError
    from cheetah3_gym.training.export import export

    try:
        onnx_path, side = export(
            args.run_dir, args.out, which=args.which, author=args.author, description=args.description
        )
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    print(f"cheetah3 export: wrote {onnx_path} and {side}")
    return 0
