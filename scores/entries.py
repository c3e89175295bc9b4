"""Entries: what gets scored. A controller entry is data (a JSON of env/controller keywords
within what the protocol allows); a learned entry is a code-free ONNX submission
(``scores.policy``). Every committed entry lives in ``scores/entries/``.

Controller entry JSON (``scores/entries/NAME.json``)::

    {"format": "cheetah3-entry/1", "name": "qp",
     "description": "balance QP trot (paper eq. 1-4) instead of the convex MPC",
     "env_kwargs": {"controller": "qp"}}

Baselines (their scores are computed by ``cheetah3 score NAME``, never typed):

=========================  ===============================================================
entry                      what it is
=========================  ===============================================================
``reference``              the reference stack: convex MPC trot, Kalman estimator,
                           contact detection (every protocol keyword at its default)
``qp``                     the balance-QP trot (``controller="qp"``)
``ground_truth``           the reference fed the true state (``estimator="ground-truth"``):
                           an oracle upper reference for the estimator
``no_contact_detection``   the reference with contact detection off (schedule as truth)
``null``                   the stand gait (``gait="stand"``, all feet planted) under the
                           task's command: it cannot step, and falls within seconds on
                           the treadmill and the stairs; anchors the low end
=========================  ===============================================================
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scores.policy import (
    Submission,
    SubmissionError,
    load_submission,
    refuse_code_files,
)

ENTRY_DIR = Path(__file__).resolve().parent / "entries"
ENTRY_FORMAT = "cheetah3-entry/1"
BASELINES = ("reference", "qp", "ground_truth", "no_contact_detection", "null")
REFERENCE = "reference"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")


@dataclass(frozen=True)
class Entry:
    """Something to score: a controller configuration or an ONNX submission."""

    name: str
    kind: str
    """``controller`` or ``onnx``."""
    env_kwargs: dict[str, Any]
    description: str
    file_sha256: str
    """SHA-256 of the entry JSON or of the ONNX file."""
    author: str = ""
    submission: Submission | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        out = {
            "name": self.name,
            "kind": self.kind,
            "env_kwargs": self.env_kwargs,
            "description": self.description,
            "file_sha256": self.file_sha256,
            "author": self.author,
        }
        if self.submission is not None:
            out["sidecar"] = self.submission.sidecar.data
        return out


def check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(
            f"entry name {name!r}: expected 1-64 letters, digits, '_', '-' or '.', "
            "starting with a letter or digit"
        )
    return name


def load_controller_entry(path: Path, protocol) -> Entry:
    try:
        text = path.read_text()
        d = json.loads(text)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not a readable entry JSON ({e})") from None
    if not isinstance(d, dict) or d.get("format") != ENTRY_FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        hint = (
            " (this looks like an ONNX policy sidecar: score the .onnx file beside it)"
            if isinstance(d, dict) and d.get("format") == "cheetah3-policy/1"
            else ""
        )
        raise ValueError(f"{path}: format = {got!r}: expected {ENTRY_FORMAT!r}{hint}")
    keys = {"format", "name", "description", "env_kwargs"}
    if set(d) != keys:
        raise ValueError(f"{path}: keys {sorted(d)}: expected exactly {sorted(keys)}")
    if not isinstance(d["env_kwargs"], dict):
        raise ValueError(f"{path}: env_kwargs = {d['env_kwargs']!r}: expected an object")
    protocol.check_entry_kwargs(d["env_kwargs"], where=str(path))
    return Entry(
        name=check_name(d["name"]),
        kind="controller",
        env_kwargs=dict(d["env_kwargs"]),
        description=str(d["description"]),
        file_sha256=hashlib.sha256(text.encode()).hexdigest(),
    )


def load_entry(spec: str | Path, protocol) -> Entry:
    """``reference``, ``qp`` or another name in ``scores/entries/``, an entry JSON path or
    an ONNX policy path; validated against ``protocol`` before anything runs."""
    spec_s = str(spec)
    path = Path(spec_s)
    if path.suffix == "" and not path.exists():
        candidate = ENTRY_DIR / f"{spec_s}.json"
        if not candidate.exists():
            names = sorted(p.stem for p in ENTRY_DIR.glob("*.json"))
            raise ValueError(
                f"entry {spec_s!r}: no such entry: expected one of {names}, an ENTRY.json or a POLICY.onnx"
            )
        return load_controller_entry(candidate, protocol)
    if path.suffix.lower() == ".json":
        if not path.exists():
            raise ValueError(f"{path}: no such file")
        return load_controller_entry(path, protocol)
    refuse_code_files(path)
    sub = load_submission(path, protocol)
    return Entry(
        name=check_name(path.stem),
        kind="onnx",
        env_kwargs=sub.env_kwargs,
        description=sub.sidecar.description,
        file_sha256=sub.sha256,
        author=sub.sidecar.author,
        submission=sub,
    )


__all__ = ["BASELINES", "REFERENCE", "Entry", "SubmissionError", "load_entry"]
