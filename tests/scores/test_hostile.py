"""The scorer against a hostile submitter (issue 17, section 5): every probe is refused with
one line, or fails its episode with the reason, and the evaluation goes on."""

from __future__ import annotations

import copy
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scores_helpers import ACT_DIM, OBS_DIM, onnx_model, sidecar, tiny_protocol_data, write_policy

from cheetah3_gym.scores.entries import load_entry
from cheetah3_gym.scores.evaluate import evaluate, make_jobs
from cheetah3_gym.scores.policy import SubmissionError, load_sidecar, load_submission
from cheetah3_gym.scores.protocol import ProtocolError, load_protocol, protocol_from_dict

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _in_process(capsys, *args) -> subprocess.CompletedProcess:
    """``cheetah3 ARGS`` run by ``main`` in this process, as a CompletedProcess (a traceback
    would raise here; the real process's exit and one line are the Ctrl-C test's)."""
    from cheetah3_gym.app.cli import main

    capsys.readouterr()
    try:
        rc = main(list(args))
    except SystemExit as exc:  # argparse refusals
        rc = exc.code
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, rc, out.out, out.err)


def _one_line_error(out, *needles):
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def _protocol(tmp_path, **limits):
    """The tiny protocol (two rope-pull episodes, one treadmill) with these limits."""
    data = tiny_protocol_data()
    data["limits"] = {**data.get("limits", {}), **limits}
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(data))
    return protocol_from_dict(data), path


def _graph(nodes, initializers, opset=17):
    """A model obs -> action around ``nodes``, which compute the float scalar ``z``:
    action = obs[:, :12] * 0 + z (valid, [batch, 12], and a few hundred bytes)."""
    from onnx import TensorProto, helper, numpy_helper

    base = [
        helper.make_node("Slice", ["obs", "s0", "s12", "s1"], ["o12"]),
        helper.make_node("Mul", ["o12", "zero_a"], ["h"]),
        helper.make_node("Add", ["h", "z"], ["action"]),
    ]
    consts = {
        "s0": np.array([0], np.int64),
        "s12": np.array([ACT_DIM], np.int64),
        "s1": np.array([1], np.int64),
        "zero_a": np.array(0.0, np.float32),
        **initializers,
    }
    graph = helper.make_graph(
        nodes + base,
        "hostile",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", OBS_DIM])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", ACT_DIM])],
        [numpy_helper.from_array(v, k) for k, v in consts.items()],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
    model.ir_version = 9
    return model


def _nonzero_count(scale: int):
    """Nodes giving the int64 scalar ``n`` = ``scale`` when any observation is non-zero, else 0."""
    from onnx import TensorProto, helper

    return [
        helper.make_node("Abs", ["obs"], ["a"]),
        helper.make_node("ReduceSum", ["a"], ["s"], keepdims=0),
        helper.make_node("Greater", ["s", "zero_f"], ["g"]),
        helper.make_node("Cast", ["g"], ["gi"], to=TensorProto.INT64),
        helper.make_node("Mul", ["gi", "scale"], ["n"]),
    ], {"zero_f": np.array(0.0, np.float32), "scale": np.array(scale, np.int64)}


def loop_model(trips: int):
    """An ONNX ``Loop`` of ``trips`` iterations on a non-zero observation, 0 on a zero one:
    it passes validation (a zero observation) and then takes as long as ``trips`` says."""
    from onnx import TensorProto, helper

    body = helper.make_graph(
        [
            helper.make_node("Identity", ["cond_in"], ["cond_out"]),
            helper.make_node("Add", ["v_in", "one"], ["v_out"]),
        ],
        "body",
        [
            helper.make_tensor_value_info("i", TensorProto.INT64, []),
            helper.make_tensor_value_info("cond_in", TensorProto.BOOL, []),
            helper.make_tensor_value_info("v_in", TensorProto.FLOAT, []),
        ],
        [
            helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
            helper.make_tensor_value_info("v_out", TensorProto.FLOAT, []),
        ],
        [helper.make_tensor("one", TensorProto.FLOAT, [], [1.0])],
    )
    nodes, inits = _nonzero_count(trips)
    nodes += [
        helper.make_node("Loop", ["n", "true", "v0"], ["v"], body=body),
        helper.make_node("Mul", ["v", "zero_f"], ["z"]),
    ]
    inits.update(true=np.array(True), v0=np.array(0.0, np.float32))
    return _graph(nodes, inits)


