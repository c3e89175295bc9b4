"""``cheetah3 train`` / ``cheetah3 export``: a tiny run trains, checkpoints, resumes exactly,
is deterministic for a seed, exports an ONNX policy equal to the torch policy, and scores;
bad tasks, modes, algorithms and config keys are refused with messages that name them."""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from cheetah3_gym.app.cli import main  # noqa: E402
from cheetah3_gym.training.config import ConfigError, dump_toml, load_config, parse_override, read_toml  # noqa: E402

#: One test process for the whole module (pytest-xdist --dist loadgroup): its module
#: fixture (three tiny training runs) runs once.
pytestmark = pytest.mark.xdist_group("training")


REPO = Path(__file__).resolve().parents[2]
#: A tiny run: one environment in the training process (``--backend inprocess``: no worker
#: process to start),
#: 64-step rollouts, 100-step training episodes (long enough to walk and have a cost of
#: transport) on a one-step staircase, checkpoints and evaluations (two 10-step episodes) on
#: the smoke protocol every 128 steps: two checkpoints with two updates between them, and an
#: episode that spans B's resume at 128 steps.
TINY = [
    "--task",
    "stairs",
    "--steps",
    "1",
    "--residual",
    "forces",
    "--algo",
    "ppo",
    "--n-envs",
    "1",
    "--backend",
    "inprocess",
    "--no-progress",
    "--override",
    "algo.n_steps=64",
    "--override",
    "algo.batch_size=64",
    "--override",
    "run.checkpoint_every=128",
    "--override",
    "run.eval_every=128",
    "--override",
    "run.eval_episodes=2",
    "--override",
    "run.eval_max_steps=10",
    "--override",
    "run.episode_steps=100",
    "--override",
    "run.eval_workers=1",
    "--override",
    'run.eval_protocol="smoke"',
]


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(
        os.environ,
        PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
        OPENBLAS_NUM_THREADS="1",
    )
    return subprocess.run(
        [sys.executable, "-m", "cheetah3_gym.app.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=REPO,
    )


def _weights(zip_path: Path) -> dict:
    with zipfile.ZipFile(zip_path) as z:
        out = {}
        for name in z.namelist():
            if name.endswith(".pth"):
                state = torch.load(io.BytesIO(z.read(name)), weights_only=True)
                for k, v in _flatten(state):
                    out[f"{name}:{k}"] = v
        return out


def _flatten(obj, prefix=""):
    if torch.is_tensor(obj):
        yield prefix, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flatten(v, f"{prefix}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _flatten(v, f"{prefix}[{i}]")


def _same_weights(a: Path, b: Path) -> bool:
    wa, wb = _weights(a), _weights(b)
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def _rows(path: Path, drop=("wall_s",)) -> list[dict]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Run A: 256 steps at once, with its progress bars (its stdout and stderr kept in
    ``A.stdout`` and ``A.stderr``). Run B: 128 steps, then ``--resume`` to 256. A trains in
    its own process beside B, which runs in this one (one torch thread each: the runs are
    independent)."""
    pytest.importorskip("cheetah3_gym.scores.protocol")  # evaluation uses the protocol's envs and scores
    base = tmp_path_factory.mktemp("train")
    a, b = base / "A", base / "B"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env["OPENBLAS_NUM_THREADS"] = "1"
    cmd = [
        sys.executable,
        "-m",
        "cheetah3_gym.app.cli",
        "train",
        *[x for x in TINY if x != "--no-progress"],
        "--timesteps",
        "256",
        "--out",
        str(a),
    ]
    run_a = subprocess.Popen(
        cmd, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=REPO
    )
    try:
        # B in this process (torch is imported already; ``python -m`` is A's).
        for args in (
            ["train", *TINY, "--timesteps", "128", "--out", str(b)],
            ["train", "--resume", str(b), "--timesteps", "256", "--no-progress"],
        ):
            assert main(args) == 0, args
        out, err = run_a.communicate(timeout=600)
    finally:
        run_a.kill()
    assert run_a.returncode == 0, err[-3000:]
    (base / "A.stdout").write_text(out)
    (base / "A.stderr").write_text(err)
    return a, b


def test_tiny_run_writes_its_run_directory(runs):
    a, _ = runs
    for name in (
        "config.toml",
        "run.json",
        "episodes.csv",
        "evaluations.csv",
        "reference.json",
        "learning_curve.png",
        "best/model.zip",
        "best/vecnormalize.pkl",
    ):
        assert (a / name).exists(), name
    steps = sorted(p.name for p in (a / "checkpoints").iterdir())
    assert steps == ["step_0000000128", "step_0000000256"]
    for ck in steps:
        assert {p.name for p in (a / "checkpoints" / ck).iterdir()} >= {
            "model.zip",
            "vecnormalize.pkl",
            "state.json",
        }
    info = json.loads((a / "run.json").read_text())
    assert info["version"] and info["git"]["commit"] and len(info["git"]["commit"]) == 40
    assert info["training_env"]["env_id"] == "Cheetah3/Stairs-v0"
    assert info["training_env"]["kwargs"]["steps"] == 1
    assert info["evaluation_env"]["protocol"] == "smoke"
    # The resolved config is complete and reads back as the same table.
    cfg = read_toml(a / "config.toml")
    assert cfg["algo"]["n_steps"] == 64 and cfg["run"]["timesteps"] == 256 and cfg["env"]["steps"] == 1
    # Evaluations: the reference (zero residual) and the policy at 0, 128 and 256 steps.
    ev = _rows(a / "evaluations.csv")
    assert [(r["kind"], r["env_steps"]) for r in ev] == [
        ("reference", "0"),
        ("policy", "0"),
        ("policy", "128"),
        ("policy", "256"),
    ]
    assert ev[0]["score_mean"] == ev[1]["score_mean"]  # zero-initialised: the policy starts as the reference
    # 100-step episodes: the two of the 256 steps (or more, after falls) finished and were scored.
    eps = _rows(a / "episodes.csv")
    assert len(eps) >= 2 and all(0.0 <= float(r["score"]) <= 100.0 for r in eps)


def _bar_states(stderr: str, desc: str) -> list[str]:
    """Every state a tqdm bar named ``desc`` was drawn in (tqdm redraws with \\r)."""
    return [s.strip() for s in re.split(r"[\r\n]", stderr) if s.strip().startswith(desc)]


def test_progress_bars_count_the_steps_that_run(runs):
    """Run A's training bar counts to the 256 steps that run (whole 64-step rollouts),
    shows the boundary's step while the evaluation there runs, every evaluation has its own
    bar, and the run ends with a one-line summary."""
    a, _ = runs
    err = (a.parent / "A.stderr").read_text()
    train = _bar_states(err, "training stairs:")
    assert train and all("/256 " in t for t in train), train[:3]
    assert re.search(r"100%\|.*\| 256/256 \[.*step/s\]", train[-1]), train[-1]
    for label in ("reference, step 0", "policy, step 128", "policy, step 256"):
        assert re.search(rf"evaluation \({label}\): 100%.*\| 2/2 ", err), label
    # Drawn at the 128-step boundary before the evaluation there began.
    before = err[: err.index("evaluation (policy, step 128)")]
    assert _bar_states(before, "training stairs:")[-1].split("|")[2].startswith(" 128/256")
    assert "collects whole rollouts" not in err  # 256 is a whole number of rollouts
    out = (a.parent / "A.stdout").read_text().strip().splitlines()[-1]
    assert re.fullmatch(
        r"cheetah3 train: 256 steps in \d+ (min \d\d )?s \(\d+\.\d steps/s\), evaluations included; "
        r"best evaluation [\d.]+ \[[\d.]+, [\d.]+\] at step (0|128|256) "
        r"\(reference [\d.]+ \[[\d.]+, [\d.]+\]\)"
        r"(, paired difference [+-][\d.]+ \[[+-][\d.]+, [+-][\d.]+\])?; "
        rf"run in {re.escape(str(a))}",
        out,
    ), out


def test_bar_total_is_the_step_learn_stops_at(capsys, tmp_path):
    """PPO stops at a whole number of n_steps × n_envs rollouts, SAC of train_freq × n_envs
    steps: the bar's total is that step and the bar ends on it; the trainer says so once."""
    import gymnasium as gym
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cheetah3_gym.training.progress import ProgressBar, end_of_training, rollout_steps
    from cheetah3_gym.training.trainer import Trainer

    venv = DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2)
    ppo = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    sac = SAC("MlpPolicy", venv, train_freq=3, learning_starts=50, batch_size=16, seed=0, device="cpu")
    for model, size, end in ((ppo, 64, 128), (sac, 6, 102)):
        assert rollout_steps(model) == size and end_of_training(model, 100) == end
        bar = ProgressBar(end)
        model.learn(100, callback=bar, progress_bar=False)
        assert model.num_timesteps == bar.bar.n == bar.bar.total == end
    # Counted from where a resumed run stands (a rollout boundary).
    ppo.num_timesteps = 192
    assert end_of_training(ppo, 200) == 256 and end_of_training(ppo, 192) == 192
    episodic = SAC("MlpPolicy", DummyVecEnv([lambda: gym.make("Pendulum-v1")]), train_freq=(1, "episode"))
    assert rollout_steps(episodic) is None and end_of_training(episodic, 100) is None
    cfg = load_config("stairs", "ppo")
    cfg["run"]["timesteps"] = 200
    trainer = Trainer(cfg, tmp_path)
    trainer.model = ppo
    capsys.readouterr()
    assert trainer._end_of_training() == 256
    assert capsys.readouterr().err == (
        "cheetah3 train: PPO collects whole rollouts of 64 steps (32 per env × 2 envs): "
        "the run stops at 256 steps, not at timesteps = 200\n"
    )
    venv.close()


def test_tensorboard_logs_reward_terms_and_metrics(runs):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    a, _ = runs
    tags = set()
    for f in (a / "tb").iterdir():
        acc = EventAccumulator(str(f))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    for term in ("tracking", "survival", "energy", "progress", "fall", "success"):
        assert f"episode/return_{term}" in tags
    assert {"episode/score", "episode/success", "episode/cot", "eval/score", "eval/success_rate"} <= tags
    # Each evaluation at its own step (the zero residual's at 0 too), as in evaluations.csv.
    steps = sorted(e.step for f in (a / "tb").iterdir() for e in _scalars(f, "eval/score"))
    assert steps == [0, 128, 256]
    # The policy's evaluations against the reference on the same seeds (the zero residual
    # at step 0 is the reference: no difference to log).
    paired = sorted(e.step for f in (a / "tb").iterdir() for e in _scalars(f, "eval/paired_diff"))
    assert paired == [128, 256]


def _scalars(path: Path, tag: str) -> list:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(path))
    acc.Reload()
    return acc.Scalars(tag) if tag in acc.Tags()["scalars"] else []


