"""Leaderboard reports: a terminal table, a Markdown table and a static HTML site.

Rows are each entry's card under one protocol hash: each submitted name's latest card in
the store, or the cards of a folder (``--cards DIR``, e.g. the committed
``scores/entries/cards/v1``, with its private-split sibling ``DIR-private`` when there is
one: the layout of :func:`scores.card.card_dir`). Cards of format 1 are rebuilt in format 2
from their own episodes (:func:`scores.card.upgrade_card`). The board ranks by the
headline, ``overall["mean"]``: the mean of the per-task mean episode scores, with its 95 %
stratified-bootstrap interval. Recipe rows (kind ``recipe``, at least
:data:`scores.entries.MIN_RECIPE_RUNS` training runs) form their own section above the
single policies and controllers (labelled "1 run"), each ranked on its own. The public
and private cards of an entry share its row: the private split's mean and success rate
beside the public ones, and the page names the private split's commitment (the SHA-256 of
the secret); an entry with only a private card ranks after those with a public one, its
task cells its private card's. The probability of improvement is recomputed against the ``reference`` row of
the same split (so every row is compared with the same reference run): per task the
Mann–Whitney statistic over the two entries' episodes, overall its mean over tasks, with
the cards' seeds (:func:`scores.stats.probability_of_improvement_ci`); without a reference
row the cards' own values stand.

Text from a card (names, kinds, descriptions, sidecars) is a submitter's: control
characters are removed (:func:`scores.safety.clean_text`) and lone surrogates replaced;
Markdown cells carry it as code (safe names) or with ``|``, ``<``, ``>``, ``&`` as entities
and Markdown punctuation escaped, so it cannot forge a row; HTML escapes it; figure labels
escape ``$`` and draw with ``text.usetex`` off, so no name reaches mathtext or TeX. A card
that lacks a field the board reads is refused with one line naming the file and the field.

The site (``--html DIR``), offline (no external loads):

* ``index.html``: the table (``<table id="leaderboard">``, one ``<tr class="entry">`` per
  row, the description wrapping in its column) and the figures beside it: per-task mean
  scores and success rates with intervals (``tasks.png``), overall mean and success rate
  (``overall.png``), both on axes zoomed to the data so differences show; performance
  profiles (``profile.png``: every row's score distribution over episodes with bands, and
  for recipes over runs); the probability of improvement (``improvement.png``);
* ``entries/SLUG.html``, one page per entry: its card summary, per-task aggregates, a
  recipe's runs, its performance profile (``entries/SLUG.png``), sidecar, provenance
  (versions, CPU) and every episode (index, seed or "private", score, success, failure);
* ``cards/SLUG.json`` (``cards/SLUG-private.json``): each card as read, linked from both
  pages; ``leaderboard.json``: the rows' aggregates.

SLUG is the entry name where it is a plain file name, else a sanitised name with a hash.
Every file is written atomically and made readable by others (mode 0644 less the umask).
"""

from __future__ import annotations

import hashlib
import html
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from cheetah3_gym.files import write_atomic
from cheetah3_gym.scores import stats
from cheetah3_gym.scores.card import (
    CARD_FORMAT,
    PUBLIC_SPLIT,
    load_card,
    scores_by_task,
    upgrade_card,
)
from cheetah3_gym.scores.entries import MIN_RECIPE_RUNS, REFERENCE
from cheetah3_gym.scores.safety import clean_text


def collect_cards(protocol, db: str | None = None, cards_dir: str | None = None) -> list[dict]:
    """The board's cards (module docstring): recipes, then single policies and controllers,
    each best headline first, an entry's private card right after its public one."""
    if cards_dir is not None:
        folder = Path(cards_dir)
        if not folder.is_dir():
            raise ValueError(f"--cards {_clean(cards_dir)!r}: not a folder")
        folders = [folder]
        private = folder.resolve().with_name(folder.resolve().name + "-private")
        if not folder.resolve().name.endswith("-private") and private.is_dir():
            folders.append(private)
        cards = [_read_card(p, protocol) for d in folders for p in sorted(d.glob("*.json"))]
    else:
        from cheetah3_gym.scores.store import Store, default_db_path

        path = Path(db) if db is not None else default_db_path()
        if not path.exists():
            raise ValueError(
                f"no results store at {path}: score entries with `cheetah3 score ENTRY --submit "
                "NAME` first, or give --db PATH or --cards DIR"
            )
        with Store(path, readonly=True) as store:
            cards = store.latest(protocol.hash)
        cards = [_stored_card(c, protocol) for c in cards]
    _check_unique(cards)
    _recompute_improvement(cards, protocol)
    return _ordered(cards)