def bomb_model(side: int, on_zero: bool):
    """``ConstantOfShape`` of [side, side] float32 (side**2 * 4 bytes), always or only on a
    non-zero observation; a few hundred bytes of ONNX."""
    from onnx import TensorProto, helper

    if on_zero:
        nodes, inits = [], {"shape": np.array([side, side], np.int64), "zero_f": np.array(0.0, np.float32)}
    else:
        nodes, inits = _nonzero_count(side)
        nodes += [
            helper.make_node("Unsqueeze", ["n", "ax0"], ["n1"]),
            helper.make_node("Concat", ["n1", "n1"], ["shape"], axis=0),
        ]
        inits["ax0"] = np.array([0], np.int64)
    value = helper.make_tensor("v", TensorProto.FLOAT, [1], [1.0])
    nodes += [
        helper.make_node("ConstantOfShape", ["shape"], ["big"], value=value),
        helper.make_node("ReduceSum", ["big"], ["t"], keepdims=0),
        helper.make_node("Mul", ["t", "zero_f"], ["z"]),
    ]
    return _graph(nodes, inits)


# --- time budgets -------------------------------------------------------------------------


def test_a_hanging_graph_fails_each_episode_on_its_call_budget(tmp_path):
    """A Loop of 10**15 iterations on any non-zero observation: validation passes, each
    episode's first call is killed at the budget, and every episode is recorded."""
    protocol, _ = _protocol(tmp_path, policy_call_s=0.5)
    path = write_policy(tmp_path, name="hang", model=loop_model(10**15))
    entry = load_entry(path, protocol)  # passes: the zero observation runs no iteration
    t0 = time.monotonic()
    eps, _ = evaluate(protocol, entry, workers=1)
    assert time.monotonic() - t0 < 60
    assert len(eps) == protocol.n_episodes
    for e in eps:
        assert e["failure"] == (
            "policy call over its budget of 0.5 s of CPU time (limits.policy_call_s) at step 0: "
            "the episode fails"
        )
        assert e["score"] == 0.0 and not e["success"] and e["metrics"]["policy_failure"] == e["failure"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the CPU budget reads /proc")
def test_the_call_budget_is_cpu_time_so_a_starved_policy_process_fails_nothing():
    """A loaded host can keep a policy process off the cores for longer than its budget: a
    call whose process is stopped (SIGSTOP) for 0.6 s, three budgets, still answers, where
    a wall-time budget failed it. A graph that spins is still killed on its CPU budget, and
    a process that never runs again on the wall limit."""
    import threading

    from cheetah3_gym.scores.sandbox import PolicyProcess, PolicyTimeout

    weight = np.linspace(-1.0, 1.0, ACT_DIM * OBS_DIM, dtype=np.float32).reshape(OBS_DIM, ACT_DIM)
    x = np.full((1, OBS_DIM), 0.5, np.float32)
    proc = PolicyProcess(
        onnx_model(weight).SerializeToString(), obs_dim=OBS_DIM, action_dim=ACT_DIM, memory_mib=1024
    )
    try:
        want = proc.run(x, timeout=0.2)
        os.kill(proc.proc.pid, signal.SIGSTOP)
        threading.Timer(0.6, os.kill, (proc.proc.pid, signal.SIGCONT)).start()
        t0 = time.monotonic()
        got = proc.run(x, timeout=0.2)
        assert time.monotonic() - t0 >= 0.55
        assert np.array_equal(got, want)
        os.kill(proc.proc.pid, signal.SIGSTOP)  # never continued: the wall limit ends it
        with pytest.raises(PolicyTimeout) as info:
            proc.run(x, timeout=0.2, wall_s=0.5)
        assert info.value.reason == "wall" and not proc.alive()
    finally:
        proc.close()
    spin = PolicyProcess(
        loop_model(10**15).SerializeToString(), obs_dim=OBS_DIM, action_dim=ACT_DIM, memory_mib=1024
    )
    try:
        with pytest.raises(PolicyTimeout) as info:
            spin.run(x, timeout=0.3)
        assert info.value.reason == "cpu" and not spin.alive()
    finally:
        spin.close()


def test_a_slow_graph_fails_its_episode_on_the_wall_budget(tmp_path):
    """Each call within its budget (about 0.1 s), the episode over its 1 s of wall."""
    data = tiny_protocol_data()
    data["tasks"] = [t for t in data["tasks"] if t["name"] == "treadmill"]
    data["limits"] = {"policy_call_s": 20.0, "episode_wall_s": 1.0}
    protocol = protocol_from_dict(data)
    entry = load_entry(write_policy(tmp_path, name="slow", model=loop_model(100_000)), protocol)
    (ep,) = evaluate(protocol, entry, workers=1)[0]
    assert ep["failure"].startswith("episode over its wall budget of 1 s (limits.episode_wall_s) at step ")
    assert ep["score"] == 0.0


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_stops_a_hung_run_and_keeps_the_finished_episodes(tmp_path):
    """SIGINT while the graph hangs (call budget 60 s) ends the run at once, exit 130, with
    one line naming the journal; a run of the reference interrupted after its first
    episode keeps that episode in the journal beside --out. The hanging run starts once the
    reference's first episode is in its journal: its start overlaps the reference's stop,
    and its spinning graph none of the reference's episode (the rope pulls last 0.5 s
    here: no pull, the episode is the test's, not its motion)."""
    data = tiny_protocol_data()
    data["limits"] = {**data.get("limits", {}), "policy_call_s": 60.0}
    for task in data["tasks"]:
        if task["name"] == "rope_pull":
            task["kwargs"]["episode_s"] = 0.5
    proto = tmp_path / "tiny.json"
    proto.write_text(json.dumps(data))
    hang = write_policy(tmp_path, name="hang", model=loop_model(10**15))
    env = dict(os.environ, PYTHONPATH=ROOT, OPENBLAS_NUM_THREADS="1")
    procs = []

    def start(entry):
        out = tmp_path / f"card-{Path(entry).stem}.json"
        cmd = ["-m", "cheetah3_gym.app.cli", "score", entry, "--protocol", str(proto), "--workers", "1"]
        p = subprocess.Popen(
            [sys.executable, *cmd, "--out", str(out)],
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
            # Ctrl-C as at a terminal, even where this process was started with SIGINT
            # ignored (a background job of a non-interactive shell), which a child inherits.
            preexec_fn=_default_sigint,
        )
        procs.append(p)
        return out, p

    def journal_of(entry, p, wait_lines):
        journal = tmp_path / f"card-{Path(entry).stem}.partial.jsonl"
        deadline = time.monotonic() + 240
        while not (journal.exists() and len(journal.read_text().splitlines()) >= wait_lines):
            assert p.poll() is None and time.monotonic() < deadline, "the run ended early"
            time.sleep(0.2)
        return journal

    def interrupt(entry, p, out, journal, wait_lines):
        assert p.poll() is None, "the run ended early"
        p.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        _, err = p.communicate(timeout=30)
        assert time.monotonic() - t0 < 30 and p.returncode == 130, err
        (line,) = err.strip().splitlines()
        assert line.startswith("cheetah3 score: interrupted: ") and line.endswith(f"kept in {journal}")
        lines = [json.loads(s) for s in journal.read_text().splitlines()]
        assert lines[0]["format"] == "cheetah3-journal/1" and lines[0]["entry"] == Path(entry).stem
        assert len(lines) - 1 == wait_lines - 1 == int(line.split(": ")[2].split()[0])
        assert all("metrics" in e and e["failure"] is None for e in lines[1:])
        assert not out.exists()

    try:
        out, p = start("reference")
        journal = journal_of("reference", p, 2)
        hang_out, hung = start(str(hang))
        interrupt("reference", p, out, journal, 2)
        hang_journal = journal_of(str(hang), hung, 1)
        # Into the first episode's first (hanging) call: 3 s after the journal's header.
        time.sleep(max(0.0, 3.0 - (time.time() - hang_journal.stat().st_mtime)))
        interrupt(str(hang), hung, hang_out, hang_journal, 1)
    finally:
        for p in procs:
            p.kill()


# --- memory -------------------------------------------------------------------------------


def test_a_memory_bomb_is_refused_at_validation_and_fails_at_run_time(tmp_path):
    protocol, _ = _protocol(tmp_path, policy_memory_mib=512)
    path = write_policy(tmp_path, name="bomb", model=bomb_model(20_000, on_zero=True))
    assert path.stat().st_size < 1024
    with pytest.raises(SubmissionError, match="needs more memory than the 512 MiB a policy's process"):
        load_submission(path, protocol)
    # Only on a non-zero observation: validation passes, the call fails and says why.
    from cheetah3_gym.scores.sandbox import PolicyMemoryError

    late = write_policy(tmp_path, name="late", model=bomb_model(20_000, on_zero=False))
    sub = load_submission(late, protocol)
    pol = sub.make_policy()
    with pytest.raises(PolicyMemoryError, match="Failed to allocate memory"):
        pol(np.ones(OBS_DIM), timeout=30.0)
    assert not pol.alive() or pol.close() is None


# --- what a submission brings -------------------------------------------------------------


def test_policy_bytes_are_read_and_hashed_once(tmp_path):
    protocol, _ = _protocol(tmp_path)
    path = write_policy(tmp_path)
    entry = load_entry(path, protocol)
    validated = path.read_bytes()
    path.write_bytes(onnx_model(bias=np.ones(ACT_DIM)).SerializeToString())  # swapped afterwards
    jobs = make_jobs(protocol, entry)
    assert all(j.policy_bytes == validated and j.policy_sha256 == entry.file_sha256 for j in jobs)


def test_sidecar_text_must_encode_as_utf8_and_loses_control_characters(tmp_path):
    protocol = load_protocol("smoke")
    path = write_policy(tmp_path, sidecar_over={"description": "fine \ud800 text"})
    with pytest.raises(SubmissionError, match=r"description: text holds '\\\\ud800'.*lone surrogate"):
        load_submission(path, protocol)
    title = "\x1b]0;owned\x07\x1b[31mred\u202e"
    path = write_policy(tmp_path, sidecar_over={"description": title, "author": title})
    entry = load_entry(path, protocol)
    assert entry.description == entry.author == " ]0;owned  [31mred "
    assert "\x1b" not in json.dumps(entry.as_dict(), ensure_ascii=False)


def test_onnx_error_text_loses_its_control_characters(tmp_path):
    from onnx import helper

    model = onnx_model()
    model.graph.node.append(helper.make_node("Evil\x1b]0;owned\x07", ["h"], ["junk"], name="\x1b[2J"))
    path = write_policy(tmp_path, model=model)
    with pytest.raises(SubmissionError) as err:
        load_submission(path, load_protocol("smoke"))
    assert "Evil ]0;owned " in str(err.value) and "\x1b" not in str(err.value)
    assert "\x07" not in str(err.value) and "\n" not in str(err.value)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_sidecars_are_read_only_as_capped_regular_files(tmp_path):
    protocol = load_protocol("smoke")
    signal.alarm(20)  # a read that blocks fails the test instead of hanging it
    try:
        for kind, make in (
            ("a folder", lambda p: p.mkdir()),
            ("a FIFO", lambda p: os.mkfifo(p)),
            ("a device", lambda p: p.symlink_to("/dev/zero")),
        ):
            path = write_policy(tmp_path, name=kind.split()[1])
            side = path.with_suffix(".json")
            side.unlink()
            make(side)
            with pytest.raises(SubmissionError, match=f"{kind}: expected the sidecar as a regular file"):
                load_submission(path, protocol)
        side.unlink()
        t0 = time.monotonic()
        side.write_text("[" * 200_000 + "]" * 200_000)
        with pytest.raises(SubmissionError, match="JSON nested too deep: expected at most 64 levels"):
            load_sidecar(side, protocol)
        nested = 0
        for _ in range(66):
            nested = [nested]
        side.write_text(json.dumps({"a": nested}))
        with pytest.raises(SubmissionError, match="JSON nested 67 levels deep: expected at most 64"):
            load_sidecar(side, protocol)
        side.write_text(" " * (2 << 20))
        with pytest.raises(SubmissionError, match="sidecar of 2097152 bytes: expected at most 1048576"):
            load_sidecar(side, protocol)
        assert time.monotonic() - t0 < 5
    finally:
        signal.alarm(0)


# --- the protocol, checked before the first episode -----------------------------------------


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["tasks"][0].update(env_id="ALE/Pong-v5"), "runs on the project's own"),
        (lambda d: d["bootstrap"].update(reps="many"), "bootstrap.reps = 'many': expected an int"),
        (lambda d: d["bootstrap"].update(reps=10**9), "bootstrap.reps = 1000000000: expected an int in"),
        (lambda d: d["bootstrap"].update(confidence=float("nan")), "bootstrap.confidence = nan"),
        (lambda d: d.update(limits={"policy_call_s": 0}), r"limits.policy_call_s = 0: expected a number"),
        (lambda d: d.update(limits={"hang": 1}), "limits = {'hang': 1}: expected an object with keys"),
        (lambda d: d["tasks"][0].update(seeds=[2**40, 1]), r"int seeds in \[0, 2\*\*32\)"),
        (lambda d: d.update(policy_rate=10**400), "policy_rate = 1000"),
    ],
)
def test_protocol_values_are_refused_at_load(change, message):
    d = copy.deepcopy(load_protocol("smoke").data)
    change(d)
    with pytest.raises(ProtocolError, match=message):
        protocol_from_dict(d)


