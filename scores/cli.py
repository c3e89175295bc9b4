"""``cheetah3 score`` and ``cheetah3 leaderboard``.

    cheetah3 score reference|qp|ENTRY.json|POLICY.onnx [--protocol v1|smoke] [--workers N]
                   [--backend process|ray] [--address ADDR] [--submit NAME] [--db PATH]
                   [--json] [--out CARD.json]
    cheetah3 leaderboard [--protocol v1|smoke] [--db PATH | --cards DIR] [--markdown]
                   [--html DIR]

``score`` validates the entry against the protocol before any episode runs, runs every
episode (progress bar with ETA on a terminal), prints the score card (``--json``: one
JSON object), appends it to the store with ``--submit NAME`` and writes it with
``--out``. ``leaderboard`` shows each submitted name's latest card under the protocol.

Before the first episode, ``score`` checks every path it will write (``--db``, ``--out``)
and caps ``--workers`` at the CPUs this process may use; the finished episodes are kept
in a journal as they finish (``scores.outputs``), and Ctrl-C stops the run with exit code
130 and one line naming the journal. ``leaderboard`` opens the store read-only, checks
``--html`` before it reads, and says which protocols the store holds when it holds
nothing under the one asked for.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def _workers(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a positive integer")
    return v


def max_workers() -> int:
    """The CPUs this process may use: the cap of ``--workers``."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _worker_count(text: str) -> int:
    v = _workers(text)
    if v > max_workers():
        raise argparse.ArgumentTypeError(
            f"{text!r:.40}: expected at most {max_workers()} (the CPUs this process may use)"
        )
    return v


def add_parser(subparsers) -> None:
    """Register ``score`` and ``leaderboard`` on the ``cheetah3`` command's subparsers."""
    sc = subparsers.add_parser("score", help="score an entry or an ONNX policy under a protocol")
    sc.add_argument(
        "entry",
        nargs="?",
        help="reference, qp, another name in scores/entries, ENTRY.json, POLICY.onnx, or a recipe "
        "(NAME.recipe.json, or a folder holding recipe.json: N >= 3 policies, one per training seed)",
    )
    sc.add_argument("--protocol", default="v1", help="protocol name (v1, smoke) or a protocol JSON path")
    sc.add_argument(
        "--workers",
        type=_worker_count,
        default=min(2, max_workers()),
        help="parallel episodes (default: 2, or 1 on a one-core machine)",
    )
    sc.add_argument("--backend", default="process", choices=("process", "ray"))
    sc.add_argument("--address", default=None, help="Ray cluster address (--backend ray)")
    sc.add_argument("--submit", default=None, metavar="NAME", help="append the result to the store as NAME")
    sc.add_argument(
        "--db",
        default=None,
        help="results store (SQLite); default $CHEETAH3_SCORES_DB or "
        "~/.local/share/cheetah3-gym/scores.sqlite",
    )
    sc.add_argument(
        "--private-seeds",
        default=None,
        metavar="FILE",
        help="the leaderboard keeper's secret: score on the protocol's private split (seeds derived "
        "from the secret, scores.private); the card records a commitment, not the seeds",
    )
    sc.add_argument(
        "--verify",
        default=None,
        metavar="CARD.json",
        help="re-run the card's episodes with its entry (scores.verify): bit-identical, or what differs "
        "and whether the re-run agrees statistically (exit 1 when it does not); no ENTRY needed",
    )
    sc.add_argument(
        "--episodes",
        type=_workers,
        default=None,
        metavar="K",
        help="with --verify: re-run K episodes spread over the tasks (default: all)",
    )
    sc.add_argument("--json", action="store_true", help="print the card as one JSON object")
    sc.add_argument("--out", default=None, metavar="CARD.json", help="also write the card here")
    sc.set_defaults(handler=cmd_score)
    lb = subparsers.add_parser("leaderboard", help="the latest score of every submitted entry")
    lb.add_argument("--protocol", default="v1", help="protocol name or path")
    lb.add_argument("--db", default=None, help="results store (default as for score)")
    lb.add_argument(
        "--cards", default=None, metavar="DIR", help="read score cards (*.json) from DIR instead of the store"
    )
    lb.add_argument("--markdown", action="store_true", help="print a Markdown table")
    lb.add_argument("--html", default=None, metavar="DIR", help="write a static page with figures to DIR")
    lb.set_defaults(handler=cmd_leaderboard)


