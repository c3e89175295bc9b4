"""The reference stack's acceptance table: every case of the locomotion issue, several seeds.

Runs the blind controller (Kalman estimator, contact detection, sensor noise on) and
prints one row per case: mean speed, steady-state velocity RMSE, yaw-rate RMSE, CoT, falls
and real-time factor (mean ± std over seeds).

    python benchmarks/stack_cases.py [--seeds 3] [--duration 20] [--jobs 2] [--only trot]
    python benchmarks/stack_cases.py --top-speed [--seeds 3] [--jobs 2] [--only gallop]

``--top-speed`` runs the top-speed protocol of ``cheetah3 reproduce`` instead: each gait
over its speed ladder (``cheetah3_gym.app.reproduce.FULL.ladders``), 10 s held after the stand
and ramp, on every seed; a gait's top speed is the highest rung that it and every lower
rung held without a fall at a steady speed within 15 % of the command.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

CASES: dict[str, dict] = {
    "stand-qp-push300": dict(
        controller="qp", gait="stand", speed=0.0, push_n=300.0, push_time=10.0, long=True
    ),
    "mpc-trot-0.5": dict(controller="mpc", gait="trot", speed=0.5),
    "mpc-trot-1.0": dict(controller="mpc", gait="trot", speed=1.0),
    "mpc-trot-1.5": dict(controller="mpc", gait="trot", speed=1.5),
    "qp-trot-0.5": dict(controller="qp", gait="trot", speed=0.5),
    "mpc-bound-1.5": dict(controller="mpc", gait="bound", speed=1.5),
    "mpc-pace-0.8": dict(controller="mpc", gait="pace", speed=0.8),
    "mpc-trot-turn-1.0": dict(controller="mpc", gait="trot", speed=0.5, yaw_rate=1.0),
    "mpc-trot-side-0.4": dict(controller="mpc", gait="trot", speed=0.0, lateral=0.4),
    "mpc-trot-bound-trot": dict(
        controller="mpc", gait="trot", speed=1.0, gait_schedule=((7.0, "bound"), (14.0, "trot"))
    ),
    "mpc-trot-1.0-knees-back": dict(controller="mpc", gait="trot", speed=1.0, knees="backward"),
    # Every registered gait, and the MPC paper's hardware figures (trot 1.2, flying trot 1.7,
    # bound 2.5, gallop 3.0, lateral 1 m/s, 180°/s yaw, kicks over 1 m/s sideways).
    "mpc-trot-run-1.7": dict(controller="mpc", gait="trot-run", speed=1.7),
    "mpc-bound-2.5": dict(controller="mpc", gait="bound", speed=2.5),
    "mpc-gallop-3.0": dict(controller="mpc", gait="gallop", speed=3.0),
    "mpc-pace-1.5": dict(controller="mpc", gait="pace", speed=1.5),
    "mpc-pronk-1.0": dict(controller="mpc", gait="pronk", speed=1.0),
    "mpc-walk-0.5": dict(controller="mpc", gait="walk", speed=0.5),
    "mpc-trot-lateral-1.0": dict(controller="mpc", gait="trot", speed=0.0, lateral=1.0),
    "mpc-trot-yaw-pi": dict(controller="mpc", gait="trot", speed=0.0, yaw_rate=3.141592653589793),
    "mpc-trot-1.0-kick300": dict(controller="mpc", gait="trot", speed=1.0, push_n=300.0, push_time=10.0),
    # The same kick with the reference re-anchored at the robot's motion while the velocity
    # error exceeds 0.5 m/s (LocomotionConfig.walking_push_speed; off in the tasks' reference).
    "mpc-trot-1.0-kick300-tracked": dict(
        controller="mpc", gait="trot", speed=1.0, push_n=300.0, push_time=10.0, walking_push_speed=0.5
    ),
    "mpc-trot-1.5-kick400-tracked": dict(
        controller="mpc", gait="trot", speed=1.5, push_n=400.0, push_time=10.0, walking_push_speed=0.5
    ),
    "mpc-trot-gallop-trot": dict(
        controller="mpc", gait="trot", speed=2.0, gait_schedule=((7.0, "gallop"), (14.0, "trot-run"))
    ),
}


def _run(args):
    name, seed, duration = args
    from cheetah3_gym.app.runner import RunSpec, run_flat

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
    ap.add_argument("--top-speed", action="store_true", help="top speed per gait (module docstring)")
    args = ap.parse_args()
    if args.top_speed:
        return top_speed(args)
    names = [n for n in CASES if args.only is None or args.only in n]
    work = [(n, s, args.duration) for n in names for s in range(args.seeds)]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(_run, work))
    rows: dict[str, list[dict]] = {}
    for name, _, rec in results:
        rows.setdefault(name, []).append(rec)
    print(
        f"{'case':26s} {'speed m/s':>12s} {'vel RMSE':>12s} {'yaw RMSE':>12s} {'CoT':>11s} "
        f"{'falls':>6s} {'RT x':>6s} {'fail':>5s}"
    )

    def ms(key, recs):
        v = np.array([r[key] for r in recs], dtype=float)
        return f"{np.nanmean(v):5.3f}±{np.nanstd(v):5.3f}"

    for name in names:
        recs = rows[name]
        falls = sum(r["fell"] or r["diverged"] for r in recs)
        print(
            f"{name:26s} {ms('mean_speed_mps', recs):>12s} {ms('velocity_rmse_mps', recs):>12s} "
            f"{ms('yaw_rate_rmse_radps', recs):>12s} {ms('cot', recs):>11s} {falls:3d}/{len(recs):<2d} "
            f"{np.mean([r['realtime_factor'] for r in recs]):6.2f} "
            f"{sum(r['solver_failures'] for r in recs):5d}"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


def top_speed(args) -> None:
    from cheetah3_gym.app import reproduce as rp

    ladders = {g: v for g, v in rp.FULL.ladders.items() if args.only is None or args.only in g}
    jobs = rp.ladder_jobs(ladders, args.seeds, hold_s=10.0)
    with ProcessPoolExecutor(args.jobs) as pool:
        results = dict(pool.map(rp.run_job, jobs))
    table = rp.gait_table(results, ladders, args.seeds)
    print(
        f"{'gait':10s} {'top cmd':>8s} {'steady':>7s} {'hardware':>9s} {'ratio':>6s}   "
        "rungs: cmd (falls/seeds, steady m/s, max tilt °)"
    )
    for gait, row in table.items():
        top = row["top_command_mps"]
        ratio = (
            row["top_speed_mps"] / row["paper_mps"] if top and np.isfinite(row["paper_mps"]) else float("nan")
        )
        rungs = "  ".join(
            f"{r['command_mps']:g} ({r['falls']}/{r['seeds']}, {r['steady_speed_mps']:.2f}, "
            f"{r['max_tilt_deg']:.0f})"
            for r in row["rungs"]
        )
        print(
            f"{gait:10s} {top if top else float('nan'):8.2f} "
            f"{row['top_speed_mps'] if top else float('nan'):7.2f} "
            f"{row['paper_mps']:9.2f} {ratio:6.2f}   {rungs}"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"gaits": table}, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
