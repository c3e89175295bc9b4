"""Score cards: an entry's episodes under a protocol, aggregated (``scores.stats``).

A card (format ``cheetah3-card/2``) is one JSON object::

    {"format": "cheetah3-card/2",
     "protocol": {"name", "version", "hash"},
     "split": {"kind": "public"}
              | {"kind": "private", "scheme": "hmac-sha256/1", "commitment": HEX},
     "entry": {"name", "kind", "env_kwargs", "description", "file_sha256", "author",
               "sidecar"?, "recipe"?, "runs"?},
     "n_runs": N,
     "overall": {"mean", "ci_low", "ci_high", "success_rate", "success_ci_low",
                 "success_ci_high", "iqm", "episodes", "failures",
                 "probability_of_improvement": {"value", "ci_low", "ci_high",
                                                "reference": {...}} or null},
     "tasks": {TASK: {"mean", "ci_low", "ci_high", "success_rate", "success_ci_low",
                      "success_ci_high", "iqm", "episodes", "failures",
                      "probability_of_improvement": {"value", "ci_low", "ci_high"} or null}},
     "runs": null | {"n", "per_run": [{"name", "tasks": {TASK: mean}, "mean"}],
                     "iqm": {"value", "ci_low", "ci_high"},
                     "profile": {"taus", "profile", "ci_low", "ci_high"}},
     "episodes": [{"task", "index", "run", "seed", "score", "success", "failure", "metrics"}],
     "provenance": {...},   # versions, CPU, platform (scores.provenance): never compared
     "run": {...}}          # timings, backend, workers: never compared

The headline is ``overall.mean``: the mean of the per-task mean episode scores (each task
weighs the same), with a 95 % stratified-bootstrap interval over each task's episodes.
Every episode counts in it, so a fall always costs; the IQM of one run's episodes (the
headline of card format 1) dropped the lowest quarter of each task's episodes, and with
it every fall of an entry that falls on fewer than a quarter of them. The IQM stays where
rliable puts it, across training runs: a recipe entry (``scores.entries``, N >= 3
policies of one recipe) carries ``runs``, the IQM over its runs × tasks matrix of
per-run task means with a bootstrap stratified over runs, and performance profiles over
runs. Per task: the mean episode score with a seeded bootstrap interval, the success
rate with a Wilson interval, and the probability of improvement over the reference (the
Mann–Whitney statistic over the two entries' episodes, resampled independently); overall
the probability of improvement is the mean over tasks (rliable's definition).

Everything but ``run`` and ``provenance`` depends only on the protocol, the split and the
entry, so the same entry gives equal cards (:func:`comparable`) across runs, worker counts
and backends. Under a private split (``scores.private``) the episodes' seeds are not in
the card, only the commitment to the secret that derives them. The probability of
improvement is over the reference entry's episodes under the same protocol hash and split,
when they are available (the store, or a card under
``scores/entries/cards/PROTOCOL/reference.json``). Format-1 cards are read by
:func:`load_card` and rebuilt from their own episodes (:func:`upgrade_card`;
``python -m cheetah3_gym.scores.recard`` rewrites the committed ones).
"""

from __future__ import annotations

import json
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from cheetah3_gym.files import write_atomic
from cheetah3_gym.scores import stats

CARD_FORMAT = "cheetah3-card/2"
CARD_FORMATS = ("cheetah3-card/1", CARD_FORMAT)
"""The formats :func:`load_card` reads (format 1 is rebuilt from its episodes)."""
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
    """The machine in words without its host name (a card is published as it is)."""
    import os

    return f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cpus".replace("  ", " ")


def scores_by_task(episodes: list[dict], task_names) -> list[np.ndarray]:
    return [np.array([e["score"] for e in episodes if e["task"] == t], dtype=float) for t in task_names]


PUBLIC_SPLIT = {"kind": "public"}
PROFILE_TAUS = tuple(float(t) for t in range(0, 101, 5))
"""Thresholds of the performance profiles a recipe card records."""