def test_multi_task_scalars_per_task(tmp_path):
    """A multi-task run logs each training episode's score and success under its task and
    each evaluation's per-task rows under ``eval/<task>/``, at the evaluation's step."""
    from types import SimpleNamespace

    from stable_baselines3.common.logger import configure

    from cheetah3_gym.training.callbacks import TrainingCallback
    from cheetah3_gym.training.trainer import Trainer

    logger = configure(str(tmp_path / "tb"), ["tensorboard"])
    trainer = Trainer(load_config("multi", "ppo"), tmp_path)
    trainer.model = SimpleNamespace(logger=logger)
    cb = TrainingCallback(trainer)
    cb.model, cb.task_name = trainer.model, "multi"
    cb.clear_episodes()
    metrics = {"success": True, "termination": "time_limit", "distance_m": 3.0}
    cb._finish(0, {"task": "stairs", "metrics": metrics})
    cb._finish(1, {"task": "treadmill", "metrics": dict(metrics, success=False)})
    logger.dump(128)
    rows = [
        {"task": t, "score_mean": m, "success_rate": r}
        for t, m, r in (("stairs", 60.0, 0.5), ("treadmill", 80.0, 1.0))
    ]
    trainer._log_evaluation({"env_steps": 256, "score_mean": 70.0, "success_rate": 0.75, "tasks": rows})
    logger.close()
    (event,) = (tmp_path / "tb").iterdir()
    got = {
        tag: [(e.step, e.value) for e in _scalars(event, tag)]
        for tag in (
            "episode/stairs/success",
            "episode/treadmill/success",
            "eval/score",
            "eval/stairs/score",
            "eval/treadmill/success_rate",
        )
    }
    assert got == {
        "episode/stairs/success": [(128, 1.0)],
        "episode/treadmill/success": [(128, 0.0)],
        "eval/score": [(256, 70.0)],
        "eval/stairs/score": [(256, 60.0)],
        "eval/treadmill/success_rate": [(256, 1.0)],
    }
    assert [e.step for e in _scalars(event, "episode/stairs/score")] == [128]


