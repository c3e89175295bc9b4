"""Leaderboard reports: a terminal table, a Markdown table and a static HTML page.

Rows are each submitted name's latest card under one protocol hash (the store), or the
cards of a folder (``--cards DIR``, e.g. the committed ``scores/entries/cards/smoke``),
sorted by overall IQM. Every figure carries its 95 % interval. The probability of
improvement is recomputed against the ``reference`` row when the board has one (so every
row is compared with the same reference run), else taken from the cards.

The page (``--html DIR``) is ``DIR/index.html`` with the table (``<table
id="leaderboard">``, one ``<tr class="entry">`` per row) and four matplotlib figures
written beside it: per-task IQMs with intervals (``tasks.png``), the overall IQM and
success rate with intervals (``overall.png``), performance profiles with bands
(``profile.png``) and the probability of improvement over the reference with intervals
(``improvement.png``). Every file is written atomically.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from scores import stats
from scores.card import load_card, scores_by_task, write_bytes_atomic
from scores.entries import REFERENCE


def collect_cards(protocol, db: str | None = None, cards_dir: str | None = None) -> list[dict]:
    """The board's cards (module docstring), best overall IQM first."""
    if cards_dir is not None:
        folder = Path(cards_dir)
        if not folder.is_dir():
            raise ValueError(f"--cards {cards_dir!r}: not a folder")
        cards = []
        for p in sorted(folder.glob("*.json")):
            c = load_card(p)
            if c["protocol"]["hash"] != protocol.hash:
                raise ValueError(
                    f"{p}: scored under protocol {c['protocol']['name']} hash "
                    f"{c['protocol']['hash'][:12]}, not {protocol.name} {protocol.hash[:12]}"
                )
            c.setdefault("submission", {"name": c["entry"]["name"], "submitted_at": "", "id": None})
            cards.append(c)
    else:
        from scores.store import Store, default_db_path

        path = Path(db) if db is not None else default_db_path()
        if not path.exists():
            raise ValueError(
                f"no results store at {path}: score entries with `cheetah3 score ENTRY --submit "
                "NAME` first, or give --db PATH or --cards DIR"
            )
        with Store(path, readonly=True) as store:
            cards = store.latest(protocol.hash)
    _recompute_improvement(cards, protocol)
    cards.sort(key=lambda c: -c["overall"]["iqm"])
    return cards


def _recompute_improvement(cards: list[dict], protocol) -> None:
    ref = next((c for c in cards if c["submission"]["name"] == REFERENCE), None)
    if ref is None:
        return
    b = protocol.bootstrap
    names = protocol.task_names
    y = scores_by_task(ref["episodes"], names)
    for c in cards:
        x = scores_by_task(c["episodes"], names)
        v, lo, hi = stats.probability_of_improvement_ci(
            x, y, reps=int(b["reps"]), seed=int(b["seed"]), confidence=float(b["confidence"])
        )
        c["overall"]["probability_of_improvement"] = {
            "value": v,
            "ci_low": lo,
            "ci_high": hi,
            "reference": {"name": REFERENCE, "id": ref["submission"].get("id")},
        }


def _f(x, nd=1) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _interval(t: dict) -> str:
    return f"{_f(t['iqm'])} [{_f(t['ci_low'])}, {_f(t['ci_high'])}]"


def _rows(cards: list[dict], protocol) -> list[dict[str, Any]]:
    rows = []
    for rank, c in enumerate(cards, 1):
        o = c["overall"]
        poi = o.get("probability_of_improvement")
        rows.append(
            {
                "rank": rank,
                "name": c["submission"]["name"],
                "kind": c["entry"]["kind"],
                "iqm": f"{_f(o['iqm'])} [{_f(o['ci_low'])}, {_f(o['ci_high'])}]",
                "success": f"{100 * o['success_rate']:.0f}% [{100 * o['success_ci_low']:.0f}, "
                f"{100 * o['success_ci_high']:.0f}]",
                "tasks": [_interval(c["tasks"][t]) for t in protocol.task_names],
                "poi": "—"
                if poi is None
                else f"{poi['value']:.2f} [{poi['ci_low']:.2f}, {poi['ci_high']:.2f}]",
                "episodes": o["episodes"],
                "description": c["entry"].get("description", ""),
            }
        )
    return rows


def _header(protocol) -> list[str]:
    return (
        ["#", "entry", "kind", "IQM [95% CI]", "success [95% CI]"]
        + [f"{t}" for t in protocol.task_names]
        + ["P(better than reference)", "episodes"]
    )


