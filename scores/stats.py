"""Aggregate statistics of score cards, as robust RL evaluation recommends (Agarwal et al.,
"Deep Reinforcement Learning at the Edge of the Statistical Precipice", NeurIPS 2021, and
its ``rliable`` library, whose definitions these follow):

* IQM: the interquartile mean (25 % trimmed mean, ``scipy.stats.trim_mean``) of all
  episode scores pooled over the tasks given (rliable's ``aggregate_iqm``);
* stratified bootstrap confidence intervals: each resample draws, within every task
  independently, as many episodes as the task has, with replacement (rliable's
  ``StratifiedBootstrap``); the interval is the percentile interval of the statistic over
  the resamples. Seeded (``numpy.random.default_rng(seed)``), so a card is reproducible;
* probability of improvement P(X > Y): per task the Mann–Whitney U statistic over
  nx·ny (ties count one half), averaged over tasks (rliable's
  ``probability_of_improvement``); its interval resamples X and Y independently, each
  stratified by task (rliable's ``StratifiedIndependentBootstrap``);
* the mean score (the card's headline since card format 2): per task the mean episode
  score, overall the mean of the per-task means so that every task weighs the same
  (rliable's ``aggregate_mean`` over a runs × tasks matrix of one run), with the same
  stratified bootstrap over each task's episodes (:func:`mean_ci`). Unlike the IQM, every
  episode counts: a fall always costs;
* across training runs (a recipe entry, one policy per training seed): the IQM of the
  runs × tasks matrix of per-run task means with a bootstrap stratified over runs
  (rliable's ``aggregate_iqm`` with ``StratifiedBootstrap``, :func:`iqm_over_runs`), and
  performance profiles over runs (:func:`performance_profile` on the matrix's columns):
  the IQM belongs there, across runs, not across one run's episodes;
* success rates with the Wilson score interval;
* performance profiles: the fraction of episodes scoring above each threshold τ, with
  stratified-bootstrap bands (rliable's ``create_performance_profile``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats as _st

TRIM = 0.25


def iqm(scores: np.ndarray | Sequence[float]) -> float:
    """Interquartile mean of all values (rliable ``aggregate_iqm``)."""
    x = np.asarray(scores, dtype=float).ravel()
    if x.size == 0:
        return float("nan")
    return float(_st.trim_mean(x, TRIM, axis=None))


def _iqm_rows(x: np.ndarray) -> np.ndarray:
    return _st.trim_mean(x, TRIM, axis=1)


def _check(per_task: Sequence[np.ndarray]) -> list[np.ndarray]:
    out = [np.asarray(a, dtype=float).ravel() for a in per_task]
    if not out or any(a.size == 0 for a in out):
        raise ValueError("expected at least one task, each with at least one score")
    return out


def _resample(per_task: list[np.ndarray], reps: int, rng: np.random.Generator) -> np.ndarray:
    """(reps, N) matrix: each row a stratified resample (tasks concatenated in order)."""
    cols = []
    for a in per_task:
        idx = rng.integers(0, a.size, size=(reps, a.size))
        cols.append(a[idx])
    return np.concatenate(cols, axis=1)


def _percentile(values: np.ndarray, confidence: float) -> tuple[float, float]:
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.percentile(values, [100 * alpha, 100 * (1 - alpha)])
    return float(lo), float(hi)


def iqm_ci(
    per_task: Sequence[np.ndarray], *, reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float, float]:
    """(IQM, low, high): the pooled IQM of ``per_task`` score arrays and its stratified
    bootstrap percentile interval."""
    data = _check(per_task)
    point = iqm(np.concatenate(data))
    rng = np.random.default_rng(seed)
    boot = _iqm_rows(_resample(data, reps, rng))
    lo, hi = _percentile(boot, confidence)
    return point, lo, hi


def _mean_rows(per_task: list[np.ndarray], reps: int, rng: np.random.Generator) -> np.ndarray:
    """(reps,) mean of per-task means over stratified resamples (tasks in order)."""
    total = np.zeros(reps)
    for a in per_task:
        total += a[rng.integers(0, a.size, size=(reps, a.size))].mean(axis=1)
    return total / len(per_task)


def mean_of_task_means(per_task: Sequence[np.ndarray]) -> float:
    """The mean of the per-task mean scores: each task weighs the same whatever its
    number of episodes (rliable's ``aggregate_mean`` of a one-run score matrix)."""
    data = _check(per_task)
    return float(np.mean([a.mean() for a in data]))


def mean_ci(
    per_task: Sequence[np.ndarray], *, reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float, float]:
    """(mean, low, high): :func:`mean_of_task_means` of ``per_task`` score arrays and its
    percentile interval over stratified bootstrap resamples (each task's episodes drawn
    with replacement within the task, as :func:`iqm_ci`). One task gives the mean
    episode score with a plain seeded bootstrap."""
    data = _check(per_task)
    point = mean_of_task_means(data)
    lo, hi = _percentile(_mean_rows(data, reps, np.random.default_rng(seed)), confidence)
    return point, lo, hi


def _check_matrix(matrix) -> np.ndarray:
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2 or m.shape[0] < 1 or m.shape[1] < 1:
        raise ValueError(f"score matrix of shape {m.shape}: expected (runs, tasks), both at least 1")
    if not np.isfinite(m).all():
        raise ValueError("score matrix holds non-finite values: expected finite scores")
    return m


def iqm_over_runs(
    matrix, *, reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float, float]:
    """(IQM, low, high) of a (runs, tasks) matrix of per-run task scores: rliable's
    ``aggregate_iqm`` with its ``StratifiedBootstrap`` (each task's column of runs drawn
    with replacement, independently per task)."""
    m = _check_matrix(matrix)
    return iqm_ci([m[:, k] for k in range(m.shape[1])], reps=reps, seed=seed, confidence=confidence)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n <= 0:
        return float("nan"), float("nan")
    z = float(_st.norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def _poi_task(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + ½ P(X = Y) for rows of x (r, nx) against rows of y (r, ny)."""
    gt = (x[:, :, None] > y[:, None, :]).sum(axis=(1, 2))
    eq = (x[:, :, None] == y[:, None, :]).sum(axis=(1, 2))
    return (gt + 0.5 * eq) / (x.shape[1] * y.shape[1])


def probability_of_improvement(x_per_task: Sequence[np.ndarray], y_per_task: Sequence[np.ndarray]) -> float:
    """P(X > Y) averaged over tasks (rliable ``probability_of_improvement``)."""
    xs, ys = _check(x_per_task), _check(y_per_task)
    if len(xs) != len(ys):
        raise ValueError(f"{len(xs)} tasks against {len(ys)}: expected the same tasks")
    return float(np.mean([_poi_task(x[None], y[None])[0] for x, y in zip(xs, ys, strict=False)]))


def probability_of_improvement_ci(
    x_per_task: Sequence[np.ndarray],
    y_per_task: Sequence[np.ndarray],
    *,
    reps: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> tuple[float, float, float]:
    """(P(X > Y), low, high) with X and Y resampled independently, stratified by task."""
    xs, ys = _check(x_per_task), _check(y_per_task)
    point = probability_of_improvement(xs, ys)
    rng = np.random.default_rng(seed)
    total = np.zeros(reps)
    for x, y in zip(xs, ys, strict=False):
        bx = x[rng.integers(0, x.size, size=(reps, x.size))]
        by = y[rng.integers(0, y.size, size=(reps, y.size))]
        for start in range(0, reps, 250):  # chunks bound the (r, nx, ny) comparison arrays
            total[start : start + 250] += _poi_task(bx[start : start + 250], by[start : start + 250])
    lo, hi = _percentile(total / len(xs), confidence)
    return point, lo, hi


def performance_profile(
    per_task: Sequence[np.ndarray],
    taus: np.ndarray,
    *,
    reps: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(profile, low, high) at thresholds ``taus``: the fraction of all episodes (tasks
    weighted by their episodes) scoring above τ, with stratified-bootstrap bands."""
    data = _check(per_task)
    taus = np.asarray(taus, dtype=float)
    pooled = np.concatenate(data)
    profile = (pooled[None, :] > taus[:, None]).mean(axis=1)
    boot = _resample(data, reps, np.random.default_rng(seed))
    fracs = (boot[:, :, None] > taus[None, None, :]).mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.percentile(fracs, [100 * alpha, 100 * (1 - alpha)], axis=0)
    return profile, lo, hi