def test_same_seed_same_run(runs):
    """Two processes with the same seed and config: same weights, same episodes."""
    a, b = runs
    ck = "checkpoints/step_0000000128/model.zip"
    assert _same_weights(a / ck, b / ck)
    sa = json.loads((a / "checkpoints/step_0000000128/state.json").read_text())
    sb = json.loads((b / "checkpoints/step_0000000128/state.json").read_text())
    assert sa["rng"] == sb["rng"]
    n = sa["episodes_rows"]
    assert _rows(a / "episodes.csv")[:n] == _rows(b / "episodes.csv")[:n]


def test_resume_continues_exactly(runs):
    """B stopped at 128 and resumed to 256 equals A, trained to 256 at once."""
    a, b = runs
    ck = "checkpoints/step_0000000256/model.zip"
    assert _same_weights(a / ck, b / ck)
    assert _rows(a / "episodes.csv") == _rows(b / "episodes.csv")
    assert _rows(a / "evaluations.csv") == _rows(b / "evaluations.csv")
    info = json.loads((b / "run.json").read_text())
    assert len(info["resumed"]) == 1


def test_reference_from_another_run(runs, tmp_path, capsys):
    """``--reference-from``: the step-0 reference evaluation is another run's (same
    evaluation settings), and the run is otherwise the run it would have been; a run whose
    evaluation differs is refused, naming the difference, before its envs start."""
    a, _ = runs
    c = tmp_path / "C"
    assert main(["train", *TINY, "--timesteps", "128", "--out", str(c), "--reference-from", str(a)]) == 0
    upto_128 = [r for r in _rows(a / "evaluations.csv") if int(r["env_steps"]) <= 128]
    assert _rows(c / "evaluations.csv") == upto_128
    ep = "evaluations/reference_step_0000000000.json"
    assert json.loads((c / ep).read_text()) == json.loads((a / ep).read_text())
    assert json.loads((c / "reference.json").read_text())["reused_from"] == str(a)
    assert json.loads((c / "run.json").read_text())["reference_from"] == str(a)
    ck = "checkpoints/step_0000000128/model.zip"
    assert _same_weights(a / ck, c / ck)
    capsys.readouterr()
    d = tmp_path / "D"
    other_seeds = ["--override", "run.eval_seed=2000000"]
    assert main(["train", *TINY, "--out", str(d), "--reference-from", str(a), *other_seeds]) == 2
    err = capsys.readouterr().err
    assert "its evaluation seeds is [1000000, 1000001], this run's is [2000000, 2000001]" in err
    assert not (d / "config.toml").exists()
    # Another residual mode and scale are not a difference (the reference acts with the zero
    # residual): the first difference named is still the seeds, which come after the env's
    # keywords; another controller keyword is one.
    other_mode = ["--residual", "footholds", "--override", "env.residual_scale=0.5"]
    assert main(["train", *TINY, "--out", str(d), "--reference-from", str(a), *other_mode, *other_seeds]) == 2
    assert "its evaluation seeds is" in capsys.readouterr().err
    assert (
        main(["train", *TINY, "--out", str(d), "--reference-from", str(a), "--estimator", "ground-truth"])
        == 2
    )
    assert "its evaluation kwargs is" in capsys.readouterr().err


