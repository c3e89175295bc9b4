"""Convex MPC solve time (controllers/convex_mpc.py, paper eq. 5).

Times ``ConvexMPC.solve`` (everything inside it: input checks, building the condensed QP,
the QP solve) over a realistic sequence of solves: the contact table shifts by one step each
call, the state varies slightly around a 1 m/s gait, footholds follow a Raibert heuristic.
Cases: trot (two feet in contact every step, 60 variables), a pushed trot (larger state
offsets, so constraints bind) and bound (front and hind pairs alternating with flight steps,
where the QP has no variables). Prints median / p90 / p99 / max
in ms per solver backend and case, the median iteration count (active-set changes or OSQP ADMM
iterations), failures, and the p99 of the first-step force error against the exact optimum
(the active-set solution; 0 for the active set itself).

Run: python benchmarks/bench_mpc.py [--solves 3000] [--solver active_set osqp]
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cheetah3_gym.controllers.convex_mpc import ConvexMPC, MPCConfig  # noqa: E402
from cheetah3_gym.plant.params import Cheetah3Params  # noqa: E402

# MIT code gait tables in 10 segments: offsets and stance lengths, legs FR, FL, HR, HL.
GAITS = {
    "trot": ((0, 5, 5, 0), 5),
    "bound": ((5, 5, 0, 0), 4),
}
#: Scenarios: (gait, state noise scale). "pushed" trots with 5× the state noise (attitude
#: ±10°, lateral velocity ±0.5 m/s, body rates ±1 rad/s), so friction and force bounds bind.
SCENARIOS = {"trot": ("trot", 1.0), "bound": ("bound", 1.0), "pushed": ("trot", 5.0)}


def contact_table(gait: str, phase: int, horizon: int = 10) -> np.ndarray:
    offsets, stance = GAITS[gait]
    table = np.zeros((horizon, 4))
    for k in range(horizon):
        seg = (phase + k) % 10
        for f in range(4):
            table[k, f] = float((seg - offsets[f]) % 10 < stance)
    return table


def make_sequence(gait: str, solves: int, seed: int = 0, speed: float = 1.0, noise: float = 1.0):
    """(x0, x_ref, r_feet, contacts) per solve, near a steady gait at ``speed`` m/s."""
    rng = np.random.default_rng(seed)
    cfg = MPCConfig()
    N, dt = cfg.horizon, cfg.dt
    hips = Cheetah3Params().hip_positions
    height = 0.45
    seq = []
    for i in range(solves):
        phase = i % 10
        x0 = np.zeros(13)
        x0[0:3] = rng.normal(0.0, np.radians(2.0) * noise, 3)
        x0[3] = speed * dt * i
        x0[5] = height + rng.normal(0.0, 0.01 * noise)
        x0[6:9] = rng.normal(0.0, 0.2 * noise, 3)
        x0[9] = speed + rng.normal(0.0, 0.1 * noise)
        x0[10:12] = rng.normal(0.0, 0.1 * noise, 2)
        x0[12] = 9.81
        x_ref = np.zeros((N, 12))
        t = dt * np.arange(1, N + 1)
        x_ref[:, 3] = x0[3] + speed * t
        x_ref[:, 5] = height
        x_ref[:, 9] = speed
        contacts = contact_table(gait, phase, N)
        # Footholds: below the hip at touchdown, shifted by the Raibert term v·T_stance/2,
        # fixed on the ground through stance; r = foothold − CoM at each step.
        stance_time = GAITS[gait][1] * dt
        r = np.empty((N, 4, 3))
        for k in range(N):
            for f in range(4):
                since_td = 0
                while since_td < 10 and contact_table(gait, phase + k - since_td - 1, 1)[0, f]:
                    since_td += 1
                r[k, f] = hips[f] + (speed * (stance_time / 2 - since_td * dt), 0.0, -height)
                r[k, f, :2] += rng.normal(0.0, 0.01, 2)
        seq.append((x0, x_ref, r, contacts))
    return seq


def bench(solver: str, scenario: str, solves: int, **config) -> dict:
    mpc = ConvexMPC(MPCConfig(solver=solver, **config))
    gait, noise = SCENARIOS[scenario]
    seq = make_sequence(gait, solves, noise=noise)
    for args in seq[:50]:  # compile, fill caches
        mpc.solve(*args)
    mpc.reset()
    exact = ConvexMPC(MPCConfig(**config))  # active set: the exact optimum, for accuracy
    times = np.empty(solves)
    iters = np.empty(solves)
    error = np.empty(solves)
    fails = 0
    for i, args in enumerate(seq):
        t0 = time.perf_counter()
        sol = mpc.solve(*args)
        times[i] = time.perf_counter() - t0
        iters[i] = sol.iterations
        fails += not sol.success
        error[i] = np.abs(sol.forces - exact.solve(*args).forces).max()
    ms = times * 1e3
    return {
        "median": np.median(ms),
        "p90": np.percentile(ms, 90),
        "p99": np.percentile(ms, 99),
        "max": ms.max(),
        "iters": np.median(iters),
        "fails": fails,
        "err": np.percentile(error, 99),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solves", type=int, default=3000)
    ap.add_argument("--solver", nargs="+", default=["active_set", "osqp"])
    args = ap.parse_args()
    print(
        f"{'solver':<12}{'case':<8}{'median':>9}{'p90':>9}{'p99':>9}{'max':>9}  ms"
        f"{'iters':>8}{'fails':>7}{'p99 |Δf| N':>13}"
    )
    for solver in args.solver:
        for case in SCENARIOS:
            r = bench(solver, case, args.solves)
            print(
                f"{solver:<12}{case:<8}{r['median']:9.3f}{r['p90']:9.3f}{r['p99']:9.3f}"
                f"{r['max']:9.3f}    {r['iters']:6.0f}{r['fails']:7d}{r['err']:13.3f}"
            )


if __name__ == "__main__":
    main()
