"""Paired comparison of a run's evaluations with the reference controller on the same seeds.

    python -m cheetah3_gym.training.compare RUN_DIR [RUN_DIR ...]

Every evaluation of a run (``evaluations/policy_step_N.json``) ran the same held-apart
(task, seed) episodes as the reference's (``evaluations/reference_step_0000000000.json``),
so the policy's score minus the reference's, episode by episode, removes the seed-to-seed
spread that two independent intervals carry: an 8-episode task whose independent
intervals span 50 points can still show a paired difference of a few points apart from 0.
For each evaluation and task (and ``all``: the mean of the task means, as the protocol
weights tasks) the table gives the policy's mean score, the reference's, the paired
difference with its 95 % interval (normal approximation, ``1.96 · sd / √n``; ``all``
combines the per-task standard errors), and the successes of both.

This is a selection tool on training evaluation seeds; a claim about an entry is the score
card's, on a protocol's seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np


def _by_key(records: list[dict]) -> dict[tuple[str, int], dict]:
    return {(r.get("task", ""), int(r["seed"])): r for r in records}


def paired_rows(policy: list[dict], reference: list[dict]) -> list[dict]:
    """Per task (in the order of ``policy``) and, for several tasks, ``all``: ``n``,
    ``policy``, ``reference``, ``diff``, ``diff_low``, ``diff_high`` (scores),
    ``policy_success`` and ``reference_success`` (counts). Episodes without a reference
    episode on the same (task, seed) are refused."""
    ref = _by_key(reference)
    tasks: list[str] = []
    for r in policy:
        if r.get("task", "") not in tasks:
            tasks.append(r.get("task", ""))
    rows = []
    for task in tasks:
        pairs = []
        for r in policy:
            if r.get("task", "") != task:
                continue
            key = (task, int(r["seed"]))
            if key not in ref:
                raise ValueError(f"policy episode {key} has no reference episode on the same task and seed")
            pairs.append(
                (
                    float(r["score"]),
                    float(ref[key]["score"]),
                    bool(r.get("success")),
                    bool(ref[key].get("success")),
                )
            )
        p = np.array([x[0] for x in pairs])
        q = np.array([x[1] for x in pairs])
        d = p - q
        se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else 0.0
        rows.append(
            {
                "task": task,
                "n": int(d.size),
                "policy": float(p.mean()),
                "reference": float(q.mean()),
                "diff": float(d.mean()),
                "diff_low": float(d.mean() - 1.96 * se),
                "diff_high": float(d.mean() + 1.96 * se),
                "se": se,
                "policy_success": int(sum(x[2] for x in pairs)),
                "reference_success": int(sum(x[3] for x in pairs)),
            }
        )
    if len(rows) > 1:
        k = len(rows)
        diff = float(np.mean([r["diff"] for r in rows]))
        se = float(math.sqrt(sum(r["se"] ** 2 for r in rows)) / k)
        rows.append(
            {
                "task": "all",
                "n": sum(r["n"] for r in rows),
                "policy": float(np.mean([r["policy"] for r in rows])),
                "reference": float(np.mean([r["reference"] for r in rows])),
                "diff": diff,
                "diff_low": diff - 1.96 * se,
                "diff_high": diff + 1.96 * se,
                "se": se,
                "policy_success": sum(r["policy_success"] for r in rows),
                "reference_success": sum(r["reference_success"] for r in rows),
            }
        )
    return rows


def run_table(run_dir: str | Path) -> list[dict]:
    """``paired_rows`` of every policy evaluation of a run, with its ``env_steps``."""
    d = Path(run_dir) / "evaluations"
    refs = sorted(d.glob("reference_step_*.json"))
    if not refs:
        raise ValueError(f"{str(run_dir)!r}: no reference evaluation (evaluations/reference_step_*.json)")
    reference = json.loads(refs[0].read_text())
    out = []
    for path in sorted(d.glob("policy_step_*.json")):
        step = int(path.stem.rsplit("_", 1)[1])
        for row in paired_rows(json.loads(path.read_text()), reference):
            out.append({"env_steps": step, **row})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cheetah3_gym.training.compare", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("run_dirs", nargs="+")
    args = ap.parse_args(argv)
    for run_dir in args.run_dirs:
        try:
            rows = run_table(run_dir)
        except ValueError as exc:
            print(f"compare: {exc}", file=sys.stderr)
            return 2
        print(f"{run_dir}")
        print(
            f"{'steps':>9s} {'task':17s} {'n':>3s} {'policy':>7s} {'ref':>7s} "
            f"{'paired diff [95 %]':>24s} {'succ':>7s} {'ref':>7s}"
        )
        for r in rows:
            print(
                f"{r['env_steps']:9d} {r['task']:17s} {r['n']:3d} {r['policy']:7.1f} {r['reference']:7.1f} "
                f"{r['diff']:+7.1f} [{r['diff_low']:+6.1f}, {r['diff_high']:+6.1f}] "
                f"{r['policy_success']:3d}/{r['n']:<3d} {r['reference_success']:3d}/{r['n']:<3d}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