def _poi(x: list[np.ndarray], y: list[np.ndarray], reps: int, seed: int, conf: float) -> dict:
    v, lo, hi = stats.probability_of_improvement_ci(x, y, reps=reps, seed=seed, confidence=conf)
    return {"value": v, "ci_low": lo, "ci_high": hi}


def _summary(eps: list[dict], per_task: list[np.ndarray], reps: int, seed: int, conf: float) -> dict:
    point, lo, hi = stats.mean_ci(per_task, reps=reps, seed=seed, confidence=conf)
    n_ok = sum(bool(e["success"]) for e in eps)
    slo, shi = stats.wilson_interval(n_ok, len(eps), conf)
    return {
        "mean": point,
        "ci_low": lo,
        "ci_high": hi,
        "success_rate": n_ok / len(eps),
        "success_ci_low": slo,
        "success_ci_high": shi,
        "iqm": stats.iqm(np.concatenate(per_task)),
        "episodes": len(eps),
        "failures": sum(e["failure"] is not None for e in eps),
    }


def _runs_section(entry_dict: dict, episodes: list[dict], names, reps: int, seed: int, conf: float):
    if entry_dict.get("kind") != "recipe":
        return None
    runs = entry_dict.get("runs") or []
    n = max((int(e.get("run", 0)) for e in episodes), default=0) + 1
    per_run, matrix = [], []
    for r in range(n):
        eps = [e for e in episodes if int(e.get("run", 0)) == r]
        means = [float(a.mean()) for a in scores_by_task(eps, names)]
        matrix.append(means)
        per_run.append(
            {
                "name": runs[r]["name"] if r < len(runs) else f"run{r}",
                "tasks": dict(zip(names, means, strict=True)),
                "mean": float(np.mean(means)),
                "success_rate": sum(bool(e["success"]) for e in eps) / len(eps),
            }
        )
    m = np.array(matrix)
    value, lo, hi = stats.iqm_over_runs(m, reps=reps, seed=seed, confidence=conf)
    taus = np.array(PROFILE_TAUS)
    prof, plo, phi = stats.performance_profile(
        [m[:, k] for k in range(m.shape[1])], taus, reps=reps, seed=seed, confidence=conf
    )
    return {
        "n": n,
        "per_run": per_run,
        "iqm": {"value": value, "ci_low": lo, "ci_high": hi},
        "profile": {
            "taus": list(PROFILE_TAUS),
            "profile": prof.tolist(),
            "ci_low": np.asarray(plo).tolist(),
            "ci_high": np.asarray(phi).tolist(),
        },
    }


def _provenance(protocol_hash: str) -> dict:
    from cheetah3_gym.scores import provenance

    return provenance.collect(protocol_hash)


def build_card(
    protocol,
    entry,
    episodes: list[dict],
    run: dict[str, Any] | None = None,
    reference_episodes: list[dict] | None = None,
    reference_info: dict | None = None,
    *,
    split: dict | None = None,
    provenance: dict | None = None,
) -> dict:
    """The score card of ``entry``'s ``episodes`` under ``protocol`` (module docstring).

    ``entry`` is an :class:`scores.entries.Entry` or its ``as_dict()``; ``split`` the
    private split's record (``scores.private.PrivateSplit.record``), public when None;
    ``provenance`` the stack that ran the episodes (:func:`scores.provenance.collect` of
    this process when None)."""
    b = protocol.bootstrap
    reps, seed, conf = int(b["reps"]), int(b["seed"]), float(b["confidence"])
    names = protocol.task_names
    entry_dict = entry if isinstance(entry, dict) else entry.as_dict()
    split = dict(split or PUBLIC_SPLIT)
    per_task = scores_by_task(episodes, names)
    ref = scores_by_task(reference_episodes, names) if reference_episodes is not None else None
    tasks = {}
    for k, (name, sc) in enumerate(zip(names, per_task, strict=True)):
        eps = [e for e in episodes if e["task"] == name]
        t = _summary(eps, [sc], reps, seed + 1 + k, conf)
        t["probability_of_improvement"] = (
            None if ref is None else _poi([sc], [ref[k]], reps, seed + 1 + k, conf)
        )
        tasks[name] = t
    overall = _summary(episodes, per_task, reps, seed, conf)
    overall["probability_of_improvement"] = (
        None if ref is None else {**_poi(per_task, ref, reps, seed, conf), "reference": reference_info or {}}
    )
    private = split.get("kind") == "private"
    eps_out = []
    for e in episodes:
        d = {k: e[k] for k in ("task", "index", "seed", "score", "success", "failure", "metrics")}
        d["run"] = int(e.get("run", 0))
        if private:
            d["seed"] = None
        eps_out.append(d)
    runs = _runs_section(entry_dict, episodes, names, reps, seed, conf)
    run = dict(run or {})
    run.setdefault("episode_timing", [e.get("timing", {}) for e in episodes])
    return {
        "format": CARD_FORMAT,
        "protocol": {"name": protocol.name, "version": protocol.version, "hash": protocol.hash},
        "split": split,
        "entry": entry_dict,
        "n_runs": runs["n"] if runs is not None else 1,
        "overall": overall,
        "tasks": tasks,
        "runs": runs,
        "episodes": eps_out,
        "provenance": provenance if provenance is not None else _provenance(protocol.hash),
        "run": run,
    }