def test_limits_are_left_out_of_the_hash():
    v1 = load_protocol("v1")
    assert v1.hash == "bb65e695573f0a85214c3c4e84eada9f890fe3e9606e7a5e9919dd5106734a54"
    assert v1.limits.policy_call_s == 0.25 and v1.limits.episode_wall_s == 900.0
    d = copy.deepcopy(v1.data)
    d["limits"] = {"policy_call_s": 1.0}
    assert protocol_from_dict(d).hash == v1.hash  # still frozen v1: same episodes
    del d["limits"]
    assert protocol_from_dict(d).limits == type(v1.limits)()


def test_protocol_keywords_and_paths_are_refused_before_any_episode(tmp_path, capsys):
    data = tiny_protocol_data()
    data["tasks"][0]["kwargs"]["colour"] = "red"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    t0 = time.monotonic()
    out = _in_process(capsys, "score", "reference", "--protocol", str(bad), "--workers", "1")
    _one_line_error(out, "task 'rope_pull': Cheetah3/RopePull-v0 takes no keyword 'colour'")
    data["tasks"][0]["kwargs"].pop("colour")
    data["tasks"][1]["kwargs"]["speeds"] = "fast"  # a keyword it takes, a value it refuses
    protocol = protocol_from_dict(data)
    with pytest.raises(ProtocolError, match="task 'treadmill': Cheetah3/Treadmill-v0 refuses its keywords"):
        evaluate(protocol, load_entry("reference", protocol), workers=1)
    assert time.monotonic() - t0 < 60  # (no episode ran: one is about 10 s here)
    (tmp_path / "dir.json").mkdir()
    for p in (tmp_path, tmp_path / "dir.json"):
        with pytest.raises(ProtocolError, match="a folder"):
            load_protocol(str(p))
    _one_line_error(_in_process(capsys, "score", "reference", "--protocol", str(tmp_path)), "a folder")
    _one_line_error(
        _in_process(capsys, "score", "reference", "--workers", "99999999999999999999"), "expected at most"
    )


