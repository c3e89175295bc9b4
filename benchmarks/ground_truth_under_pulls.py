"""Why the ground-truth-estimator baseline does not beat the reference under rope pulls
(issue 17, section 7; the write-up is ``scores/entries/ground_truth_under_pulls.md``).

Runs v1 rope-pull episodes (the protocol's task keywords, the scorer's environment
construction) under one of several estimator variants and prints one line per episode;
``--trace DIR`` also saves a per-tick trace (true and estimated state, rope tension,
planned forces) of each episode to ``DIR/<task>_<variant>_<seed>.npz``.

    python benchmarks/ground_truth_under_pulls.py --task rope_pull --variant kalman --seeds 1000:1064
    python benchmarks/ground_truth_under_pulls.py --task rope_pull --variant ground-truth \\
        --variant gt-kf-velocity --seeds 1006,1043 --trace /tmp/traces

Variants (``estimator="ground-truth"`` keyword unless said otherwise):

* ``kalman``: the reference (``estimator="kalman"``);
* ``ground-truth``: the baseline as scored (the simulator's state every tick);
* ``gt-kf-velocity``: the true state, except the trunk velocity, which is the Kalman
  filter's (run alongside on the same sensors), in its own body frame rotated by the true
  orientation (so that the Kalman filter's yaw drift does not enter);
* ``kf-true-velocity``: the Kalman filter's state, except the trunk velocity, which is the
  true one in the true body frame rotated by the filter's orientation;
* ``gt-late``: the true state one tick (1 ms) late (a timing check: if the baseline's
  truth were early or late by a tick, this would move its rates).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import cheetah3_gym.controllers.locomotion as locomotion  # noqa: E402
from cheetah3_gym.controllers.estimation import GroundTruthEstimator, StateEstimator  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
VARIANTS = ("kalman", "ground-truth", "gt-kf-velocity", "kf-true-velocity", "gt-late")


class _HybridEstimator(GroundTruthEstimator):
    """The ground-truth estimator with a Kalman estimator run beside it on the same
    sensors; ``mode`` says which parts of the estimate come from which."""

    mode = "ground-truth"

    def __init__(self, config=None, params=None):
        super().__init__(config, params)
        self._kf = StateEstimator(config, params)
        self._kf_ready = False
        self._late: tuple | None = None

    def reset(self, *args, **kwargs) -> None:
        super().reset()
        self._kf_ready = False
        self._late = None

    def set_truth(self, position, velocity, quaternion, omega_body, foot_positions=None, **kw) -> None:
        now = (np.array(position), np.array(velocity), np.array(quaternion), np.array(omega_body))
        if self.mode == "gt-late":
            prev, self._late = self._late, now
            now = prev if prev is not None else now
        super().set_truth(*now)

    def update(self, gyro, accel, p_rel_body, v_rel_body, trust, contact_height=None, height_trust=None):
        gt = super().update(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)
        if self.mode in ("ground-truth", "gt-late"):
            return gt
        if not self._kf_ready:
            p = np.array(p_rel_body, dtype=float)
            self._kf.reset(accel=accel, p_rel_body=p, position=np.array([0.0, 0.0, -p[:, 2].mean()]))
            self._kf_ready = True
        kf = self._kf.update(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust)
        if self.mode == "gt-kf-velocity":
            gt.velocity = gt.rotation @ (kf.rotation.T @ kf.velocity)
            return gt
        kf.velocity = kf.rotation @ (gt.rotation.T @ gt.velocity)  # kf-true-velocity
        return kf

    def update_trusted(self, *args):
        return self.update(*args)

    @property
    def numerical_resets(self) -> int:
        return self._kf.numerical_resets if self._kf_ready else 0

    @numerical_resets.setter
    def numerical_resets(self, value) -> None:
        pass


def _make_env(task: str, variant: str):
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    import cheetah3_gym.registration  # noqa: F401
    from cheetah3_gym.envs.wrappers import EpisodeMetricsInfo

    protocol = json.loads((ROOT / "scores/protocols/v1.json").read_text())
    spec = next((t for t in protocol["tasks"] if t["name"] == task), None)
    if spec is None:
        raise SystemExit(f"--task {task!r}: expected one of {[t['name'] for t in protocol['tasks']]}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in spec["kwargs"].items()}
    kwargs["estimator"] = "kalman" if variant == "kalman" else "ground-truth"

    class Hybrid(_HybridEstimator):
        mode = variant

    # The stack builds its estimator by this name; the hybrid replaces it for the variants.
    locomotion.GroundTruthEstimator = Hybrid if variant != "ground-truth" else GroundTruthEstimator
    base = load_env_creator(gym.spec(spec["env_id"]).entry_point)(**kwargs)
    steps = int(math.ceil(base.episode_duration_s * base.policy_rate - 1e-9))
    return EpisodeMetricsInfo(gym.wrappers.TimeLimit(base, steps)), spec


def _rpy(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def run(env, seed: int, trace: bool):
    """One episode; returns (metrics, trace dict or None)."""
    u = env.unwrapped
    env.reset(seed=seed)
    rows = []
    if trace:
        ctrl = u.controller
        inner = ctrl.step
        d = u.data

        def step(reading, command, residual, truth=None):
            t = u.sim.time
            q = d.qpos[3:7].copy()
            v_true = d.qvel[0:3].copy()
            out = inner(reading, command, residual, truth=truth)
            est = out.estimate
            rows.append(
                [t, u._tension, *d.qpos[0:3], *v_true, *_rpy(q), *d.qvel[3:6]]
                + [*est.position, *est.velocity, *est.rpy, *est.omega_body]
                + list(np.asarray(out.planned_forces).ravel())
                + list(np.asarray(out.control_contact, dtype=float))
            )
            return out

        ctrl.step = step
    while True:
        _, _, terminated, truncated, info = env.step(None)
        if terminated or truncated:
            break
    metrics = info.get("metrics") or u.episode_metrics()
    if not trace:
        return metrics, None
    return metrics, {"rows": np.array(rows)}


COLUMNS = (
    ["t", "tension", "px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw", "wx", "wy", "wz"]
    + ["epx", "epy", "epz", "evx", "evy", "evz", "eroll", "epitch", "eyaw", "ewx", "ewy", "ewz"]
    + [f"f{leg}{ax}" for leg in ("FR", "FL", "HR", "HL") for ax in "xyz"]
    + ["cFR", "cFL", "cHR", "cHL"]
)


def mcnemar_p(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value for b and c discordant pairs (binomial, p = 1/2)."""
    n, k = b + c, min(b, c)
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)


