"""Score cards: an entry's episodes under a protocol, aggregated (``scores.stats``).

A card is one JSON object::

    {"format": "cheetah3-card/1",
     "protocol": {"name", "version", "hash"},
     "entry": {"name", "kind", "env_kwargs", "description", "file_sha256", "author", ...},
     "overall": {"iqm", "ci_low", "ci_high", "success_rate", "success_ci_low",
                 "success_ci_high", "episodes", "failures",
                 "probability_of_improvement": {"value", "ci_low", "ci_high",
                                                "reference": {...}} or null},
     "tasks": {TASK: {"iqm", "ci_low", "ci_high", "success_rate", "success_ci_low",
                      "success_ci_high", "episodes", "failures"}},
     "episodes": [{"task", "index", "seed", "score", "success", "failure", "metrics"}],
     "run": {...}}     # timings, backend, workers, machine, versions: never compared

Everything but ``run`` depends only on the protocol and the entry, so the same entry
gives equal cards across runs, worker counts and backends. Intervals are 95 % (the
protocol's ``bootstrap.confidence``): stratified bootstrap over each task's episodes
for the IQMs and the probability of improvement (seeded with ``bootstrap.seed``), Wilson
for success rates. The probability of improvement is over the reference entry's
episodes under the same protocol hash, when they are available (the store, or a card
under ``scores/entries/cards/PROTOCOL/reference.json``).
"""

from __future__ import annotations

import json
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from scores import stats

CARD_FORMAT = "cheetah3-card/1"
CARD_DIR = Path(__file__).resolve().parent / "entries" / "cards"


def package_version() -> str:
    try:
        from importlib.metadata import version

        return version("cheetah3-gym")
    except Exception:
        return "unknown"


def git_revision() -> str:
    root = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        rev = out.stdout.strip()
        if out.returncode != 0 or not rev:
            return "unknown"
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine() -> str:
    import os

    return (
        f"{platform.node()} {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cpus".strip()
    )


def scores_by_task(episodes: list[dict], task_names) -> list[np.ndarray]:
    return [np.array([e["score"] for e in episodes if e["task"] == t], dtype=float) for t in task_names]


def build_card(
    protocol,
    entry,
    episodes: list[dict],
    run: dict[str, Any] | None = None,
    reference_episodes: list[dict] | None = None,
    reference_info: dict | None = None,
) -> dict:
    """The score card of ``entry``'s ``episodes`` under ``protocol`` (module docstring)."""
    b = protocol.bootstrap
    reps, seed, conf = int(b["reps"]), int(b["seed"]), float(b["confidence"])
    names = protocol.task_names
    per_task = scores_by_task(episodes, names)
    tasks = {}
    for k, (name, sc) in enumerate(zip(names, per_task, strict=False)):
        eps = [e for e in episodes if e["task"] == name]
        point, lo, hi = stats.iqm_ci([sc], reps=reps, seed=seed + 1 + k, confidence=conf)
        n_ok = sum(bool(e["success"]) for e in eps)
        slo, shi = stats.wilson_interval(n_ok, len(eps), conf)
        tasks[name] = {
            "iqm": point,
            "ci_low": lo,
            "ci_high": hi,
            "success_rate": n_ok / len(eps),
            "success_ci_low": slo,
            "success_ci_high": shi,
            "episodes": len(eps),
            "failures": sum(e["failure"] is not None for e in eps),
        }
    point, lo, hi = stats.iqm_ci(per_task, reps=reps, seed=seed, confidence=conf)
    n_ok = sum(bool(e["success"]) for e in episodes)
    slo, shi = stats.wilson_interval(n_ok, len(episodes), conf)
    poi = None
    if reference_episodes is not None:
        ref = scores_by_task(reference_episodes, names)
        v, plo, phi = stats.probability_of_improvement_ci(
            per_task, ref, reps=reps, seed=seed, confidence=conf
        )
        poi = {"value": v, "ci_low": plo, "ci_high": phi, "reference": reference_info or {}}
    overall = {
        "iqm": point,
        "ci_low": lo,
        "ci_high": hi,
        "success_rate": n_ok / len(episodes),
        "success_ci_low": slo,
        "success_ci_high": shi,
        "episodes": len(episodes),
        "failures": sum(e["failure"] is not None for e in episodes),
        "probability_of_improvement": poi,
    }
    eps_out = [
        {k: e[k] for k in ("task", "index", "seed", "score", "success", "failure", "metrics")}
        for e in episodes
    ]
    run = dict(run or {})
    run.setdefault("episode_timing", [e.get("timing", {}) for e in episodes])
    return {
        "format": CARD_FORMAT,
        "protocol": {"name": protocol.name, "version": protocol.version, "hash": protocol.hash},
        "entry": entry.as_dict(),
        "overall": overall,
        "tasks": tasks,
        "episodes": eps_out,
        "run": run,
    }


def comparable(card: dict) -> dict:
    """The card without its ``run`` section (timings, machine): equal for equal results."""
    return {k: v for k, v in card.items() if k != "run"}


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (never half a file)."""
    import os
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """Write JSON to ``path`` atomically (:func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode())


def load_card(path: str | Path) -> dict:
    d = json.loads(Path(path).read_text())
    if not isinstance(d, dict) or d.get("format") != CARD_FORMAT:
        raise ValueError(f"{path}: expected a score card (format {CARD_FORMAT!r})")
    return d


def committed_reference(protocol) -> dict | None:
    """The committed reference card of ``protocol`` if its hash matches."""
    path = CARD_DIR / protocol.name / "reference.json"
    if not path.exists():
        return None
    card = load_card(path)
    return card if card["protocol"]["hash"] == protocol.hash else None


def _fmt(x: float | None, nd: int = 1) -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def format_card(card: dict) -> str:
    """A terminal rendering of a card."""
    e, p, o = card["entry"], card["protocol"], card["overall"]
    lines = [
        f"score card: {e['name']} ({e['kind']}) under protocol {p['name']} (hash {p['hash'][:12]})",
        f"  {'task':18s} {'IQM':>6s} {'95% CI':>15s} {'success':>8s} {'95% CI':>13s} {'episodes':>8s}",
    ]
    rows = list(card["tasks"].items()) + [("overall", o)]
    for name, t in rows:
        lines.append(
            f"  {name:18s} {_fmt(t['iqm']):>6s} [{_fmt(t['ci_low']):>5s}, {_fmt(t['ci_high']):>5s}] "
            f"{100 * t['success_rate']:7.0f}% [{100 * t['success_ci_low']:3.0f}, "
            f"{100 * t['success_ci_high']:3.0f}]% {t['episodes']:8d}"
        )
    poi = o["probability_of_improvement"]
    if poi is None:
        lines.append(
            "  probability of improvement over the reference: — (no reference result under this "
            "protocol hash: score `reference` with --submit first)"
        )
    else:
        lines.append(
            f"  probability of improvement over the reference: {poi['value']:.2f} "
            f"[{poi['ci_low']:.2f}, {poi['ci_high']:.2f}]"
        )
    if o["failures"]:
        lines.append(f"  failed episodes (policy or runtime errors): {o['failures']}")
        for ep in card["episodes"]:
            if ep["failure"]:
                lines.append(f"    {ep['task']} #{ep['index']} seed {ep['seed']}: {ep['failure']}")
    run = card.get("run", {})
    if "wall_s" in run:
        lines.append(
            f"  wall time {run['wall_s']:.1f} s ({run.get('backend')}, {run.get('workers')} workers)"
        )
    return "\n".join(lines)
