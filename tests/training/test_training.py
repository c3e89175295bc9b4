"""``cheetah3 train`` / ``cheetah3 export``: a tiny run trains, checkpoints, resumes exactly,
is deterministic for a seed, exports an ONNX policy equal to the torch policy, and scores;
bad tasks, modes, algorithms and config keys are refused with messages that name them."""

from __future__ import annotations

import csv
import io
import json
import os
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

REPO = Path(__file__).resolve().parents[2]
#: A tiny run: one environment in the training process (no worker processes to start),
#: 128-step rollouts, 100-step training episodes on a one-step staircase, checkpoints and
#: (shortened) evaluations on the smoke protocol every 256 steps.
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
    "--no-progress",
    "--override",
    "algo.n_steps=128",
    "--override",
    "algo.batch_size=64",
    "--override",
    "run.checkpoint_every=256",
    "--override",
    "run.eval_every=256",
    "--override",
    "run.eval_episodes=2",
    "--override",
    "run.eval_max_steps=30",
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
    """Run A: 512 steps at once. Run B: 256 steps, then ``--resume`` to 512. A trains in
    its own process beside B's two (one torch thread each: the runs are independent)."""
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
        *TINY,
        "--timesteps",
        "512",
        "--out",
        str(a),
    ]
    run_a = subprocess.Popen(
        cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env, cwd=REPO
    )
    try:
        for args in (
            ["train", *TINY, "--timesteps", "256", "--out", str(b)],
            ["train", "--resume", str(b), "--timesteps", "512", "--no-progress"],
        ):
            r = _cli(*args)
            assert r.returncode == 0, r.stderr[-3000:]
        _, err = run_a.communicate(timeout=600)
    finally:
        run_a.kill()
    assert run_a.returncode == 0, err[-3000:]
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
    assert steps == ["step_0000000256", "step_0000000512"]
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
    assert cfg["algo"]["n_steps"] == 128 and cfg["run"]["timesteps"] == 512 and cfg["env"]["steps"] == 1
    # Evaluations: the reference (zero residual) and the policy at 0, 256 and 512 steps.
    ev = _rows(a / "evaluations.csv")
    assert [(r["kind"], r["env_steps"]) for r in ev] == [
        ("reference", "0"),
        ("policy", "0"),
        ("policy", "256"),
        ("policy", "512"),
    ]
    assert ev[0]["score_mean"] == ev[1]["score_mean"]  # zero-initialised: the policy starts as the reference
    # 100-step episodes: episodes finished and were scored.
    eps = _rows(a / "episodes.csv")
    assert len(eps) >= 4 and all(0.0 <= float(r["score"]) <= 100.0 for r in eps)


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


def test_same_seed_same_run(runs):
    """Two processes with the same seed and config: same weights, same episodes."""
    a, b = runs
    ck = "checkpoints/step_0000000256/model.zip"
    assert _same_weights(a / ck, b / ck)
    sa = json.loads((a / "checkpoints/step_0000000256/state.json").read_text())
    sb = json.loads((b / "checkpoints/step_0000000256/state.json").read_text())
    assert sa["rng"] == sb["rng"]
    n = sa["episodes_rows"]
    assert _rows(a / "episodes.csv")[:n] == _rows(b / "episodes.csv")[:n]


def test_resume_continues_exactly(runs):
    """B stopped at 256 and resumed to 512 equals A, trained to 512 at once."""
    a, b = runs
    ck = "checkpoints/step_0000000512/model.zip"
    assert _same_weights(a / ck, b / ck)
    assert _rows(a / "episodes.csv") == _rows(b / "episodes.csv")
    assert _rows(a / "evaluations.csv") == _rows(b / "evaluations.csv")
    info = json.loads((b / "run.json").read_text())
    assert len(info["resumed"]) == 1


def test_weights_differ_from_the_start(runs):
    """The run learned something: the final weights are not the initial ones (a check
    that the equality tests above compare real updates)."""
    a, _ = runs
    first, last = (
        _weights(a / "checkpoints/step_0000000256/model.zip"),
        _weights(a / "checkpoints/step_0000000512/model.zip"),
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
    test_score_command_on_smoke_stores_and_prints_the_card)."""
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
    sac = [x for x in TINY if x not in ("algo.n_steps=128",)]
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