def comparable(card: dict) -> dict:
    """The card without its ``run`` and ``provenance`` sections (timings, machine,
    versions): equal for equal results."""
    return {k: v for k, v in card.items() if k not in ("run", "provenance")}


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """Write JSON to ``path`` atomically (``cheetah3_gym.files.write_atomic``)."""
    return write_atomic(path, json.dumps(obj, indent=1, sort_keys=True) + "\n")


def upgrade_card(card: dict, protocol=None, reference_episodes: list[dict] | None = None) -> dict:
    """A format-1 card rebuilt in format 2 from its own episodes (nothing re-run): the
    same entry, episodes and run record, the new aggregates, and a provenance that says
    the stack that ran the episodes was not recorded. ``protocol`` defaults to the shipped
    protocol of the card's name, whose hash must match."""
    if card.get("format") == CARD_FORMAT:
        return card
    from cheetah3_gym.scores.protocol import load_protocol

    p = card["protocol"]
    if protocol is None:
        protocol = load_protocol(p["name"])
    if protocol.hash != p["hash"]:
        raise ValueError(
            f"card of {card['entry']['name']!r} was scored under protocol {p['name']} hash "
            f"{p['hash'][:12]}, not {protocol.name} {protocol.hash[:12]}: cannot rebuild it"
        )
    return rebuild_card(card, protocol, reference_episodes)


def rebuild_card(
    card: dict, protocol, reference_episodes: list[dict] | None = None, reference_info: dict | None = None
) -> dict:
    """``card`` (format 1 or 2) re-aggregated from its own episodes under the current
    format: entry, split, episodes and provenance kept (format 1 recorded none: it says
    so), the ``run`` record kept but for the store's machine path."""
    poi = card["overall"].get("probability_of_improvement")
    run = dict(card.get("run", {}))
    if "stored" in run:
        run["stored"] = {k: (Path(v).name if k == "db" else v) for k, v in run["stored"].items()}
    prov = card.get("provenance") or {
        "recorded": False,
        "note": "scored under card format 1, which recorded no versions or CPU; "
        "aggregates rebuilt from the card's own episodes (python -m cheetah3_gym.scores.recard)",
        "protocol_hash": protocol.hash,
    }
    return build_card(
        protocol,
        card["entry"],
        card["episodes"],
        run,
        reference_episodes,
        reference_info if reference_info is not None else (poi or {}).get("reference"),
        split=card.get("split"),
        provenance=prov,
    )


def load_card(path: str | Path) -> dict:
    """Read a score card (format 1 or 2; format 1 rebuilt in format 2 in memory)."""
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as e:
        raise ValueError(f"{path}: not a readable score card ({e})") from None
    if not isinstance(d, dict) or d.get("format") not in CARD_FORMATS:
        raise ValueError(f"{path}: expected a score card (format {CARD_FORMAT!r})")
    return upgrade_card(d) if d["format"] != CARD_FORMAT else d


