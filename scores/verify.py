"""``cheetah3 score --verify CARD.json``: re-run some of a card's episodes and say whether
they reproduce, and if not, why and whether the numbers still stand.

Bit-identical episodes are promised only on the pinned stack (``constraints/pinned.txt``)
and the same CPU family (``scores.provenance``): a change in the last bit of one sensor
sample flips which treadmill seeds fall. So a re-run reports three things:

* **bit-identical** or not: every metric, the score, the success flag and the failure of
  every re-run episode against the card's; otherwise the first differing episode and
  metric, with both values;
* **why**: every version or CPU feature that differs between the card's provenance and
  this machine (:func:`scores.provenance.differences`), or that the card records none;
* **whether it agrees statistically**, per task. The re-run replays the card's own seeds,
  so its outcomes are paired with the card's: the test is McNemar's exact test on the
  episodes that flip (success to fall against fall to success, a two-sided binomial test
  at 1/2), each task at 5 % / T (Bonferroni over the T tasks, so that the verdict as a whole
  errs at most 5 %). A paired test asks the right question of a subset: the card's rate over
  all its episodes says nothing about the few that were re-run. The re-run's success rate
  and Wilson interval are shown beside the card's for a full re-run, where "the success
  rates fall within the card's intervals" is the reading the note uses.

The episodes re-run are spread over the tasks: with ``episodes=K``, index 0 of every task
(protocol order), then index 1, and so on until K (for a recipe, its runs in turn at each
index). The entry comes from the card: a controller entry by name from ``scores/entries``
(its keywords must equal the card's), an ONNX entry from ``scores/entries/NAME.onnx`` (its
SHA-256 must equal the card's), a recipe from ``NAME.recipe.json`` or ``NAME/recipe.json``
there; or an explicit entry given by the caller, checked the same way.

Reads only ``card["protocol"]``, ``card["entry"]``, ``card["episodes"]`` and
``card.get("provenance")``, so that it works on card formats 1 and 2.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

ALPHA = 0.05
TEST = (
    "McNemar's exact test on the re-run's paired flips (two-sided binomial at 1/2), "
    "each task at 5 %/T (Bonferroni over the T tasks)"
)
NO_PROVENANCE = "the card records no provenance"


def _fail(msg: str):
    raise ValueError(msg)


def _card_entry_file(card_entry: dict) -> str:
    """Where the card's entry lives in ``scores/entries`` (module docstring)."""
    from cheetah3_gym.scores.entries import ENTRY_DIR

    name, kind = card_entry.get("name"), card_entry.get("kind")
    if not isinstance(name, str) or "/" in name or "\\" in name or name.startswith("."):
        _fail(f"card entry name {name!r}: expected a plain entry name")
    if kind == "controller":
        return name
    if kind == "onnx":
        return str(ENTRY_DIR / f"{name}.onnx")
    if kind == "recipe":
        for p in (ENTRY_DIR / f"{name}.recipe.json", ENTRY_DIR / name / "recipe.json"):
            if p.is_file():
                return str(p.parent if p.name == "recipe.json" else p)
        _fail(
            f"card entry {name!r} is a recipe: neither {name}.recipe.json nor {name}/recipe.json "
            "in scores/entries"
        )
    _fail(f"card entry kind {kind!r}: expected 'controller', 'onnx' or 'recipe'")


def _check_entry(entry, card_entry: dict) -> None:
    """Refuse an entry that is not the one the card scored."""
    if entry.kind != card_entry.get("kind"):
        _fail(
            f"entry {entry.name!r} is a {entry.kind} entry: the card scored a {card_entry.get('kind')} entry"
        )
    if entry.kind == "controller":
        if entry.env_kwargs != card_entry.get("env_kwargs"):
            _fail(
                f"entry {entry.name!r} runs with {entry.env_kwargs}: the card's entry ran with "
                f"{card_entry.get('env_kwargs')}"
            )
        return
    if entry.file_sha256 != card_entry.get("file_sha256"):
        _fail(
            f"entry {entry.name!r}: SHA-256 {entry.file_sha256[:16]}...: the card scored "
            f"{str(card_entry.get('file_sha256'))[:16]}... (not the same file)"
        )
    if entry.kind == "recipe":
        want = [r.get("file_sha256") for r in card_entry.get("runs") or []]
        got = [r.file_sha256 for r in entry.runs]
        if want != got:
            _fail(f"recipe {entry.name!r}: its runs' SHA-256s differ from the card's runs")