def _cells(r) -> list[str]:
    return [
        str(r["rank"]),
        r["name"],
        r["kind"],
        r["iqm"],
        r["success"],
        *r["tasks"],
        r["poi"],
        str(r["episodes"]),
    ]


def terminal_table(cards: list[dict], protocol) -> str:
    head = _header(protocol)
    body = [_cells(r) for r in _rows(cards, protocol)]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    line = "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=False))
    out = [
        f"leaderboard: protocol {protocol.name} (hash {protocol.hash[:12]}), {len(cards)} entries; "
        "task columns: IQM [95% CI]",
        line,
        "-" * len(line),
    ]
    out += ["  ".join(c.ljust(w) for c, w in zip(b, widths, strict=False)) for b in body]
    return "\n".join(out)


def markdown_table(cards: list[dict], protocol) -> str:
    head = _header(protocol)
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in _rows(cards, protocol):
        cells = _cells(r)
        cells[1] = f"`{cells[1]}`"
        out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(out)


def _save(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    write_bytes_atomic(path, buf.getvalue())


def _figures(cards: list[dict], protocol, out: Path) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    names = [c["submission"]["name"] for c in cards]
    colours = plt.get_cmap("tab10")(np.arange(len(cards)) % 10)
    tasks = protocol.task_names
    figs = []

    fig, ax = plt.subplots(figsize=(2.2 + 1.6 * len(tasks), 3.6))
    width = 0.8 / max(1, len(cards))
    for k, c in enumerate(cards):
        x = np.arange(len(tasks)) + (k - (len(cards) - 1) / 2) * width
        v = np.array([c["tasks"][t]["iqm"] for t in tasks])
        lo = np.array([c["tasks"][t]["ci_low"] for t in tasks])
        hi = np.array([c["tasks"][t]["ci_high"] for t in tasks])
        ax.bar(x, v, width, color=colours[k], label=names[k])
        ax.errorbar(x, v, yerr=[v - lo, hi - v], fmt="none", ecolor="black", capsize=3, lw=1)
    ax.set_xticks(np.arange(len(tasks)), tasks)
    ax.set_ylim(0, 100)
    ax.set_ylabel("episode score IQM (95% CI)")
    ax.legend(
        fontsize=8, ncol=min(len(cards), 5), loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False
    )
    ax.set_title(f"Per-task IQM, protocol {protocol.name}")
    _save(fig, out / "tasks.png")
    plt.close(fig)
    figs.append(
        ("tasks.png", "Per-task interquartile mean of episode scores with 95% stratified-bootstrap CIs")
    )

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 0.6 + 0.45 * len(cards)), sharey=True)
    y = np.arange(len(cards))[::-1]
    for k, c in enumerate(cards):
        o = c["overall"]
        a1.errorbar(
            o["iqm"],
            y[k],
            xerr=[[o["iqm"] - o["ci_low"]], [o["ci_high"] - o["iqm"]]],
            fmt="o",
            color=colours[k],
            capsize=4,
        )
        sr = 100 * o["success_rate"]
        a2.errorbar(
            sr,
            y[k],
            xerr=[[sr - 100 * o["success_ci_low"]], [100 * o["success_ci_high"] - sr]],
            fmt="s",
            color=colours[k],
            capsize=4,
        )
    a1.set_yticks(y, names)
    a1.set_xlim(0, 100)
    a2.set_xlim(0, 100)
    a1.set_xlabel("overall IQM (95% CI)")
    a2.set_xlabel("success rate, % (95% Wilson CI)")
    _save(fig, out / "overall.png")
    plt.close(fig)
    figs.append(("overall.png", "Overall IQM and success rate with 95% intervals"))

    fig, ax = plt.subplots(figsize=(6, 3.8))
    taus = np.linspace(0, 100, 101)
    b = protocol.bootstrap
    for k, c in enumerate(cards):
        prof, lo, hi = stats.performance_profile(
            scores_by_task(c["episodes"], tasks), taus, reps=min(int(b["reps"]), 1000), seed=int(b["seed"])
        )
        ax.plot(taus, prof, color=colours[k], label=names[k])
        ax.fill_between(taus, lo, hi, color=colours[k], alpha=0.2)
    ax.set_xlabel("episode score τ")
    ax.set_ylabel("fraction of episodes with score > τ")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    ax.set_title("Performance profiles (95% bands)")
    _save(fig, out / "profile.png")
    plt.close(fig)
    figs.append(("profile.png", "Performance profiles: fraction of episodes scoring above each threshold"))

    fig, ax = plt.subplots(figsize=(6, 0.6 + 0.45 * len(cards)))
    for k, c in enumerate(cards):
        poi = c["overall"].get("probability_of_improvement")
        if poi is None:
            continue
        ax.errorbar(
            poi["value"],
            y[k],
            xerr=[[poi["value"] - poi["ci_low"]], [poi["ci_high"] - poi["value"]]],
            fmt="o",
            color=colours[k],
            capsize=4,
        )
    ax.axvline(0.5, color="grey", ls="--", lw=1)
    ax.set_yticks(y, names)
    ax.set_xlim(0, 1)
    ax.set_xlabel("P(entry > reference) (95% CI)")
    ax.set_title("Probability of improvement over the reference")
    _save(fig, out / "improvement.png")
    plt.close(fig)
    figs.append(("improvement.png", "Probability of improvement over the reference with 95% CIs"))
    return figs


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>cheetah3-gym leaderboard: protocol {protocol}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; font-size: 0.9em; }}
th, td {{ border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: right; white-space: nowrap; }}
td.desc {{ white-space: normal; min-width: 20em; }}
td.name, td.kind, td.desc {{ text-align: left; }}
th {{ background: #eee; }}
figure {{ display: inline-block; margin: 1em; vertical-align: top; }}
figcaption {{ font-size: 0.85em; max-width: 36em; }}
</style></head>
<body>
<h1>cheetah3-gym leaderboard</h1>
<p>Protocol <code>{protocol}</code> (version {version}, hash <code>{hash}</code>), {n} entries.
Scores per episode are in [0, 100]; IQM is the interquartile mean over all episodes with its
95% stratified-bootstrap confidence interval; success rates carry 95% Wilson intervals; the
probability of improvement compares each entry's episodes with the reference's.</p>
<table id="leaderboard">
<thead><tr>{head}</tr></thead>
<tbody>
{rows}
</tbody></table>
{figures}
<script>
// Marks the page when every figure has loaded (the browser test reads it).
window.addEventListener("load", function () {{
  var imgs = document.querySelectorAll("img");
  var ok = Array.prototype.every.call(imgs, function (i) {{ return i.complete && i.naturalWidth > 0; }});
  document.body.setAttribute("data-figures-loaded", ok ? imgs.length : "no");
}});
</script>
</body></html>
"""


def write_html(cards: list[dict], protocol, folder: str | Path) -> Path:
    """Write the page and its figures into ``folder``; returns the page's path."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    if not cards:
        raise ValueError(f"no entries under protocol {protocol.name}: nothing to draw")
    figs = _figures(cards, protocol, out)
    head = "".join(f"<th>{html.escape(h)}</th>" for h in _header(protocol) + ["description"])
    rows = []
    for r in _rows(cards, protocol):
        cells = _cells(r)
        tds = [
            f"<td>{html.escape(cells[0])}</td>",
            f'<td class="name">{html.escape(cells[1])}</td>',
            f'<td class="kind">{html.escape(cells[2])}</td>',
        ]
        tds += [f"<td>{html.escape(c)}</td>" for c in cells[3:]]
        tds.append(f'<td class="desc">{html.escape(r["description"])}</td>')
        rows.append(f'<tr class="entry" data-entry="{html.escape(r["name"])}">' + "".join(tds) + "</tr>")
    figures = "\n".join(
        f'<figure><img src="{f}" alt="{html.escape(cap)}"><figcaption>{html.escape(cap)}'
        "</figcaption></figure>"
        for f, cap in figs
    )
    page = _PAGE.format(
        protocol=html.escape(protocol.name),
        version=protocol.version,
        hash=protocol.hash,
        n=len(cards),
        head=head,
        rows="\n".join(rows),
        figures=figures,
    )
    path = out / "index.html"
    write_bytes_atomic(path, page.encode())
    write_bytes_atomic(
        out / "leaderboard.json",
        json.dumps(
            [
                {"name": r["name"], "kind": r["kind"], "overall": c["overall"], "tasks": c["tasks"]}
                for r, c in zip(_rows(cards, protocol), cards, strict=False)
            ],
            indent=1,
            sort_keys=True,
        ).encode(),
    )
    return path
