"""Where ``cheetah3 score`` and ``cheetah3 leaderboard`` write, checked before any work, and
the journal of a scoring run's finished episodes.

A scoring run takes minutes to hours; a path that cannot be written must say so before
the first episode, not lose the card after the last one. :func:`check_output_file` and
:func:`check_output_dir` try what the write will do (create a file in the folder: the
permission bits say nothing when running as root) and raise ``ValueError`` with one line.

The :class:`Journal` keeps every finished episode of a run, one JSON line each, as it
finishes: beside ``--out`` (``CARD.partial.jsonl``), or in the temporary folder without
``--out``. A run that completes removes it; a run stopped by Ctrl-C (or killed) leaves it,
with a header line naming the protocol, the entry and the number of episodes planned.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from cheetah3_gym.scores.store import _can_create_in

JOURNAL_FORMAT = "cheetah3-journal/1"


def _existing_ancestor(path: Path) -> Path:
    folder = path
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return folder


def check_output_file(path: str | Path, flag: str) -> None:
    """Raise ``ValueError`` unless a file can be written at ``path`` (its folders made as
    needed, as ``cheetah3_gym.files.write_atomic`` does)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: a folder: expected a file name (e.g. {path}/card.json)")
    if path.exists() and not path.is_file():
        raise ValueError(f"{flag} {path}: not a regular file")
    folder = _existing_ancestor(path.parent)
    if not folder.is_dir():
        raise ValueError(f"{flag} {path}: {folder} is a file, not a folder")
    if not _can_create_in(folder):
        raise ValueError(f"{flag} {path}: cannot write in {folder}")


def check_output_dir(path: str | Path, flag: str) -> None:
    """Raise ``ValueError`` unless ``path`` is, or can be made, a folder one can write in."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {path}: a file, not a folder")
    folder = _existing_ancestor(path)
    if not folder.is_dir():
        raise ValueError(f"{flag} {path}: {folder} is a file, not a folder")
    if not _can_create_in(folder):
        raise ValueError(f"{flag} {path}: cannot write in {folder}")


class Journal:
    """The finished episodes of one scoring run (module docstring)."""

    def __init__(self, out: str | Path | None, header: dict[str, Any], *, keep_seeds: bool = True):
        self.keep_seeds = keep_seeds
        self.count = 0
        if out is not None:
            out = Path(out)
            self.path = out.with_name(out.stem + ".partial.jsonl")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "w", encoding="utf-8")
        else:
            fd, name = tempfile.mkstemp(prefix="cheetah3-score-", suffix=".partial.jsonl")
            self.path = Path(name)
            self._f = os.fdopen(fd, "w", encoding="utf-8")
        self._write({"format": JOURNAL_FORMAT, **header})

    def _write(self, obj: dict) -> None:
        self._f.write(json.dumps(obj, sort_keys=True) + "\n")
        self._f.flush()

    def add(self, episode: dict) -> None:
        """Append one finished episode (``scores.evaluate.run_episode``'s result)."""
        ep = dict(episode)
        if not self.keep_seeds:
            ep["seed"] = None  # a private split's seeds stay with its keeper
        self._write(ep)
        self.count += 1

    def keep(self) -> Path:
        self._f.close()
        return self.path

    def discard(self) -> None:
        self._f.close()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass


def read_journal(path: str | Path) -> tuple[dict, list[dict]]:
    """(header, episodes) of a journal."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    header = json.loads(lines[0])
    if header.get("format") != JOURNAL_FORMAT:
        raise ValueError(f"{path}: format = {header.get('format')!r}: expected {JOURNAL_FORMAT!r}")
    return header, [json.loads(line) for line in lines[1:] if line.strip()]