def _err(cmd: str, msg: str) -> int:
    """Bad input: ``cheetah3 CMD: error: MSG`` on stderr and exit code 2 (the front door's
    ``CommandError``)."""
    from cheetah3_gym.errors import CommandError
    from cheetah3_gym.scores.safety import clean_text

    raise CommandError(clean_text(msg))


def _check_score_outputs(args) -> None:
    """Every path ``score`` will write or read back, before the first episode (``ValueError``)."""
    from pathlib import Path

    from cheetah3_gym.scores.outputs import check_output_file
    from cheetah3_gym.scores.store import check_store_path, default_db_path

    db = Path(args.db) if args.db else default_db_path()
    if args.submit is not None:
        check_store_path(db, write=True)
        if getattr(args, "private_seeds", None) is not None and db.exists() and db.stat().st_size:
            from cheetah3_gym.scores.store import Store

            with Store(db, readonly=True) as store:
                if not store.takes_null_seeds():
                    raise ValueError(
                        f"--db {db}: this store predates private splits (its episodes need a seed): "
                        "store private cards in a new --db"
                    )
    elif db.exists():
        check_store_path(db, write=False)  # read for the reference's episodes
    if args.out:
        check_output_file(args.out, "--out")


def _check_out_spares_inputs(out, protocol_arg: str, entry) -> None:
    """``--out`` must not name a file the run reads: the protocol, the entry JSON, a policy
    or its sidecar, a recipe (``ValueError``)."""
    from pathlib import Path

    from cheetah3_gym.scores.entries import ENTRY_DIR

    inputs = [Path(protocol_arg)] if Path(protocol_arg).is_file() else []
    subs = [r.submission for r in entry.runs] if entry.kind == "recipe" else [entry.submission]
    for sub in subs:
        if sub is not None:
            inputs += [sub.onnx_path, sub.sidecar_path]
    if entry.kind == "controller":
        inputs.append(ENTRY_DIR / f"{entry.name}.json")
    target = Path(out).resolve()
    for p in inputs:
        if Path(p).resolve() == target:
            raise ValueError(f"--out {out}: the run reads this file ({p}): expected a new path for the card")


def _store_holds(db, protocol) -> str:
    """One line: the store has nothing under ``protocol``, and what it does hold."""
    from cheetah3_gym.scores.store import Store, default_db_path

    with Store(db or default_db_path(), readonly=True) as store:
        held = store.protocols()
    what = f"no entries under protocol {protocol.name} (hash {protocol.hash[:12]}) in {store.path}"
    if not held:
        return f"{what}: the store holds no entries"
    return f"{what}; it holds " + ", ".join(
        f"{p['name']} v{p['version']} (hash {p['hash'][:12]}, {p['entries']} entries)" for p in held
    )


def _reference_for(protocol, entry, episodes, db_path, split=None):
    """(reference episodes, info) for the probability of improvement under the same
    protocol hash and split (public, or private with the same commitment), or (None, None)."""
    from cheetah3_gym.scores.card import PUBLIC_SPLIT, card_dir, committed_reference, reference_source
    from cheetah3_gym.scores.entries import REFERENCE

    split = split or PUBLIC_SPLIT
    if entry.kind == "controller" and entry.name == REFERENCE and not entry.env_kwargs:
        return episodes, {"source": "this run", "name": REFERENCE}
    from cheetah3_gym.scores.store import Store, default_db_path

    path = db_path or default_db_path()
    if os.path.exists(path):
        with Store(path, readonly=True) as store:
            cards = store.latest(protocol.hash, REFERENCE)
        cards = [c for c in cards if c.get("split", PUBLIC_SPLIT) == split]
        if cards:
            c = cards[-1]
            return c["episodes"], {"source": "store", "name": REFERENCE, "id": c["submission"]["id"]}
    c = committed_reference(protocol, split)
    if c is not None:
        source = reference_source(card_dir(protocol.name, split).name)
        return c["episodes"], {"source": source, "name": REFERENCE}
    return None, None


def cmd_verify(args) -> int:
    """``cheetah3 score --verify CARD.json [--episodes K] [ENTRY]`` (``scores.verify``)."""
    from cheetah3_gym.scores.card import load_card
    from cheetah3_gym.scores.verify import exit_code, format_verify, verify_card

    try:
        card = load_card(args.verify)
        report = verify_card(
            card, args.episodes, args.workers, entry=args.entry, private_seeds=args.private_seeds
        )
    except ValueError as e:
        return _err("score", f"--verify {args.verify}: {e}")
    if args.json:
        print(json.dumps(report, sort_keys=True, default=str))
    else:
        print(format_verify(report))
    return exit_code(report)