def test_weights_differ_from_the_start(runs):
    """The run learned something: the final weights are not the initial ones (a check
    that the equality tests above compare real updates)."""
    a, _ = runs
    first, last = (
        _weights(a / "checkpoints/step_0000000128/model.zip"),
        _weights(a / "checkpoints/step_0000000256/model.zip"),
    )
    assert any(not torch.equal(first[k], last[k]) for k in first)


@pytest.fixture(scope="module")
def exported(runs, tmp_path_factory):
    a, _ = runs
    out = tmp_path_factory.mktemp("export") / "p.onnx"
    # In this process (torch is imported already); ``python -m ... train`` is the runs' above.
    assert main(["export", str(a), "--out", str(out), "--which", "latest", "--author", "tests"]) == 0
    return a, out


def test_export_sidecar(exported):
    a, out = exported
    import hashlib

    side = json.loads(out.with_suffix(".json").read_text())
    assert side["format"] == "cheetah3-policy/1"
    assert side["residual"] == "forces" and side["residual_scale"] == 1.0
    assert side["obs_dim"] == 107 and side["action_dim"] == 12
    assert side["observation_normalization"] is None
    assert side["onnx_sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    assert side["trained_on"]["env_id"] == "Cheetah3/Stairs-v0"
    assert side["trained_on"]["kwargs"]["steps"] == 1
    # How to train it again: the command as one shell line, at the run's git revision.
    info = json.loads((a / "run.json").read_text())
    command = side["trained_on"]["command"]
    assert command.startswith("cheetah3 train --task stairs ") and shlex.split(command) == info["command"]
    assert 'run.eval_protocol="smoke"' in shlex.split(command)
    assert side["trained_on"]["git"] == info["git"] and len(info["git"]["commit"]) == 40
    assert "tasks" not in side["trained_on"] and "resume_commands" not in side["trained_on"]
    from cheetah3_gym.scores.policy import load_sidecar
    from cheetah3_gym.scores.protocol import load_protocol

    assert load_sidecar(out.with_suffix(".json"), load_protocol("smoke")).trained_on["command"] == command


def test_multi_task_provenance_names_its_tasks():
    """A multi-task run's sidecar names the protocol and tasks it trained on, and every
    command that made it (the first, then each --resume)."""
    from cheetah3_gym.training.export import _provenance

    cfg = load_config("multi", "ppo")
    info = {
        "command": ["cheetah3", "train", "--task", "multi", "--algo", "ppo", "--out", "runs/m 1"],
        "resumed": [{"command": ["cheetah3", "train", "--resume", "runs/m 1"]}],
        "git": {"commit": "a" * 40, "dirty": False},
        "version": "0.1.0",
    }
    got = _provenance(cfg, info)
    assert got["command"] == "cheetah3 train --task multi --algo ppo --out 'runs/m 1'"
    assert got["resume_commands"] == ["cheetah3 train --resume 'runs/m 1'"]
    assert got["protocol"] == "v1"
    assert got["tasks"] == ["treadmill", "stairs", "rope_pull", "rope_pull_stairs"]
    assert got["git"] == info["git"] and got["package_version"] == "0.1.0"


def test_onnx_equals_torch_deterministic_actions(exported):
    """On observations recorded from the env, the ONNX graph (normalisation folded in)
    gives the torch policy's deterministic actions to 1e-5."""
    ort = pytest.importorskip("onnxruntime")
    from cheetah3_gym.envs.runner import make_task_env
    from cheetah3_gym.training.export import load_policy, torch_actions

    a, out = exported
    model, norm, _, _ = load_policy(a, "latest")
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    env, _ = make_task_env("stairs", residual="forces", steps=1)
    obs, _ = env.reset(seed=7)
    recorded = [obs]
    for _ in range(60):
        act = sess.run(["action"], {"obs": obs[None].astype(np.float32)})[0][0]
        obs, _, term, trunc, _ = env.step(np.clip(act, -1, 1))
        recorded.append(obs)
        if term or trunc:
            break
    env.close()
    obs = np.array(recorded)
    got = sess.run(["action"], {"obs": obs.astype(np.float32)})[0]
    want = torch_actions(model, norm, obs)
    assert got.shape == want.shape == (len(obs), 12)
    np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)
    assert np.abs(want).max() > 1e-4  # a trained (non-zero) residual is compared
    # The run's own prediction path (SB3 predict through VecNormalize) agrees after clipping.
    pred = model.predict(norm.normalize_obs(obs), deterministic=True)[0]
    np.testing.assert_allclose(np.clip(got, -1, 1), pred, atol=1e-5, rtol=0)


