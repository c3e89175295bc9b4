"""Entries: what gets scored. A controller entry is data (a JSON of env/controller keywords
within what the protocol allows); a learned entry is a code-free ONNX submission
(``scores.policy``), one training run; a recipe entry groups the policies of one training
recipe, one per training seed, so that its card speaks for the recipe and not for one
lucky run. Every committed entry lives in ``scores/entries/``.

Recipe JSON (``NAME.recipe.json``, or ``recipe.json`` in a folder; at least
:data:`MIN_RECIPE_RUNS` runs, each an ONNX submission with its sidecar, paths relative to
the recipe file; every run with the same residual mode, scale and keywords)::

    {"format": "cheetah3-recipe/1", "name": "treadmill_ppo_footholds",
     "description": "...", "author": "...",
     "recipe": {"config": "training/configs/treadmill_ppo_footholds.toml",
                "timesteps": 614400, "seeds": [0, 1, 2]},
     "runs": ["seed0.onnx", "seed1.onnx", "seed2.onnx"]}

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
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cheetah3_gym.scores.policy import (
    Submission,
    SubmissionError,
    load_submission,
    refuse_code_files,
)
from cheetah3_gym.scores.safety import load_json, read_regular_file

ENTRY_DIR = Path(__file__).resolve().parent / "entries"
ENTRY_FORMAT = "cheetah3-entry/1"
BASELINES = ("reference", "qp", "ground_truth", "no_contact_detection", "null")
REFERENCE = "reference"
RECIPE_FORMAT = "cheetah3-recipe/1"
MIN_RECIPE_RUNS = 3
"""A recipe's claim rests on at least this many training runs (seeds)."""
MAX_RECIPE_BYTES = 256 * 1024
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
    runs: tuple[Entry, ...] = field(default=(), repr=False)
    """A recipe's runs: one ONNX entry per training seed (empty for other kinds)."""
    recipe: dict[str, Any] | None = None
    """A recipe's own description of how its runs were made (config, command, budget)."""

    @property
    def n_runs(self) -> int:
        return len(self.runs) if self.kind == "recipe" else 1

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
        if self.kind == "recipe":
            out["recipe"] = self.recipe
            out["runs"] = [
                {"name": r.name, "file_sha256": r.file_sha256, "sidecar": r.submission.sidecar.data}
                for r in self.runs
            ]
        return out


def check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(
            f"entry name {name!r}: expected 1-64 letters, digits, '_', '-' or '.', "
            "starting with a letter or digit"
        )
    return name


def load_controller_entry(path: Path, protocol) -> Entry:
    raw = read_regular_file(path, MAX_RECIPE_BYTES, "entry JSON")
    d = load_json(raw, str(path))
    text = raw.decode("utf-8")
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


def _onnx_entry(path: Path, protocol) -> Entry:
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


def load_recipe(path: Path, protocol) -> Entry:
    """A recipe entry (module docstring): N >= :data:`MIN_RECIPE_RUNS` ONNX policies of one
    recipe, each validated as a submission, all with the same residual mode, scale and
    controller keywords."""
    raw = read_regular_file(path, MAX_RECIPE_BYTES, "recipe JSON")
    d = load_json(raw, str(path))
    text = raw.decode("utf-8")
    if not isinstance(d, dict) or d.get("format") != RECIPE_FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise ValueError(f"{path}: format = {got!r}: expected {RECIPE_FORMAT!r}")
    keys = {"format", "name", "description", "author", "recipe", "runs"}
    if set(d) != keys:
        raise ValueError(f"{path}: keys {sorted(d)}: expected exactly {sorted(keys)}")
    if not isinstance(d["description"], str) or not d["description"].strip():
        raise ValueError(f"{path}: description = {d['description']!r}: expected a non-empty string")
    if not isinstance(d["author"], str):
        raise ValueError(f"{path}: author = {d['author']!r}: expected a string")
    if not isinstance(d["recipe"], dict):
        raise ValueError(f"{path}: recipe = {d['recipe']!r}: expected an object (config, command, budget)")
    runs = d["runs"]
    if not isinstance(runs, list) or len(runs) < MIN_RECIPE_RUNS:
        n = len(runs) if isinstance(runs, list) else runs
        raise ValueError(
            f"{path}: runs = {n!r}: a recipe names at least {MIN_RECIPE_RUNS} policies, one per "
            "training seed (a single policy is scored as NAME.onnx, labelled one run)"
        )
    entries = []
    for k, r in enumerate(runs):
        if (
            not isinstance(r, str)
            or Path(r).is_absolute()
            or ".." in Path(r).parts
            or not r.endswith(".onnx")
        ):
            raise ValueError(
                f"{path}: runs[{k}] = {r!r}: expected the relative path of a POLICY.onnx inside the "
                "recipe's folder"
            )
        entries.append(_onnx_entry(path.parent / r, protocol))
    shas = [e.file_sha256 for e in entries]
    if len(set(shas)) != len(shas):
        raise ValueError(f"{path}: runs name the same policy twice: expected one policy per training seed")
    first = entries[0]
    for e in entries[1:]:
        if e.env_kwargs != first.env_kwargs:
            raise ValueError(
                f"{path}: run {e.name!r} runs with {e.env_kwargs}, run {first.name!r} with "
                f"{first.env_kwargs}: the runs of one recipe share residual mode, scale and keywords"
            )
    name = d["name"]
    return Entry(
        name=check_name(name),
        kind="recipe",
        env_kwargs=dict(first.env_kwargs),
        description=d["description"],
        file_sha256=hashlib.sha256(text.encode()).hexdigest(),
        author=d["author"],
        runs=tuple(entries),
        recipe=d["recipe"],
    )


def load_entry(spec: str | Path, protocol) -> Entry:
    """``reference``, ``qp`` or another name in ``scores/entries/``, an entry JSON path, an
    ONNX policy path or a recipe (``NAME.recipe.json``, or a folder holding
    ``recipe.json``); validated against ``protocol`` before anything runs."""
    spec_s = str(spec)
    path = Path(spec_s)
    if path.is_dir() and (path / "recipe.json").is_file():
        return load_recipe(path / "recipe.json", protocol)
    if spec_s.endswith(".recipe.json"):
        return load_recipe(path, protocol)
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
    return _onnx_entry(path, protocol)


__all__ = [
    "BASELINES",
    "MIN_RECIPE_RUNS",
    "REFERENCE",
    "Entry",
    "SubmissionError",
    "load_entry",
    "load_recipe",
]
