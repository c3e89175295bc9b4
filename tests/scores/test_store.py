"""The SQLite store: WAL, append-only, one transaction per entry, a killed write."""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from cheetah3_gym.scores.store import Store, default_db_path

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _card(name="reference", n=3, score=50.0):
    eps = [
        {
            "task": "stairs",
            "index": i,
            "seed": i,
            "score": score + i,
            "success": True,
            "failure": None,
            "metrics": {"success": True, "cot": 4.0 + i},
        }
        for i in range(n)
    ]
    return {
        "format": "cheetah3-card/1",
        "protocol": {"name": "smoke", "version": 0, "hash": "h" * 64},
        "entry": {
            "name": name,
            "kind": "controller",
            "env_kwargs": {},
            "description": "",
            "file_sha256": "f" * 64,
            "author": "",
        },
        "overall": {"iqm": score},
        "tasks": {},
        "episodes": eps,
        "run": {
            "wall_s": 1.5,
            "backend": "process",
            "workers": 2,
            "machine": "m",
            "package_version": "0.1.0",
            "git_revision": "abc",
        },
    }


def test_add_and_read_back(tmp_path):
    with Store(tmp_path / "s.sqlite") as s:
        assert s.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        a = s.add("reference", _card())
        b = s.add("reference", _card(score=60.0))
        c = s.add("qp", _card("qp", score=40.0))
        assert (a, b, c) == (1, 2, 3) and s.count() == 3
        latest = {card["submission"]["name"]: card for card in s.latest("h" * 64)}
        assert latest["reference"]["overall"]["iqm"] == 60.0 and latest["qp"]["submission"]["id"] == 3
        assert s.latest("x" * 64) == []
        eps = s.episodes(b)
        assert [e["score"] for e in eps] == [60.0, 61.0, 62.0] and eps[1]["metrics"]["cot"] == 5.0
        row = s.conn.execute(
            "SELECT protocol_hash, git_revision, file_sha256, wall_s, machine FROM entries WHERE id = 1"
        ).fetchone()
        assert row == ("h" * 64, "abc", "f" * 64, 1.5, "m")


def test_append_only(tmp_path):
    with Store(tmp_path / "s.sqlite") as s:
        s.add("reference", _card())
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            s.conn.execute("UPDATE entries SET name = 'x'")
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            s.conn.execute("DELETE FROM episodes")
        assert s.count() == 1 and len(s.episodes(1)) == 3


def test_insert_or_replace_cannot_overwrite_a_row(tmp_path):
    """REPLACE deletes the conflicting row without firing delete triggers: the insert
    triggers refuse any key that is already there, in every table."""
    db = tmp_path / "s.sqlite"
    with Store(db) as s:
        s.add("reference", _card())
        before = s.conn.execute("SELECT * FROM entries").fetchall()
    conn = sqlite3.connect(db)  # a raw connection, as a forger would use
    for sql in (
        "INSERT OR REPLACE INTO entries SELECT * FROM entries WHERE id = 1",
        "REPLACE INTO entries (id, name, card_json, submitted_at, protocol_name, protocol_version, "
        "protocol_hash, package_version, git_revision, entry_kind, entry_json, file_sha256, wall_s, "
        "backend, workers, machine) SELECT id, 'forged', '{}', submitted_at, protocol_name, "
        "protocol_version, protocol_hash, package_version, git_revision, entry_kind, entry_json, "
        "file_sha256, wall_s, backend, workers, machine FROM entries WHERE id = 1",
        "INSERT OR REPLACE INTO episodes SELECT entry_id, task, idx, seed, 100.0, 1, NULL, '{}', run "
        "FROM episodes",
        "REPLACE INTO meta VALUES ('schema_version', '99')",
    ):
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            conn.execute(sql)
    conn.close()
    with Store(db) as s:
        assert s.conn.execute("SELECT * FROM entries").fetchall() == before
        assert [e["score"] for e in s.episodes(1)] == [50.0, 51.0, 52.0]
        assert s.conn.execute("SELECT value FROM meta").fetchall() == [("2",)]


def test_a_read_only_store_creates_nothing(tmp_path):
    db = tmp_path / "s.sqlite"
    with pytest.raises(ValueError, match="no results store there"):
        Store(db, readonly=True)
    assert not db.exists()
    with Store(db) as s:
        s.add("reference", _card())
    with Store(db, readonly=True) as s:
        assert s.count() == 1 and s.protocols() == [
            {"name": "smoke", "version": 0, "hash": "h" * 64, "entries": 1}
        ]
        with pytest.raises(sqlite3.OperationalError, match="readonly|read-only"):
            s.conn.execute("INSERT INTO meta VALUES ('x', 'y')")


