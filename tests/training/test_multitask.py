"""Multi-task training env (``training.multitask``): a seed fixes the task and the episode,
a chosen task runs the protocol's own episode bit for bit, the task is never observed, bad
keywords are refused; the evaluator runs every seed on every task."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from cheetah3_gym.envs.runner import make_task_env  # noqa: E402
from cheetah3_gym.scores.protocol import load_protocol  # noqa: E402
from cheetah3_gym.training.environment import Evaluator, evaluation_tasks  # noqa: E402
from cheetah3_gym.training.multitask import MultiTaskEnv  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = MultiTaskEnv("smoke", residual="footholds", reward_weights={"fall": 30.0})
    yield e
    e.close()


def test_seed_fixes_the_task_and_the_draw_covers_every_task(env):
    # Eight seeds: their draws hold every task (each reset settles the robot).
    tasks = [env.reset(seed=s)[1]["task"] for s in range(8)]
    again = [env.reset(seed=s)[1]["task"] for s in range(8)]
    assert tasks == again
    assert set(tasks) == set(env.task_names) == {"treadmill", "stairs", "rope_pull", "rope_pull_stairs"}


def test_chosen_task_is_the_protocols_episode(env):
    """``options={"task": name}`` with seed s gives the protocol env's episode of seed s."""
    proto = load_protocol("smoke")
    task = next(t for t in proto.tasks if t.name == "rope_pull_stairs")
    plain, _ = make_task_env("rope-pull", **task.env_kwargs({"residual": "footholds"}, proto.policy_rate))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.5, 0.5, size=(15, 12)).astype(np.float32)
    o1, i1 = env.reset(seed=5, options={"task": "rope_pull_stairs"})
    o2, _ = plain.reset(seed=5)
    assert i1["task"] == "rope_pull_stairs"
    np.testing.assert_array_equal(o1, o2)
    for a in actions:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = plain.step(a)
        np.testing.assert_array_equal(o1, o2)
    plain.close()


def test_observation_is_the_tasks_own(env):
    """No task id: the multi-task observation space is each task env's space."""
    assert all(e.observation_space == env.observation_space for e in env.envs)
    assert env.observation_space.shape == (107,)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"residual": "footholds", "speeds": (1.0,)}, "unknown keyword(s) ['speeds']"),
        ({"residual": None}, "residual = None"),
        ({"residual": "footholds", "tasks": ["stairs", "ice"]}, "tasks = ['stairs', 'ice']"),
        ({"residual": "footholds", "tasks": ["stairs"], "task_weights": [1.0, 2.0]}, "task_weights"),
        (
            {
                "residual": "footholds",
                "tasks": ["stairs"],
                "task_keywords": {"treadmill": {"speeds": (2.0,)}},
            },
            "task_keywords names ['treadmill']",
        ),
        (
            {"residual": "footholds", "task_keywords": {"treadmill": {"residual_scale": 2.0}}},
            "sets ['residual_scale']",
        ),
        ({"residual": "footholds", "task_keywords": {"stairs": {}}}, "task_keywords['stairs'] = {}"),
    ],
)
def test_bad_keywords_refused(kwargs, message):
    with pytest.raises(ValueError) as err:
        MultiTaskEnv("smoke", **kwargs)
    assert message in str(err.value)


def test_evaluator_runs_every_seed_on_every_task():
    run_env = {"residual": "footholds", "tasks": ["stairs", "rope_pull"]}
    names, kw = evaluation_tasks("multi", run_env, "smoke")
    assert names == ["stairs", "rope_pull"] and kw["protocol"] == "smoke"
    ev = Evaluator("multi", names, kw, [3, 4], n_workers=1, max_episode_steps=8)
    try:
        records = ev.run(None)
    finally:
        ev.close()
    assert [(r["task"], r["seed"]) for r in records] == [
        ("stairs", 3),
        ("stairs", 4),
        ("rope_pull", 3),
        ("rope_pull", 4),
    ]
    assert all(np.isfinite(r["score"]) for r in records)


def test_a_curriculum_changes_the_training_episodes_and_never_the_evaluation():
    """``task_keywords`` replace the protocol's keywords of one task in training; the
    evaluation env of the same run is built from the protocol's keywords alone."""
    run_env = {
        "residual": "footholds",
        "tasks": ["treadmill"],
        "task_keywords": {"treadmill": {"speeds": [2.0, 2.5]}},
    }
    train = MultiTaskEnv("smoke", **{k: (tuple(v) if isinstance(v, list) else v) for k, v in run_env.items()})
    try:
        assert train.task_kwargs["treadmill"]["speeds"] == (2.0, 2.5)
        assert train.envs[0].unwrapped.speeds == (2.0, 2.5)
    finally:
        train.close()
    names, kw = evaluation_tasks("multi", run_env, "smoke")
    assert "task_keywords" not in kw
    proto = next(t for t in load_protocol("smoke").tasks if t.name == "treadmill")
    evaluation = MultiTaskEnv(**kw)
    try:
        assert evaluation.task_kwargs["treadmill"]["speeds"] == tuple(proto.kwargs["speeds"]) != (2.0, 2.5)
    finally:
        evaluation.close()
