"""The results store: SQLite, append-only, WAL, one transaction per scored entry.

Default path: ``$CHEETAH3_SCORES_DB``, else ``$XDG_DATA_HOME/cheetah3-gym/scores.sqlite``
(``~/.local/share/cheetah3-gym/scores.sqlite``); ``--db PATH`` on the command line.

Tables:

* ``entries``: one row per scored entry: submission name, time (UTC), protocol name,
  version and hash, package version, git revision, entry kind and JSON, the policy or
  entry file's SHA-256, the card (JSON), wall time, backend, workers, machine;
* ``episodes``: one row per episode of an entry: task, index, seed (null under a private
  split), score, success, failure reason, every metric (JSON), and the recipe run.

Triggers refuse ``UPDATE`` and ``DELETE`` on every table, and an ``INSERT`` whose key is
already there (``INSERT OR REPLACE`` would otherwise delete the old row without firing the
delete triggers): the store is append-only, a new result is a new row, and the leaderboard
shows each name's latest. An entry and all its episodes are written in one ``BEGIN
IMMEDIATE`` transaction, so a process killed during a write leaves the database as it was
before (``tests/scores/test_store.py`` kills one).

``Store(path, readonly=True)`` (what ``cheetah3 leaderboard`` and the reference lookup
use) opens an existing store read-only and creates nothing; :func:`check_store_path`
refuses, with one line, a path that is a folder, a file that is not SQLite, a SQLite
database that is not a results store, or a store that cannot be written, so that
``cheetah3 score`` checks its ``--db`` before the first episode.
"""

from __future__ import annotations

import json
import os
import sqlite3
import tempfile
import time
import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import Any

SCHEMA_VERSION = 2
"""2: episodes carry the recipe run they belong to (``run``, part of the key) and may have no
seed (a private split). A version-1 store still reads and takes single-run public cards."""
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
    seed INTEGER,
    score REAL NOT NULL,
    success INTEGER NOT NULL,
    failure TEXT,
    metrics_json TEXT NOT NULL,
    run INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (entry_id, run, task, idx)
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
CREATE TRIGGER IF NOT EXISTS entries_no_replace BEFORE INSERT ON entries
    WHEN EXISTS (SELECT 1 FROM entries WHERE id = NEW.id)
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS episodes_no_replace BEFORE INSERT ON episodes
    WHEN EXISTS (SELECT 1 FROM episodes WHERE entry_id = NEW.entry_id AND task = NEW.task AND idx = NEW.idx
                 AND (NOT EXISTS (SELECT 1 FROM pragma_table_info('episodes') WHERE name = 'run')
                      OR run = NEW.run))
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS meta_no_update BEFORE UPDATE ON meta
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS meta_no_delete BEFORE DELETE ON meta
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
CREATE TRIGGER IF NOT EXISTS meta_no_replace BEFORE INSERT ON meta
    WHEN EXISTS (SELECT 1 FROM meta WHERE key = NEW.key)
    BEGIN SELECT RAISE(ABORT, 'the results store is append-only'); END;
"""
STORE_TABLES = {"meta", "entries", "episodes"}
_SQLITE_MAGIC = b"SQLite format 3\x00"


def default_db_path() -> Path:
    env = os.environ.get("CHEETAH3_SCORES_DB")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "cheetah3-gym" / "scores.sqlite"


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (tried: permission bits say nothing to root)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def _tables(conn) -> set[str]:
    return {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def check_store_path(path: str | Path, *, write: bool) -> None:
    """Raise ``ValueError`` (one line) unless ``path`` can serve as the results store: an
    existing SQLite file that is a results store (or empty), or, with ``write``, a new file
    in a folder where one can be created, or an existing store that can be written."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(
            f"--db {path}: a folder: expected the results store's file (e.g. {path}/scores.sqlite)"
        )
    if path.exists():
        if not path.is_file():
            raise ValueError(f"--db {path}: not a regular file: expected a SQLite results store")
        try:
            with open(path, "rb") as f:
                head = f.read(len(_SQLITE_MAGIC))
        except OSError as e:
            raise ValueError(f"--db {path}: cannot read it ({e.strerror})") from None
        if head and head != _SQLITE_MAGIC:
            raise ValueError(f"--db {path}: not a SQLite database: expected a results store")
        if head:
            try:
                conn = Store._connect(path, readonly=True)
                try:
                    tables = _tables(conn)
                finally:
                    conn.close()
            except sqlite3.Error as e:
                raise ValueError(f"--db {path}: not a readable SQLite database ({e})") from None
            if tables and not STORE_TABLES <= tables:
                raise ValueError(
                    f"--db {path}: a SQLite database that is not a results store (its tables: "
                    f"{', '.join(sorted(tables)[:8])}): expected tables {sorted(STORE_TABLES)}"
                )
        if write and not (os.access(path, os.W_OK) and _can_create_in(path.parent)):
            raise ValueError(
                f"--db {path}: cannot be written (a store writes beside itself, in {path.parent})"
            )
        return
    if not write:
        raise ValueError(f"--db {path}: no results store there")
    folder = path.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir() or not _can_create_in(folder):
        raise ValueError(f"--db {path}: cannot create the store: {folder} is not a folder one can write to")


