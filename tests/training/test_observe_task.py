"""Multi-task training with the task observed (``MultiTaskEnv(observe_task=True)``): the
observation ends with the task's one-hot in the protocol's task order (whatever subset is
drawn), the env's own values are the unobserved env's bit for bit, the training config takes
``[env] observe_task`` as a bool only, and the training evaluation sees the same layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from cheetah3_gym.training.config import ConfigError, load_config  # noqa: E402
from cheetah3_gym.training.environment import Evaluator, evaluation_tasks  # noqa: E402
from cheetah3_gym.training.multitask import MultiTaskEnv  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "training" / "configs"
TASKS = ("treadmill", "stairs", "rope_pull", "rope_pull_stairs")  # the smoke protocol's order


@pytest.fixture(scope="module")
def envs():
    plain = MultiTaskEnv("smoke", residual="footholds")
    seen = MultiTaskEnv("smoke", residual="footholds", observe_task=True)
    yield plain, seen
    plain.close()
    seen.close()


def test_observation_is_the_tasks_own_and_its_one_hot(envs):
    plain, seen = envs
    base = plain.observation_space.shape[0]
    assert seen.observation_space.shape == (base + 4,)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.5, 0.5, size=(3, 12)).astype(np.float32)
    for i, name in enumerate(TASKS):
        o1, _ = plain.reset(seed=11, options={"task": name})
        o2, info = seen.reset(seed=11, options={"task": name})
        assert info["task"] == name
        assert o2[:base].tobytes() == o1.tobytes()
        np.testing.assert_array_equal(o2[base:], np.eye(4)[i])
        for a in actions:
            o1, r1, *_ = plain.step(a)
            o2, r2, *_ = seen.step(a)
            assert o2[:base].tobytes() == o1.tobytes() and r2 == r1
            np.testing.assert_array_equal(o2[base:], np.eye(4)[i])


def test_one_hot_follows_the_protocols_order_not_the_drawn_subset():
    env = MultiTaskEnv("smoke", residual="footholds", tasks=["rope_pull"], observe_task=True)
    try:
        obs, _ = env.reset(seed=3)
        np.testing.assert_array_equal(obs[-4:], [0.0, 0.0, 1.0, 0.0])
    finally:
        env.close()


def test_observe_task_must_be_a_bool():
    with pytest.raises(ValueError, match=r"observe_task = 1: expected True or False"):
        MultiTaskEnv("smoke", residual="footholds", tasks=["stairs"], observe_task=1)


def test_the_config_takes_observe_task_as_a_bool():
    cfg = load_config("multi", "ppo", user_file=CONFIGS / "multi_ppo_task.toml")
    assert cfg["env"]["observe_task"] is True
    assert "observe_task" not in load_config("multi", "ppo")["env"]
    with pytest.raises(ConfigError, match=r"\[env\] observe_task = 'yes': expected true or false"):
        load_config("multi", "ppo", overrides=[{"env": {"observe_task": "yes"}}])


def test_the_training_evaluation_observes_the_task():
    names, kw = evaluation_tasks("multi", {"residual": "footholds", "observe_task": True}, "smoke")
    assert kw["observe_task"] is True and names == list(TASKS)
    ev = Evaluator("multi", ["rope_pull_stairs"], kw, [3], n_workers=1, max_episode_steps=4)
    try:
        assert ev.venv.observation_space.shape == (111,)
        obs = ev._reset(0, ("rope_pull_stairs", 3))
        np.testing.assert_array_equal(obs[-4:], [0.0, 0.0, 0.0, 1.0])
        assert len(ev.run(None)) == 1
    finally:
        ev.close()


def test_training_evaluation_seeds_avoid_v2s_seeds():
    from cheetah3_gym.training.environment import protocol_seeds

    assert set(range(5000, 5064)) | set(range(1000, 1064)) <= protocol_seeds()
