"""``cheetah3 score --verify``: bit-identical re-runs, the first differing metric, the stack
that differs, the paired statistics, and one-line refusals of cards it cannot re-run."""

from __future__ import annotations

import copy
import json

import pytest

from cheetah3_gym.scores import provenance
from cheetah3_gym.scores.card import CARD_DIR, load_card
from cheetah3_gym.scores.evaluate import make_jobs, run_episode
from cheetah3_gym.scores.verify import (
    NO_PROVENANCE,
    _statistics,
    exit_code,
    first_difference,
    format_verify,
    mcnemar_p,
    select_episodes,
    verify_card,
)

SMOKE_NULL = CARD_DIR / "smoke" / "null.json"


@pytest.fixture(scope="module")
def fresh_card():
    """The committed smoke card of the null entry, its first episode (treadmill #0) replaced
    by what this machine gives, and its provenance by this machine's with another MuJoCo
    version: a card whose first episode the re-run reproduces to the bit."""
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.protocol import load_protocol

    card = load_card(SMOKE_NULL)
    protocol = load_protocol("smoke")
    keys = {(e["task"], e["index"]) for e in select_episodes(card, list(protocol.task_names), 1)}
    assert keys == {("treadmill", 0)}
    jobs = [j for j in make_jobs(protocol, load_entry("null", protocol)) if (j.task, j.index) in keys]
    fresh = {(r["task"], r["index"]): r for r in map(run_episode, jobs)}
    for k, e in enumerate(card["episodes"]):
        r = fresh.get((e["task"], e["index"]))
        if r is not None:
            card["episodes"][k] = {**e, **{f: r[f] for f in ("score", "success", "failure", "metrics")}}
    prov = provenance.collect(protocol.hash)
    prov["packages"]["mujoco"] = "0.0.1"
    card["provenance"] = prov
    return card


def test_a_reproducing_card_is_bit_identical_and_names_the_differing_versions(fresh_card):
    report = verify_card(fresh_card, 1, 1)
    assert report["verdict"] == "bit-identical" and exit_code(report) == 0
    assert report["identical"] == report["episodes"] == 1 and report["first_difference"] is None
    assert [d for d in report["provenance"]["differences"] if d.startswith("packages.mujoco")] == [
        f"packages.mujoco: 0.0.1 -> {provenance.package_versions()['mujoco']}"
    ]
    assert format_verify(report).splitlines()[-1] == "verdict: bit-identical"


def test_cli_names_the_first_differing_metric_and_agrees_statistically(fresh_card, tmp_path, capsys):
    from cheetah3_gym.app.cli import main

    card = copy.deepcopy(fresh_card)
    ep = next(e for e in card["episodes"] if (e["task"], e["index"]) == ("treadmill", 0))
    ep["metrics"]["max_tilt_deg"] += 1e-12
    del card["provenance"]
    path = tmp_path / "card.json"
    path.write_text(json.dumps(card))
    assert main(["score", "--verify", str(path), "--episodes", "1", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "1 of 1 episodes differ, 0 flip" in out
    assert "first difference: treadmill #0 metrics.max_tilt_deg" in out
    assert f"stack: {NO_PROVENANCE}" in out
    assert (
        out.strip().splitlines()[-1] == "verdict: not bit-identical, but agrees statistically with the card"
    )


def test_episodes_are_spread_over_the_tasks_index_by_index():
    card = load_card(SMOKE_NULL)
    tasks = ["treadmill", "stairs", "rope_pull", "rope_pull_stairs"]
    got = [(e["task"], e["index"]) for e in select_episodes(card, tasks, 5)]
    assert got == [(t, 0) for t in tasks] + [("treadmill", 1)]
    assert len(select_episodes(card, tasks, None)) == len(card["episodes"])
    with pytest.raises(ValueError, match="expected an int >= 1"):
        select_episodes(card, tasks, 0)


def test_first_difference_reads_metrics_in_order_then_score_and_failure():
    a = {"metrics": {"a": 1.0, "b": 2.0}, "score": 5.0, "success": True, "failure": None}
    assert first_difference(a, copy.deepcopy(a)) is None
    assert first_difference(a, {**a, "metrics": {"a": 1.0, "b": 2.0000000000000004}})[0] == "metrics.b"
    assert first_difference(a, {**a, "metrics": {"a": 1.0}}) == ("metrics.b", 2.0, "absent")
    assert first_difference(a, {**a, "metrics": {"a": 1, "b": 2.0}})[0] == "metrics.a"  # int is not float
    assert first_difference(a, {**a, "failure": "policy over budget"})[0] == "failure"


def _pairs(task, card_success, rerun_success):
    return [
        ({"task": task, "success": c}, {"task": task, "success": r})
        for c, r in zip(card_success, rerun_success, strict=True)
    ]


def test_paired_flips_one_way_disagree_and_balanced_flips_agree():
    assert mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(3, 3) == pytest.approx(1.0)
    # 20 episodes of a task: 10 flip from success to fall, none back; the other task flips
    # 5 each way (same success rate as its card).
    card = {
        "episodes": [{"task": "a", "success": True}] * 20
        + [{"task": "b", "success": i < 10} for i in range(20)]
    }
    pairs = _pairs("a", [True] * 20, [False] * 10 + [True] * 10)
    pairs += _pairs("b", [i < 10 for i in range(20)], [5 <= i < 15 for i in range(20)])
    st = _statistics(card, pairs, ["a", "b"], 0.95)
    a, b = st["tasks"]["a"], st["tasks"]["b"]
    assert (a["flips_to_fall"], a["flips_to_success"]) == (10, 0) and a["p_value"] < 0.025
    assert not a["agrees"] and a["alpha"] == pytest.approx(0.025)  # Bonferroni over 2 tasks
    assert b["agrees"] and b["rerun_rate_within_card_ci"] and b["p_value"] == pytest.approx(1.0)
    assert not st["agrees"]
    report = {"verdict": "disagrees statistically"}
    assert exit_code(report) == 1


@pytest.mark.parametrize(
    "tamper, message",
    [
        (lambda c: c["entry"].update(env_kwargs={"gait": "trot"}), "the card's entry ran with"),
        (lambda c: c["entry"].update(kind="onnx", name="treadmill_ppo_forces"), "not the same file"),
        (lambda c: c["protocol"].update(hash="0" * 64), "this checkout's 'smoke' has hash"),
        (lambda c: c.update(split={"kind": "private", "commitment": "ab"}), "--private-seeds FILE"),
        (lambda c: c["entry"].update(name="../../etc/passwd"), "expected a plain entry name"),
        (lambda c: c.update(episodes=[]), "no episodes"),
    ],
)
def test_a_card_it_cannot_rerun_is_refused_before_any_episode(tamper, message):
    card = load_card(SMOKE_NULL)
    tamper(card)
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        verify_card(card, 1, 1)


def test_cli_refusals_are_one_line(tmp_path, capsys):
    from cheetah3_gym.app.cli import main

    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert main(["score", "--verify", str(bad)]) == 2
    assert main(["score", "--episodes", "2", "reference", "--protocol", "smoke"]) == 2
    assert main(["score"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "Traceback" not in "".join(err)
