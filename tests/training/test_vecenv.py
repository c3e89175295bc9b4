"""``training.vecenv``: several envs per worker process and Ray actors give the same
observations, rewards, episode ends and training run as SB3's vector envs for a seed, bit for
bit; bad backends and sizes are refused with messages that name them.

The reference is SB3's ``DummyVecEnv`` in this process (no worker process to start); the
worker processes' envs are held to it, and SB3's ``SubprocVecEnv`` to it too (slow)."""

from __future__ import annotations

import csv
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv  # noqa: E402

from cheetah3_gym.training.config import ConfigError, load_config  # noqa: E402
from cheetah3_gym.training.environment import EnvFactory  # noqa: E402
from cheetah3_gym.training.vecenv import MultiEnvSubprocVecEnv, RayVecEnv, make_vec_env  # noqa: E402

#: 20-step episodes of the treadmill with foothold residuals: 40 steps hold two per env (the
#: first's end, the reset and the whole second episode, ended on the last step).
#: One test process for the whole module (pytest-xdist --dist loadgroup): one local Ray start
#: (tests/conftest.py ray_local) and its module fixture once.
pytestmark = pytest.mark.xdist_group("ray")


FACTORY = EnvFactory("treadmill", {"residual": "footholds"}, max_episode_steps=20)
STEPS = 40
#: Envs of each vector env: two, held by one worker process or one Ray actor (several envs
#: per worker) against two ``SubprocVecEnv`` processes.
N_ENVS = 2


def _rollout(venv, seed: int = 7) -> dict:
    """Seeded reset (per-env ``_seeds``, as the trainer's exact resume sets them), then
    ``STEPS`` steps of fixed random actions; everything that must match, step by step."""
    venv._seeds = [seed + 10 * i for i in range(venv.num_envs)]
    out = {"obs": [venv.reset()], "rew": [], "done": [], "terminal": [], "reset_info": []}
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, venv.num_envs) + venv.action_space.shape)
    for a in actions.astype(np.float32):
        obs, rew, done, infos = venv.step(a)
        out["obs"].append(obs)
        out["rew"].append(rew)
        out["done"].append(done)
        out["terminal"] += [(i, info["terminal_observation"]) for i, info in enumerate(infos) if done[i]]
    return {k: v for k, v in out.items() if k != "reset_info"}


