"""Leaderboard reports: tables, the HTML site and its figures, checked in headless Chromium."""

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from cheetah3_gym.scores import stats
from cheetah3_gym.scores.card import build_card, scores_by_task, write_json_atomic
from cheetah3_gym.scores.entries import Entry
from cheetah3_gym.scores.protocol import load_protocol
from cheetah3_gym.scores.store import Store

PROVENANCE = {
    "python": "3.11.7",
    "packages": {"mujoco": "4.2.0", "numpy": "2.4.6"},
    "cpu": {"model": "Test CPU", "machine": "x86_64", "flags": ["avx2", "fma"]},
    "bit_exact": "Episodes are bit-identical only on the same stack.",
}
COMMITMENT = "ab" * 32
PRIVATE = {"kind": "private", "scheme": "hmac-sha256/1", "commitment": COMMITMENT}


def _entry(name, description=None):
    return Entry(
        name=name,
        kind="controller",
        env_kwargs={},
        description=f"the {name} entry" if description is None else description,
        file_sha256="0" * 64,
    )


def _episodes(protocol, level, spread, seed, runs=1):
    rng = np.random.default_rng(seed)
    eps = []
    for run in range(runs):
        for t in protocol.tasks:
            for i, s in enumerate(t.seeds):
                score = float(np.clip(rng.normal(level, spread), 0, 100))
                eps.append(
                    {
                        "task": t.name,
                        "index": i,
                        "seed": s,
                        "run": run,
                        "score": score,
                        "success": score > 50,
                        "failure": None,
                        "metrics": {"success": score > 50},
                    }
                )
    return eps


def _card(protocol, entry, eps, ref_eps, split=None):
    return build_card(protocol, entry, eps, {}, ref_eps, split=split, provenance=PROVENANCE)


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    """A store with three entries under the smoke protocol, the reference in the middle."""
    protocol = load_protocol("smoke")
    ref_eps = _episodes(protocol, 70, 10, 0)
    db = tmp_path_factory.mktemp("board") / "scores.sqlite"
    with Store(db) as store:
        for name, level, seed in (("reference", 70, 0), ("better", 85, 1), ("null", 5, 2)):
            eps = ref_eps if name == "reference" else _episodes(protocol, level, 8, seed)
            store.add(name, _card(protocol, _entry(name), eps, ref_eps))
        # An older "null" result is superseded by the latest one, a card of format 1 (its
        # aggregates rebuilt from its episodes when read).
        new = _card(protocol, _entry("null"), _episodes(protocol, 2, 1, 3), ref_eps)
        keys = ("task", "index", "seed", "score", "success", "failure", "metrics")
        old = {
            "format": "cheetah3-card/1",
            "protocol": new["protocol"],
            "entry": new["entry"],
            "overall": {"iqm": 2.0, "probability_of_improvement": None},
            "tasks": {},
            "episodes": [{k: e[k] for k in keys} for e in new["episodes"]],
            "run": {},
        }
        store.add("null", old)
    return protocol, db, new


def test_tables_rank_by_mean_with_intervals(board, capsys):
    from cheetah3_gym.app.cli import main

    protocol, db, null = board
    assert main(["leaderboard", "--protocol", "smoke", "--db", str(db), "--markdown"]) == 0
    md = capsys.readouterr().out.strip().splitlines()
    assert md[0].startswith(
        "| # | entry | kind | runs | mean [95% CI] | success [95% CI] | treadmill | stairs |"
    )
    rows = md[2:]
    assert [re.search(r"`(\w+)`", r).group(1) for r in rows] == ["better", "reference", "null"]
    assert all("| 1 run |" in r for r in rows)
    assert re.search(r"\| \d+\.\d \[\d+\.\d, \d+\.\d\] / \d+% \|", rows[0])  # task: mean [CI] / success
    assert f"| {null['overall']['mean']:.1f} [{null['overall']['ci_low']:.1f}, " in rows[2]
    poi = [float(r.split("|")[-3].split()[0]) for r in rows]
    assert poi[0] > 0.75 and poi[1] == 0.5 and poi[2] == 0.0
    assert main(["leaderboard", "--protocol", "smoke", "--db", str(db)]) == 0
    term = capsys.readouterr().out.strip().splitlines()
    assert "leaderboard: protocol smoke" in term[0] and len(term) == 3 + 3
    assert all(line == line.rstrip() for line in term)