def cmd_score(args) -> int:
    from cheetah3_gym.scores.card import (
        build_card,
        format_card,
        git_revision,
        machine,
        package_version,
    )
    from cheetah3_gym.scores.entries import check_name, load_entry
    from cheetah3_gym.scores.evaluate import evaluate
    from cheetah3_gym.scores.protocol import load_protocol

    if args.verify is not None:
        return cmd_verify(args)
    if args.episodes is not None:
        return _err("score", "--episodes: only with --verify CARD.json (a score runs every episode)")
    if args.entry is None:
        return _err("score", "expected an ENTRY to score (or --verify CARD.json)")
    try:
        protocol = load_protocol(args.protocol)
        entry = load_entry(args.entry, protocol)
        if args.submit is not None:
            check_name(args.submit)
    except ValueError as e:
        return _err("score", str(e))
    split = None
    if args.private_seeds is not None:
        from cheetah3_gym.scores.private import load_split

        try:
            split = load_split(args.private_seeds)
        except ValueError as e:
            return _err("score", str(e))
    if args.address is not None and args.backend != "ray":
        return _err("score", f"--address {args.address!r}: only --backend ray joins a cluster")
    try:
        _check_score_outputs(args)
        if args.out:
            _check_out_spares_inputs(args.out, args.protocol, entry)
    except ValueError as e:
        return _err("score", str(e))
    from cheetah3_gym.scores.outputs import Journal

    n_planned = protocol.n_episodes * getattr(entry, "n_runs", 1)
    p = protocol
    journal = Journal(
        args.out,
        {"protocol": {"name": p.name, "version": p.version, "hash": p.hash}, "entry": entry.name},
        keep_seeds=getattr(args, "private_seeds", None) is None,
    )

    bar = None
    try:
        from tqdm import tqdm

        bar = tqdm(
            total=protocol.n_episodes,
            unit="episode",
            file=sys.stderr,
            disable=None,
            desc=f"{entry.name} on {protocol.name}",
        )
    except ImportError:
        pass

    def progress(result, done, total):
        journal.add(result)
        if bar is not None:
            bar.set_postfix_str(f"{result['task']} #{result['index']}: {result['score']:.0f}")
            bar.update(1)

    try:
        episodes, run = evaluate(
            protocol,
            entry,
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            progress=progress,
            seeds=split.seeds(protocol) if split is not None else None,
        )
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        print(
            f"cheetah3 score: interrupted: {journal.count} of {n_planned} episodes finished, kept in "
            f"{journal.keep()}",
            file=sys.stderr,
        )
        return 130
    except (RuntimeError, ValueError) as e:
        journal.discard()
        return _err("score", str(e))
    finally:
        if bar is not None:
            bar.close()
    run.update(package_version=package_version(), git_revision=git_revision(), machine=machine())
    record = split.record if split is not None else None
    ref_eps, ref_info = _reference_for(protocol, entry, episodes, args.db, record)
    card = build_card(protocol, entry, episodes, run, ref_eps, ref_info, split=record)
    if args.submit is not None:
        from cheetah3_gym.scores.store import Store

        with Store(args.db) as store:
            entry_id = store.add(args.submit, card)
        card["run"]["stored"] = {"db": store.path.name, "id": entry_id}  # no machine path in a card
    if args.out:
        from cheetah3_gym.scores.card import write_json_atomic

        write_json_atomic(args.out, card)
    if args.json:
        print(json.dumps(card, sort_keys=True))
    else:
        print(format_card(card))
        if args.submit is not None:
            print(f"  stored as {args.submit!r} (id {entry_id}) in {store.path}")
    journal.discard()  # the card holds every episode now
    return 0


def cmd_leaderboard(args) -> int:
    from cheetah3_gym.scores import report
    from cheetah3_gym.scores.protocol import load_protocol

    try:
        protocol = load_protocol(args.protocol)
        if args.html:
            from cheetah3_gym.scores.outputs import check_output_dir

            check_output_dir(args.html, "--html")
        cards = report.collect_cards(protocol, db=args.db, cards_dir=args.cards)
        if not cards and args.cards is None:
            print(_store_holds(args.db, protocol), file=sys.stderr)
        if args.html:
            path = report.write_html(cards, protocol, args.html)
            print(f"leaderboard page written to {path}", file=sys.stderr)
    except ValueError as e:
        return _err("leaderboard", str(e))
    if args.markdown:
        print(report.markdown_table(cards, protocol))
    elif not args.html:
        print(report.terminal_table(cards, protocol))
    return 0
