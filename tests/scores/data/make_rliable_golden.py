"""Golden values of rliable 1.2.0 on fixed data, for ``tests/scores/test_stats.py``.

``rliable.metrics`` imports wherever rliable installs, so the point estimates are also
checked against it directly. ``rliable.library`` (stratified bootstrap intervals and
performance profiles) needs ``arch < 8``, which fails to import under pandas 3 (arch 7.2
calls ``pandas.util._decorators.deprecate_kwarg`` with its pandas-2 signature). So its
outputs on the fixed data below are written to ``rliable_golden.json``, with the versions
that made them, and the tests compare ``scores.stats`` with them without rliable.

The data (stored in the JSON, so the tests do not depend on this script's generator):

* ``episodes``: 16 episodes x 3 tasks of episode scores in [0, 100] with falls (low
  scores) and ties, the tasks at different levels: one entry's episodes as rliable's
  (runs, tasks) matrix, the rows being episodes (``scores.stats.mean_ci``,
  ``iqm_ci``, ``performance_profile``: a stratified bootstrap over episodes);
* ``runs``: 5 runs x 4 tasks of per-run task means (a recipe: ``iqm_over_runs``,
  ``mean_ci`` and ``performance_profile`` on the matrix's columns: stratified over runs);
* ``x``, ``y``: 10 x 3 each, for the probability of improvement and its interval
  (``StratifiedIndependentBootstrap``).

Intervals are rliable's ``get_interval_estimates`` (percentile method, 95 %, ``reps``
resamples; rliable draws its indices from numpy's global generator, seeded here), the
profiles ``create_performance_profile`` (score distributions). The tolerance of each
interval endpoint is the Monte-Carlo error of the two bootstraps, which draw different
resamples: the standard deviation of ``scores.stats``'s endpoint over 40 seeds at the
tests' resample count, combined with rliable's (the same statistic at ``reps``
resamples, so smaller by sqrt(test_reps / reps)), times 4.

Run (rliable.library needs pandas < 3, so in its own environment)::

    python -m venv /tmp/rlvenv
    /tmp/rlvenv/bin/pip install rliable==1.2.0 "pandas<3" numpy scipy
    /tmp/rlvenv/bin/python tests/scores/data/make_rliable_golden.py
"""

from __future__ import annotations

import json
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

from cheetah3_gym.scores import stats  # noqa: E402  (numpy and scipy only)

OUT = Path(__file__).resolve().parent / "rliable_golden.json"
RL_REPS = 50000
TEST_REPS = 20000
TEST_SEED = 1
MC_SEEDS = 40
MC_SIGMAS = 4.0
TAUS = np.linspace(0.0, 100.0, 21)


def data() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(2024)
    levels, fall_p = (85.0, 62.0, 40.0), (0.1, 0.25, 0.4)
    eps = np.empty((16, 3))
    for k in range(3):
        ok = np.clip(rng.normal(levels[k], 8.0, 16), 0, 100)
        fall = rng.uniform(0, 30, 16)
        eps[:, k] = np.where(rng.uniform(size=16) < fall_p[k], fall, ok)
    runs = np.clip(rng.normal([78.0, 70.0, 55.0, 88.0], 7.0, size=(5, 4)), 0, 100)
    x = np.clip(rng.normal([70.0, 60.0, 80.0], 12.0, size=(10, 3)), 0, 100)
    y = np.clip(rng.normal([65.0, 62.0, 70.0], 12.0, size=(10, 3)), 0, 100)
    return {
        "episodes": np.round(eps, 1),
        "runs": np.round(runs, 2),
        "x": np.round(x, 0),  # rounded to whole points: ties between x and y
        "y": np.round(y, 0),
    }


def cols(m: np.ndarray) -> list[np.ndarray]:
    return [m[:, k] for k in range(m.shape[1])]