def _folder(tmp_path, protocol):
    """A cards folder and its private sibling: a 3-run recipe, two controllers on the
    public seeds, the same two on a private split, and a private-only entry."""
    pub, prv = tmp_path / "cards", tmp_path / "cards-private"
    ref_eps = _episodes(protocol, 70, 10, 0)
    prv_ref = _episodes(protocol, 68, 10, 10)
    recipe = {
        "name": "rec",
        "kind": "recipe",
        "env_kwargs": {"residual": "footholds"},
        "description": "three seeds",
        "file_sha256": "1" * 64,
        "author": "",
        "recipe": {"seeds": [0, 1, 2]},
        "runs": [{"name": f"seed{k}", "file_sha256": f"{k}" * 64, "sidecar": {"k": k}} for k in range(3)],
    }
    cards = {
        pub / "reference.json": _card(protocol, _entry("reference"), ref_eps, ref_eps),
        pub / "alpha.json": _card(protocol, _entry("alpha"), _episodes(protocol, 80, 8, 1), ref_eps),
        pub / "rec.json": _card(protocol, recipe, _episodes(protocol, 75, 8, 2, runs=3), ref_eps),
        prv / "reference.json": _card(protocol, _entry("reference"), prv_ref, prv_ref, PRIVATE),
        prv / "alpha.json": _card(
            protocol, _entry("alpha"), _episodes(protocol, 60, 8, 11), prv_ref, PRIVATE
        ),
        prv / "omega.json": _card(
            protocol, _entry("omega"), _episodes(protocol, 90, 5, 12), prv_ref, PRIVATE
        ),
    }
    for path, card in cards.items():
        write_json_atomic(path, card)
    return pub, cards, ref_eps, prv_ref


def test_recipes_apart_and_private_cards_beside_public(tmp_path):
    from cheetah3_gym.scores import report

    protocol = load_protocol("smoke")
    pub, cards, ref_eps, prv_ref = _folder(tmp_path, protocol)
    got = report.collect_cards(protocol, cards_dir=str(pub))
    order = [(c["entry"]["name"], c["split"]["kind"]) for c in got]
    assert order[0] == ("rec", "public")  # the recipe section first
    assert order.index(("alpha", "private")) == order.index(("alpha", "public")) + 1
    md = report.markdown_table(got, protocol).splitlines()
    recipe_title = next(i for i, line in enumerate(md) if line.startswith("**Recipes"))
    single_title = next(i for i, line in enumerate(md) if line.startswith("**Single policies"))
    assert recipe_title < single_title
    assert md[recipe_title + 2].startswith(
        "| # | entry | kind | runs | mean [95% CI] | success [95% CI] | private mean"
    )
    rec_row = md[recipe_title + 4]
    assert "`rec`" in rec_row and "| 3 runs |" in rec_row
    rows = {re.search(r"`(\w+)`", r).group(1): r.split(" | ") for r in md if r.startswith("| ") and "`" in r}
    alpha = cards[pub / "alpha.json"]["overall"]
    alpha_prv = cards[pub.parent / "cards-private" / "alpha.json"]["overall"]
    assert rows["alpha"][4].startswith(f"{alpha['mean']:.1f} [") and rows["alpha"][6].startswith(
        f"{alpha_prv['mean']:.1f} ["
    )
    assert rows["omega"][4] == "—" and rows["omega"][6].startswith("9")  # private only
    assert rows["reference"][6] != "—"
    assert any(COMMITMENT in line for line in md)
    # The probability of improvement against the reference of the same split, per task
    # (Mann-Whitney over episodes) and overall (its mean over tasks).
    by = {(c["entry"]["name"], c["split"]["kind"]): c for c in got}
    a = by[("alpha", "private")]
    x, y = scores_by_task(a["episodes"], protocol.task_names), scores_by_task(prv_ref, protocol.task_names)
    per_task = [a["board"]["tasks"][t]["value"] for t in protocol.task_names]
    assert per_task[1] == stats.probability_of_improvement([x[1]], [y[1]])
    assert a["board"]["probability_of_improvement"]["value"] == pytest.approx(np.mean(per_task), abs=1e-12)
    assert by[("reference", "private")]["board"]["probability_of_improvement"]["value"] == 0.5