def card_dir(protocol_name: str, split: dict | None = None) -> Path:
    """Where the committed cards of a protocol and split live: ``cards/NAME`` for the
    public seeds, ``cards/NAME-private`` for the private split."""
    private = (split or PUBLIC_SPLIT).get("kind") == "private"
    return CARD_DIR / (f"{protocol_name}-private" if private else protocol_name)


def reference_source(folder: str) -> str:
    """How a card names the committed reference card it was compared with: the file's path
    in the repository (the scorer, ``recard`` and the baselines' run write the same)."""
    return f"scores/entries/cards/{folder}/reference.json"


def committed_reference(protocol, split: dict | None = None) -> dict | None:
    """The committed reference card of ``protocol`` and ``split`` if its hash (and the
    private split's commitment) match."""
    split = split or PUBLIC_SPLIT
    path = card_dir(protocol.name, split) / "reference.json"
    if not path.exists():
        return None
    card = load_card(path)
    same = card["protocol"]["hash"] == protocol.hash and card.get("split", PUBLIC_SPLIT) == split
    return card if same else None


def _fmt(x: float | None, nd: int = 1) -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def format_card(card: dict) -> str:
    """A terminal rendering of a card."""
    e, p, o = card["entry"], card["protocol"], card["overall"]
    split = card.get("split", PUBLIC_SPLIT)
    where = (
        "public seeds"
        if split.get("kind") != "private"
        else f"private seeds (commitment {split['commitment'][:16]}…)"
    )
    n_runs = card.get("n_runs", 1)
    lines = [
        f"score card: {e['name']} ({e['kind']}, {n_runs} run{'s' if n_runs != 1 else ''}) under protocol "
        f"{p['name']} (hash {p['hash'][:12]}), {where}",
        f"  {'task':18s} {'mean':>6s} {'95% CI':>15s} {'success':>8s} {'95% CI':>13s} {'P(>ref)':>8s} "
        f"{'episodes':>8s}",
    ]
    rows = list(card["tasks"].items()) + [("overall", o)]
    for name, t in rows:
        poi = t.get("probability_of_improvement")
        lines.append(
            f"  {name:18s} {_fmt(t['mean']):>6s} [{_fmt(t['ci_low']):>5s}, {_fmt(t['ci_high']):>5s}] "
            f"{100 * t['success_rate']:7.0f}% [{100 * t['success_ci_low']:3.0f}, "
            f"{100 * t['success_ci_high']:3.0f}]% {_fmt(poi and poi['value'], 2):>8s} {t['episodes']:8d}"
        )
    runs = card.get("runs")
    if runs:
        iq = runs["iqm"]
        lines.append(
            f"  across {runs['n']} runs: IQM of runs × tasks {iq['value']:.1f} "
            f"[{iq['ci_low']:.1f}, {iq['ci_high']:.1f}] (bootstrap over runs)"
        )
        for r in runs["per_run"]:
            per = ", ".join(f"{k} {v:.1f}" for k, v in r["tasks"].items())
            lines.append(f"    {r['name']}: mean {r['mean']:.1f} ({per})")
    poi = o["probability_of_improvement"]
    if poi is None:
        lines.append(
            "  probability of improvement over the reference: — (no reference result under this "
            "protocol hash and split: score `reference` with --submit first)"
        )
    else:
        lines.append(
            f"  probability of improvement over the reference: {poi['value']:.2f} "
            f"[{poi['ci_low']:.2f}, {poi['ci_high']:.2f}] (mean over tasks)"
        )
    if o["failures"]:
        lines.append(f"  failed episodes (policy or runtime errors): {o['failures']}")
        for ep in card["episodes"]:
            if ep["failure"]:
                seed = "private" if ep["seed"] is None else ep["seed"]
                lines.append(f"    {ep['task']} #{ep['index']} seed {seed}: {ep['failure']}")
    run = card.get("run", {})
    if "wall_s" in run:
        lines.append(
            f"  wall time {run['wall_s']:.1f} s ({run.get('backend')}, {run.get('workers')} workers)"
        )
    return "\n".join(lines)
