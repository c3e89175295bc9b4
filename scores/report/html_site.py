"""The static HTML site (``--html DIR``, offline): ``index.html`` with the table and the
figures, one page per entry, each card as JSON and ``leaderboard.json``; every submitter's
text HTML-escaped."""

from __future__ import annotations

import html
import json
from pathlib import Path

from cheetah3_gym.scores.report.board import (
    _SECTION_TITLE,
    _board,
    _cells,
    _commitments,
    _f,
    _header,
    _mean_ci,
    _pct,
    _poi_text,
    _runs_text,
    _short,
    _success_ci,
)
from cheetah3_gym.scores.report.fields import _clean, _poi, _private, _split
from cheetah3_gym.scores.report.figures import _entry_figure, _figures, _runs_profile
from cheetah3_gym.scores.report.writer import _umask, _write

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
    """Write the site (the package docstring) into ``folder``; returns the page's path."""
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
