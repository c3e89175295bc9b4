"""A training evaluation runs the policy as the scorer will run its export: the graph that
``cheetah3 export`` writes (the same bytes), with the scorer's actions bit for bit. The
torch policy agrees only to about 1e-7, which turns episode outcomes on these tasks
(training/RESULTS.md), so model selection must see the scorer's actions."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def model_and_obs():
    """A PPO footholds policy with non-zero weights behind a VecNormalize with non-trivial
    statistics, and 40 observations recorded from the stairs env under it."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from cheetah3_gym.envs.runner import make_task_env

    venv = VecNormalize(DummyVecEnv([lambda: make_task_env("stairs", residual="footholds", steps=1)[0]]))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=3, device="cpu")
    rng = np.random.default_rng(0)
    with torch.no_grad():
        for p in model.policy.action_net.parameters():
            p.copy_(torch.as_tensor(rng.normal(0.0, 0.3, p.shape), dtype=torch.float32))
    dim = venv.observation_space.shape[0]
    venv.obs_rms.mean = rng.normal(0.0, 0.5, dim)
    venv.obs_rms.var = rng.uniform(0.2, 3.0, dim)
    env, _ = make_task_env("stairs", residual="footholds", steps=1)
    obs, _ = env.reset(seed=11)
    recorded = [obs]
    for _ in range(39):
        a = model.predict(venv.normalize_obs(obs), deterministic=True)[0]
        obs, _, term, trunc, _ = env.step(a)
        recorded.append(obs)
        if term or trunc:
            break
    env.close()
    return model, venv, np.array(recorded)


def test_evaluation_policy_gives_the_scorers_actions_bit_for_bit(model_and_obs, tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from cheetah3_gym.scores.policy import OnnxPolicy
    from cheetah3_gym.training.onnx_graph import build_onnx
    from cheetah3_gym.training.trainer import Trainer

    model, venv, obs = model_and_obs
    trainer = Trainer.__new__(Trainer)  # only the model and the algorithm are needed here
    trainer.model, trainer.algorithm = model, "ppo"
    policy = trainer.evaluation_policy()
    got = policy(obs)

    # The graph an export writes from the saved model and normalisation is the same bytes.
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    norm = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), venv.venv)
    exported = build_onnx(loaded, norm, "ppo").SerializeToString()
    import hashlib

    assert hashlib.sha256(exported).hexdigest() == policy.sha256

    # The scorer's sandboxed policy on those bytes gives the same actions, bit for bit.
    dim, adim = obs.shape[1], model.action_space.shape[0]
    scored = OnnxPolicy(exported, None, obs_dim=dim, action_dim=adim, memory_mib=1024, call_s=10.0)
    try:
        want = np.array([scored(o) for o in obs])
    finally:
        scored.close()
    assert got.shape == want.shape == (len(obs), adim)
    assert got.dtype == np.float64
    assert np.array_equal(got, want)
    assert np.abs(want).max() > 1e-3  # a non-zero residual is compared
    # The torch path agrees only approximately (the reason for running the graph).
    torch_actions = model.predict(venv.normalize_obs(obs), deterministic=True)[0]
    np.testing.assert_allclose(got, torch_actions, atol=1e-5, rtol=0)


def test_in_process_policy_passes_non_finite_actions_through():
    """As the scorer's policy does: the episode then fails instead of acting on a clip."""
    import onnx
    from onnx import TensorProto, helper

    from cheetah3_gym.scores.policy import InProcessPolicy

    # action = obs / 0: inf where obs > 0, nan at 0.
    graph = helper.make_graph(
        [helper.make_node("Div", ["obs", "zero"], ["action"])],
        "div",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 2])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, 2])],
        initializer=[helper.make_tensor("zero", TensorProto.FLOAT, [1], [0.0])],
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    policy = InProcessPolicy(m.SerializeToString(), -np.ones(2), np.ones(2))
    out = policy(np.array([[2.0, 0.0], [-3.0, -1.0]]))
    assert np.isinf(out[0, 0]) and np.isnan(out[0, 1])
    assert np.all(np.isneginf(out[1]))