def summarize(path: str) -> None:
    """Success per (task, variant) in a --jsonl file and in the committed v1 cards, and
    every pair's discordant seeds with the exact McNemar p-value."""
    runs: dict[str, dict[int, bool]] = {}
    for line in pathlib.Path(path).read_text().splitlines():
        r = json.loads(line)
        runs.setdefault(f"{r['task']}/{r['variant']}", {})[r["seed"]] = r["success"]
    for name, card in (("reference", "kalman"), ("ground_truth", "ground-truth")):
        data = json.loads((ROOT / f"scores/entries/cards/v1/{name}.json").read_text())
        for e in data["episodes"]:
            if e["task"].startswith("rope_pull"):
                runs.setdefault(f"{e['task']}/{card} (v1 card)", {})[e["seed"]] = bool(e["success"])
    names = sorted(runs)
    for n in names:
        v = runs[n]
        print(f"{n:45s} {sum(v.values()):3d} / {len(v):3d}")
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if a.split("/")[0] != b.split("/")[0]:
                continue
            seeds = sorted(set(runs[a]) & set(runs[b]))
            only_a = [s for s in seeds if runs[a][s] and not runs[b][s]]
            only_b = [s for s in seeds if runs[b][s] and not runs[a][s]]
            print(
                f"{a} vs {b}: {len(seeds)} seeds, {len(only_a)} only the first survives, "
                f"{len(only_b)} only the second, McNemar p = {mcnemar_p(len(only_a), len(only_b)):.2f}"
            )


def _seeds(text: str) -> list[int]:
    if ":" in text:
        a, b = text.split(":")
        return list(range(int(a), int(b)))
    return [int(s) for s in text.split(",")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="rope_pull", help="a v1 task name (default rope_pull)")
    ap.add_argument("--variant", action="append", choices=VARIANTS, help="repeatable (default kalman)")
    ap.add_argument("--seeds", default="1000:1064", help="a:b (half-open) or a,b,c (default 1000:1064)")
    ap.add_argument("--trace", default=None, help="folder for per-tick traces (.npz)")
    ap.add_argument("--jsonl", default=None, help="append one JSON line per episode to this file")
    ap.add_argument("--summary", default=None, help="summarize a --jsonl file and the v1 cards; run nothing")
    args = ap.parse_args(argv)
    if args.summary:
        summarize(args.summary)
        return 0
    for variant in args.variant or ["kalman"]:
        env, _ = _make_env(args.task, variant)
        for seed in _seeds(args.seeds):
            t0 = time.perf_counter()
            metrics, tr = run(env, seed, args.trace is not None)
            line = {
                "task": args.task,
                "variant": variant,
                "seed": seed,
                "success": bool(metrics["success"]),
                "termination": metrics["termination"],
                "duration_s": round(float(metrics["duration_s"]), 3),
                "max_tilt_deg": round(float(metrics["max_tilt_deg"]), 1),
                "pulls": metrics.get("pulls"),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
            print(json.dumps(line), flush=True)
            if args.jsonl:
                with open(args.jsonl, "a") as f:
                    f.write(json.dumps(line) + "\n")
            if tr is not None:
                out = pathlib.Path(args.trace)
                out.mkdir(parents=True, exist_ok=True)
                np.savez_compressed(
                    out / f"{args.task}_{variant}_{seed}.npz", columns=np.array(COLUMNS), **tr
                )
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
