"""The board's cards, collected and checked: read from a folder of cards or the results
store, format 1 rebuilt in format 2, each refused (one line naming the file and the field)
when it lacks what the board reads, one card per entry and split, and the probability of
improvement recomputed against the reference card of the same split."""

from __future__ import annotations

import json
import re
from pathlib import Path

from cheetah3_gym.scores import stats
from cheetah3_gym.scores.card import (
    CARD_FORMAT,
    PUBLIC_SPLIT,
    load_card,
    scores_by_task,
    upgrade_card,
)
from cheetah3_gym.scores.entries import REFERENCE
from cheetah3_gym.scores.report.board import _ordered
from cheetah3_gym.scores.report.fields import _clean, _name, _number, _private, _recipe, _split

_SUMMARY = ("mean", "ci_low", "ci_high", "success_rate", "success_ci_low", "success_ci_high", "episodes")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def collect_cards(protocol, db: str | None = None, cards_dir: str | None = None) -> list[dict]:
    """The board's cards (the package docstring): recipes, then single policies and controllers,
    each best headline first, an entry's private card right after its public one."""
    if cards_dir is not None:
        folder = Path(cards_dir)
        if not folder.is_dir():
            raise ValueError(f"--cards {_clean(cards_dir)!r}: not a folder")
        folders = [folder]
        private = folder.resolve().with_name(folder.resolve().name + "-private")
        if not folder.resolve().name.endswith("-private") and private.is_dir():
            folders.append(private)
        cards = [_read_card(p, protocol) for d in folders for p in sorted(d.glob("*.json"))]
    else:
        from cheetah3_gym.scores.store import Store, default_db_path

        path = Path(db) if db is not None else default_db_path()
        if not path.exists():
            raise ValueError(
                f"no results store at {path}: score entries with `cheetah3 score ENTRY --submit "
                "NAME` first, or give --db PATH or --cards DIR"
            )
        with Store(path, readonly=True) as store:
            cards = store.latest(protocol.hash)
        cards = [_stored_card(c, protocol) for c in cards]
    _check_unique(cards)
    _recompute_improvement(cards, protocol)
    return _ordered(cards)


def _check_card(c: dict, protocol, where: str) -> None:
    """Refuse (one line) a card that lacks what the board reads, naming the field."""

    def bad(field: str, value, expected: str):
        raise ValueError(f"{where}: {field} = {_clean(repr(value))[:60]}: expected {expected}")

    e = c.get("entry")
    if not isinstance(e, dict):
        bad("entry", e, "an object")
    if not isinstance(e.get("name"), str) or not e["name"].strip():
        bad("entry.name", e.get("name"), "a non-empty string")
    for k in ("kind", "description"):
        if not isinstance(e.get(k, ""), str):
            bad(f"entry.{k}", e.get(k), "a string")
    tasks = c.get("tasks")
    if not isinstance(tasks, dict):
        bad("tasks", tasks, "an object with one entry per task")
    for field, s in [("overall", c.get("overall"))] + [
        (f"tasks.{t}", tasks.get(t)) for t in protocol.task_names
    ]:
        if not isinstance(s, dict):
            bad(field, s, "an object of aggregates")
        for k in _SUMMARY:
            if not _number(s.get(k)):
                bad(f"{field}.{k}", s.get(k), "a number")
    eps = c.get("episodes")
    if not isinstance(eps, list) or not eps:
        bad("episodes", eps, "a list of episodes")
    for i, ep in enumerate(eps):
        if (
            not isinstance(ep, dict)
            or ep.get("task") not in protocol.task_names
            or not _number(ep.get("score"))
        ):
            bad(f"episodes[{i}]", ep, "an episode of a protocol task with a numeric score")
    missing = set(protocol.task_names) - {ep["task"] for ep in eps}
    if missing:
        bad("episodes", f"none of task {sorted(missing)[0]}", "at least one episode of every task")
    if not isinstance(c.get("n_runs", 1), int) or c.get("n_runs", 1) < 1:
        bad("n_runs", c.get("n_runs"), "a positive integer")
    split = c.get("split", PUBLIC_SPLIT)
    if not isinstance(split, dict) or split.get("kind") not in ("public", "private"):
        bad("split", split, '{"kind": "public"} or a private split')
    if split["kind"] == "private" and not _HEX64.match(str(split.get("commitment"))):
        bad("split.commitment", split.get("commitment"), "the secret's SHA-256, 64 hex digits")


