"""Evaluation: identical per-episode metrics across runs, worker counts and backends;
the score command end to end; ONNX policies that act, emit NaN, or reproduce the reference.

The reference controller is scored on the tiny protocol once per module (``reference_run``);
the tests compare their own evaluations with those episodes."""

import copy
import json
import math

import numpy as np
import pytest
from scores_helpers import ACT_DIM, OBS_DIM, onnx_model, tiny_protocol_data, write_policy

from cheetah3_gym.scores.card import build_card, comparable
from cheetah3_gym.scores.entries import load_entry
from cheetah3_gym.scores.evaluate import evaluate
from cheetah3_gym.scores.protocol import protocol_from_dict

#: One test process for the whole module (pytest-xdist --dist loadgroup): one local Ray start
#: (tests/conftest.py ray_local) and its module fixture once.
pytestmark = pytest.mark.xdist_group("ray")


def _main(capsys, *args) -> tuple[int, str, str]:
    """``cheetah3 ARGS`` in this process: (exit status, stdout, stderr)."""
    from cheetah3_gym.app.cli import main

    try:
        rc = main(list(args))
    except SystemExit as exc:  # argparse refusals
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def _part(protocol, task, episodes=None):
    """The tiny protocol cut to one task's first ``episodes`` (all of them by default): the
    same episodes as the reference run's of that task (an episode is its task and seed),
    for the tests that compare fewer episodes with the reference's."""
    data = copy.deepcopy(protocol.data)
    (t,) = [t for t in data["tasks"] if t["name"] == task]
    if episodes is not None:
        t["episodes"], t["seeds"] = episodes, t["seeds"][:episodes]
    data["tasks"] = [t]
    return protocol_from_dict(data)


def _first_rope_pull(protocol):
    """The tiny protocol cut to its first episode (rope pull, seed 0: the reference run's
    ``ref[0]``)."""
    return _part(protocol, "rope_pull", 1)


@pytest.fixture(scope="module")
def reference_run():
    """(protocol, reference entry, episodes, run): the reference controller scored once on
    the tiny protocol in this process."""
    protocol = protocol_from_dict(tiny_protocol_data())
    entry = load_entry("reference", protocol)
    eps, run = evaluate(protocol, entry, workers=1)
    return protocol, entry, eps, run


def test_same_cards_across_runs_and_worker_counts(reference_run, capsys, tmp_path):
    protocol, entry, eps1, run1 = reference_run
    assert run1["workers"] == 1 and len(eps1) == protocol.n_episodes
    # The same process, its environments reused: the first episode again, the same to the bit.
    eps1b, _ = evaluate(_first_rope_pull(protocol), entry, workers=1)
    assert [{k: v for k, v in e.items() if k != "timing"} for e in eps1b] == [
        {k: v for k, v in e.items() if k != "timing"} for e in eps1[:1]
    ]
    # Two worker processes, one rope pull each, through the score command (run in this
    # process: ``python -m`` is tests/scores/test_hostile.py's Ctrl-C test's).
    rope = _part(protocol, "rope_pull")
    rope_path = tmp_path / "rope_pull.json"
    rope_path.write_text(json.dumps(rope.data))
    eps_rope = eps1[:2]
    prov = {"source": "this run", "name": "reference"}
    card1 = build_card(rope, load_entry("reference", rope), eps_rope, run1, eps_rope, prov)
    args = ("score", "reference", "--protocol", str(rope_path), "--workers", "2", "--json")
    rc, out, err = _main(capsys, *args)
    assert rc == 0, err
    card2 = json.loads(out)
    assert card2["run"]["workers"] == 2
    assert json.dumps(comparable(card2), sort_keys=True) == json.dumps(comparable(card1), sort_keys=True)
    assert [e["metrics"] for e in card2["episodes"]] == [e["metrics"] for e in eps_rope]
    assert all("realtime_factor" not in e["metrics"] for e in eps1)
    # The seeds are the protocol's and the episodes differ from one another.
    assert [(e["task"], e["seed"]) for e in eps1] == [("rope_pull", 0), ("rope_pull", 1), ("treadmill", 0)]
    assert eps1[0]["metrics"] != eps1[1]["metrics"]