_SURROGATE = re.compile("[\ud800-\udfff]")


def _clean(text: Any) -> str:
    """A submitter's text made safe to show: a string (lone surrogates replaced) without
    control characters, on one line."""
    s = text if isinstance(text, str) else str(text)
    return clean_text(_SURROGATE.sub("\ufffd", s))


_SUMMARY = ("mean", "ci_low", "ci_high", "success_rate", "success_ci_low", "success_ci_high", "episodes")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check_card(c: dict, protocol, where: str) -> None:
    """Refuse (one line) a card that lacks what the board reads, naming the field."""

    def bad(field: str, value, expected: str):
        raise ValueError(f"{where}: {field} = {_clean(repr(value))[:60]}: expected {expected}")

    e = c.get("entry")
    if not isinstance(e, dict):
        bad("entry", e, "an object")
    if not isinstance(e.get("name"), str) or not e["name"].strip():
        bad("entry.name", e.get("name"), "a non-empty string")
    for k in ("kind", "description"):
        if not isinstance(e.get(k, ""), str):
            bad(f"entry.{k}", e.get(k), "a string")
    tasks = c.get("tasks")
    if not isinstance(tasks, dict):
        bad("tasks", tasks, "an object with one entry per task")
    for field, s in [("overall", c.get("overall"))] + [
        (f"tasks.{t}", tasks.get(t)) for t in protocol.task_names
    ]:
        if not isinstance(s, dict):
            bad(field, s, "an object of aggregates")
        for k in _SUMMARY:
            if not _number(s.get(k)):
                bad(f"{field}.{k}", s.get(k), "a number")
    eps = c.get("episodes")
    if not isinstance(eps, list) or not eps:
        bad("episodes", eps, "a list of episodes")
    for i, ep in enumerate(eps):
        if (
            not isinstance(ep, dict)
            or ep.get("task") not in protocol.task_names
            or not _number(ep.get("score"))
        ):
            bad(f"episodes[{i}]", ep, "an episode of a protocol task with a numeric score")
    missing = set(protocol.task_names) - {ep["task"] for ep in eps}
    if missing:
        bad("episodes", f"none of task {sorted(missing)[0]}", "at least one episode of every task")
    if not isinstance(c.get("n_runs", 1), int) or c.get("n_runs", 1) < 1:
        bad("n_runs", c.get("n_runs"), "a positive integer")
    split = c.get("split", PUBLIC_SPLIT)
    if not isinstance(split, dict) or split.get("kind") not in ("public", "private"):
        bad("split", split, '{"kind": "public"} or a private split')
    if split["kind"] == "private" and not _HEX64.match(str(split.get("commitment"))):
        bad("split.commitment", split.get("commitment"), "the secret's SHA-256, 64 hex digits")


def _read_card(path: Path, protocol) -> dict:
    where = _clean(str(path))
    try:
        c = load_card(path)
        p = c["protocol"]
        if p["hash"] != protocol.hash:
            raise ValueError(
                f"{where}: scored under protocol {_clean(p['name'])} hash {_clean(p['hash'])[:12]}, "
                f"not {protocol.name} {protocol.hash[:12]}"
            )
        _check_card(c, protocol, where)
    except ValueError as e:
        raise ValueError(_clean(str(e))) from None
    except (KeyError, TypeError, AttributeError, IndexError) as e:
        raise ValueError(f"{where}: not a score card ({type(e).__name__}: {_clean(e)[:60]})") from None
    c["submission"] = {"name": c["entry"]["name"], "submitted_at": "", "id": None}
    return c


def _stored_card(c: dict, protocol) -> dict:
    """A card from the store in format 2 (format 1 rebuilt from its episodes), checked."""
    sub = c.get("submission", {})
    where = f"the store's entry {_clean(sub.get('name'))!r} (id {sub.get('id')})"
    try:
        if c.get("format") != CARD_FORMAT:
            c = upgrade_card(c, protocol)
        _check_card(c, protocol, where)
    except ValueError as e:
        raise ValueError(_clean(str(e))) from None
    except (KeyError, TypeError, AttributeError, IndexError) as e:
        raise ValueError(f"{where}: not a score card ({type(e).__name__}: {_clean(e)[:60]})") from None
    c["submission"] = sub
    return c


