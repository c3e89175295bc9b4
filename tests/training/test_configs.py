"""Every packaged training config loads and validates: the base configs alone, the layers
on top of their base (a typo in a key or a wrong type is refused at load time, not after
half an hour of training)."""

from pathlib import Path

import pytest

from cheetah3_gym.training.config import load_config

CONFIGS = Path(__file__).resolve().parents[2] / "training" / "configs"

#: Layer file → (task, algorithm) of the base config it goes on top of (its header says so).
LAYERS = {
    "treadmill_ppo_footholds.toml": ("treadmill", "ppo"),
    "rope-pull-stairs_ppo_footholds.toml": ("rope-pull", "ppo"),
    "multi_ppo_weighted.toml": ("multi", "ppo"),
    "multi_ppo_half_scale.toml": ("multi", "ppo"),
    "multi_ppo_task.toml": ("multi", "ppo"),
    "multi_ppo_task_gait_timing.toml": ("multi", "ppo"),
    "multi_ppo_task_hard_treadmill.toml": ("multi", "ppo"),
}


def test_every_layer_file_is_listed():
    bases = {f"{t}_{a}.toml" for t in ("treadmill", "stairs", "rope-pull") for a in ("ppo", "sac")}
    multi = {"multi_ppo.toml", "multi_sac.toml"}
    assert {p.name for p in CONFIGS.glob("*.toml")} == bases | multi | set(LAYERS)


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.name)
def test_every_packaged_config_validates(path):
    pytest.importorskip("stable_baselines3")  # the algorithm's arguments are checked against it
    if path.name in LAYERS:
        task, algo = LAYERS[path.name]
        cfg = load_config(task, algo, user_file=path)
    else:
        task, algo = path.stem.split("_")
        cfg = load_config(task, algo)
    assert cfg["task"] == task and cfg["algorithm"] == algo
    assert cfg["run"]["timesteps"] > 0 and cfg["env"]["residual"]


def test_the_rope_stairs_layer_trains_on_the_protocols_stairs_task():
    pytest.importorskip("stable_baselines3")
    from cheetah3_gym.training.environment import protocol_task_name

    cfg = load_config("rope-pull", "ppo", user_file=CONFIGS / "rope-pull-stairs_ppo_footholds.toml")
    assert cfg["env"]["residual"] == "footholds" and cfg["policy"]["log_std_init"] == -1.5
    assert protocol_task_name("rope-pull", cfg["env"]) == "rope_pull_stairs"


def test_the_weighted_multi_task_layer_draws_one_weight_per_task():
    pytest.importorskip("stable_baselines3")
    from cheetah3_gym.scores.protocol import load_protocol

    cfg = load_config("multi", "ppo", user_file=CONFIGS / "multi_ppo_weighted.toml")
    weights = cfg["env"]["task_weights"]
    assert len(weights) == len(load_protocol("v1").tasks) and abs(sum(weights) - 1.0) < 1e-12
    assert cfg["env"]["residual"] == "footholds" and cfg["run"]["eval_episodes"] == 8


def test_the_half_scale_layer_halves_the_residual_and_keeps_the_uniform_draw():
    pytest.importorskip("stable_baselines3")
    base = load_config("multi", "ppo")
    cfg = load_config("multi", "ppo", user_file=CONFIGS / "multi_ppo_half_scale.toml")
    assert cfg["env"]["residual_scale"] == 0.5 * base["env"]["residual_scale"]
    assert "task_weights" not in cfg["env"] and cfg["env"]["residual"] == "footholds"


def test_the_multi_task_sac_config_carries_both_fixes_of_the_first_sac_run():
    """A penalty on |a| and a smaller actor step (training/RESULTS.md), on footholds."""
    pytest.importorskip("stable_baselines3")
    cfg = load_config("multi", "sac")
    assert cfg["algo"]["action_penalty"] > 0 and 0 < cfg["algo"]["actor_lr_scale"] < 1
    assert cfg["env"]["residual"] == "footholds" and cfg["run"]["eval_episodes"] * 4 >= 32


def test_the_gait_timing_layer_trains_and_evaluates_on_a_protocol_that_lists_the_mode():
    pytest.importorskip("stable_baselines3")
    from cheetah3_gym.scores.protocol import load_protocol

    cfg = load_config("multi", "ppo", user_file=CONFIGS / "multi_ppo_task_gait_timing.toml")
    assert cfg["env"]["residual"] == "gait_timing" and cfg["env"]["observe_task"] is True
    protocol = load_protocol(cfg["run"]["eval_protocol"])
    assert "gait_timing" in protocol.residual_modes and protocol.observe_task, protocol.residual_modes
    assert cfg["run"]["eval_episodes"] >= 32  # an evaluation that can tell a model apart