HOSTILE = "evil|forged | row |\n| 1 | x\x1b]0;pwned\x07 $\\foo{$ <b>`tick`</b>"


def test_hostile_names_cannot_forge_rows_or_reach_mathtext(tmp_path, capsys):
    from cheetah3_gym.app.cli import main

    protocol = load_protocol("smoke")
    folder = tmp_path / "cards"
    ref_eps = _episodes(protocol, 70, 10, 0)
    write_json_atomic(folder / "reference.json", _card(protocol, _entry("reference"), ref_eps, ref_eps))
    bad = _card(protocol, _entry("x"), _episodes(protocol, 60, 8, 1), ref_eps)
    bad["entry"]["name"] = HOSTILE
    bad["entry"]["kind"] = "controller|x"
    bad["entry"]["description"] = "</td><script>alert(1)</script> $x^{$ \ud800"
    write_json_atomic(folder / "evil.json", bad)
    assert main(["leaderboard", "--protocol", "smoke", "--cards", str(folder), "--markdown"]) == 0
    md = capsys.readouterr().out.strip().splitlines()
    assert len(md) == 4  # header, rule, two rows: no forged row
    pipes = [len(re.findall(r"(?<!\\)\|", line)) for line in md]
    assert pipes == [pipes[0]] * 4
    assert "\x1b" not in "".join(md) and "<b>" not in "".join(md)
    assert main(["leaderboard", "--protocol", "smoke", "--cards", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out and len(out.strip().splitlines()) == 3 + 2
    site = tmp_path / "site"
    assert main(["leaderboard", "--protocol", "smoke", "--cards", str(folder), "--html", str(site)]) == 0
    capsys.readouterr()
    page = (site / "index.html").read_text()
    assert "<script>alert" not in page and "&lt;script&gt;alert(1)" in page and "\x1b" not in page
    names = sorted(p.name for p in (site / "entries").glob("*.html"))
    assert names[1] == "reference.html" and re.fullmatch(r"evil_forged___row.*-[0-9a-f]{8}\.html", names[0])
    assert (site / "cards" / names[0].replace(".html", ".json")).exists()
    # A card that lacks what the board reads is refused with one line naming the field.
    del bad["overall"]["mean"]
    write_json_atomic(folder / "evil.json", bad)
    (folder / "evil.json").rename(folder / "evil\x1b[31m.json")
    assert main(["leaderboard", "--protocol", "smoke", "--cards", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "overall.mean = None: expected a number" in err and "\x1b" not in err
    assert len(err.strip().splitlines()) == 1


def test_leaderboard_errors(tmp_path, capsys):
    from cheetah3_gym.app.cli import main

    assert main(["leaderboard", "--protocol", "smoke", "--db", str(tmp_path / "none.sqlite")]) == 2
    assert "no results store at" in capsys.readouterr().err
    from cheetah3_gym.scores.card import CARD_DIR

    assert main(["leaderboard", "--protocol", "v1", "--cards", str(CARD_DIR / "smoke")]) == 2
    assert "scored under protocol smoke hash" in capsys.readouterr().err
    assert main(["leaderboard", "--protocol", "smoke", "--cards", str(tmp_path / "nowhere")]) == 2
    assert "not a folder" in capsys.readouterr().err


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _browser(args, profile, timeout=120):
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
        "--disable-dev-shm-usage",
        "--hide-scrollbars",
    ]
    return subprocess.run(
        [_chromium(), *flags, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def test_html_site_in_headless_chromium(tmp_path):
    from cheetah3_gym.scores import report

    protocol = load_protocol("smoke")
    pub, cards, _, _ = _folder(tmp_path, protocol)
    got = report.collect_cards(protocol, cards_dir=str(pub))
    out = tmp_path / "site"
    old = os.umask(0o027)
    try:
        report.write_html(got, protocol, out)
    finally:
        os.umask(old)
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert files == sorted(
        ["index.html", "leaderboard.json", "tasks.png", "overall.png", "profile.png", "improvement.png"]
        + [f"entries/{n}.{x}" for n in ("rec", "alpha", "reference", "omega") for x in ("html", "png")]
        + [f"cards/{n}.json" for n in ("rec", "alpha", "reference")]
        + [f"cards/{n}-private.json" for n in ("alpha", "reference", "omega")]
    )
    assert {oct(os.stat(out / f).st_mode & 0o777) for f in files} == {"0o640"}  # 0644 less the umask
    for f in files:
        if f.endswith(".png"):
            assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Each card copied as read (what the board added left out), linked from both pages.
    assert json.loads((out / "cards" / "alpha-private.json").read_text()) == json.loads(
        json.dumps(cards[pub.parent / "cards-private" / "alpha.json"])
    )
    page = (out / "index.html").read_text()
    entry = (out / "entries" / "rec.html").read_text()
    for text, base in ((page, out), (entry, out / "entries")):
        links = re.findall(r'(?:href|src)="([^"]+)"', text)
        assert links and all((base / link).resolve().is_file() for link in links), links
        assert not re.search(r"(?:href|src)=\"(?:https?:)?//", text)  # offline: no external loads
    assert page.count('<tr class="entry"') == 4 and page.count("<img ") == 4 and COMMITMENT in page
    assert 'href="../cards/rec.json"' in entry and "seed1" in entry and "Test CPU" in entry
    assert entry.count('<table class="episodes"') == 4 and "IQM over runs" in entry
    prv_page = (out / "entries" / "omega.html").read_text()
    assert ">private</td>" in prv_page and COMMITMENT in prv_page
    if _chromium() is None:
        pytest.skip("no Chromium here (CI installs Debian's chromium): the site was checked as text only")
    url = (out / "index.html").as_uri()
    shot = tmp_path / "shot.png"
    # One browser start for the picture and the page's DOM (headless Chromium does both).
    r = _browser(
        [f"--screenshot={shot}", "--dump-dom", "--window-size=1400,2000", "--virtual-time-budget=5000", url],
        tmp_path / "profile1",
    )
    assert r.returncode == 0, r.stderr[-2000:]
    import imageio.v3 as iio

    img = iio.imread(shot)
    assert img.shape[:2] == (2000, 1400) and img[..., :3].std() > 10  # not a blank page
    dom = r.stdout
    assert re.findall(r'data-entry="(\w+)"', dom) == ["rec", "alpha", "reference", "omega"]
    assert 'data-figures-loaded="4"' in dom, "not every figure loaded in the browser"
    assert 'data-tables-fit="yes"' in dom, "the table runs off the right edge at 1400 px"
    entry_url = (out / "entries" / "rec.html").as_uri()
    r = _browser(
        ["--dump-dom", "--window-size=1400,2000", "--virtual-time-budget=5000", entry_url], tmp_path / "p3"
    )
    assert 'data-figures-loaded="1"' in r.stdout and 'data-tables-fit="yes"' in r.stdout
    assert len(re.findall(r'<table class="episodes"', r.stdout)) == 4