def _name(c: dict) -> str:
    return (c.get("submission") or {}).get("name") or c["entry"]["name"]


def _split(c: dict) -> dict:
    return c.get("split") or PUBLIC_SPLIT


def _private(c: dict) -> bool:
    return _split(c).get("kind") == "private"


def _recipe(c: dict) -> bool:
    return c["entry"].get("kind") == "recipe" and int(c.get("n_runs", 1)) >= MIN_RECIPE_RUNS


def _check_unique(cards: list[dict]) -> None:
    seen = {}
    for c in cards:
        key = (_recipe(c), _name(c), _private(c))
        if key in seen:
            raise ValueError(
                f"two {'private' if key[2] else 'public'} cards of entry {_clean(key[1])!r}: "
                "expected one card per entry and split"
            )
        seen[key] = c


def _recompute_improvement(cards: list[dict], protocol) -> None:
    """Each card's probability of improvement over the reference card of its split, per
    task and overall, into ``card["board"]`` (the card itself stays as read)."""
    b = protocol.bootstrap
    reps, seed, conf = int(b["reps"]), int(b["seed"]), float(b["confidence"])
    names = protocol.task_names
    groups: dict[str, list[dict]] = {}
    for c in cards:
        groups.setdefault(json.dumps(_split(c), sort_keys=True), []).append(c)
    for group in groups.values():
        ref = next((c for c in group if _name(c) == REFERENCE and not _recipe(c)), None)
        if ref is None:
            continue
        y = scores_by_task(ref["episodes"], names)
        for c in group:
            x = scores_by_task(c["episodes"], names)
            tasks = {}
            for k, t in enumerate(names):
                v, lo, hi = stats.probability_of_improvement_ci(
                    [x[k]], [y[k]], reps=reps, seed=seed + 1 + k, confidence=conf
                )
                tasks[t] = {"value": v, "ci_low": lo, "ci_high": hi}
            v, lo, hi = stats.probability_of_improvement_ci(x, y, reps=reps, seed=seed, confidence=conf)
            ref_id = (ref.get("submission") or {}).get("id")
            c["board"] = {
                "probability_of_improvement": {
                    "value": v,
                    "ci_low": lo,
                    "ci_high": hi,
                    "reference": {"name": REFERENCE, "id": ref_id},
                },
                "tasks": tasks,
            }


def _poi(c: dict, task: str | None = None) -> dict | None:
    board = c.get("board")
    if board is not None:
        return board["probability_of_improvement"] if task is None else board["tasks"][task]
    src = c["overall"] if task is None else c["tasks"][task]
    return src.get("probability_of_improvement")


def _finite(x, default: float = -math.inf) -> float:
    return float(x) if _number(x) and math.isfinite(x) else default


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


# ----------------------------------------------------------------------------- the site


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write(path: Path, data: bytes, mask: int) -> None:
    """Atomic write, then mode 0644 less the umask."""
    write_atomic(path, data)
    os.chmod(path, 0o644 & ~mask)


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


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1400px; padding: 0 1em;
       color: #222; line-height: 1.4; }