# --- output paths and the store -------------------------------------------------------------


def test_output_paths_are_checked_before_the_first_episode(tmp_path, capsys):
    from argparse import Namespace

    from cheetah3_gym.scores.cli import _check_score_outputs

    text = tmp_path / "notes.txt"
    text.write_text("not a database\n")
    for db, submit, out, needle in (
        (tmp_path, "x", None, "a folder"),
        (text, "x", None, "not a SQLite database"),
        (text, None, None, "not a SQLite database"),  # read for the reference
        (None, None, tmp_path, "a folder: expected a file name"),
        (None, None, text / "card.json", "is a file, not a folder"),
    ):
        with pytest.raises(ValueError, match=needle):
            _check_score_outputs(Namespace(db=db and str(db), submit=submit, out=out and str(out)))
    t0 = time.monotonic()
    out = _in_process(
        capsys, "score", "reference", "--protocol", "smoke", "--submit", "x", "--db", str(tmp_path)
    )
    _one_line_error(out, f"--db {tmp_path}: a folder")
    assert time.monotonic() - t0 < 60  # (before the first episode: smoke takes minutes)
    _one_line_error(
        _in_process(
            capsys, "leaderboard", "--protocol", "smoke", "--cards", str(tmp_path), "--html", str(text)
        ),
        "a file, not a folder",
    )


