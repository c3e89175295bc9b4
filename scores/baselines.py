"""Compute the baseline entries' score cards (never typed): one command per protocol.

    python -m cheetah3_gym.scores.baselines --protocol smoke [--workers 2] [--submit] [--db PATH]
                               [--private-seeds FILE]

scores ``reference`` first, then ``qp``, ``ground_truth``, ``no_contact_detection`` and
``null`` (``scores.entries``) against it, and writes each card atomically to
``scores/entries/cards/PROTOCOL/NAME.json`` (the committed record the README's table is
made from: ``cheetah3 leaderboard --protocol smoke --cards scores/entries/cards/smoke
--markdown``). ``--submit`` also appends every card to the store. ``--private-seeds FILE``
scores them on the protocol's private split (``scores.private``) into
``scores/entries/cards/PROTOCOL-private/``. One entry alone is
``cheetah3 score NAME --protocol PROTOCOL --submit NAME --out scores/entries/cards/PROTOCOL/NAME.json``.
"""

from __future__ import annotations

import argparse
import sys
import time

from cheetah3_gym.scores.card import (
    build_card,
    card_dir,
    format_card,
    git_revision,
    machine,
    package_version,
    reference_source,
    write_json_atomic,
)
from cheetah3_gym.scores.entries import BASELINES, REFERENCE, load_entry
from cheetah3_gym.scores.evaluate import evaluate
from cheetah3_gym.scores.protocol import load_protocol


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cheetah3_gym.scores.baselines", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--protocol", default="smoke")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--entries", default=",".join(BASELINES), help="comma-separated baseline names")
    ap.add_argument("--submit", action="store_true", help="also append the cards to the store")
    ap.add_argument("--db", default=None)
    ap.add_argument(
        "--private-seeds", default=None, metavar="FILE", help="the keeper's secret (scores.private)"
    )
    args = ap.parse_args(argv)
    protocol = load_protocol(args.protocol)
    split = None
    if args.private_seeds is not None:
        from cheetah3_gym.scores.private import load_split

        split = load_split(args.private_seeds)
    record = split.record if split is not None else None
    seeds = split.seeds(protocol) if split is not None else None
    names = [n.strip() for n in args.entries.split(",") if n.strip()]
    if REFERENCE in names:
        names.remove(REFERENCE)
        names.insert(0, REFERENCE)
    out_dir = card_dir(protocol.name, record)
    ref_eps = None
    ref_path = out_dir / f"{REFERENCE}.json"
    if REFERENCE not in names and ref_path.exists():
        from cheetah3_gym.scores.card import load_card

        ref = load_card(ref_path)
        if ref["protocol"]["hash"] == protocol.hash and ref.get("split") == (record or {"kind": "public"}):
            ref_eps = ref["episodes"]
    for name in names:
        entry = load_entry(name, protocol)
        t0 = time.perf_counter()
        episodes, run = evaluate(protocol, entry, workers=args.workers, seeds=seeds)
        run.update(package_version=package_version(), git_revision=git_revision(), machine=machine())
        if name == REFERENCE:
            ref_eps = episodes
        info = {
            "source": "this run" if name == REFERENCE else reference_source(out_dir.name),
            "name": REFERENCE,
        }
        card = build_card(
            protocol, entry, episodes, run, ref_eps, info if ref_eps is not None else None, split=record
        )
        write_json_atomic(out_dir / f"{name}.json", card)
        if args.submit:
            from cheetah3_gym.scores.store import Store

            with Store(args.db) as store:
                store.add(name, card)
        print(format_card(card), flush=True)
        print(
            f"  -> {out_dir / (name + '.json')} ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