.wrap { overflow-x: auto; max-width: 100%; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; text-align: right; vertical-align: top; }
th { background: #eee; text-align: center; }
td.num { white-space: nowrap; }
td.name, td.kind, td.desc, td.text, th.text { text-align: left; }
td.name { min-width: 8em; max-width: 16em; overflow-wrap: anywhere; }
td.desc { min-width: 12em; }
div.desc { max-width: 26em; overflow-wrap: anywhere; white-space: normal; }
tr.section th { text-align: left; background: #f6f6f6; font-weight: 600; }
small { color: #555; }
pre { background: #f7f7f7; padding: 0.6em; max-width: 100%; overflow-x: auto; white-space: pre-wrap;
      overflow-wrap: anywhere; font-size: 0.8em; }
figure { display: inline-block; margin: 1em 1em 1em 0; vertical-align: top; max-width: 100%; }
figure img { max-width: 100%; height: auto; }
figcaption { font-size: 0.85em; max-width: 40em; }
code { overflow-wrap: anywhere; }
div.grid { display: flex; flex-wrap: wrap; gap: 0 2em; align-items: flex-start; }
summary { cursor: pointer; font-weight: 600; }
"""

_SCRIPT = """<script>
// Marks the page when every figure has loaded and whether every table fits the window
// (the browser test reads both).
window.addEventListener("load", function () {
  var imgs = document.querySelectorAll("img");
  var ok = Array.prototype.every.call(imgs, function (i) { return i.complete && i.naturalWidth > 0; });
  document.body.setAttribute("data-figures-loaded", ok ? imgs.length : "no");
  var width = document.documentElement.clientWidth;
  var fits = Array.prototype.every.call(document.querySelectorAll("table"), function (t) {
    return t.getBoundingClientRect().right <= width + 1;
  });
  document.body.setAttribute("data-tables-fit", fits ? "yes" : "no");
});
</script>"""


def _page(title: str, body: str) -> bytes:
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style></head>\n<body>\n{body}\n{_SCRIPT}\n"
        "</body></html>\n"
    ).encode()


def _e(text) -> str:
    return html.escape(_clean(text), quote=True)


def _e_name(name: str) -> str:
    """An entry name for HTML, with a soft break after each ``_`` (where a long name wraps)."""
    return _e(name).replace("_", "_<wbr>")


def _two(pair) -> str:
    main, ci = pair
    return f"{html.escape(main)}<br><small>{html.escape(ci)}</small>" if ci else html.escape(main)


def _html_rows(board, protocol, private_cols: bool, ncols: int) -> str:
    out = []
    for section, rows in board:
        if len(board) > 1:
            out.append(
                f'<tr class="section"><th colspan="{ncols}">{html.escape(_SECTION_TITLE[section])}</th></tr>'
            )
        for r in rows:
            c = _cells(r, protocol, private_cols)
            tds = [
                f'<td class="num">{c["rank"]}</td>',
                f'<td class="name"><a href="entries/{r["slug"]}.html">{_e_name(_short(r["name"]))}</a></td>',
                f'<td class="kind">{_e(c["kind"])}</td>',
                f'<td class="num">{c["runs"]}</td>',
                f'<td class="num">{_two(c["mean"])}</td>',
                f'<td class="num">{_two(c["success"])}</td>',
            ]
            if private_cols:
                prv = f"{_two(c['private_mean'])}<br>{_two(c['private_success'])}" if r["private"] else "—"
                tds.append(f'<td class="num">{prv}</td>')
            tds += [f'<td class="num">{_two(m)}<br>{html.escape(s)}</td>' for m, s in c["tasks"]]
            tds += [
                f'<td class="num">{html.escape(c["poi"])}</td>',
                f'<td class="num">{c["episodes"]}</td>',
                f'<td class="desc"><div class="desc">{_e(c["description"])}</div></td>',
            ]
            out.append(f'<tr class="entry" data-entry="{_e(r["name"])}">' + "".join(tds) + "</tr>")
    return "\n".join(out)


def _card_json(c: dict) -> bytes:
    """The card as read (format 2), without what the board added."""
    d = {k: v for k, v in c.items() if k not in ("submission", "board")}
    return (json.dumps(d, indent=1, sort_keys=True, ensure_ascii=True) + "\n").encode()


def _card_file(row: dict, split: str) -> str:
    return f"{row['slug']}{'-private' if split == 'private' else ''}.json"


def _split_words(c: dict) -> str:
    s = _split(c)
    if s.get("kind") != "private":
        return "public seeds (listed in the protocol)"
    return (
        f"private split ({html.escape(_clean(s.get('scheme', '')))}): seeds derived from a secret; "
        f"commitment (SHA-256 of the secret) <code>{html.escape(s['commitment'])}</code>"
    )


def _summary_table(c: dict, protocol) -> str:
    head = [
        "",
        "mean [95% CI]",
        "success [95% CI]",
        "IQM (informational)",
        "P(better than reference)",
        "episodes",
        "failures",
    ]
    rows = []
    for name, s, p in [(t, c["tasks"][t], _poi(c, t)) for t in protocol.task_names] + [
        ("overall", c["overall"], _poi(c))
    ]:
        rows.append(
            "<tr>"
            + f'<td class="text">{html.escape(name)}</td>'
            + f'<td class="num">{html.escape(" ".join(_mean_ci(s)))}</td>'
            + f'<td class="num">{html.escape(" ".join(_success_ci(s)))}</td>'
            + f'<td class="num">{_f(s.get("iqm"))}</td>'
            + f'<td class="num">{html.escape(_poi_text(p))}</td>'
            + f'<td class="num">{_f(s.get("episodes"), 0)}</td>'
            + f'<td class="num">{_f(s.get("failures"), 0)}</td>'
            + "</tr>"
        )
    return (
        '<div class="wrap"><table class="summary"><thead><tr>'
        + "".join(f"<th>{html.escape(h)}</th>" for h in head)
        + "</tr></thead><tbody>"
        + "".join(rows)
        + "</tbody></table></div>"
    )


def _runs_table(c: dict, protocol) -> str:
    runs = c.get("runs")
    if not isinstance(runs, dict) or not isinstance(runs.get("per_run"), list):
        return ""
    head = ["run", *protocol.task_names, "mean", "success"]
    rows = []
    for r in runs["per_run"]:
        if not isinstance(r, dict):
            continue
        t = r.get("tasks") if isinstance(r.get("tasks"), dict) else {}
        rows.append(
            f'<tr><td class="text">{_e(r.get("name", ""))}</td>'
            + "".join(f'<td class="num">{_f(t.get(k))}</td>' for k in protocol.task_names)
            + f'<td class="num">{_f(r.get("mean"))}</td>'
            + f'<td class="num">{_pct(r.get("success_rate"))}%</td></tr>'
        )
    iqm = runs.get("iqm") if isinstance(runs.get("iqm"), dict) else {}
    return (
        f"<h2>Runs ({_f(runs.get('n'), 0)})</h2>\n<p>IQM over runs × tasks of the per-run task means: "
        f"<b>{_f(iqm.get('value'))}</b> [{_f(iqm.get('ci_low'))}, {_f(iqm.get('ci_high'))}] (95%, stratified "
        "bootstrap over runs).</p>\n"
        '<div class="wrap"><table class="runs"><thead><tr>'
        + "".join(f"<th>{html.escape(h)}</th>" for h in head)
        + "</tr></thead><tbody>"
        + "".join(rows)
        + "</tbody></table></div>"
    )


def _provenance_html(c: dict) -> str:
    prov = c.get("provenance")
    if not isinstance(prov, dict):
        return "<p>Not recorded.</p>"
    if prov.get("recorded") is False:
        return f"<p>{_e(prov.get('note', 'not recorded'))}</p>"
    rows = []
    if "python" in prov:
        impl = prov.get("python_implementation")
        rows.append(("Python", f"{prov.get('python')}" + (f" ({impl})" if impl else "")))
    pk = prov.get("packages")
    if isinstance(pk, dict):
        rows += [(k, v) for k, v in pk.items()]
    cpu = prov.get("cpu") if isinstance(prov.get("cpu"), dict) else {}
    if cpu:
        rows.append(("CPU", f"{cpu.get('model', '')} ({cpu.get('machine', '')})"))
        if isinstance(cpu.get("flags"), list):
            rows.append(("CPU features", " ".join(map(str, cpu["flags"]))))
        nb = cpu.get("numba") if isinstance(cpu.get("numba"), dict) else {}
        if nb:
            rows.append(("numba host CPU", nb.get("host_cpu_name", "")))
        npd = cpu.get("numpy") if isinstance(cpu.get("numpy"), dict) else {}
        if isinstance(npd.get("features"), list):
            rows.append(("NumPy CPU dispatch", " ".join(map(str, npd["features"]))))
    plat = prov.get("platform")
    if isinstance(plat, dict):
        rows.append(("platform", " ".join(str(v) for v in plat.values())))
    body = "".join(f'<tr><td class="text">{_e(k)}</td><td class="text">{_e(v)}</td></tr>' for k, v in rows)
    note = f"<p><small>{_e(prov['bit_exact'])}</small></p>" if isinstance(prov.get("bit_exact"), str) else ""
    return f'<div class="wrap"><table class="provenance"><tbody>{body}</tbody></table></div>{note}'


def _episodes_html(c: dict, protocol) -> str:
    recipe = c["entry"].get("kind") == "recipe"
    out = []
    for t in protocol.task_names:
        eps = [e for e in c["episodes"] if e["task"] == t]
        head = (["run"] if recipe else []) + ["index", "seed", "score", "success", "failure"]
        rows = []
        for e in eps:
            seed = e.get("seed")
            cells = ([_f(e.get("run", 0), 0)] if recipe else []) + [
                _f(e.get("index"), 0),
                "private" if seed is None else _e(seed),
                _f(e["score"]),
                "yes" if e.get("success") else "no",
            ]
            fail = e.get("failure")
            rows.append(
                "<tr>"
                + "".join(f'<td class="num">{x}</td>' for x in cells)
                + f'<td class="text">{"" if fail is None else _e(fail)}</td></tr>'
            )
        out.append(
            f"<div><h3>{html.escape(t)} ({len(eps)} episodes)</h3>\n"
            f'<table class="episodes" data-task="{html.escape(t)}"><thead><tr>'
            + "".join(f"<th>{h}</th>" for h in head)
            + "</tr></thead><tbody>"
            + "".join(rows)
            + "</tbody></table></div>"
        )
    return '<div class="grid">' + "\n".join(out) + "</div>"


def _entry_page(row: dict, protocol, figure: str) -> bytes:
    c = row["card"]
    e = c["entry"]
    links = " · ".join(
        f'<a href="../cards/{html.escape(_card_file(row, s))}">{s} card (JSON)</a>'
        for s in ("public", "private")
        if row[s] is not None
    )
    sections = []
    for s in ("public", "private"):
        card = row[s]
        if card is None:
            continue
        sections.append(
            f"<h2>{'Public' if s == 'public' else 'Private'} split</h2>\n<p>{_split_words(card)}.</p>\n"
            + _summary_table(card, protocol)
        )
    sidecar = e.get("sidecar")
    recipe = e.get("recipe")
    extra = ""
    if recipe is not None:
        extra += (
            f"<h2>Recipe</h2>\n<details><summary>the recipe</summary><pre>{_e_json(recipe)}</pre></details>\n"
        )
    if isinstance(e.get("runs"), list):
        extra += (
            "<h2>Runs' files</h2>\n<details><summary>names, SHA-256 and sidecars</summary><pre>"
            + _e_json(e["runs"])
            + "</pre></details>\n"
        )
    section = _SECTION_TITLE["recipe" if row["recipe"] else "single"].split(":")[0].lower()
    facts = [
        ("kind", f"{_e(e.get('kind', ''))} ({_runs_text(c)})"),
        ("author", _e(e.get("author", "")) or "—"),
        ("file SHA-256", f"<code>{_e(e.get('file_sha256', ''))}</code>"),
        ("environment keywords", f"<code>{_e_json(e.get('env_kwargs', {}), None)}</code>"),
        (
            "protocol",
            f"{html.escape(protocol.name)} (version {html.escape(str(protocol.version))}, hash "
            f"<code>{html.escape(protocol.hash)}</code>)",
        ),
        ("rank", f"{row['rank']} among {section}"),
    ]
    facts_html = "".join(f'<tr><td class="text">{k}</td><td class="text">{v}</td></tr>' for k, v in facts)
    over_runs = "; right: over runs" if row["recipe"] and _runs_profile(c) else ""
    episodes = "".join(
        f"<h2>Episodes{'' if row['private'] is None else ', ' + s + ' split'}</h2>\n"
        + _episodes_html(row[s], protocol)
        for s in ("public", "private")
        if row[s] is not None
    )
    if sidecar is not None:
        sidecar_html = f"<details><summary>the sidecar JSON</summary><pre>{_e_json(sidecar)}</pre></details>"
    elif isinstance(e.get("runs"), list):
        sidecar_html = "<p>One per run: under the runs' files above.</p>"
    else:
        sidecar_html = "<p>None (not an ONNX submission).</p>"
    body = f"""<p><a href="../index.html">← leaderboard</a> · {links}</p>
<h1>{_e(row["name"])}</h1>
<p>{_e(e.get("description", ""))}</p>
<div class="wrap"><table class="facts"><tbody>{facts_html}</tbody></table></div>
{"".join(sections)}
{_runs_table(c, protocol)}
<figure><img src="{html.escape(figure)}" alt="performance profile of this entry"><figcaption>Performance
profile: the fraction of episodes scoring above each threshold, per task and over all tasks (95%
stratified-bootstrap band; dashed: the reference){over_runs}.</figcaption></figure>
{extra}<h2>Sidecar</h2>
{sidecar_html}
<h2>Provenance</h2>
{_provenance_html(c)}
{episodes}
"""
    return _page(f"{_clean(row['name'])}: cheetah3-gym leaderboard entry", body)


def _e_json(value, indent: int | None = 1) -> str:
    return html.escape(
        _clean_json_text(json.dumps(value, indent=indent, sort_keys=True, ensure_ascii=False, default=str))
    )


def _clean_json_text(text: str) -> str:
    # Keep the newlines of the indentation; clean each line.
    return "\n".join(_clean(line) for line in text.split("\n"))


def write_html(cards: list[dict], protocol, folder: str | Path) -> Path:
    """Write the site (module docstring) into ``folder``; returns the page's path."""
    out = Path(folder)
    if not cards:
        raise ValueError(f"no entries under protocol {protocol.name}: nothing to draw")
    out.mkdir(parents=True, exist_ok=True)
    mask = _umask()
    board = _board(cards)
    cache: dict = {}
    figs = _figures(board, protocol, out, mask, cache)
    private_cols = any(_private(c) for c in cards)
    head = _header(protocol, private_cols)
    if private_cols:
        head = head[:6] + ["private split: mean [95% CI], success [95% CI]"] + head[8:]
    head = head + ["description"]
    n = sum(len(rows) for _, rows in board)
    commit = "".join(f"<li><code>{html.escape(h)}</code></li>" for h in _commitments(cards))
    private_note = (
        "<p>Private split: the seeds of these cards are derived from a secret the leaderboard's keeper "
        "holds (HMAC-SHA256 of the secret, the protocol, the task and the episode index), so nobody has "
        f"tuned on them. Commitment (SHA-256 of the secret):</p><ul>{commit}</ul>"
        if commit
        else ""
    )
    figures = "\n".join(
        f'<figure><img src="{f}" alt="{html.escape(cap)}">'
        f"<figcaption>{html.escape(cap)}</figcaption></figure>"
        for f, cap in figs
    )
    body = f"""<h1>cheetah3-gym leaderboard</h1>
<p>Protocol <code>{html.escape(protocol.name)}</code> (version {html.escape(str(protocol.version))}, hash
<code>{html.escape(protocol.hash)}</code>), {n} entries. Episode scores are in [0, 100]. Rows rank by the
<b>mean of the per-task mean episode scores</b> (every task weighs the same and every episode counts, so a
fall always costs), with its 95% stratified-bootstrap interval; success rates carry 95% Wilson intervals;
task cells give the mean score, its interval and the success rate; the probability of improvement compares
each entry's episodes with the reference's, per task (Mann–Whitney) and averaged over tasks. Recipes group
one policy per training seed; a single policy is one training run. Each entry links to its page (card,
sidecar, versions, every episode) and its JSON card.</p>
{private_note}
<div class="wrap"><table id="leaderboard">
<thead><tr>{"".join(f"<th>{html.escape(h)}</th>" for h in head)}</tr></thead>
<tbody>
{_html_rows(board, protocol, private_cols, len(head))}
</tbody></table></div>
{figures}
"""
    path = out / "index.html"
    for _, rows in board:
        for r in rows:
            for s in ("public", "private"):
                if r[s] is not None:
                    _write(out / "cards" / _card_file(r, s), _card_json(r[s]), mask)
            _entry_figure(r, board, protocol, out / "entries" / f"{r['slug']}.png", mask, cache)
            _write(out / "entries" / f"{r['slug']}.html", _entry_page(r, protocol, f"{r['slug']}.png"), mask)
    _write(path, _page(f"cheetah3-gym leaderboard: protocol {protocol.name}", body), mask)
    summary = [
        {
            "name": _clean(r["name"]),
            "section": section,
            "rank": r["rank"],
            "kind": _clean(r["card"]["entry"].get("kind", "")),
            "n_runs": int(r["card"].get("n_runs", 1)),
            "page": f"entries/{r['slug']}.html",
            **{
                s: None
                if r[s] is None
                else {
                    "card": f"cards/{_card_file(r, s)}",
                    "split": _split(r[s]),
                    "overall": {**r[s]["overall"], "probability_of_improvement": _poi(r[s])},
                    "tasks": {
                        t: {**r[s]["tasks"][t], "probability_of_improvement": _poi(r[s], t)}
                        for t in protocol.task_names
                    },
                }
                for s in ("public", "private")
            },
        }
        for section, rows in board
        for r in rows
    ]
    _write(out / "leaderboard.json", (json.dumps(summary, indent=1, sort_keys=True) + "\n").encode(), mask)
    return path
