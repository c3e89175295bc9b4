"""The learning-curve plot of a run: ``learning_curve.png`` in its directory.

One task: top row the protocol's per-episode score, bottom row the success rate; left
column against environment steps, right column against wall time. A multi-task run
(``evaluations.csv`` rows for several tasks and their ``all`` row): one row per task and
the ``all`` row last, score on the left and success rate on the right, against environment
steps.

Training episodes (on the training env, with exploration noise; a task row: that task's
episodes, ``episodes.csv``'s ``task`` column) are drawn as a moving average over 20
episodes; evaluations (the protocol's env for the task, held-apart seeds, deterministic
policy) as points with their 95 % interval (score: the trainer's normal interval of the
mean; success: Wilson); the reference controller's evaluation on the same env and seeds as
a dashed line at its level inside a grey band, its 95 % interval. Runs written before the
``task`` columns existed plot as one task.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

#: Training episodes in the moving average.
WINDOW = 20
ALL = "all"


def _read(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _f(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _moving(values: list[float], window: int) -> list[float]:
    out, acc = [], []
    for v in values:
        acc.append(v)
        if len(acc) > window:
            acc.pop(0)
        good = [a for a in acc if math.isfinite(a)]
        out.append(sum(good) / len(good) if good else math.nan)
    return out


def _interval(row: dict, ykey: str) -> tuple[float, float, float]:
    """(level, low, high) of an evaluation row: the mean score and its interval, or the
    success rate and its Wilson interval over the row's ``n`` episodes."""
    from cheetah3_gym.scores.stats import wilson_interval

    if ykey == "score":
        return _f(row["score_mean"]), _f(row["score_ci_low"]), _f(row["score_ci_high"])
    rate, n = _f(row["success_rate"]), _f(row.get("n"))
    if not (math.isfinite(rate) and math.isfinite(n) and n >= 1):
        return rate, math.nan, math.nan
    lo, hi = wilson_interval(int(round(rate * n)), int(n))
    return rate, lo, hi


def _panel(ax, xkey: str, ykey: str, eps: list[dict], pol: list[dict], ref: dict | None) -> None:
    """One panel: training episodes, policy evaluations, the reference's level and band."""
    scale = 1.0 if xkey == "env_steps" else 1 / 60.0
    if eps:
        ax.plot(
            [_f(r[xkey]) * scale for r in eps],
            _moving([_f(r[ykey]) for r in eps], WINDOW),
            color="tab:blue",
            alpha=0.6,
            marker="." if len(eps) < WINDOW else None,  # a task's first few episodes are seen too
            label=f"training episodes, training env (mean of {WINDOW})",
        )
    if ref is not None:
        level, lo, hi = _interval(ref, ykey)
        if math.isfinite(lo) and math.isfinite(hi):
            ax.axhspan(lo, hi, color="0.5", alpha=0.2, lw=0, label="reference, 95 % interval")
        ax.axhline(level, color="k", ls="--", lw=1, label="reference, evaluation env and seeds")
    if pol:
        stats = [_interval(r, ykey) for r in pol]
        m = [s[0] for s in stats]
        below = [max(0.0, s[0] - s[1]) if math.isfinite(s[1]) else 0.0 for s in stats]
        above = [max(0.0, s[2] - s[0]) if math.isfinite(s[2]) else 0.0 for s in stats]
        ax.errorbar(
            [_f(r[xkey]) * scale for r in pol],
            m,
            yerr=[below, above],
            fmt="o-",
            color="tab:red",
            capsize=3,
            label="policy, evaluation env and seeds (95 %)",
        )
    if ykey == "success":
        ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)


def learning_curve_figure(run_dir: str | Path, title: str | None = None):
    """The matplotlib figure of the run's learning curve (module docstring); the caller
    closes it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    eps = _read(run_dir / "episodes.csv")
    evals = _read(run_dir / "evaluations.csv")
    tasks = list(dict.fromkeys(r["task"] for r in evals if r.get("task") and r["task"] != ALL))
    multi = len(tasks) > 1

    def kind(k: str, task: str | None) -> list[dict]:
        return [r for r in evals if r["kind"] == k and (task is None or r.get("task") == task)]

    if not multi:
        ref = kind("reference", None)
        pol, ref_row = kind("policy", None), (ref[0] if ref else None)
        height = 7.0
        fig, axes = plt.subplots(2, 2, figsize=(11, height), sharey="row", squeeze=False)
        for col, xkey, xlabel in ((0, "env_steps", "environment steps"), (1, "wall_s", "wall time, min")):
            for row, ykey, ylabel in ((0, "score", "episode score"), (1, "success", "success rate")):
                ax = axes[row, col]
                _panel(ax, xkey, ykey, eps, pol, ref_row)
                ax.set_xlabel(xlabel)
                ax.set_ylabel(ylabel)
    else:
        names = tasks + [ALL]
        height = 2.4 * len(names) + 1.2
        fig, axes = plt.subplots(len(names), 2, figsize=(11, height), sharex=True, squeeze=False)
        for row, name in enumerate(names):
            task_eps = eps if name == ALL else [r for r in eps if r.get("task") == name]
            ref = kind("reference", name)
            for col, ykey, ylabel in ((0, "score", "episode score"), (1, "success", "success rate")):
                ax = axes[row, col]
                _panel(ax, "env_steps", ykey, task_eps, kind("policy", name), ref[0] if ref else None)
                ax.set_ylabel(ylabel)
                ax.set_title("all tasks (mean of the task means)" if name == ALL else name, fontsize=10)
        for ax in axes[-1]:
            ax.set_xlabel("environment steps")
    handles, labels = [], []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.suptitle(title or f"learning curve: {run_dir.name}")
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.5 / height, 1, 1))  # room for the legend, half an inch
    return fig


def plot_learning_curve(run_dir: str | Path, out: str | Path | None = None, title: str | None = None) -> Path:
    """Draw the run's learning curve into ``out`` (default the run's
    ``learning_curve.png``), written atomically; return its path."""
    out = Path(out) if out is not None else Path(run_dir) / "learning_curve.png"
    fig = learning_curve_figure(run_dir, title)
    import matplotlib.pyplot as plt  # after the figure, which chose the Agg backend

    tmp = out.with_name(out.stem + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(out)
    return out