def select_episodes(card: dict, task_names: list[str], episodes: int | None) -> list[dict]:
    """The card episodes to re-run: all of them, or ``episodes`` spread over the tasks
    (module docstring)."""
    eps = card["episodes"]
    if episodes is None:
        return list(eps)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        _fail(f"episodes = {episodes!r}: expected an int >= 1")
    order = {t: k for k, t in enumerate(task_names)}
    ranked = sorted(eps, key=lambda e: (e["index"], e.get("run", 0), order.get(e["task"], len(order))))
    return ranked[:episodes]


def first_difference(card_ep: dict, rerun: dict) -> tuple[str, Any, Any] | None:
    """(field, card value, re-run value) of the first thing that differs between a card
    episode and its re-run (metrics in sorted order, then score, success, failure), or
    None when they are identical to the bit."""
    cm, rm = card_ep.get("metrics") or {}, rerun.get("metrics") or {}
    for k in sorted(set(cm) | set(rm)):
        a, b = cm.get(k, "absent"), rm.get(k, "absent")
        if a != b or type(a) is not type(b):
            return f"metrics.{k}", a, b
    for k in ("score", "success", "failure"):
        if card_ep.get(k) != rerun.get(k):
            return k, card_ep.get(k), rerun.get(k)
    return None


def mcnemar_p(to_fall: int, to_success: int) -> float:
    """Two-sided exact McNemar p-value of ``to_fall`` against ``to_success`` flips."""
    n = to_fall + to_success
    if n == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(to_fall, n, 0.5).pvalue)


def _statistics(card: dict, pairs: list[tuple[dict, dict]], task_names: list[str], confidence: float) -> dict:
    from cheetah3_gym.scores.stats import wilson_interval

    tasks: dict[str, dict] = {}
    re_tasks = [t for t in task_names if any(c["task"] == t for c, _ in pairs)]
    per_alpha = ALPHA / max(1, len(re_tasks))
    for t in re_tasks:
        mine = [(c, r) for c, r in pairs if c["task"] == t]
        all_card = [e for e in card["episodes"] if e["task"] == t]
        k_card = sum(bool(e["success"]) for e in all_card)
        k_same = sum(bool(c["success"]) for c, _ in mine)
        k_re = sum(bool(r["success"]) for _, r in mine)
        to_fall = sum(bool(c["success"]) and not r["success"] for c, r in mine)
        to_success = sum(not c["success"] and bool(r["success"]) for c, r in mine)
        p = mcnemar_p(to_fall, to_success)
        card_ci = wilson_interval(k_card, len(all_card), confidence)
        re_ci = wilson_interval(k_re, len(mine), confidence)
        rate = k_re / len(mine)
        tasks[t] = {
            "episodes": len(mine),
            "card_successes": k_card,
            "card_episodes": len(all_card),
            "card_success_rate": k_card / len(all_card) if all_card else math.nan,
            "card_success_ci": list(card_ci),
            "card_successes_same_episodes": k_same,
            "rerun_successes": k_re,
            "rerun_success_rate": rate,
            "rerun_success_ci": list(re_ci),
            "rerun_rate_within_card_ci": bool(card_ci[0] <= rate <= card_ci[1]),
            "flips_to_fall": to_fall,
            "flips_to_success": to_success,
            "p_value": p,
            "alpha": per_alpha,
            "agrees": bool(p >= per_alpha),
        }
    return {
        "test": TEST,
        "alpha": ALPHA,
        "tasks": tasks,
        "agrees": all(v["agrees"] for v in tasks.values()),
    }


def _run(jobs: list, workers: int) -> list[dict]:
    from cheetah3_gym.scores import evaluate as ev

    if workers == 1:
        return [ev.run_episode(j) for j in jobs]
    return list(ev._run_process(jobs, workers))


