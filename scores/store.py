"""The results store: SQLite, append-only, WAL, one transaction per scored entry.

Default path: ``$CHEETAH3_SCORES_DB``, else ``$XDG_DATA_HOME/cheetah3-gym/scores.sqlite``
(``~/.local/share/cheetah3-gym/scores.sqlite``); ``--db PATH`` on the command line.

Tables:

* ``entries``: one row per scored entry: submission name, time (UTC), protocol name,
  version and hash, package version, git revision, entry kind and JSON, the policy or
  entry file's SHA-256, the card (JSON), wall time, backend, workers, machine;
* ``episodes``: one row per episode of an entry: task, index, seed, score, success,
  failure reason, every metric (JSON).

Triggers refuse ``UPDATE`` and ``DELETE`` on both (append-only: a new result is a new
row; the leaderboard shows each name's latest). An entry and all its episodes are
written in one ``BEGIN IMMEDIATE`` transaction, so a process killed during a write leaves
the database as it was before (``tests/scores/test_store.py`` kills one).
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

SCHEMA_VERSION = 1
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS entries (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    submitted_at TEXT NOT NULL,
    protocol_name TEXT NOT NULL,
    protocol_version INTEGER NOT NULL,
    protocol_hash TEXT NOT NULL,
    package_version TEXT NOT NULL,
    git_revision TEXT NOT NULL,
    entry_kind TEXT NOT NULL,
    entry_json TEXT NOT NULL,
    file_sha256 TEXT NOT NULL,
    card_json TEXT NOT NULL,
    wall_s REAL NOT NULL,
    backend TEXT NOT NULL,
    workers INTEGER NOT NULL,
    machine TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS episodes (
    entry_id INTEGER NOT NULL REFERENCES entries(id),
    task TEXT NOT NULL,
    idx INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    score REAL NOT NULL,
    success INTEGER NOT NULL,
    failure TEXT,
    metrics_json TEXT NOT NULL,
    PRIMARY KEY (entry_id, task, idx)
);
CREATE INDEX IF NOT EXISTS entries_by_protocol ON entries (protocol_hash, name, id);
CREATE TRIGGER IF NOT EXISTS entries_no_update BEFORE UPDATE ON entries
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS entries_no_delete BEFORE DELETE ON entries
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS episodes_no_update BEFORE UPDATE ON episodes
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS episodes_no_delete BEFORE DELETE ON episodes
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
"""


def default_db_path() -> Path:
    env = os.environ.get("CHEETAH3_SCORES_DB")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "cheetah3-gym" / "scores.sqlite"


class Store:
    """The results store at ``path`` (created with its schema when missing)."""

    def __init__(self, path: str | Path | None = None):
        self.path = Path(path) if path is not None else default_db_path()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = sqlite3.connect(str(self.path), timeout=30.0, isolation_level=None)
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=FULL")
        self.conn.execute("PRAGMA foreign_keys=ON")
        self.conn.executescript(_SCHEMA)
        self.conn.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def add(self, name: str, card: dict, *, _after_entry_row: Callable[[], None] | None = None) -> int:
        """Append a scored entry and its episodes in one transaction; returns its id."""
        run = card.get("run", {})
        p, e = card["protocol"], card["entry"]
        c = self.conn
        c.execute("BEGIN IMMEDIATE")
        try:
            cur = c.execute(
                "INSERT INTO entries (name, submitted_at, protocol_name, protocol_version, protocol_hash, "
                "package_version, git_revision, entry_kind, entry_json, file_sha256, card_json, wall_s, "
                "backend, workers, machine) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    name,
                    time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    p["name"],
                    int(p["version"]),
                    p["hash"],
                    str(run.get("package_version", "unknown")),
                    str(run.get("git_revision", "unknown")),
                    e["kind"],
                    json.dumps(e, sort_keys=True),
                    e["file_sha256"],
                    json.dumps(card, sort_keys=True),
                    float(run.get("wall_s", 0.0)),
                    str(run.get("backend", "")),
                    int(run.get("workers", 0)),
                    str(run.get("machine", "")),
                ),
            )
            entry_id = int(cur.lastrowid)
            if _after_entry_row is not None:
                _after_entry_row()
            c.executemany(
                "INSERT INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [
                    (
                        entry_id,
                        ep["task"],
                        int(ep["index"]),
                        int(ep["seed"]),
                        float(ep["score"]),
                        int(bool(ep["success"])),
                        ep["failure"],
                        json.dumps(ep["metrics"], sort_keys=True),
                    )
                    for ep in card["episodes"]
                ],
            )
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise
        return entry_id

    def count(self) -> int:
        return int(self.conn.execute("SELECT COUNT(*) FROM entries").fetchone()[0])

    def latest(self, protocol_hash: str, name: str | None = None) -> list[dict[str, Any]]:
        """The latest card of each name (or of ``name``) under ``protocol_hash``."""
        q = (
            "SELECT e.id, e.name, e.card_json, e.submitted_at FROM entries e JOIN "
            "(SELECT name, MAX(id) AS id FROM entries WHERE protocol_hash = ? GROUP BY name) m ON e.id = m.id"
        )
        args: tuple = (protocol_hash,)
        if name is not None:
            q += " WHERE e.name = ?"
            args += (name,)
        rows = self.conn.execute(q + " ORDER BY e.id", args).fetchall()
        out = []
        for entry_id, nm, card_json, at in rows:
            card = json.loads(card_json)
            card["submission"] = {"id": entry_id, "name": nm, "submitted_at": at}
            out.append(card)
        return out

    def episodes(self, entry_id: int) -> list[dict[str, Any]]:
        rows = self.conn.execute(
            "SELECT task, idx, seed, score, success, failure, metrics_json FROM episodes "
            "WHERE entry_id = ? ORDER BY task, idx",
            (entry_id,),
        ).fetchall()
        return [
            {
                "task": t,
                "index": i,
                "seed": s,
                "score": sc,
                "success": bool(ok),
                "failure": f,
                "metrics": json.loads(m),
            }
            for t, i, s, sc, ok, f, m in rows
        ]
