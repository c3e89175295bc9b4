"""The learning-curve plot of a run: ``learning_curve.png`` in its directory.

Top row: the protocol's per-episode score; bottom row: success rate; left column against
environment steps, right column against wall time. Training episodes (on the training
env, with exploration noise) are drawn as a moving average (window of 20 episodes);
evaluations (the protocol's env for the task, held-apart seeds, deterministic policy) as
points with their 95 % interval; the reference controller's evaluation on the same env
and seeds as a horizontal line.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path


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


def plot_learning_curve(run_dir: str | Path, out: str | Path | None = None, title: str | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "learning_curve.png"
    eps = _read(run_dir / "episodes.csv")
    evals = _read(run_dir / "evaluations.csv")
    ref = [r for r in evals if r["kind"] == "reference"]
    pol = [r for r in evals if r["kind"] == "policy"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    for col, xkey, xlabel in ((0, "env_steps", "environment steps"), (1, "wall_s", "wall time, min")):
        scale = 1.0 if xkey == "env_steps" else 1 / 60.0
        for row, ykey, ylabel in ((0, "score", "episode score"), (1, "success", "success rate")):
            ax = axes[row, col]
            if eps:
                x = [_f(r[xkey]) * scale for r in eps]
                ax.plot(
                    x,
                    _moving([_f(r[ykey]) for r in eps], 20),
                    color="tab:blue",
                    alpha=0.6,
                    label="training episodes, training env (mean of 20)",
                )
            if pol:
                x = [_f(r[xkey]) * scale for r in pol]
                if ykey == "score":
                    m = [_f(r["score_mean"]) for r in pol]
                    lo = [m_ - _f(r["score_ci_low"]) for m_, r in zip(m, pol, strict=True)]
                    hi = [_f(r["score_ci_high"]) - m_ for m_, r in zip(m, pol, strict=True)]
                    ax.errorbar(
                        x,
                        m,
                        yerr=[lo, hi],
                        fmt="o-",
                        color="tab:red",
                        capsize=3,
                        label="policy, evaluation env and seeds (95 %)",
                    )
                else:
                    ax.plot(
                        x,
                        [_f(r["success_rate"]) for r in pol],
                        "o-",
                        color="tab:red",
                        label="policy, evaluation env and seeds",
                    )
            if ref:
                y = _f(ref[0]["score_mean"] if ykey == "score" else ref[0]["success_rate"])
                ax.axhline(y, color="k", ls="--", lw=1, label="reference, evaluation env and seeds")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle(title or f"learning curve: {run_dir.name}")
    fig.tight_layout()
    tmp = out.with_name(out.stem + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(out)
    return out