class Store:
    """The results store at ``path`` (created with its schema when missing), or, with
    ``readonly``, an existing store opened read-only (nothing is created or written)."""

    def __init__(self, path: str | Path | None = None, *, readonly: bool = False):
        self.path = Path(path) if path is not None else default_db_path()
        self.readonly = readonly
        try:
            if readonly:
                check_store_path(self.path, write=False)
                self.conn = self._connect(self.path, readonly=True)
                tables = _tables(self.conn)
                if not STORE_TABLES <= tables:
                    self.conn.close()
                    raise ValueError(f"--db {self.path}: an empty database, not a results store")
                return
            check_store_path(self.path, write=True)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.conn = self._connect(self.path, readonly=False)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=FULL")
            self.conn.execute("PRAGMA foreign_keys=ON")
            self.conn.executescript(_SCHEMA)
            self.conn.execute(
                "INSERT INTO meta SELECT 'schema_version', ? WHERE NOT EXISTS "
                "(SELECT 1 FROM meta WHERE key = 'schema_version')",
                (str(SCHEMA_VERSION),),
            )
        except sqlite3.Error as e:
            raise ValueError(f"--db {self.path}: {e}") from None

    @staticmethod
    def _connect(path: Path, *, readonly: bool) -> sqlite3.Connection:
        if readonly:
            uri = "file:" + urllib.parse.quote(str(Path(path).resolve())) + "?mode=ro"
            conn = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None)
            conn.execute("PRAGMA query_only=ON")
            return conn
        return sqlite3.connect(str(path), timeout=30.0, isolation_level=None)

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
            runs = self.takes_runs()
            if not runs and any(int(ep.get("run", 0)) for ep in card["episodes"]):
                raise ValueError(
                    f"--db {self.path}: a store made before recipe entries cannot hold a recipe's "
                    "runs: give a new --db"
                )
            cols = "entry_id, task, idx, seed, score, success, failure, metrics_json" + (
                ", run" if runs else ""
            )
            c.executemany(
                f"INSERT INTO episodes ({cols}) VALUES (?, ?, ?, ?, ?, ?, ?, ?{', ?' if runs else ''})",
                [
                    (
                        entry_id,
                        ep["task"],
                        int(ep["index"]),
                        None if ep["seed"] is None else int(ep["seed"]),  # null: a private split
                        float(ep["score"]),
                        int(bool(ep["success"])),
                        ep["failure"],
                        json.dumps(ep["metrics"], sort_keys=True),
                    )
                    + ((int(ep.get("run", 0)),) if runs else ())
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

    def takes_runs(self) -> bool:
        """Whether episodes carry their recipe run (schema 2); a version-1 store does not."""
        return any(c[1] == "run" for c in self.conn.execute("PRAGMA table_info(episodes)").fetchall())

    def takes_null_seeds(self) -> bool:
        """Whether episodes without a seed (a private split's) can be stored: a store made
        before private splits declares its seed column NOT NULL."""
        cols = self.conn.execute("PRAGMA table_info(episodes)").fetchall()
        return not any(c[1] == "seed" and c[3] for c in cols)

    def protocols(self) -> list[dict[str, Any]]:
        """The protocols the store holds results under: name, version, hash, entries (distinct
        names), in name order."""
        rows = self.conn.execute(
            "SELECT protocol_name, protocol_version, protocol_hash, COUNT(DISTINCT name) FROM entries "
            "GROUP BY protocol_hash ORDER BY protocol_name, protocol_version"
        ).fetchall()
        return [{"name": n, "version": v, "hash": h, "entries": k} for n, v, h, k in rows]

    def latest(self, protocol_hash: str, name: str | None = None) -> list[dict[str, Any]]:
        """The latest card of each name (or of ``name``) and split under ``protocol_hash``:
        an entry's public card and its private-split card are both kept, in id order."""
        q = "SELECT id, name, card_json, submitted_at FROM entries WHERE protocol_hash = ?"
        args: tuple = (protocol_hash,)
        if name is not None:
            q += " AND name = ?"
            args += (name,)
        latest: dict[tuple, dict[str, Any]] = {}
        for entry_id, nm, card_json, at in self.conn.execute(q + " ORDER BY id", args):
            card = json.loads(card_json)
            card["submission"] = {"id": entry_id, "name": nm, "submitted_at": at}
            split = card.get("split") or {"kind": "public"}
            latest[(nm, split.get("kind"), split.get("commitment"))] = card
        return sorted(latest.values(), key=lambda c: c["submission"]["id"])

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
