"""Card format 2: a headline that counts falls, recipes over training runs, the committed
cards rewritten from their own episodes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scores_helpers import onnx_model, write_policy

from cheetah3_gym.scores.card import CARD_DIR, CARD_FORMAT, build_card, comparable, load_card
from cheetah3_gym.scores.protocol import load_protocol

PROV = {"recorded": False}


def _episodes(scores_by_task: dict[str, list[float]], run: int = 0, fall_below: float = 50.0):
    return [
        {
            "task": t,
            "index": i,
            "run": run,
            "seed": 1000 + i,
            "score": float(s),
            "success": s >= fall_below,
            "failure": None,
            "metrics": {"fell": s < fall_below},
        }
        for t, scores in scores_by_task.items()
        for i, s in enumerate(scores)
    ]


def _entry(name: str, kind: str = "controller", **more) -> dict:
    return {
        "name": name,
        "kind": kind,
        "env_kwargs": {},
        "description": name,
        "file_sha256": "0" * 64,
        "author": "",
        **more,
    }


def test_more_falls_rank_lower_even_where_the_iqm_is_equal():
    """Fewer than a quarter of the episodes fall: the IQM (card format 1's headline) cannot
    see them, the mean of task means (format 2's) does."""
    p = load_protocol("v1")
    steady = {t: [85.0] * 64 for t in p.task_names}
    falls = {t: [85.0] * 56 + [5.0] * 8 for t in p.task_names}
    a = build_card(p, _entry("steady"), _episodes(steady), provenance=PROV)
    b = build_card(p, _entry("falls"), _episodes(falls), provenance=PROV)
    assert a["overall"]["iqm"] == b["overall"]["iqm"] == 85.0
    assert b["overall"]["mean"] == pytest.approx(75.0)
    assert b["overall"]["mean"] < a["overall"]["mean"] == 85.0
    assert b["overall"]["ci_high"] < a["overall"]["ci_low"]
    assert b["tasks"]["stairs"]["success_rate"] == 56 / 64


def test_the_overall_mean_weighs_every_task_the_same():
    p = load_protocol("v1")
    eps = _episodes(
        {
            "treadmill": [100.0] * 64,
            "stairs": [0.0] * 8,
            "rope_pull": [50.0] * 8,
            "rope_pull_stairs": [50.0] * 8,
        }
    )
    card = build_card(p, _entry("x"), eps, provenance=PROV)
    assert card["overall"]["mean"] == pytest.approx(50.0)  # pooled, it would be 100·64/88 + ... ≈ 77
    lo, hi = card["overall"]["ci_low"], card["overall"]["ci_high"]
    assert lo == hi == pytest.approx(50.0)  # constant within tasks: no spread to resample


def test_per_task_probability_of_improvement_and_its_mean():
    p = load_protocol("v1")
    rng = np.random.default_rng(0)
    ref = _episodes({t: list(rng.uniform(40, 80, 64)) for t in p.task_names})
    better = {t: [90.0] * 64 for t in p.task_names}
    better["stairs"] = [0.0] * 64
    card = build_card(p, _entry("x"), _episodes(better), None, ref, {"name": "reference"}, provenance=PROV)
    tasks = card["tasks"]
    assert tasks["treadmill"]["probability_of_improvement"]["value"] == 1.0
    assert tasks["stairs"]["probability_of_improvement"]["value"] == 0.0
    assert card["overall"]["probability_of_improvement"]["value"] == pytest.approx(0.75)
    assert card["overall"]["probability_of_improvement"]["reference"] == {"name": "reference"}


def test_a_recipe_card_aggregates_over_its_runs():
    p = load_protocol("v1")
    eps = []
    for r, level in enumerate((70.0, 80.0, 90.0)):
        eps += _episodes({t: [level] * 64 for t in p.task_names}, run=r)
    runs = [{"name": f"seed{r}", "file_sha256": str(r) * 64, "sidecar": {}} for r in range(3)]
    card = build_card(p, _entry("recipe", "recipe", runs=runs, recipe={}), eps, provenance=PROV)
    assert card["n_runs"] == 3
    r = card["runs"]
    assert [x["mean"] for x in r["per_run"]] == [70.0, 80.0, 90.0]
    assert [x["name"] for x in r["per_run"]] == ["seed0", "seed1", "seed2"]
    assert r["iqm"]["value"] == pytest.approx(80.0)
    assert r["iqm"]["ci_low"] <= 80.0 <= r["iqm"]["ci_high"]
    prof = dict(zip(r["profile"]["taus"], r["profile"]["profile"], strict=True))
    assert prof[75.0] == pytest.approx(2 / 3) and prof[95.0] == 0.0
    assert card["overall"]["episodes"] == 3 * 256
    single = build_card(p, _entry("one"), _episodes({t: [80.0] * 64 for t in p.task_names}), provenance=PROV)
    assert single["n_runs"] == 1 and single["runs"] is None


def _recipe(folder: Path, n: int, **over) -> Path:
    names = []
    for k in range(n):
        w = np.zeros((107, 12), np.float32)
        w[0, k % 12] = 1e-3 * (k + 1)  # distinct policies (distinct hashes)
        write_policy(folder, f"seed{k}", onnx_model(w))
        names.append(f"seed{k}.onnx")
    d = {
        "format": "cheetah3-recipe/1",
        "name": "tiny_recipe",
        "description": "three tiny policies",
        "author": "tests",
        "recipe": {"seeds": list(range(n))},
        "runs": names,
        **over,
    }
    path = folder / "recipe.json"
    path.write_text(json.dumps(d))
    return path


def test_a_recipe_entry_loads_and_refuses_what_is_not_one(tmp_path, tiny_protocol):
    from cheetah3_gym.scores.entries import load_entry

    protocol, _ = tiny_protocol
    path = _recipe(tmp_path, 3)
    entry = load_entry(tmp_path, protocol)  # a folder holding recipe.json
    assert entry.kind == "recipe" and entry.n_runs == 3
    assert [r.name for r in entry.runs] == ["seed0", "seed1", "seed2"]
    assert entry.as_dict()["runs"][2]["file_sha256"] == entry.runs[2].file_sha256
    d = json.loads(path.read_text())
    for bad, match in (
        ({"runs": d["runs"][:2]}, "at least 3 policies"),
        ({"runs": [d["runs"][0]] * 3}, "the same policy twice"),
        ({"runs": ["../x.onnx", "a.onnx", "b.onnx"]}, "relative path"),
        ({"extra": 1}, "expected exactly"),
    ):
        path.write_text(json.dumps({**d, **bad}))
        with pytest.raises(ValueError, match=match):
            load_entry(tmp_path, protocol)
    write_policy(tmp_path, "seed2", onnx_model(), {"residual": "footholds"})
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="share residual mode"):
        load_entry(tmp_path, protocol)


def test_a_recipe_scores_each_run_on_the_same_episodes(tmp_path, tiny_protocol):
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.evaluate import evaluate, make_jobs

    protocol, _ = tiny_protocol
    _recipe(tmp_path, 3)
    entry = load_entry(tmp_path, protocol)
    jobs = make_jobs(protocol, entry)
    assert len(jobs) == 3 * protocol.n_episodes
    assert {j.policy_sha256 for j in jobs if j.run == 1} == {entry.runs[1].file_sha256}
    assert sorted((j.task, j.index, j.seed) for j in jobs if j.run == 0) == sorted(
        (j.task, j.index, j.seed) for j in jobs if j.run == 2
    )
    # One episode per run is enough to hold the plumbing: evaluate, card, runs section (the
    # treadmill's belt speed held 0.1 s: a 1.6 s episode).
    tread = protocol.data["tasks"][1]
    one = {**protocol.data, "tasks": [{**tread, "kwargs": {**tread["kwargs"], "hold_s": 0.1}}]}
    from cheetah3_gym.scores.protocol import protocol_from_dict

    p1 = protocol_from_dict(one)
    entry1 = load_entry(tmp_path, p1)  # once: each load checks the three policies in their sandboxes
    episodes, _ = evaluate(p1, entry1, workers=1)
    assert [e["run"] for e in episodes] == [0, 1, 2]
    card = build_card(p1, entry1, episodes, provenance=PROV)
    assert card["n_runs"] == 3 and len(card["runs"]["per_run"]) == 3


def test_committed_cards_are_in_the_current_format_and_carry_no_machine_paths():
    """`python -m cheetah3_gym.scores.recard` rewrote them from their own episodes; --check finds nothing
    to change, and no card names a developer's path or host."""
    from cheetah3_gym.scores.recard import main

    for folder in sorted(p for p in CARD_DIR.iterdir() if p.is_dir()):
        for path in folder.glob("*.json"):
            text = path.read_text()
            assert json.loads(text)["format"] == CARD_FORMAT, path
            for marker in ("/work/", "/home/", "/root/", "/tmp/"):
                assert marker not in text, (path, marker)
        name = folder.name.removesuffix("-private")
        assert main(["--protocol", name, "--cards", str(folder), "--check"]) == 0, folder


def test_a_format_1_card_is_read_and_rebuilt_from_its_episodes(tmp_path):
    p = load_protocol("v1")
    eps = _episodes({t: [80.0] * 63 + [10.0] for t in p.task_names})
    new = build_card(p, _entry("x"), eps, provenance=PROV)
    old = {**new, "format": "cheetah3-card/1"}
    old.pop("provenance"), old.pop("split"), old.pop("runs"), old.pop("n_runs")
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    card = load_card(path)
    assert card["format"] == CARD_FORMAT
    assert card["overall"]["mean"] == pytest.approx(new["overall"]["mean"])
    assert card["provenance"]["recorded"] is False
    assert comparable(card)["split"] == {"kind": "public"}