def test_the_leaderboard_reads_a_store_read_only_and_says_what_it_holds(tmp_path, capsys):
    from test_store import _card

    from cheetah3_gym.scores.store import Store

    foreign = tmp_path / "app.sqlite"
    with sqlite3.connect(foreign) as c:
        c.execute("CREATE TABLE users (name TEXT)")
    before = foreign.read_bytes()
    _one_line_error(
        _in_process(capsys, "leaderboard", "--db", str(foreign)), "not a results store (its tables: users)"
    )
    assert foreign.read_bytes() == before
    with pytest.raises(ValueError, match="not a results store"):
        Store(foreign)  # nor does a write open take it over
    db = tmp_path / "scores.sqlite"
    card = _card()
    smoke = load_protocol("smoke")
    card["protocol"] = {"name": "smoke", "version": smoke.version, "hash": smoke.hash}
    with Store(db) as s:
        s.add("reference", card)
    out = _in_process(capsys, "leaderboard", "--protocol", "v1", "--db", str(db))
    assert out.returncode == 0, out.stderr
    assert f"no entries under protocol v1 (hash {load_protocol('v1').hash[:12]})" in out.stderr
    assert f"it holds smoke v0 (hash {smoke.hash[:12]}, 1 entries)" in out.stderr
    with Store(db, readonly=True) as s:
        with pytest.raises(sqlite3.OperationalError):
            s.conn.execute("CREATE TABLE t (x)")