def _assert_same(a: dict, b: dict) -> None:
    for k in ("obs", "rew", "done"):
        np.testing.assert_array_equal(np.array(a[k]), np.array(b[k]), err_msg=k)
    assert [i for i, _ in a["terminal"]] == [i for i, _ in b["terminal"]]
    for (_, x), (_, y) in zip(a["terminal"], b["terminal"], strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.fixture(scope="module")
def reference() -> dict:
    """SB3's in-process ``DummyVecEnv``: the rollout every backend must give. Its reward
    buffer is float64 here, as the rewards that ``SubprocVecEnv`` and the backends return
    (``DummyVecEnv`` keeps float32)."""
    venv = DummyVecEnv([FACTORY] * N_ENVS)
    venv.buf_rews = np.zeros(N_ENVS, dtype=np.float64)
    try:
        out = _rollout(venv)
    finally:
        venv.close()
    assert np.array(out["done"]).sum() == N_ENVS * (STEPS // 20)  # every env ended two episodes
    return out


@pytest.mark.slow
def test_subprocvecenv_matches_the_in_process_reference(reference):
    """SB3's ``SubprocVecEnv`` (two worker processes) gives the in-process rollout. Slow: the
    envs in a worker process are held to it by test_several_envs_per_worker_match_reference."""
    venv = SubprocVecEnv([FACTORY] * N_ENVS)
    try:
        _assert_same(_rollout(venv), reference)
    finally:
        venv.close()


def test_several_envs_per_worker_match_reference(reference):
    venv = make_vec_env(FACTORY, N_ENVS, envs_per_worker=2)
    try:
        assert isinstance(venv, MultiEnvSubprocVecEnv) and len(venv.processes) == 1
        _assert_same(_rollout(venv), reference)
        assert venv.env_is_wrapped(Monitor, indices=[1, 0]) == [True, True]
        venv.set_attr("probe", 2.0, indices=1)
        assert not venv.has_attr("probe")  # env 0 has none
        with pytest.raises(AttributeError):
            venv.get_attr("probe", indices=[0])
        venv.set_attr("probe", 1.0, indices=[0])
        assert venv.get_attr("probe", indices=[1, 0]) == [2.0, 1.0]  # in the order asked
        seeds = venv.env_method("reset", seed=3, indices=[1, 0])
        np.testing.assert_array_equal(seeds[0][0], seeds[1][0])  # the same seed, the same start
        assert venv.seed(100) == [100, 101]
    finally:
        venv.close()


def test_envs_in_process_match_reference(reference):
    venv = make_vec_env(FACTORY, N_ENVS, backend="inprocess")
    try:
        _assert_same(_rollout(venv), reference)
    finally:
        venv.close()


def test_ray_actors_match_reference(reference, ray_local):
    venv = make_vec_env(FACTORY, N_ENVS, backend="ray", envs_per_worker=2)
    try:
        assert isinstance(venv, RayVecEnv) and len(venv.actors) == 1
        _assert_same(_rollout(venv), reference)
    finally:
        venv.close()
    assert ray_local.is_initialized()  # the caller's instance is left to the caller


def test_bad_backend_and_sizes_refused():
    with pytest.raises(
        ValueError, match=r"backend = 'mpi': expected one of \['subproc', 'ray', 'inprocess'\]"
    ):
        make_vec_env(FACTORY, 2, backend="mpi")
    with pytest.raises(ValueError, match=r"envs_per_worker = 0: expected an int >= 1"):
        make_vec_env(FACTORY, 2, envs_per_worker=0)
    with pytest.raises(ValueError, match=r"n_envs = 3: expected a positive multiple of envs_per_worker = 2"):
        make_vec_env(FACTORY, 3, envs_per_worker=2)
    for key, value, match in (
        ("backend", "mpi", r"\[run\] backend = 'mpi': expected one of \['subproc', 'ray', 'inprocess'\]"),
        ("envs_per_worker", 0, r"\[run\] envs_per_worker = 0: expected an int >= 1"),
        ("envs_per_worker", 3, r"\[run\] n_envs = 2: expected a multiple of envs_per_worker = 3"),
        ("address", "10.0.0.1:6379", r"\[run\] address = '10.0.0.1:6379'.*backend = 'ray'"),
    ):
        with pytest.raises(ConfigError, match=match):
            load_config("stairs", "ppo", overrides=[{"run": {key: value}}])


def test_train_command_refuses_bad_worker_layouts(capsys):
    from cheetah3_gym.app.cli import main

    base = ["train", "--task", "stairs", "--algo", "ppo", "--no-progress"]
    for flags, message in (
        (["--n-envs", "64"], "--n-envs 64 with 1 env(s) per worker: 64 worker processes, expected at most"),
        (
            ["--n-envs", "3", "--envs-per-worker", "2"],
            "n_envs = 3: expected a multiple of envs_per_worker = 2",
        ),
        (["--address", "10.0.0.1:6379"], "a cluster address needs backend = 'ray'"),
    ):
        assert main(base + flags) == 2
        assert message in capsys.readouterr().err


def _tiny_run(tmp: Path, **run) -> tuple[dict, list]:
    from cheetah3_gym.training.trainer import train

    over = {
        "run": {
            "timesteps": 256,
            "n_envs": 2,
            "checkpoint_every": 256,
            "eval_every": 0,
            "episode_steps": 40,
            **run,
        },
        "env": {"steps": 1},
        "algo": {"n_steps": 64, "batch_size": 64, "n_epochs": 2},
    }
    out = train(load_config("stairs", "ppo", overrides=[over]), tmp, progress=False)
    with zipfile.ZipFile(out / "checkpoints" / f"step_{256:010d}" / "model.zip") as z:
        weights = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
    with open(out / "episodes.csv", newline="") as fh:
        episodes = [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(fh)]
    vec_env = json.loads((out / "run.json").read_text())["training_env"]["vec_env"]
    assert vec_env.startswith({"ray": "RayVecEnv", "subproc": "SubprocVecEnv"}[run.get("backend", "subproc")])
    return weights, episodes


@pytest.mark.slow
def test_ray_training_run_matches_subproc(tmp_path, ray_local):
    w_sub, ep_sub = _tiny_run(tmp_path / "subproc")
    w_ray, ep_ray = _tiny_run(tmp_path / "ray", backend="ray")
    assert ep_sub and ep_ray == ep_sub
    assert w_ray.keys() == w_sub.keys()
    for k in w_sub:
        assert torch.equal(w_ray[k], w_sub[k]), k
