"""Success rate of the reference controller on a task over N seeds, for given settings
(to choose each task's default difficulty: most but not all episodes should succeed).

    python benchmarks/calibrate_tasks.py --task stairs --seeds 10
    python benchmarks/calibrate_tasks.py --task stairs --seeds 10 --set rise=0.15 --set steps=6
    python benchmarks/calibrate_tasks.py --task rope-pull --seeds 20 --grid strength=60:120,100:200
    python benchmarks/calibrate_tasks.py --task treadmill --seeds 5 --set gait=bound --json

``--set KEY=VALUE`` passes a keyword to the environment (numbers, booleans, ``none``,
and ``a:b`` for a (low, high) range or a tuple such as ``speeds=0.5:1.0:1.5``);
``--grid KEY=V1,V2,...`` repeats the measurement for each value. Each line reports the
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

from envs.runner import TASKS, run_task  # noqa: E402


def parse_value(text: str):
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    if low == "none":
        return None
    if ":" in text:
        return tuple(parse_value(p) for p in text.split(":"))
    try:
        v = float(text)
        return int(v) if v.is_integer() and "." not in text and "e" not in low else v
    except ValueError:
        return text


def parse_setting(text: str) -> tuple[str, object]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KEY=VALUE")
    k, v = text.split("=", 1)
    return k.strip().replace("-", "_"), parse_value(v)


def parse_grid(text: str) -> tuple[str, list]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: expected KEY=V1,V2,...")
    k, v = text.split("=", 1)
    return k.strip().replace("-", "_"), [parse_value(x) for x in v.split(",")]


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
    ap.add_argument("--set", dest="settings", type=parse_setting, action="append", default=[])
    ap.add_argument("--grid", type=parse_grid, default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    base = dict(args.settings)
    variants = [dict(base)] if args.grid is None else [{**base, args.grid[0]: v} for v in args.grid[1]]
    results = []
    for kw in variants:
        out = run_task(args.task, episodes=args.seeds, seed=args.seed0, controller=args.controller,
                       gait=args.gait, estimator=args.estimator, knees=args.knees,
                       progress=not args.json and sys.stderr.isatty(), **kw)
        results.append(out)
        if not args.json:
            n = out["n_episodes"]
            k = sum(bool(e["success"]) for e in out["episodes"])
            lo, hi = wilson(k, n)
            reasons = collections.Counter(e["termination"] for e in out["episodes"])
            print(f"{args.task} {kw or '(defaults)'}: success {k}/{n} = {k / n:.0%} "
                  f"[95% {lo:.0%}–{hi:.0%}]  ends {dict(reasons)}  "
                  f"mean t {out.get('duration_s', float('nan')):.1f} s  wall {out['wall_s']:.0f} s",
                  flush=True)
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[0], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
