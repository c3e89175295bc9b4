"""The reference stack's acceptance table: every case of the locomotion issue, several seeds.

Runs the blind controller (Kalman estimator, contact detection, sensor noise on) and
prints one row per case: mean speed, steady-state velocity RMSE, yaw-rate RMSE, CoT, falls
and real-time factor (mean ± std over seeds).

    python benchmarks/stack_cases.py [--seeds 3] [--duration 20] [--jobs 2] [--only trot]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

CASES: dict[str, dict] = {
    "stand-qp-push300": dict(controller="qp", gait="stand", speed=0.0, push_n=300.0, push_time=10.0, long=True),
    "mpc-trot-0.5": dict(controller="mpc", gait="trot", speed=0.5),
    "mpc-trot-1.0": dict(controller="mpc", gait="trot", speed=1.0),
    "mpc-trot-1.5": dict(controller="mpc", gait="trot", speed=1.5),
    "qp-trot-0.5": dict(controller="qp", gait="trot", speed=0.5),
    "mpc-bound-1.5": dict(controller="mpc", gait="bound", speed=1.5),
    "mpc-pace-0.8": dict(controller="mpc", gait="pace", speed=0.8),
    "mpc-trot-turn-1.0": dict(controller="mpc", gait="trot", speed=0.5, yaw_rate=1.0),
    "mpc-trot-side-0.4": dict(controller="mpc", gait="trot", speed=0.0, lateral=0.4),
    "mpc-trot-bound-trot": dict(controller="mpc", gait="trot", speed=1.0,
                                gait_schedule=((7.0, "bound"), (14.0, "trot"))),
    "mpc-trot-1.0-knees-back": dict(controller="mpc", gait="trot", speed=1.0, knees="backward"),
}


def _run(args):
    name, seed, duration = args
    from cheetah3_gym.runner import RunSpec, run_flat

    kw = dict(CASES[name])
    long = kw.pop("long", False)
    spec = RunSpec(duration=30.0 if long else duration, seed=seed, **kw)
    return name, seed, run_flat(spec).as_dict()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=None, help="substring of the case names to run")
    ap.add_argument("--json", default=None, help="also write all records to this file")
    args = ap.parse_args()
    names = [n for n in CASES if args.only is None or args.only in n]
    work = [(n, s, args.duration) for n in names for s in range(args.seeds)]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_run, work))
    rows: dict[str, list[dict]] = {}
    for name, _, rec in results:
        rows.setdefault(name, []).append(rec)
    print(f"{'case':26s} {'speed m/s':>12s} {'vel RMSE':>12s} {'yaw RMSE':>12s} {'CoT':>11s} "
          f"{'falls':>6s} {'RT x':>6s} {'fail':>5s}")

    def ms(key, recs):
        v = np.array([r[key] for r in recs], dtype=float)
        return f"{np.nanmean(v):5.3f}±{np.nanstd(v):5.3f}"

    for name in names:
        recs = rows[name]
        falls = sum(r["fell"] or r["diverged"] for r in recs)
        print(f"{name:26s} {ms('mean_speed_mps', recs):>12s} {ms('velocity_rmse_mps', recs):>12s} "
              f"{ms('yaw_rate_rmse_radps', recs):>12s} {ms('cot', recs):>11s} {falls:3d}/{len(recs):<2d} "
              f"{np.mean([r['realtime_factor'] for r in recs]):6.2f} "
              f"{sum(r['solver_failures'] for r in recs):5d}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