def verify_card(
    card: dict,
    episodes: int | None = None,
    workers: int = 1,
    *,
    entry: str | Path | None = None,
    private_seeds: str | Path | None = None,
) -> dict:
    """Re-run ``episodes`` of ``card``'s episodes (all when None) on ``workers`` processes
    and compare them with the card (module docstring). ``entry`` overrides where the entry
    is found (checked against the card's); ``private_seeds`` is the keeper's secret for a
    card on the private split (its commitment must match the card's).

    Returns ``{"card", "episodes", "identical", "bit_identical", "first_difference",
    "flips", "provenance": {"recorded", "differences"}, "statistics", "verdict",
    "wall_s"}``; ``verdict`` is ``"bit-identical"``, ``"agrees statistically"`` or
    ``"disagrees statistically"``. Raises ``ValueError`` for a card that cannot be
    re-run here (another protocol hash, an entry that is not the card's, a private card
    without its secret)."""
    from cheetah3_gym.scores import provenance
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.evaluate import make_jobs
    from cheetah3_gym.scores.protocol import load_protocol

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        _fail(f"workers = {workers!r}: expected an int >= 1")
    try:
        proto_rec, card_entry, card_eps = card["protocol"], card["entry"], card["episodes"]
        name, want_hash = proto_rec["name"], proto_rec["hash"]
    except (KeyError, TypeError):
        _fail("not a score card: expected 'protocol' (name, hash), 'entry' and 'episodes'")
    if not isinstance(card_eps, list) or not card_eps:
        _fail("the card holds no episodes to re-run")
    protocol = load_protocol(name)
    if protocol.hash != want_hash:
        _fail(
            f"the card was made under protocol {name!r} hash {want_hash[:16]}...: this checkout's "
            f"{name!r} has hash {protocol.hash[:16]}... (its episodes are not the card's)"
        )
    ent = load_entry(entry if entry is not None else _card_entry_file(card_entry), protocol)
    _check_entry(ent, card_entry)

    seeds = None
    split = card.get("split") or {"kind": "public"}
    if split.get("kind") == "private":
        if private_seeds is None:
            _fail(
                "the card is on the private split (its seeds are not recorded): it is verified by "
                "the keeper of the secret (--private-seeds FILE)"
            )
        from cheetah3_gym.scores.private import load_split

        sp = load_split(private_seeds)
        if sp.record != split:
            _fail("--private-seeds: the secret does not match the card's commitment")
        seeds = sp.seeds(protocol)

    chosen = select_episodes(card, list(protocol.task_names), episodes)
    jobs = {(j.task, j.index, getattr(j, "run", 0)): j for j in make_jobs(protocol, ent, seeds)}
    limits = getattr(protocol, "limits", None)
    todo = []
    for e in chosen:
        key = (e["task"], e["index"], e.get("run", 0))
        job = jobs.get(key)
        if job is None:
            _fail(f"card episode {key}: not an episode of protocol {name!r} for this entry")
        if e.get("seed") is not None and e["seed"] != job.seed:
            _fail(f"card episode {e['task']} #{e['index']}: seed {e['seed']}: the protocol gives {job.seed}")
        if limits is not None and hasattr(job, "limits"):
            job = dataclasses.replace(job, limits=limits)
        todo.append(job)

    t0 = time.perf_counter()
    results = {(r["task"], r["index"], r.get("run", 0)): r for r in _run(todo, workers)}
    wall = time.perf_counter() - t0
    pairs = [(e, results[(e["task"], e["index"], e.get("run", 0))]) for e in chosen]

    first = None
    identical = 0
    for c, r in pairs:
        d = first_difference(c, r)
        if d is None:
            identical += 1
        elif first is None:
            first = {
                "task": c["task"],
                "index": c["index"],
                "run": c.get("run", 0),
                "field": d[0],
                "card": d[1],
                "rerun": d[2],
            }
    flips = sum(bool(c["success"]) != bool(r["success"]) for c, r in pairs)
    here = provenance.collect(protocol.hash)
    recorded = card.get("provenance")
    # A card rewritten from format 1 carries a stub ({"recorded": false, "note": ...}).
    has = isinstance(recorded, dict) and recorded.get("recorded") is not False and "packages" in recorded
    prov = {
        "recorded": has,
        "differences": provenance.differences(recorded, here) if has else [NO_PROVENANCE],
        "here": here,
    }
    conf = float(protocol.bootstrap.get("confidence", 0.95))
    st = _statistics(card, pairs, list(protocol.task_names), conf)
    bit = identical == len(pairs)
    verdict = (
        "bit-identical" if bit else ("agrees statistically" if st["agrees"] else "disagrees statistically")
    )
    return {
        "card": {
            "entry": card_entry.get("name"),
            "kind": card_entry.get("kind"),
            "protocol": name,
            "hash": want_hash,
            "episodes": len(card_eps),
        },
        "episodes": len(pairs),
        "identical": identical,
        "bit_identical": bit,
        "first_difference": first,
        "flips": flips,
        "provenance": prov,
        "statistics": st,
        "verdict": verdict,
        "wall_s": wall,
    }


