"""Time a few episodes of every task of a protocol and project the protocol's cost.

    python benchmarks/bench_scores.py [--protocol v1] [--entry reference] [--episodes 2] [--workers 1 2]

Runs the first ``--episodes`` seeds of each task (a sub-protocol with the same task
keywords) with each worker count, and prints per task the wall seconds per episode, the
simulated seconds per wall second, and the projected wall time of the whole protocol:
the run's wall time × (Σ_tasks episodes × seconds per episode) / (the same over the
subset), with seconds per episode from the one-worker run (the first worker count given
must be 1). The load average is printed too: other processes on the machine slow it.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main() -> int:
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.evaluate import evaluate
    from cheetah3_gym.scores.protocol import load_protocol, protocol_from_dict

    ap = argparse.ArgumentParser()
    ap.add_argument("--protocol", default="v1")
    ap.add_argument("--entry", default="reference")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    full = load_protocol(args.protocol)
    data = copy.deepcopy(full.data)
    data["frozen"] = False
    data.pop("hash", None)
    for t in data["tasks"]:
        t["seeds"] = t["seeds"][: args.episodes]
        t["episodes"] = len(t["seeds"])
    sub = protocol_from_dict(data)
    entry = load_entry(args.entry, full)
    print(
        f"{args.entry} on the first {args.episodes} seeds of each {full.name} task; "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus"
    )
    if args.workers[0] != 1:
        ap.error(f"--workers {args.workers}: the first count must be 1 (it measures each task's cost)")
    per_episode = {}
    for workers in args.workers:
        t0 = time.perf_counter()
        eps, _ = evaluate(sub, entry, workers=workers)
        wall = time.perf_counter() - t0
        if workers == 1:
            for t in full.tasks:
                mine = [e for e in eps if e["task"] == t.name]
                w = sum(e["timing"]["wall_s"] for e in mine) / len(mine)
                sim = sum(e["metrics"]["duration_s"] for e in mine) / len(mine)
                per_episode[t.name] = w
                print(
                    f"  {t.name:18s} {w:6.2f} s/episode  {sim / w:5.2f}x real time  "
                    f"x {t.episodes} episodes = {w * t.episodes / 60:5.1f} min"
                )
        # The whole protocol costs this run's wall time times the ratio of its serial work
        # (per-task seconds per episode of the one-worker run) to the subset's.
        full_work = sum(per_episode[t.name] * t.episodes for t in full.tasks)
        sub_work = sum(per_episode[t.name] * t.episodes for t in sub.tasks)
        print(
            f"  workers={workers}: {len(eps)} episodes in {wall:.1f} s; projected {full.name}: "
            f"{wall * full_work / sub_work / 60:.1f} min"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
