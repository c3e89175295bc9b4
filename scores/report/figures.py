"""The site's figures (matplotlib, PNG, ``text.usetex`` off, labels with ``$`` escaped): the
board's per-task and overall intervals on axes zoomed to the data, the performance profiles,
the probability of improvement, and each entry's own profiles."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cheetah3_gym.scores import stats
from cheetah3_gym.scores.card import scores_by_task
from cheetah3_gym.scores.entries import REFERENCE
from cheetah3_gym.scores.report.fields import _clean, _finite, _poi
from cheetah3_gym.scores.report.writer import _write


def _label(text: str, limit: int = 36) -> str:
    """A figure label: clean, shortened, ``$`` escaped (never mathtext)."""
    s = _clean(text)
    s = s if len(s) <= limit else s[: limit - 1] + "…"
    return s.replace("$", r"\$")


def _png(fig) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def _focus(points: list[tuple[float, float, float]], marks, bounds) -> tuple[float, float]:
    """Axis limits that show the differences: the span of the intervals (and ``marks``) with
    a margin. A few values far from the rest (the ``null`` anchor near 0 against entries
    near 70: at most a quarter of the values, cut off by a gap over half the whole span
    and 1.5 times the rest's span) are left out of it, drawn at the edge with their value."""
    lo_b, hi_b = bounds
    vs = sorted(v for v, _, _ in points)
    keep = points
    if len(vs) >= 3:
        gap, i = max((vs[k + 1] - vs[k], k) for k in range(len(vs) - 1))
        low, high = vs[: i + 1], vs[i + 1 :]
        rest = high if len(high) >= len(low) else low
        if (
            min(len(low), len(high)) <= max(1, len(vs) // 4)
            and gap > 0.5 * (vs[-1] - vs[0])
            and gap > 1.5 * (rest[-1] - rest[0])
        ):
            cut = (vs[i] + vs[i + 1]) / 2
            upper = rest is high
            keep = [q for q in points if (q[0] > cut) == upper]
            marks = [m for m in marks if (m > cut) == upper]
    vals = [x for q in keep for x in q[1:]] + list(marks)
    lo, hi = min(vals), max(vals)
    pad = max(0.06 * (hi - lo), 0.01 * (hi_b - lo_b))
    return max(lo_b - pad, lo - pad), min(hi_b + pad, hi + pad)  # a marker at a bound shows whole


_PROFILE_TAUS = np.linspace(0.0, 100.0, 101)


def _episode_profile(c: dict, protocol, cache: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    key = id(c)
    if key not in cache:
        b = protocol.bootstrap
        cache[key] = stats.performance_profile(
            scores_by_task(c["episodes"], protocol.task_names),
            _PROFILE_TAUS,
            reps=min(int(b["reps"]), 1000),
            seed=int(b["seed"]),
            confidence=float(b["confidence"]),
        )
    return cache[key]


def _runs_profile(c: dict) -> tuple[np.ndarray, ...] | None:
    runs = c.get("runs")
    prof = runs.get("profile") if isinstance(runs, dict) else None
    if not isinstance(prof, dict):
        return None
    try:
        arrays = tuple(np.asarray(prof[k], dtype=float) for k in ("taus", "profile", "ci_low", "ci_high"))
    except (KeyError, TypeError, ValueError):
        return None
    if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
        return None
    return arrays


def _interval_panel(ax, rows, colours, get, scale=1.0, ref=None, bounds=(0.0, 100.0), marker="o"):
    """One horizontal interval per row (filled: public card; hollow, below: private), on
    an axis zoomed to the data (:func:`_focus`); a value outside it is drawn as an arrow
    at the edge with the value written beside."""
    n = len(rows)
    points = []
    for k, r in enumerate(rows):
        for split, dy, face in (("public", 0.0, colours[k]), ("private", -0.3, "white")):
            c = r[split]
            s = None if c is None else get(c)
            if s is None:
                continue
            v, lo, hi = (scale * _finite(s[i], math.nan) for i in range(3))
            if all(math.isfinite(x) for x in (v, lo, hi)):
                points.append((v, lo, hi, n - 1 - k + dy, colours[k], face))
    marks = [ref] if ref is not None and math.isfinite(ref) else []
    if not points:
        return
    x0, x1 = _focus([q[:3] for q in points], marks, bounds)
    for v, lo, hi, y, colour, face in points:
        if x0 <= v <= x1:
            ax.errorbar(v, y, xerr=[[v - lo], [hi - v]], fmt=marker, color=colour, mfc=face, capsize=3, ms=5)
        else:
            edge, sym, ha = (x0, "<", "left") if v < x0 else (x1, ">", "right")
            ax.plot([edge], [y], marker=sym, color=colour, mfc=face, ms=7, clip_on=False)
            off = 0.02 * (x1 - x0) * (1 if v < x0 else -1)
            ax.text(
                edge + off,
                y,
                f" {v:.2f} " if bounds[1] <= 1 else f" {v:.1f} ",
                va="center",
                ha=ha,
                fontsize=8,
            )
    for m in marks:
        ax.axvline(m, color="grey", ls="--", lw=0.8)
    ax.set_xlim(x0, x1)
    ax.grid(axis="x", color="#ddd", lw=0.6)
    ax.set_ylim(-0.8, n - 0.4)


def _mean_of(t: str | None):
    def get(c):
        s = c["overall"] if t is None else c["tasks"][t]
        return s["mean"], s["ci_low"], s["ci_high"]

    return get


def _success_of(t: str | None):
    def get(c):
        s = c["overall"] if t is None else c["tasks"][t]
        return s["success_rate"], s["success_ci_low"], s["success_ci_high"]

    return get


def _poi_of(c):
    p = _poi(c)
    return None if p is None else (p["value"], p["ci_low"], p["ci_high"])


def _reference_value(rows, get, scale=1.0):
    ref = next((r for r in rows if r["name"] == REFERENCE and not r["recipe"] and r["public"]), None)
    return None if ref is None else scale * _finite(get(ref["public"])[0], math.nan)


def _figures(board, protocol, out: Path, mask: int, cache: dict) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    rows = [r for _, part in board for r in part]
    labels = [_label(r["name"]) + (" (recipe)" if r["recipe"] else "") for r in rows]
    colours = plt.get_cmap("tab10")(np.arange(len(rows)) % 10)
    tasks = protocol.task_names
    n = len(rows)
    ys = np.arange(n)[::-1]
    figs = []
    private = any(r["private"] for r in rows)
    split_note = "; hollow: private split" if private else ""

    with plt.rc_context({"text.usetex": False}):
        fig, axes = plt.subplots(
            2, len(tasks), figsize=(2.2 + 2.6 * len(tasks), 1.6 + 0.7 * n), sharey=True, squeeze=False
        )
        for j, t in enumerate(tasks):
            _interval_panel(axes[0, j], rows, colours, _mean_of(t), ref=_reference_value(rows, _mean_of(t)))
            _interval_panel(
                axes[1, j],
                rows,
                colours,
                _success_of(t),
                scale=100.0,
                ref=_reference_value(rows, _success_of(t), 100.0),
                marker="s",
            )
            axes[0, j].set_title(_label(t))
            axes[0, j].set_xlabel("mean episode score")
            axes[1, j].set_xlabel("success, % (Wilson)")
        for i in range(2):
            axes[i, 0].set_yticks(ys, labels)
        fig.suptitle(f"Per task, 95% intervals; dashed: the reference{split_note}", fontsize=10)
        fig.tight_layout()
        _write(out / "tasks.png", _png(fig), mask)
        plt.close(fig)
        figs.append(
            (
                "tasks.png",
                "Per-task mean episode score (95% bootstrap CI, top) and success rate (95% Wilson CI, "
                "bottom); each axis spans the data, the dashed line is the reference",
            )
        )

        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 1.0 + 0.45 * n), sharey=True)
        _interval_panel(a1, rows, colours, _mean_of(None), ref=_reference_value(rows, _mean_of(None)))
        _interval_panel(
            a2,
            rows,
            colours,
            _success_of(None),
            scale=100.0,
            ref=_reference_value(rows, _success_of(None), 100.0),
            marker="s",
        )
        a1.set_yticks(ys, labels)
        a1.set_xlabel("mean of per-task mean scores (95% CI): the headline")
        a2.set_xlabel("success rate, % (95% Wilson CI)")
        fig.suptitle(f"Overall; dashed: the reference{split_note}", fontsize=10)
        fig.tight_layout()
        _write(out / "overall.png", _png(fig), mask)
        plt.close(fig)
        figs.append(
            ("overall.png", "Overall mean score and success rate with 95% intervals, axes zoomed to the data")
        )

        recipes = [
            (k, r) for k, r in enumerate(rows) if r["recipe"] and r["public"] and _runs_profile(r["public"])
        ]
        fig, axes = plt.subplots(1, 2 if recipes else 1, figsize=(12 if recipes else 7, 4.2), squeeze=False)
        ax = axes[0, 0]
        for k, r in enumerate(rows):
            if r["public"] is None:
                continue
            prof, lo, hi = _episode_profile(r["public"], protocol, cache)
            ax.plot(_PROFILE_TAUS, prof, color=colours[k], label=labels[k], lw=1.3)
            ax.fill_between(_PROFILE_TAUS, lo, hi, color=colours[k], alpha=0.15, lw=0)
        ax.set_xlabel("episode score τ")
        ax.set_ylabel("fraction of episodes with score > τ")
        ax.set_title("Score distributions over episodes (95% bands)", fontsize=10)
        ax.set_ylim(0, 1.02)
        ax.grid(color="#eee", lw=0.6)
        if recipes:
            ax2 = axes[0, 1]
            for k, r in recipes:
                taus, prof, lo, hi = _runs_profile(r["public"])
                ax2.plot(taus, prof, color=colours[k], label=labels[k], lw=1.3)
                ax2.fill_between(taus, lo, hi, color=colours[k], alpha=0.15, lw=0)
            ax2.set_xlabel("per-run task mean τ")
            ax2.set_ylabel("fraction of runs × tasks above τ")
            ax2.set_title("Recipes over runs (95% bands, bootstrap over runs)", fontsize=10)
            ax2.set_ylim(0, 1.02)
            ax2.grid(color="#eee", lw=0.6)
        axes[0, -1].legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
        _write(out / "profile.png", _png(fig), mask)
        plt.close(fig)
        figs.append(
            (
                "profile.png",
                "Performance profiles: the fraction of episodes scoring above each threshold (stratified "
                "bootstrap bands)" + ("; recipes: over their runs' per-task means" if recipes else ""),
            )
        )

        fig, ax = plt.subplots(figsize=(7, 1.0 + 0.45 * n))
        _interval_panel(ax, rows, colours, _poi_of, ref=0.5, bounds=(0.0, 1.0))
        ax.set_yticks(ys, labels)
        ax.set_xlabel("P(entry's episode > reference's), mean over tasks (95% CI)")
        ax.set_title(f"Probability of improvement over the reference{split_note}", fontsize=10)
        _write(out / "improvement.png", _png(fig), mask)
        plt.close(fig)
        figs.append(("improvement.png", "Probability of improvement over the reference with 95% CIs"))
    return figs


def _entry_figure(row: dict, board, protocol, path: Path, mask: int, cache: dict) -> None:
    """This entry's profiles: per task and overall over its episodes (the reference's
    overall dashed); a recipe adds its runs and the profile over runs."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    c = row["card"]
    runs = _runs_profile(c) if row["recipe"] else None
    ref = next(
        (r["public"] for _, part in board for r in part if r["name"] == REFERENCE and not r["recipe"]), None
    )
    with plt.rc_context({"text.usetex": False}):
        fig, axes = plt.subplots(1, 2 if runs else 1, figsize=(11 if runs else 6.5, 3.8), squeeze=False)
        ax = axes[0, 0]
        colours = plt.get_cmap("tab10")(np.arange(len(protocol.task_names)) % 10)
        for k, t in enumerate(protocol.task_names):
            sc = np.array([e["score"] for e in c["episodes"] if e["task"] == t], dtype=float)
            if sc.size:
                ax.plot(
                    _PROFILE_TAUS,
                    (sc[None, :] > _PROFILE_TAUS[:, None]).mean(axis=1),
                    color=colours[k],
                    lw=1,
                    label=_label(t),
                )
        prof, lo, hi = _episode_profile(c, protocol, cache)
        ax.plot(_PROFILE_TAUS, prof, color="black", lw=1.8, label="all tasks")
        ax.fill_between(_PROFILE_TAUS, lo, hi, color="black", alpha=0.12, lw=0)
        if ref is not None and ref is not c:
            ax.plot(
                _PROFILE_TAUS,
                _episode_profile(ref, protocol, cache)[0],
                color="grey",
                ls="--",
                lw=1.2,
                label="reference",
            )
        ax.set_xlabel("episode score τ")
        ax.set_ylabel("fraction of episodes with score > τ")
        ax.set_ylim(0, 1.02)
        ax.grid(color="#eee", lw=0.6)
        ax.legend(fontsize=8, frameon=False)
        ax.set_title(_label(row["name"], 60), fontsize=10)
        if runs:
            taus, p, plo, phi = runs
            ax2 = axes[0, 1]
            ax2.plot(taus, p, color="black", lw=1.8, label="over runs")
            ax2.fill_between(taus, plo, phi, color="black", alpha=0.12, lw=0)
            ax2.set_xlabel("per-run task mean τ")
            ax2.set_ylabel("fraction of runs × tasks above τ")
            ax2.set_ylim(0, 1.02)
            ax2.grid(color="#eee", lw=0.6)
            ax2.set_title("Over runs (bootstrap over runs, 95%)", fontsize=10)
        _write(path, _png(fig), mask)
        plt.close(fig)