def _val(v: Any) -> str:
    return repr(v) if isinstance(v, float) else str(v)


def format_verify(report: dict) -> str:
    """A terminal rendering of :func:`verify_card`'s report; its last line is the verdict."""
    c, st = report["card"], report["statistics"]
    n, same = report["episodes"], report["identical"]
    lines = [
        f"verify {c['entry']} ({c['kind']}) on {c['protocol']} (hash {c['hash'][:12]}): "
        f"{n} of the card's {c['episodes']} episodes re-run in {report['wall_s']:.0f} s"
    ]
    if report["bit_identical"]:
        lines.append(f"  bit-identical: all {n} episodes equal the card's in every metric")
    else:
        f = report["first_difference"]
        run = f" run {f['run']}" if f.get("run") else ""
        lines.append(
            f"  not bit-identical: {n - same} of {n} episodes differ, {report['flips']} flip between "
            "success and fall"
        )
        lines.append(
            f"  first difference: {f['task']} #{f['index']}{run} {f['field']}: card {_val(f['card'])}, "
            f"re-run {_val(f['rerun'])}"
        )
    diffs = report["provenance"]["differences"]
    if not report["provenance"]["recorded"]:
        lines.append(f"  stack: {NO_PROVENANCE}")
    elif diffs:
        lines.append("  stack differences (card -> this machine):")
        lines += [f"    {d}" for d in diffs]
    else:
        lines.append("  stack: the same versions and CPU features as the card's")
    lines.append(f"  statistics: {st['test']}")
    w = max([len(t) for t in st["tasks"]] + [4])
    for t, v in st["tasks"].items():
        lo, hi = v["card_success_ci"]
        rlo, rhi = v["rerun_success_ci"]
        lines.append(
            f"    {t:<{w}}  {v['episodes']:>3} ep  same episodes: card {v['card_successes_same_episodes']}, "
            f"re-run {v['rerun_successes']} successes; flips {v['flips_to_fall']} to fall, "
            f"{v['flips_to_success']} to success; p {v['p_value']:.3f}"
            f"{'' if v['agrees'] else ' < ' + format(v['alpha'], '.4f')}; re-run "
            f"{100 * v['rerun_success_rate']:.0f} % [{100 * rlo:.0f}, {100 * rhi:.0f}], card "
            f"{100 * v['card_success_rate']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
        )
    verdict = report["verdict"]
    if verdict == "bit-identical":
        lines.append("verdict: bit-identical")
    elif verdict == "agrees statistically":
        lines.append("verdict: not bit-identical, but agrees statistically with the card")
    else:
        bad = [t for t, v in st["tasks"].items() if not v["agrees"]]
        lines.append(f"verdict: DISAGREES statistically with the card on {', '.join(bad)}")
    return "\n".join(lines)


def exit_code(report: dict) -> int:
    """0 when bit-identical or agreeing statistically, 1 when the re-run disagrees."""
    return 1 if report["verdict"] == "disagrees statistically" else 0