def ours(kind: str, d: dict[str, np.ndarray], seed: int):
    """cheetah3_gym.scores.stats's (low, high) (or profile bands) for golden entry ``kind``."""
    if kind == "mean_episodes":
        return stats.mean_ci(cols(d["episodes"]), reps=TEST_REPS, seed=seed)[1:]
    if kind == "iqm_episodes":
        return stats.iqm_ci(cols(d["episodes"]), reps=TEST_REPS, seed=seed)[1:]
    if kind == "iqm_runs":
        return stats.iqm_over_runs(d["runs"], reps=TEST_REPS, seed=seed)[1:]
    if kind == "mean_runs":
        return stats.mean_ci(cols(d["runs"]), reps=TEST_REPS, seed=seed)[1:]
    if kind == "poi":
        return stats.probability_of_improvement_ci(cols(d["x"]), cols(d["y"]), reps=TEST_REPS, seed=seed)[1:]
    if kind in ("profile_episodes", "profile_runs"):
        m = d["episodes" if kind == "profile_episodes" else "runs"]
        return stats.performance_profile(cols(m), TAUS, reps=TEST_REPS, seed=seed)[1:]
    raise KeyError(kind)


def tolerance(kind: str, d) -> list:
    """MC_SIGMAS x the combined Monte-Carlo standard deviation of each endpoint."""
    samples = np.array([np.asarray(ours(kind, d, 1000 + s), dtype=float) for s in range(MC_SEEDS)])
    sd = samples.std(axis=0, ddof=1) * np.sqrt(1.0 + TEST_REPS / RL_REPS)
    return (MC_SIGMAS * sd + 1e-9).tolist()


def main() -> None:
    import rliable.library as rly
    import rliable.metrics as rlm

    d = data()
    out = {
        "made_by": "tests/scores/data/make_rliable_golden.py",
        "versions": {p: version(p) for p in ("rliable", "arch", "numpy", "scipy", "pandas")},
        "rliable_reps": RL_REPS,
        "confidence": 0.95,
        "method": "percentile",
        "test_reps": TEST_REPS,
        "test_seed": TEST_SEED,
        "tolerance_note": (
            f"each interval endpoint: {MC_SIGMAS:g} x the Monte-Carlo standard deviation of the "
            f"two bootstraps (scores.stats's endpoint over {MC_SEEDS} seeds at test_reps "
            "resamples, combined with rliable's at rliable_reps); point estimates and profiles "
            "exactly (1e-12)"
        ),
        "data": {k: v.tolist() for k, v in d.items()},
        "taus": TAUS.tolist(),
        "results": {},
    }

    def interval(name, kind, scores, fn):
        np.random.seed(0)  # rliable's StratifiedBootstrap draws from the global generator
        point, ci = rly.get_interval_estimates({"a": scores}, lambda *a: np.array([fn(*a)]), reps=RL_REPS)
        out["results"][name] = {
            "rliable": f"get_interval_estimates(func={fn.__name__})",
            "point": float(point["a"][0]),
            "ci_low": float(ci["a"][0, 0]),
            "ci_high": float(ci["a"][1, 0]),
            "tolerance": tolerance(kind, d),
        }
        print(name, out["results"][name], flush=True)

    interval("mean_episodes", "mean_episodes", d["episodes"], rlm.aggregate_mean)
    interval("iqm_episodes", "iqm_episodes", d["episodes"], rlm.aggregate_iqm)
    interval("iqm_runs", "iqm_runs", d["runs"], rlm.aggregate_iqm)
    interval("mean_runs", "mean_runs", d["runs"], rlm.aggregate_mean)
    interval("poi", "poi", [d["x"], d["y"]], rlm.probability_of_improvement)

    for name, key in (("profile_episodes", "episodes"), ("profile_runs", "runs")):
        np.random.seed(0)
        prof, cis = rly.create_performance_profile({"a": d[key]}, TAUS, reps=RL_REPS)
        out["results"][name] = {
            "rliable": "create_performance_profile(use_score_distribution=True)",
            "profile": np.asarray(prof["a"], dtype=float).tolist(),
            "low": np.asarray(cis["a"][0], dtype=float).tolist(),
            "high": np.asarray(cis["a"][1], dtype=float).tolist(),
            "tolerance": tolerance(name, d),
        }
        print(name, "done", flush=True)

    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
