"""Cross-version check: the same entry's cards under other stacks against the committed card.

For every task: each card's success rate with its Wilson interval, whether that rate lies
within the committed card's interval, how many episodes score differently and how many
flip between success and fall (the cards replay the same seeds, so they pair), and the
exact McNemar p-value of the flips (``scores.verify``). Reads only ``card["episodes"]``,
so cards of format 1 and 2 mix.

    python benchmarks/cross_version.py scores/entries/cards/v1/reference.json \\
        "mujoco 3.11.0=/work/xver/mj3110.json" "mujoco 4.2.0=/work/xver/mj420.json"

prints a Markdown table (benchmarks/cross_version.md holds the figures and the commands
that made the cards).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cheetah3_gym.scores.stats import wilson_interval
from cheetah3_gym.scores.verify import mcnemar_p


def _episodes(path: str) -> dict[tuple, dict]:
    card = json.loads(Path(path).read_text(encoding="utf-8"))
    return {(e["task"], e["index"], e.get("run", 0)): e for e in card["episodes"]}


def rows(committed: str, others: list[tuple[str, str]], confidence: float = 0.95) -> list[dict]:
    """One row per (task, card): the committed card's row first in each task."""
    base = _episodes(committed)
    tasks = list(dict.fromkeys(k[0] for k in base))
    cards = [("committed card", base)] + [(name, _episodes(p)) for name, p in others]
    out = []
    for t in tasks:
        keys = [k for k in base if k[0] == t]
        n = len(keys)
        k0 = sum(bool(base[k]["success"]) for k in keys)
        lo0, hi0 = wilson_interval(k0, n, confidence)
        for name, eps in cards:
            missing = [k for k in keys if k not in eps]
            if missing:
                raise ValueError(f"{name}: lacks {len(missing)} of the committed card's {t} episodes")
            k = sum(bool(eps[x]["success"]) for x in keys)
            lo, hi = wilson_interval(k, n, confidence)
            to_fall = sum(bool(base[x]["success"]) and not eps[x]["success"] for x in keys)
            to_success = sum(not base[x]["success"] and bool(eps[x]["success"]) for x in keys)
            out.append(
                {
                    "task": t,
                    "card": name,
                    "episodes": n,
                    "successes": k,
                    "rate": k / n,
                    "ci": (lo, hi),
                    "within": lo0 <= k / n <= hi0,
                    "differ": sum(eps[x]["metrics"] != base[x]["metrics"] for x in keys),
                    "to_fall": to_fall,
                    "to_success": to_success,
                    "p": mcnemar_p(to_fall, to_success),
                }
            )
    return out


def markdown(table: list[dict]) -> str:
    lines = [
        "| task | stack | success | 95 % Wilson | within the committed interval | episodes that differ "
        "| flips (to fall / to success) | McNemar p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        lo, hi = r["ci"]
        lines.append(
            f"| {r['task']} | {r['card']} | {r['successes']}/{r['episodes']} ({100 * r['rate']:.0f} %) "
            f"| [{100 * lo:.0f}, {100 * hi:.0f}] % | {'yes' if r['within'] else '**no**'} "
            f"| {r['differ']} | {r['to_fall']} / {r['to_success']} | {r['p']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("committed", help="the committed card (JSON)")
    ap.add_argument("others", nargs="+", metavar="NAME=CARD.json", help="cards of the same entry elsewhere")
    args = ap.parse_args(argv)
    others = []
    for spec in args.others:
        name, sep, path = spec.rpartition("=")
        if not sep or not name:
            print(f"cross_version: {spec!r}: expected NAME=CARD.json", file=sys.stderr)
            return 2
        others.append((name, path))
    print(markdown(rows(args.committed, others)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