def _read_card(path: Path, protocol) -> dict:
    where = _clean(str(path))
    try:
        c = load_card(path)
        p = c["protocol"]
        if p["hash"] != protocol.hash:
            raise ValueError(
                f"{where}: scored under protocol {_clean(p['name'])} hash {_clean(p['hash'])[:12]}, "
                f"not {protocol.name} {protocol.hash[:12]}"
            )
        _check_card(c, protocol, where)
    except ValueError as e:
        raise ValueError(_clean(str(e))) from None
    except (KeyError, TypeError, AttributeError, IndexError) as e:
        raise ValueError(f"{where}: not a score card ({type(e).__name__}: {_clean(e)[:60]})") from None
    c["submission"] = {"name": c["entry"]["name"], "submitted_at": "", "id": None}
    return c


def _stored_card(c: dict, protocol) -> dict:
    """A card from the store in format 2 (format 1 rebuilt from its episodes), checked."""
    sub = c.get("submission", {})
    where = f"the store's entry {_clean(sub.get('name'))!r} (id {sub.get('id')})"
    try:
        if c.get("format") != CARD_FORMAT:
            c = upgrade_card(c, protocol)
        _check_card(c, protocol, where)
    except ValueError as e:
        raise ValueError(_clean(str(e))) from None
    except (KeyError, TypeError, AttributeError, IndexError) as e:
        raise ValueError(f"{where}: not a score card ({type(e).__name__}: {_clean(e)[:60]})") from None
    c["submission"] = sub
    return c


def _check_unique(cards: list[dict]) -> None:
    seen = {}
    for c in cards:
        key = (_recipe(c), _name(c), _private(c))
        if key in seen:
            raise ValueError(
                f"two {'private' if key[2] else 'public'} cards of entry {_clean(key[1])!r}: "
                "expected one card per entry and split"
            )
        seen[key] = c


def _recompute_improvement(cards: list[dict], protocol) -> None:
    """Each card's probability of improvement over the reference card of its split, per
    task and overall, into ``card["board"]`` (the card itself stays as read)."""
    b = protocol.bootstrap
    reps, seed, conf = int(b["reps"]), int(b["seed"]), float(b["confidence"])
    names = protocol.task_names
    groups: dict[str, list[dict]] = {}
    for c in cards:
        groups.setdefault(json.dumps(_split(c), sort_keys=True), []).append(c)
    for group in groups.values():
        ref = next((c for c in group if _name(c) == REFERENCE and not _recipe(c)), None)
        if ref is None:
            continue
        y = scores_by_task(ref["episodes"], names)
        for c in group:
            x = scores_by_task(c["episodes"], names)
            tasks = {}
            for k, t in enumerate(names):
                v, lo, hi = stats.probability_of_improvement_ci(
                    [x[k]], [y[k]], reps=reps, seed=seed + 1 + k, confidence=conf
                )
                tasks[t] = {"value": v, "ci_low": lo, "ci_high": hi}
            v, lo, hi = stats.probability_of_improvement_ci(x, y, reps=reps, seed=seed, confidence=conf)
            ref_id = (ref.get("submission") or {}).get("id")
            c["board"] = {
                "probability_of_improvement": {
                    "value": v,
                    "ci_low": lo,
                    "ci_high": hi,
                    "reference": {"name": REFERENCE, "id": ref_id},
                },
                "tasks": tasks,
            }
