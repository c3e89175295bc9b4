"""The board: its rows in order (recipes, then single policies and controllers, each best
headline first, an entry's public and private cards in one row, each row's file-name slug),
the cells of a row, and the board as a terminal table and as a GitHub Markdown table."""

from __future__ import annotations

import hashlib
import math
import re
from typing import Any

from cheetah3_gym.scores.entries import MIN_RECIPE_RUNS
from cheetah3_gym.scores.report.fields import (
    _clean,
    _finite,
    _name,
    _number,
    _poi,
    _private,
    _recipe,
    _split,
)


def _board(cards: list[dict]) -> list[tuple[str, list[dict]]]:
    """[(section, rows)]: section "recipe" or "single" (present ones only), rows best
    headline first, each {"name", "public", "private", "card" (the public card, else the
    private), "rank", "slug"}."""
    rows: dict[tuple, dict] = {}
    for c in cards:
        key = (_recipe(c), _name(c))
        row = rows.setdefault(key, {"name": _name(c), "recipe": key[0], "public": None, "private": None})
        row["private" if _private(c) else "public"] = c
    for row in rows.values():
        row["card"] = row["public"] or row["private"]
    ordered = sorted(
        rows.values(),
        key=lambda r: (
            not r["recipe"],
            r["public"] is None,
            -_finite(r["card"]["overall"]["mean"]),
            r["name"],
        ),
    )
    used: set[str] = set()
    out = []
    for section, flag in (("recipe", True), ("single", False)):
        part = [r for r in ordered if r["recipe"] == flag]
        for rank, r in enumerate(part, 1):
            r["rank"] = rank
            r["slug"] = _slug(r["name"], used)
        if part:
            out.append((section, part))
    return out


_SECTION_TITLE = {
    "recipe": f"Recipes: {MIN_RECIPE_RUNS} or more training runs each (one policy per training seed)",
    "single": "Single policies and controllers: 1 run each",
}


def _ordered(cards: list[dict]) -> list[dict]:
    out = []
    for _, rows in _board(cards):
        for r in rows:
            out += [c for c in (r["public"], r["private"]) if c is not None]
    return out


_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")


def _slug(name: str, used: set[str]) -> str:
    """A file name for ``name``: itself where it is a plain name, else a sanitised stem and a
    hash of the name (and a counter when two rows would share one)."""
    if _SAFE_NAME.match(name):
        slug = name
    else:
        stem = re.sub(r"[^A-Za-z0-9_.\-]", "_", name).lstrip("._-")[:48] or "entry"
        slug = f"{stem}-{hashlib.sha256(name.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"
    base, k = slug, 2
    while slug.lower() in used:
        slug, k = f"{base}-{k}", k + 1
    used.add(slug.lower())
    return slug


def _commitments(cards: list[dict]) -> list[str]:
    return sorted({_split(c)["commitment"] for c in cards if _private(c)})


def _short(name: str, limit: int = 80) -> str:
    """A name for a table cell: clean, at most ``limit`` characters (whole on its page)."""
    s = _clean(name)
    return s if len(s) <= limit else s[: limit - 1] + "…"


def _f(x, nd=1) -> str:
    return "—" if not _number(x) or not math.isfinite(x) else f"{x:.{nd}f}"


def _pct(x) -> str:
    return "—" if not _number(x) or not math.isfinite(x) else f"{100 * x:.0f}"


def _mean_ci(s: dict) -> tuple[str, str]:
    return _f(s["mean"]), f"[{_f(s['ci_low'])}, {_f(s['ci_high'])}]"


def _success_ci(s: dict) -> tuple[str, str]:
    return f"{_pct(s['success_rate'])}%", f"[{_pct(s['success_ci_low'])}, {_pct(s['success_ci_high'])}]"


def _poi_text(p: dict | None) -> str:
    return "—" if p is None else f"{_f(p['value'], 2)} [{_f(p['ci_low'], 2)}, {_f(p['ci_high'], 2)}]"


def _runs_text(c: dict) -> str:
    n = int(c.get("n_runs", 1))
    return "1 run" if n == 1 else f"{n} runs"


