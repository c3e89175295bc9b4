"""``run_task``: the reference controller on a task over consecutive seeds, summarised."""

import json
import os

import numpy as np
import pytest

from cheetah3_gym.envs.rendering import has_display
from cheetah3_gym.envs.runner import TASKS, run_task


def test_run_task_summarises_episodes_over_consecutive_seeds():
    out = run_task(
        "rope-pull", episodes=2, seed=5, max_episode_steps=4, first_pull_s=0.02, strength=(80.0, 80.0)
    )
    json.dumps(out)  # JSON-ready (no NaN, no numpy types)
    assert out["env_id"] == "Cheetah3/RopePull-v0" and out["n_episodes"] == 2
    assert [e["seed"] for e in out["episodes"]] == [5, 6]
    assert out["success_rate"] == 1.0
    for e in out["episodes"]:
        assert e["termination"] == "time_limit" and e["env_steps"] == 4 and e["pulls"] == 1
    assert out["energy_j"] == pytest.approx(np.mean([e["energy_j"] for e in out["episodes"]]))
    # Booleans are counted as rates (never averaged under their own name); NaN never printed.
    assert out["fell_rate"] == 0.0 and out["diverged_rate"] == 0.0 and "fell" not in out
    assert out["env_steps"] == 4.0 and out["max_episode_steps"] == 4
    # Settings: every keyword of the task as it ran, the given and the defaults.
    s = out["settings"]
    assert s["strength"] == [80.0, 80.0] and s["first_pull_s"] == 0.02
    assert s["interval"] == [1.5, 3.0] and s["speed"] == 0.5 and s["terrain"] == "flat"
    assert s["sensor_noise"] is True and s["operator_gain"] == 0.0 and s["width"] == 640
    from cheetah3_gym.envs.rope_pull import RopePullEnv

    assert set(s) == RopePullEnv.valid_keywords()
    # Perception is reported per episode (too short here for a steady state: no figures).
    from cheetah3_gym.plant.perception import PERCEPTION_KEYS

    assert set(out["perception"]) == set(PERCEPTION_KEYS)
    assert all(set(e["perception"]) == set(PERCEPTION_KEYS) for e in out["episodes"])


def test_run_task_time_limit_follows_the_task_settings():
    from cheetah3_gym.envs.runner import make_task_env

    env, env_id = make_task_env("treadmill", speeds=(0.5,), hold_s=1.0)
    assert env_id == "Cheetah3/Treadmill-v0"
    assert env.env._max_episode_steps == int(np.ceil(env.unwrapped.episode_duration_s * 50))
    env.close()
    stairs = run_task("stairs", episodes=1, max_episode_steps=2, rise=0.15, sensor_noise=False)
    assert stairs["settings"]["rise"] == 0.15 and stairs["settings"]["sensor_noise"] is False
    assert stairs["settings"]["steps"] == 4 and stairs["settings"]["operator_gain"] == 0.0
    treadmill = run_task("treadmill", episodes=1, max_episode_steps=1)
    assert treadmill["settings"]["operator_gain"] == 0.5  # the treadmill's own default


def test_run_task_rejects_bad_input():
    with pytest.raises(ValueError, match=r"task = 'ice': expected one of \['flat', 'rope-pull', 'stairs'"):
        run_task("ice")
    with pytest.raises(ValueError, match="unknown keyword"):
        run_task("stairs", rize=0.1, max_episode_steps=1)
    with pytest.raises(ValueError, match="episodes = 0"):
        run_task("stairs", episodes=0)
    with pytest.raises(ValueError, match="run_task runs the reference controller alone"):
        run_task("stairs", residual="forces")
    assert set(TASKS) == {"treadmill", "stairs", "rope-pull", "flat"}


def test_run_task_writes_a_video(tmp_path):
    path = tmp_path / "stairs.mp4"
    out = run_task("stairs", episodes=1, max_episode_steps=3, video=str(path))
    assert out["n_episodes"] == 1
    assert path.exists() and os.path.getsize(path) > 1000
    import imageio.v2 as imageio

    reader = imageio.get_reader(str(path))
    frames = [f for f in reader.iter_data()]
    reader.close()
    assert len(frames) == 4 and frames[0].shape == (480, 640, 3)  # the reset frame and one per step


def test_human_mode_needs_a_display():
    from cheetah3_gym.envs.stairs import StairsEnv

    if has_display():
        pytest.skip("a display exists here")
    with pytest.raises(RuntimeError, match="needs a display"):
        StairsEnv(render_mode="human")
