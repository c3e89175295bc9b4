"""Success rate of the reference controller on a task over N seeds, for given settings
(to choose each task's default difficulty: most but not all episodes should succeed).

    python benchmarks/calibrate_tasks.py --task stairs --seeds 10
    python benchmarks/calibrate_tasks.py --task stairs --seeds 10 --set rise=0.15 --set steps=6
    python benchmarks/calibrate_tasks.py --task rope-pull --seeds 20 --grid strength=60:120,100:200
    python benchmarks/calibrate_tasks.py --task treadmill --seeds 5 --set gait=bound --json

``--set KEY=VALUE`` passes a keyword to the environment, read as ``cheetah3 run --set``
reads it (``cheetah3_gym.envs.keywords``: numbers, ``true``/``false``, ``none``, and tuples
such as a (low, high) range written ``a,b`` or ``a:b``); ``--grid KEY=V1,V2,...`` repeats
the measurement for each value (commas separate the values there, so tuples inside a grid
are written ``a:b``). Each line reports the
success rate with a Wilson 95 % interval, the termination reasons and the mean episode
length; ``--json`` prints every run_task result.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import collections  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402

from cheetah3_gym.envs.keywords import parse_grid, parse_setting  # noqa: E402
from cheetah3_gym.envs.runner import TASKS, run_task  # noqa: E402


def _typed(parse):
    """An argparse type from one of ``cheetah3_gym.envs.keywords``' parsers (one-line errors)."""

    def convert(text: str):
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return convert


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", required=True, choices=sorted(TASKS))
    ap.add_argument("--seeds", type=int, default=10, help="episodes (seeds seed0 … seed0 + N − 1)")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--controller", default="mpc", choices=("mpc", "qp"))
    ap.add_argument("--gait", default="trot")
    ap.add_argument("--estimator", default="kalman", choices=("kalman", "ground-truth"))
    ap.add_argument("--knees", default="forward", choices=("forward", "backward"))
    ap.add_argument("--set", dest="settings", type=_typed(parse_setting), action="append", default=[])
    ap.add_argument("--grid", type=_typed(parse_grid), default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    base = dict(args.settings)
    variants = [dict(base)] if args.grid is None else [{**base, args.grid[0]: v} for v in args.grid[1]]
    results = []
    for kw in variants:
        try:
            out = run_task(
                args.task,
                episodes=args.seeds,
                seed=args.seed0,
                controller=args.controller,
                gait=args.gait,
                estimator=args.estimator,
                knees=args.knees,
                progress=not args.json and sys.stderr.isatty(),
                **kw,
            )
        except ValueError as exc:  # a keyword the task refuses: its message names it
            print(f"calibrate_tasks.py: error: {exc}", file=sys.stderr)
            return 2
        results.append(out)
        if not args.json:
            n = out["n_episodes"]
            k = sum(bool(e["success"]) for e in out["episodes"])
            lo, hi = wilson(k, n)
            reasons = collections.Counter(e["termination"] for e in out["episodes"])
            print(
                f"{args.task} {kw or '(defaults)'}: success {k}/{n} = {k / n:.0%} "
                f"[95% {lo:.0%}–{hi:.0%}]  ends {dict(reasons)}  "
                f"mean t {out.get('duration_s', float('nan')):.1f} s  wall {out['wall_s']:.0f} s",
                flush=True,
            )
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[0], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
