"""``cheetah3 reproduce``: the command line of the report (its parser and handler)."""

from __future__ import annotations

import os
import sys
import time

from cheetah3_gym.app.reproduce.output import reproduce, rerender
from cheetah3_gym.app.reproduce.settings import FULL, QUICK, SETTINGS


def add_parser(subparsers) -> None:
    ap = subparsers.add_parser("reproduce", help="re-run the paper's experiments and write a report")
    ap.set_defaults(handler=main)
    ap.add_argument("--out", default="reproduce_report", help="output folder (default: reproduce_report)")
    ap.add_argument("--quick", action="store_true", help="few points, one seed (under a minute on 2 cores)")
    ap.add_argument("--settings", choices=sorted(SETTINGS), default=None, help=_suppress())
    ap.add_argument("--rerender", action="store_true", help=_suppress())
    ap.add_argument(
        "--workers",
        type=int,
        default=max(1, min(4, (os.cpu_count() or 1))),
        help="worker processes (default: CPU count, at most 4)",
    )


def _suppress():
    import argparse

    return argparse.SUPPRESS


def main(args) -> int:
    if args.workers < 1:
        print(f"cheetah3 reproduce: --workers {args.workers}: expected a positive integer", file=sys.stderr)
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen frames, before MuJoCo loads
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    settings = SETTINGS[args.settings] if args.settings else (QUICK if args.quick else FULL)
    t0 = time.perf_counter()
    try:
        if args.rerender:
            rerender(args.out)
        else:
            reproduce(args.out, settings, workers=args.workers, progress=sys.stderr.isatty())
    except RuntimeError as exc:
        print(f"cheetah3 reproduce: {exc}", file=sys.stderr)
        return 2
    print(
        f"cheetah3 reproduce: report written to {os.path.join(args.out, 'report.md')} "
        f"(and report.html, results.json, figures/) in {time.perf_counter() - t0:.0f} s"
    )
    return 0