def test_a_zero_onnx_residual_reproduces_the_reference(tmp_path, reference_run):
    """On the tiny protocol's first episode."""
    tiny, _, ref, _ = reference_run
    protocol = _first_rope_pull(tiny)
    for residual in ("joint_torques",):
        path = write_policy(tmp_path, name=f"zero_{residual}", sidecar_over={"residual": residual})
        eps, _ = evaluate(protocol, load_entry(path, protocol))
        assert [e["metrics"] for e in eps] == [ref[0]["metrics"]], residual
        assert [e["score"] for e in eps] == [ref[0]["score"]]


def test_a_nan_policy_fails_its_episodes_and_the_evaluation_goes_on(tmp_path, tiny_protocol):
    protocol, _ = tiny_protocol
    bias = np.zeros(ACT_DIM)
    bias[3] = np.nan
    path = write_policy(tmp_path, name="nan", model=onnx_model(bias=bias))
    entry = load_entry(path, protocol)  # validation passes: NaN is a run-time failure
    eps, _ = evaluate(protocol, entry, workers=1)
    assert len(eps) == protocol.n_episodes
    for e in eps:
        assert e["score"] == 0.0 and not e["success"]
        assert e["failure"] == "policy output 1 non-finite value(s) at step 0: the episode fails"
        assert e["metrics"]["policy_failure"] == e["failure"]
    card = build_card(protocol, entry, eps, {})
    assert card["overall"]["failures"] == protocol.n_episodes and card["overall"]["iqm"] == 0.0


def test_an_acting_policy_changes_the_episodes(tmp_path, reference_run):
    """A constant residual force (+30 N forward on every stance foot) is applied: the
    rope-pull walk goes faster than the reference's (on the first rope-pull episode)."""
    tiny, _, ref, _ = reference_run
    protocol = _first_rope_pull(tiny)
    w = np.zeros((OBS_DIM, ACT_DIM))
    bias = np.zeros(ACT_DIM)
    bias[0::3] = 1.0
    path = write_policy(tmp_path, name="push", model=onnx_model(w, bias))
    (eps,), _ = evaluate(protocol, load_entry(path, protocol))
    assert eps["metrics"]["distance_m"] > ref[0]["metrics"]["distance_m"] + 0.05


def test_score_command_stores_and_prints_the_card(tmp_path, reference_run, capsys):
    """``cheetah3 score`` on the tiny protocol's file: the card on stdout (--json), in --out
    and in the --db store (--submit), with the episodes of this module's run. In this
    process (a ``python -m cheetah3_gym.app.cli score`` process is tests/scores/
    test_hostile.py's Ctrl-C test's), on the tiny protocol's treadmill task (one episode:
    the command and the card are the test, the episodes test_same_cards_...'s)."""
    tiny, _, ref, _ = reference_run
    protocol = _part(tiny, "treadmill")
    ref = [e for e in ref if e["task"] == "treadmill"]
    path = tmp_path / "treadmill.json"
    path.write_text(json.dumps(protocol.data))
    db = tmp_path / "scores.sqlite"
    rc, out, err = _main(
        capsys,
        "score",
        "reference",
        "--protocol",
        str(path),
        "--workers",
        "1",
        "--json",
        "--submit",
        "reference",
        "--db",
        str(db),
        "--out",
        str(tmp_path / "card.json"),
    )
    assert rc == 0, err
    card = json.loads(out)
    assert card["protocol"] == {"name": "tiny", "version": protocol.version, "hash": protocol.hash}
    assert card["entry"]["name"] == "reference" and card["entry"]["kind"] == "controller"
    o = card["overall"]
    assert o["ci_low"] <= o["mean"] <= o["ci_high"] and o["episodes"] == protocol.n_episodes
    poi = o["probability_of_improvement"]
    assert poi["value"] == 0.5 and poi["ci_low"] <= 0.5 <= poi["ci_high"]
    assert set(card["tasks"]) == set(protocol.task_names)
    for t in card["tasks"].values():
        assert {"mean", "ci_low", "ci_high", "success_rate", "episodes"} <= set(t)
        assert "wall_s" not in t
    assert [e["metrics"] for e in card["episodes"]] == [e["metrics"] for e in ref]
    assert card["run"]["stored"]["id"] == 1
    assert json.loads((tmp_path / "card.json").read_text())["overall"] == o
    from cheetah3_gym.scores.store import Store

    with Store(db) as store:
        (stored,) = store.latest(protocol.hash, "reference")
        assert stored["overall"] == o
        assert [e["metrics"] for e in store.episodes(1)] == [
            e["metrics"] for e in sorted(card["episodes"], key=lambda e: (e["task"], e["index"]))
        ]