def _cells(row: dict, protocol, private_cols: bool) -> dict[str, Any]:
    """The row's cells as (main, interval) pairs or strings, by column."""
    pub, prv, c = row["public"], row["private"], row["card"]
    dash = ("—", "")
    cells: dict[str, Any] = {
        "rank": str(row["rank"]),
        "name": _short(row["name"]),
        "kind": _clean(c["entry"].get("kind", "")),
        "runs": _runs_text(c),
        "mean": _mean_ci(pub["overall"]) if pub else dash,
        "success": _success_ci(pub["overall"]) if pub else dash,
    }
    if private_cols:
        cells["private_mean"] = _mean_ci(prv["overall"]) if prv else dash
        cells["private_success"] = _success_ci(prv["overall"]) if prv else dash
    cells["tasks"] = [(_mean_ci(c["tasks"][t]), _success_ci(c["tasks"][t])[0]) for t in protocol.task_names]
    cells["poi"] = _poi_text(_poi(c))
    cells["episodes"] = str(c["overall"]["episodes"])
    cells["description"] = _clean(c["entry"].get("description", ""))
    return cells


def _header(protocol, private_cols: bool) -> list[str]:
    head = ["#", "entry", "kind", "runs", "mean [95% CI]", "success [95% CI]"]
    if private_cols:
        head += ["private mean [95% CI]", "private success [95% CI]"]
    return head + list(protocol.task_names) + ["P(better than reference)", "episodes"]


def _flat(cells: dict, private_cols: bool) -> list[str]:
    def pair(p) -> str:
        return " ".join(x for x in p if x)

    out = [
        cells["rank"],
        cells["name"],
        cells["kind"],
        cells["runs"],
        pair(cells["mean"]),
        pair(cells["success"]),
    ]
    if private_cols:
        out += [pair(cells["private_mean"]), pair(cells["private_success"])]
    out += [f"{pair(m)} / {s}" for m, s in cells["tasks"]]
    return out + [cells["poi"], cells["episodes"]]


def _legend_lines(cards: list[dict]) -> list[str]:
    lines = []
    for h in _commitments(cards):
        lines.append(
            f"private split: seeds derived from a secret whose SHA-256 (the commitment) is {h}; "
            "anyone can check them once the secret is published"
        )
    return lines


def terminal_table(cards: list[dict], protocol) -> str:
    board = _board(cards)
    private_cols = any(_private(c) for c in cards)
    head = _header(protocol, private_cols)
    body = [(s, [_flat(_cells(r, protocol, private_cols), private_cols) for r in rows]) for s, rows in board]
    flat = [b for _, rows in body for b in rows]
    widths = [max([len(h)] + [len(b[i]) for b in flat]) for i, h in enumerate(head)]
    line = "  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))
    n = sum(len(rows) for _, rows in board)
    out = [
        f"leaderboard: protocol {protocol.name} (hash {protocol.hash[:12]}), {n} entries, ranked by the "
        "mean of per-task mean episode scores; task columns: mean [95% CI] / success",
        line,
        "-" * len(line),
    ]
    for section, rows in body:
        if len(body) > 1:
            out.append(f"{_SECTION_TITLE[section]}:")
        out += ["  ".join(c.ljust(w) for c, w in zip(b, widths, strict=True)).rstrip() for b in rows]
    return "\n".join(out + _legend_lines(cards))


_MD_PUNCT = re.compile(r"([\\`*_\[\]()#+!~{}])")


def _md_text(text: str) -> str:
    """``text`` as inert Markdown table-cell text: punctuation escaped, ``| < > &`` as
    entities (a table row splits on ``|`` before entities are read)."""
    s = _MD_PUNCT.sub(r"\\\1", _clean(text))
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace("|", "&#124;")


def _md_name(name: str) -> str:
    return f"`{name}`" if _SAFE_NAME.match(name) else _md_text(name)


def markdown_table(cards: list[dict], protocol) -> str:
    """The board as GitHub Markdown: one table per section (a bold title above each when
    both recipes and single runs are present), then the private split's commitment."""
    board = _board(cards)
    private_cols = any(_private(c) for c in cards)
    head = _header(protocol, private_cols)
    out = []
    for section, rows in board:
        if len(board) > 1:
            out += [f"**{_SECTION_TITLE[section]}**", ""]
        out += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        for r in rows:
            cells = _flat(_cells(r, protocol, private_cols), private_cols)
            cells[1], cells[2] = _md_name(cells[1]), _md_text(cells[2])
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    out += [f"{line}." for line in _legend_lines(cards)]
    return "\n".join(out).rstrip("\n")