def test_score_accepts_the_export(exported, tmp_path, capsys):
    """The export scores on one short rope-pull episode of the smoke protocol (the whole
    smoke protocol through ``cheetah3 score`` is tests/scores/test_evaluate.py's
    test_score_command_stores_and_prints_the_card)."""
    pytest.importorskip("cheetah3_gym.scores.cli")
    import copy

    from cheetah3_gym.scores.protocol import load_protocol

    data = copy.deepcopy(load_protocol("smoke").data)
    rope = next(t for t in data["tasks"] if t["name"] == "rope_pull")
    rope["kwargs"].update(episode_s=2.5, first_pull_s=1.0)
    rope["episodes"], rope["seeds"] = 1, [0]
    data.update(name="tiny", tasks=[rope])
    data["bootstrap"]["reps"] = 500
    protocol = tmp_path / "tiny.json"
    protocol.write_text(json.dumps(data))
    _, out = exported
    capsys.readouterr()
    rc = main(["score", str(out), "--protocol", str(protocol), "--workers", "1", "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err[-3000:]
    card = json.loads(captured.out)
    assert card  # the card parsed; its fields are the scorer's


# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, message",
    [
        (["--task", "walk", "--algo", "ppo"], "invalid choice: 'walk'"),
        (["--task", "stairs", "--residual", "knees", "--algo", "ppo"], "invalid choice: 'knees'"),
        (["--task", "stairs", "--algo", "dqn"], "invalid choice: 'dqn'"),
    ],
)
def test_bad_task_mode_algorithm_refused(args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "override, message",
    [
        ("algo.learning_rat=1e-4", r"unknown key\(s\) \['learning_rat'\] in \[algo\]"),
        ("run.timestep=5", r"unknown key\(s\) \['timestep'\] in \[run\]"),
        ("policy.net_arch=[0]", r"net_arch = \[0\]: expected a list of layer widths"),
        ("env.rise_m=0.1", r"unknown key\(s\) \['rise_m'\] in \[env\]"),
        ("env.reward_weights.falls=3.0", r"unknown key\(s\) \['falls'\] in \[env.reward_weights\]"),
        ("run.n_envs=0", r"\[run\] n_envs = 0: expected an int >= 1"),
        ("training.seed=1", r"unknown key\(s\) \['training'\] in \[top level\]"),
        ("seed", r"expected SECTION.KEY=VALUE"),
    ],
)
def test_bad_config_keys_refused(override, message, capsys, tmp_path):
    rc = main(
        ["train", "--task", "stairs", "--algo", "ppo", "--out", str(tmp_path / "r"), "--override", override]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("cheetah3 train: ")
    import re

    assert re.search(message, err), err
    assert not (tmp_path / "r").exists()


def test_bad_config_file_refused(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text('algorithm = "sac"\n')
    assert main(["train", "--task", "stairs", "--algo", "ppo", "--config", str(f)]) == 2
    assert "algorithm = 'sac' but the command line asks for 'ppo'" in capsys.readouterr().err
    f.write_text("[algo]\nn_step = 5\n")
    assert main(["train", "--task", "stairs", "--algo", "ppo", "--config", str(f)]) == 2
    assert "unknown key(s) ['n_step'] in [algo]" in capsys.readouterr().err
    assert main(["train", "--task", "stairs", "--algo", "ppo", "--config", str(tmp_path / "none.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_a_config_file_that_names_its_task_and_algorithm_needs_neither_flag(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text('task = "stairs"\nalgorithm = "ppo"\n[algo]\nn_step = 5\n')
    assert main(["train", "--config", str(f)]) == 2  # past the flags, refused by the stairs PPO keys
    assert "unknown key(s) ['n_step'] in [algo]" in capsys.readouterr().err
    f.write_text('task = "moon"\nalgorithm = "ppo"\n')
    assert main(["train", "--config", str(f)]) == 2
    assert "'moon'" in capsys.readouterr().err
    f.write_text("[algo]\nn_steps = 64\n")
    assert main(["train", "--config", str(f)]) == 2
    assert "--task and --algo required (the config file names neither)" in capsys.readouterr().err


def test_resume_refusals(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "not a run directory (no config.toml)" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path), "--algo", "sac"]) == 2
    assert "--resume continues a run with its own config.toml" in capsys.readouterr().err
    assert main(["train", "--residual", "forces"]) == 2
    assert "--task and --algo required" in capsys.readouterr().err


def test_every_packaged_config_is_valid_and_round_trips():
    for task in ("treadmill", "stairs", "rope-pull"):
        for algo in ("ppo", "sac"):
            cfg = load_config(task, algo)
            assert cfg["task"] == task and cfg["algorithm"] == algo
            assert cfg["policy"]["zero_init_action"] is True
            import tomllib

            assert tomllib.loads(dump_toml(cfg)) == cfg


def test_overrides_layer_on_the_packaged_config():
    cfg = load_config(
        "treadmill",
        "sac",
        overrides=[
            parse_override("algo.learning_rate=1e-3"),
            parse_override("env.speeds=[2.0, 2.5]"),
            parse_override("env.reward_weights.fall=50"),
        ],
    )
    assert cfg["algo"]["learning_rate"] == 1e-3
    assert cfg["env"]["speeds"] == [2.0, 2.5]
    assert cfg["env"]["reward_weights"]["fall"] == 50
    assert cfg["algo"]["buffer_size"] == load_config("treadmill", "sac")["algo"]["buffer_size"]
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['buffer'\] in \[algo\]"):
        load_config("treadmill", "sac", overrides=[parse_override("algo.buffer=5")])


def test_existing_run_directory_refused(runs, capsys):
    a, _ = runs
    assert main(["train", *TINY, "--timesteps", "256", "--out", str(a)]) == 2
    assert "already holds a run: use --resume" in capsys.readouterr().err


def test_zero_initialised_policies_act_as_the_reference():
    """PPO and SAC both start with a zero deterministic action (the reference controller)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cheetah3_gym.training.environment import EnvFactory
    from cheetah3_gym.training.trainer import _policy_kwargs, _zero_init, model_class

    venv = DummyVecEnv([EnvFactory("stairs", {"residual": "forces", "steps": 1})])
    obs = venv.reset()
    for algo in ("ppo", "sac"):
        cfg = load_config("stairs", algo)
        model = model_class(algo)(
            "MlpPolicy",
            venv,
            seed=0,
            device="cpu",
            policy_kwargs=_policy_kwargs(cfg),
            **{k: v for k, v in cfg["algo"].items() if k != "buffer_size"},
            **({"buffer_size": 1000} if algo == "sac" else {}),
        )
        _zero_init(model, cfg)
        act = model.predict(obs, deterministic=True)[0]
        assert np.array_equal(act, np.zeros_like(act))
        noisy = np.array([model.predict(obs, deterministic=False)[0] for _ in range(50)])
        # Small initial exploration noise: log-std -2 (PPO) / -2.5 (SAC).
        assert 0.02 < noisy.std() < 0.2
    venv.close()


@pytest.mark.slow
def test_sac_resume_continues_exactly(tmp_path):
    sac = [x for x in TINY if x not in ("algo.n_steps=64",)]
    sac = [
        ("sac" if x == "ppo" else x)
        for i, x in enumerate(sac)
        if not (x == "--override" and sac[i + 1] == "--override")
    ]
    sac += ["--override", "algo.learning_starts=100", "--override", "algo.buffer_size=5000"]
    a, b = tmp_path / "A", tmp_path / "B"
    for args in (
        ["train", *sac, "--timesteps", "512", "--out", str(a)],
        ["train", *sac, "--timesteps", "256", "--out", str(b)],
        ["train", "--resume", str(b), "--timesteps", "512", "--no-progress"],
    ):
        r = _cli(*args)
        assert r.returncode == 0, r.stderr[-3000:]
    for ck in ("step_0000000256", "step_0000000512"):
        assert _same_weights(a / "checkpoints" / ck / "model.zip", b / "checkpoints" / ck / "model.zip")
    shutil.rmtree(tmp_path)


# ------------------------------------------------------------------------------------------
def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _eval_row(step, kind, task, mean, n=4, rate=0.5) -> dict:
    return {
        "env_steps": step,
        "wall_s": step / 10 + 1,
        "kind": kind,
        "task": task,
        "n": n,
        "score_mean": mean,
        "score_ci_low": mean - 5,
        "score_ci_high": mean + 5,
        "success_rate": rate,
    }


def test_learning_curve_of_a_multi_task_run(tmp_path):
    """One row of panels per task and the ``all`` row; each task row's training curve is
    that task's episodes; every panel has the reference's level inside its 95 % band."""
    from cheetah3_gym.training.plot import learning_curve_figure, plot_learning_curve

    tasks = ("stairs", "rope_pull")
    evals = []
    for step, kind in ((0, "reference"), (0, "policy"), (256, "policy")):
        evals += [_eval_row(step, kind, t, 40.0 + 20 * i + step / 64) for i, t in enumerate(tasks)]
        evals.append(_eval_row(step, kind, "all", 50.0 + step / 64, n=8))
    _write_csv(tmp_path / "evaluations.csv", evals)
    episodes = [
        {"env_steps": 50 * k, "wall_s": k, "env": 0, "task": tasks[k % 2], "length": 50, "return": 1.0}
        | {"score": 10.0 if k % 2 == 0 else 90.0, "success": k % 2, "termination": ""}
        for k in range(10)
    ]
    _write_csv(tmp_path / "episodes.csv", episodes)
    import matplotlib.pyplot as plt

    fig = learning_curve_figure(tmp_path)
    try:
        axes = fig.axes
        assert [ax.get_title() for ax in axes] == [
            "stairs",
            "stairs",
            "rope_pull",
            "rope_pull",
            "all tasks (mean of the task means)",
            "all tasks (mean of the task means)",
        ]
        stairs_score, rope_score, all_score = axes[0], axes[2], axes[4]
        assert set(stairs_score.lines[0].get_ydata()) == {10.0}  # the stairs episodes only
        assert set(rope_score.lines[0].get_ydata()) == {90.0}
        assert all_score.lines[0].get_ydata()[-1] == 50.0  # every episode
        for ax in axes:
            assert len(ax.patches) == 1  # the reference's band
        # The reference's level and band on the score panel of a task: its own row's.
        level = [ln for ln in rope_score.lines if ln.get_linestyle() == "--"]
        assert [ln.get_ydata()[0] for ln in level] == [60.0]
        fig.canvas.draw()
        box = rope_score.patches[0].get_window_extent().get_points()
        y = rope_score.transData.inverted().transform(box)[:, 1]
        np.testing.assert_allclose(sorted(y), [55.0, 65.0], atol=0.5)
    finally:
        plt.close(fig)
    assert plot_learning_curve(tmp_path).stat().st_size > 10_000


def test_learning_curve_of_a_run_before_task_columns(tmp_path):
    """A run written before the ``task`` columns plots as one task: score and success
    against steps and wall time, with the reference's band."""
    from cheetah3_gym.training.plot import learning_curve_figure

    evals = [_eval_row(s, k, None, 50.0) for s, k in ((0, "reference"), (0, "policy"), (256, "policy"))]
    for r in evals:
        del r["task"]
    _write_csv(tmp_path / "evaluations.csv", evals)
    _write_csv(
        tmp_path / "episodes.csv",
        [
            {"env_steps": 50 * k, "wall_s": k, "env": 0, "length": 50, "score": 5.0, "success": 0}
            for k in range(5)
        ],
    )
    import matplotlib.pyplot as plt

    fig = learning_curve_figure(tmp_path)
    try:
        assert len(fig.axes) == 4
        assert [ax.get_ylabel() for ax in fig.axes] == ["episode score"] * 2 + ["success rate"] * 2
        assert all(len(ax.patches) == 1 for ax in fig.axes)
    finally:
        plt.close(fig)
