"""The ``cheetah3`` command: a registry of subcommands.

    cheetah3                      the main job on built-in defaults (``cheetah3 run``)
    cheetah3 run --help           simulate the reference controller (flat ground or a task)
    cheetah3 envs                 the Gymnasium ids and their keywords
    cheetah3 score / leaderboard  score a policy under a protocol; the submitted scores
    cheetah3 train / export       train a residual policy (stable-baselines3); export it to ONNX

Each subcommand lives in its own module, listed in :data:`SUBCOMMANDS`; the module has
``add_parser(subparsers)``, which adds its parser and sets ``handler`` (a function of the
parsed arguments that returns the exit code) with ``set_defaults``. The modules import
nothing heavy at module level, so ``cheetah3 --help`` stays fast; their handlers import
what they need.

Bad input exits with code 2 and one line on stderr, never a traceback: argparse's own
errors (unknown options, bad numbers), and any :class:`CommandError` a handler raises
for what it was given (handlers turn the environments' ``ValueError``, which names the
keyword, into one), and a rendering backend that cannot work here
(``envs.rendering.RenderingError``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from cheetah3_gym.errors import CommandError  # noqa: F401  (re-exported: the commands raise it)

#: Modules that add a subcommand (``add_parser(subparsers)``), in the order of ``--help``.
SUBCOMMANDS: tuple[str, ...] = (
    "cheetah3_gym.app.cli_run",
    "cheetah3_gym.envs.cli",
    "cheetah3_gym.scores.cli",  # score, leaderboard
    "cheetah3_gym.app.reproduce",
    "cheetah3_gym.app.bus_cli",  # plot, replay
    "cheetah3_gym.training.cli",  # train, export
)

#: What ``cheetah3`` with no arguments runs.
DEFAULT_ARGS = ("run", "--duration", "10")


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line: ``PROG: error: MESSAGE (see PROG
    --help)``, exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {_one_line(message)} (see {self.prog} --help)\n")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def build_parser() -> Parser:
    from cheetah3_gym.app.cli_run import READY_GAITS, UNTUNED_GAITS

    ap = Parser(
        prog="cheetah3",
        description="MIT Cheetah 3 simulation and Gymnasium benchmark. "
        "Without a subcommand: `cheetah3 " + " ".join(DEFAULT_ARGS) + "` (the blind MPC trot at "
        "1 m/s on flat ground).",
        epilog=f"gaits ready to use: {', '.join(READY_GAITS)} (cheetah3 run --help)\n"
        + (f"registered but not tuned: {', '.join(UNTUNED_GAITS)}\n" if UNTUNED_GAITS else "")
        + "cheetah3 envs lists the Gymnasium ids and their keywords.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(name).add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    ap = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        argv = list(DEFAULT_ARGS)
    args = ap.parse_args(argv)
    if getattr(args, "handler", None) is None:
        ap.print_help()
        return 2
    args.argv = argv
    prog = f"cheetah3 {args.command}"
    try:
        return int(args.handler(args))
    except CommandError as exc:
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        from cheetah3_gym.envs.rendering import RenderingError

        if not isinstance(exc, RenderingError):
            raise
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return 2


def __getattr__(name: str):
    """``cheetah3 run``'s task options and value readers, for other subcommands' parsers
    (``TASK_FLOATS``, ``TASK_INTS``, ``_finite_float``, ``_parse_value``);
    ``cheetah3_gym.app.cli_run.add_task_options`` / ``task_keywords`` add and read them all,
    and ``cheetah3_gym.envs.keywords`` reads KEY=VALUE text. Resolved on use: ``cli_run``
    imports this module."""
    if name in ("TASK_FLOATS", "TASK_INTS"):
        from cheetah3_gym.app.cli_run import TASK_OPTIONS

        kind = "float" if name == "TASK_FLOATS" else "int"
        return tuple(n for n, (k, _) in TASK_OPTIONS.items() if k == kind)
    if name == "_finite_float":
        from cheetah3_gym.app.cli_run import _number

        return _number
    if name == "_parse_value":
        from cheetah3_gym.envs.keywords import parse_value

        return parse_value
    raise AttributeError(f"module 'cheetah3_gym.app.cli' has no attribute {name!r}")


if __name__ == "__main__":
    # ``python -m cheetah3_gym.app.cli``: run the importable module's main, so that the
    # subcommands' CommandError is the class main catches.
    from cheetah3_gym.app.cli import main as _main

    sys.exit(_main())