def test_probability_of_improvement_uses_the_stored_reference(tmp_path, reference_run, capsys):
    """``cheetah3 score`` in this process (the command line itself and ``--submit`` are
    test_score_command_stores_and_prints_the_card's) on the tiny protocol's
    treadmill episode; the stored reference card is the module's run of that episode."""
    from cheetah3_gym.scores.store import Store

    tiny, _, ref, run = reference_run
    data = {**tiny.data, "tasks": [t for t in tiny.data["tasks"] if t["name"] == "treadmill"]}
    path = tmp_path / "treadmill.json"
    path.write_text(json.dumps(data))
    protocol = protocol_from_dict(data)
    entry = load_entry("reference", protocol)
    ref = [e for e in ref if e["task"] == "treadmill"]
    db = tmp_path / "scores.sqlite"
    rc, out, err = _main(capsys, "score", "null", "--protocol", str(path), "--workers", "1", "--db", str(db))
    assert rc == 0, err
    assert "probability of improvement over the reference: — (no reference result" in out
    with Store(db) as store:
        assert store.add("reference", build_card(protocol, entry, ref, run, ref, {"source": "this run"})) == 1
    args = ("score", "null", "--protocol", str(path), "--workers", "1", "--db", str(db), "--json")
    rc, out, err = _main(capsys, *args)
    assert rc == 0, err
    poi = json.loads(out)["overall"]["probability_of_improvement"]
    assert poi["reference"]["source"].startswith("store") and poi["reference"]["id"] == 1
    assert poi["ci_low"] <= poi["value"] <= poi["ci_high"] and poi["value"] < 0.3


def test_score_command_errors(capsys):
    rc, _, err = _main(capsys, "score", "model.zip", "--protocol", "smoke")
    assert rc == 2 and "refused" in err and "cheetah3 export RUN_DIR" in err
    rc, _, err = _main(capsys, "score", "reference", "--protocol", "v7")
    assert rc == 2 and "no such protocol" in err
    rc, _, err = _main(capsys, "score", "reference", "--protocol", "smoke", "--address", "ray://x:1")
    assert rc == 2 and "only --backend ray joins a cluster" in err


def test_ray_backend_gives_the_same_episodes(reference_run, ray_local):
    """Two actors on the tiny protocol's two rope pulls: the episodes, in the protocol's
    order, are the process backend's (the treadmill task runs the same way)."""
    tiny, entry, ref, _ = reference_run
    protocol = _part(tiny, "rope_pull")
    ref = [e for e in ref if e["task"] == "rope_pull"]
    assert len(ref) == 2
    eps, run = evaluate(protocol, entry, workers=2, backend="ray")
    assert ray_local.is_initialized()  # the caller's instance is left to the caller
    assert run["backend"] == "ray"
    assert [e["metrics"] for e in eps] == [e["metrics"] for e in ref]
    assert [e["score"] for e in eps] == [e["score"] for e in ref]
    assert all(math.isfinite(e["score"]) for e in eps)