def test_a_store_made_before_private_splits_says_it_needs_seeds(tmp_path):
    from cheetah3_gym.scores import store as st

    old = tmp_path / "old.sqlite"
    with sqlite3.connect(old) as c:
        c.executescript(st._SCHEMA.replace("seed INTEGER,", "seed INTEGER NOT NULL,"))
    with Store(old) as s, Store(tmp_path / "new.sqlite") as n:
        assert not s.takes_null_seeds() and n.takes_null_seeds()
        private = _card()
        for ep in private["episodes"]:
            ep["seed"] = None
        assert n.episodes(n.add("private", private))[0]["seed"] is None


def test_a_failed_write_leaves_nothing(tmp_path):
    with Store(tmp_path / "s.sqlite") as s:
        s.add("reference", _card())
        bad = _card()
        bad["episodes"].append(dict(bad["episodes"][0]))  # a duplicate (task, index): the insert fails
        with pytest.raises(sqlite3.IntegrityError):
            s.add("reference", bad)
        assert s.count() == 1
        assert s.conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 3


KILLED_WRITER = r"""
import json, sys, time
sys.path.insert(0, sys.argv[3])
from cheetah3_gym.scores.store import Store
card = json.loads(open(sys.argv[2]).read())
def pause():
    open(sys.argv[2] + ".ready", "w").close()
    time.sleep(60)
with Store(sys.argv[1]) as s:
    s.add("victim", card, _after_entry_row=pause)
"""


def test_a_process_killed_during_a_write_leaves_the_database_as_it_was(tmp_path):
    db = tmp_path / "s.sqlite"
    with Store(db) as s:
        s.add("reference", _card())
    card_path = tmp_path / "card.json"
    card_path.write_text(json.dumps(_card("victim", n=50)))
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(db), str(card_path), ROOT])
    try:
        deadline = time.monotonic() + 60
        while not os.path.exists(str(card_path) + ".ready"):
            assert proc.poll() is None, "the writer exited early"
            assert time.monotonic() < deadline, "the writer never reached its write"
            time.sleep(0.05)
        # The entry row is inserted, its transaction open: kill the writer there.
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    with Store(db) as s:
        assert s.conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert s.count() == 1
        assert [c["submission"]["name"] for c in s.latest("h" * 64)] == ["reference"]
        assert s.conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 3
        assert s.add("after", _card("after")) == 2  # and it takes new entries


def test_default_path(monkeypatch, tmp_path):
    monkeypatch.setenv("CHEETAH3_SCORES_DB", str(tmp_path / "x.sqlite"))
    assert default_db_path() == tmp_path / "x.sqlite"
    monkeypatch.delenv("CHEETAH3_SCORES_DB")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert default_db_path() == tmp_path / "cheetah3-gym" / "scores.sqlite"


def test_a_recipe_card_and_a_private_card_are_stored_beside_the_public_one(tmp_path):
    """Runs share (task, index) keys; the latest card is kept per name and split."""
    from cheetah3_gym.scores.store import Store

    def card(split, runs):
        return {
            "protocol": {"name": "p", "version": 1, "hash": "h"},
            "entry": {"name": "r", "kind": "recipe", "file_sha256": "0" * 64},
            "split": split,
            "episodes": [
                {
                    "task": "t",
                    "index": i,
                    "run": r,
                    "seed": None,
                    "score": 50.0 + r,
                    "success": True,
                    "failure": None,
                    "metrics": {},
                }
                for r in range(runs)
                for i in range(2)
            ],
            "run": {},
        }

    with Store(tmp_path / "s.sqlite") as store:
        store.add("r", card({"kind": "public"}, 3))
        store.add("r", card({"kind": "private", "commitment": "c" * 64}, 3))
        store.add("r", card({"kind": "public"}, 3))
        assert store.conn.execute("SELECT COUNT(*) FROM episodes WHERE run = 2").fetchone()[0] == 6
        latest = store.latest("h")
        assert [(c["split"]["kind"], c["submission"]["id"]) for c in latest] == [
            ("private", 2),
            ("public", 3),
        ]