# --- fuzzing --------------------------------------------------------------------------------

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**30), max_value=10**30)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
_FUZZ = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _one_line(e: BaseException) -> None:
    assert str(e) and "\n" not in str(e) and "\x1b" not in str(e)


@_FUZZ
@given(
    key=st.sampled_from(sorted(sidecar(b"x")) + ["extra"]),
    value=_json,
    raw=st.one_of(st.none(), st.binary(max_size=64)),
)
def test_fuzzed_sidecars_give_one_line_or_load(tmp_path, key, value, raw):
    protocol = load_protocol("smoke")
    path = tmp_path / "fuzz.json"
    d = sidecar(b"x")
    d[key] = value
    path.write_bytes(raw if raw is not None else json.dumps(d, allow_nan=True).encode())
    try:
        load_sidecar(path, protocol)
    except SubmissionError as e:
        _one_line(e)


@_FUZZ
@given(
    where=st.sampled_from(["top", "task", "kwargs", "bootstrap", "limits"]),
    key=st.sampled_from(
        ["name", "version", "frozen", "policy_rate", "tasks", "entry_keywords", "residual_modes", "episodes"]
        + ["seeds", "env_id", "kwargs", "reps", "seed", "confidence", "policy_call_s", "residual_scale_max"]
    ),
    value=_json,
    raw=st.one_of(st.none(), st.binary(max_size=64)),
)
def test_fuzzed_protocol_files_give_one_line_or_load(tmp_path, where, key, value, raw):
    d = copy.deepcopy(load_protocol("smoke").data)
    target = {
        "top": d,
        "task": d["tasks"][0],
        "kwargs": d["tasks"][0]["kwargs"],
        "bootstrap": d["bootstrap"],
        "limits": d["limits"],
    }[where]
    target[key] = value
    path = tmp_path / "fuzz.json"
    path.write_bytes(raw if raw is not None else json.dumps(d, allow_nan=True).encode())
    try:
        load_protocol(str(path))
    except ProtocolError as e:
        _one_line(e)


def test_an_entry_json_that_is_a_fifo_or_too_deep_is_refused_in_one_line(tmp_path):
    from cheetah3_gym.scores.protocol import load_protocol

    protocol = load_protocol("smoke")
    fifo = tmp_path / "entry.json"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="a FIFO: expected the entry JSON as a regular file"):
        load_entry(fifo, protocol)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match="nested"):
        load_entry(deep, protocol)


def test_out_may_not_overwrite_a_file_the_run_reads(tmp_path, capsys):
    from cheetah3_gym.app.cli import main

    policy = write_policy(tmp_path, "pol")
    sidecar_before = policy.with_suffix(".json").read_text()
    rc = main(["score", str(policy), "--protocol", "smoke", "--out", str(policy.with_suffix(".json"))])
    assert rc == 2
    assert "the run reads this file" in capsys.readouterr().err
    assert policy.with_suffix(".json").read_text() == sidecar_before
