"""Rewrite score cards in the current card format from their own episodes (nothing re-run).

    python -m cheetah3_gym.scores.recard [--protocol v1] [--cards DIR] [--check]

For every card in ``DIR`` (default: the committed ``scores/entries/cards/PROTOCOL``), the
per-episode scores, successes and metrics stay as they were scored; the aggregates (the
mean-of-task-means headline, per-task means, success intervals, the probability of
improvement over the folder's ``reference`` card) are computed anew (``scores.card``),
machine paths are dropped, a controller entry's description follows its committed
entry file where the keywords it ran with are unchanged, and a recipe's description and
sidecars follow its committed folder where its policies' bytes are unchanged. The reference card is rebuilt
first so every other card is compared with the same reference episodes. ``--check``
writes nothing and exits 1 when a card would change (a test holds the committed cards to
it).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cheetah3_gym.scores.card import (
    CARD_FORMAT,
    card_dir,
    comparable,
    rebuild_card,
    reference_source,
    write_json_atomic,
)
from cheetah3_gym.scores.entries import REFERENCE
from cheetah3_gym.scores.protocol import load_protocol


def _read(path: Path) -> dict:
    d = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(d, dict) or "episodes" not in d or "protocol" not in d:
        raise ValueError(f"{path}: not a score card")
    return d


def _current_description(card: dict, protocol) -> dict:
    """A controller entry's card with the committed entry file's description (and that
    file's hash) where the file's keywords are the ones the card's episodes ran with: a
    description that was corrected after scoring (e.g. ``ground_truth``'s) reaches the
    page, while a card whose keywords differ keeps the entry it was scored with."""
    from cheetah3_gym.scores.entries import ENTRY_DIR, load_entry

    e = card["entry"]
    if e.get("kind") == "recipe" and (ENTRY_DIR / e["name"] / "recipe.json").exists():
        return _current_recipe(card, protocol)
    if e.get("kind") != "controller" or not (ENTRY_DIR / f"{e['name']}.json").exists():
        return card
    current = load_entry(e["name"], protocol)
    if current.env_kwargs != e["env_kwargs"] or current.description == e["description"]:
        return card
    entry = {**e, "description": current.description, "file_sha256": current.file_sha256}
    return {**card, "entry": entry}


def _current_recipe(card: dict, protocol) -> dict:
    """A recipe's card with the committed recipe's description and sidecars where its runs
    are the same policies (the same names and ONNX bytes) that the episodes ran: metadata
    corrected after scoring (a training command's paths) reaches the card, and a recipe
    whose policies changed keeps the entry it was scored with."""
    from cheetah3_gym.scores.entries import ENTRY_DIR, load_entry

    e = card["entry"]
    current = load_entry(str(ENTRY_DIR / e["name"]), protocol).as_dict()
    runs = [(r["name"], r["file_sha256"]) for r in e.get("runs", [])]
    if runs != [(r["name"], r["file_sha256"]) for r in current["runs"]]:
        return card
    return {**card, "entry": {**current, "name": e["name"]}}


def recard(folder: Path, protocol) -> list[tuple[Path, dict, dict]]:
    """(path, old card, new card) for every card in ``folder``, the reference first."""
    paths = sorted(folder.glob("*.json"), key=lambda p: (p.stem != REFERENCE, p.stem))
    if not paths:
        raise ValueError(f"{folder}: no cards (*.json)")
    out, ref_eps = [], None
    for path in paths:
        old = _read(path)
        if old["protocol"]["hash"] != protocol.hash:
            raise ValueError(
                f"{path}: scored under protocol hash {old['protocol']['hash'][:12]}, not "
                f"{protocol.name} {protocol.hash[:12]}"
            )
        info = {"name": REFERENCE, "source": reference_source(folder.name)}
        if path.stem == REFERENCE:
            ref_eps = old["episodes"]
            info = {"name": REFERENCE, "source": "this run"}
        new = rebuild_card(
            _current_description(old, protocol), protocol, ref_eps, info if ref_eps is not None else None
        )
        out.append((path, old, new))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cheetah3_gym.scores.recard", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--protocol", default="v1")
    ap.add_argument("--cards", default=None, metavar="DIR")
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if a card would change")
    args = ap.parse_args(argv)
    try:
        protocol = load_protocol(args.protocol)
        folder = Path(args.cards) if args.cards else card_dir(protocol.name)
        results = recard(folder, protocol)
    except ValueError as e:
        print(f"python -m cheetah3_gym.scores.recard: error: {e}", file=sys.stderr)
        return 2
    stale = 0
    for path, old, new in results:
        same = old.get("format") == CARD_FORMAT and comparable(old) == comparable(new) and old == new
        o, was = new["overall"], old["overall"].get("iqm", float("nan"))
        state = "unchanged" if same else ("would change" if args.check else "rewritten")
        print(
            f"{path.name:34s} mean {o['mean']:5.1f} [{o['ci_low']:5.1f}, {o['ci_high']:5.1f}]  "
            f"success {100 * o['success_rate']:3.0f}%  (was IQM {was:.1f})"
            f"  {state}"
        )
        if not same:
            stale += 1
            if not args.check:
                write_json_atomic(path, new)
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
