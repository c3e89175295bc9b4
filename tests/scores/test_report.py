"""Leaderboard reports: tables, the HTML page and its figures, checked in headless Chromium."""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from scores.card import build_card
from scores.entries import Entry
from scores.protocol import load_protocol
from scores.store import Store


def _entry(name):
    return Entry(
        name=name, kind="controller", env_kwargs={}, description=f"the {name} entry", file_sha256="0" * 64
    )


def _episodes(protocol, level, spread, seed):
    rng = np.random.default_rng(seed)
    eps = []
    for t in protocol.tasks:
        for i, s in enumerate(t.seeds):
            score = float(np.clip(rng.normal(level, spread), 0, 100))
            eps.append(
                {
                    "task": t.name,
                    "index": i,
                    "seed": s,
                    "score": score,
                    "success": score > 50,
                    "failure": None,
                    "metrics": {"success": score > 50},
                }
            )
    return eps


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    """A store with three entries under the smoke protocol, the reference in the middle."""
    protocol = load_protocol("smoke")
    ref_eps = _episodes(protocol, 70, 10, 0)
    db = tmp_path_factory.mktemp("board") / "scores.sqlite"
    with Store(db) as store:
        for name, level, seed in (("reference", 70, 0), ("better", 85, 1), ("null", 5, 2)):
            eps = ref_eps if name == "reference" else _episodes(protocol, level, 8, seed)
            store.add(name, build_card(protocol, _entry(name), eps, {"wall_s": 1.0}, ref_eps))
        # An older "better" result is superseded by the latest one.
        store.add("null", build_card(protocol, _entry("null"), _episodes(protocol, 2, 1, 3), {}, ref_eps))
    return protocol, db


def test_tables_rank_by_iqm_with_intervals(board, capsys):
    from cheetah3_gym.cli import main

    protocol, db = board
    assert main(["leaderboard", "--protocol", "smoke", "--db", str(db), "--markdown"]) == 0
    md = capsys.readouterr().out.strip().splitlines()
    assert md[0].startswith("| # | entry | kind | IQM [95% CI] | success [95% CI] | treadmill |")
    rows = md[2:]
    assert [re.search(r"`(\w+)`", r).group(1) for r in rows] == ["better", "reference", "null"]
    ref_row = rows[1]
    assert "| 0.50 [" in ref_row  # the reference against itself
    poi = [float(r.split("|")[-3].split()[0]) for r in rows]
    assert poi[0] > 0.75 and poi[1] == 0.5 and poi[2] == 0.0
    assert main(["leaderboard", "--protocol", "smoke", "--db", str(db)]) == 0
    term = capsys.readouterr().out
    assert "leaderboard: protocol smoke" in term and len(term.strip().splitlines()) == 3 + 3


def test_leaderboard_errors(tmp_path, capsys):
    from cheetah3_gym.cli import main

    assert main(["leaderboard", "--protocol", "smoke", "--db", str(tmp_path / "none.sqlite")]) == 2
    assert "no results store at" in capsys.readouterr().err
    from scores.card import CARD_DIR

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


def test_html_page_in_headless_chromium(board, tmp_path):
    from cheetah3_gym.cli import main

    protocol, db = board
    out = tmp_path / "site"
    assert main(["leaderboard", "--protocol", "smoke", "--db", str(db), "--html", str(out)]) == 0
    for name in ("index.html", "tasks.png", "overall.png", "profile.png", "improvement.png"):
        data = (out / name).read_bytes()
        assert len(data) > 500
        if name.endswith(".png"):
            assert data[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "index.html").read_text()
    assert page.count('<tr class="entry"') == 3 and page.count("<img ") == 4
    if _chromium() is None:
        pytest.skip("no Chromium here (CI installs Debian's chromium): the page was checked as text only")
    url = (out / "index.html").as_uri()
    shot = tmp_path / "shot.png"
    r = _browser([f"--screenshot={shot}", "--window-size=1400,2000", url], tmp_path / "profile1")
    assert shot.exists(), r.stderr[-2000:]
    import imageio.v3 as iio

    img = iio.imread(shot)
    assert img.shape[0] == 2000 and img.shape[1] == 1400
    assert img[..., :3].std() > 10  # not a blank page
    r = _browser(["--dump-dom", "--virtual-time-budget=5000", url], tmp_path / "profile2")
    dom = r.stdout
    assert r.returncode == 0, r.stderr[-2000:]
    assert len(re.findall(r'<tr class="entry"', dom)) == 3
    assert re.findall(r'data-entry="(\w+)"', dom) == ["better", "reference", "null"]
    assert 'data-figures-loaded="4"' in dom, "not every figure loaded in the browser"
    assert os.path.getsize(shot) > 10000
