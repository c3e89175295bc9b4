"""``training.residual_sac.ResidualSAC``: the action penalty enters the replay buffer, the
actor's step is scaled after the critic warm-up, and bad settings are refused."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from cheetah3_gym.training.residual_sac import ResidualSAC  # noqa: E402


def _model(**kw):
    return ResidualSAC("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=0, batch_size=8, seed=0, **kw)


def _stored(model, steps=6):
    model.learn(steps)
    buf = model.replay_buffer
    return buf.actions[:steps, 0], buf.rewards[:steps, 0]


def test_the_action_penalty_lowers_each_stored_reward_by_w_times_mean_a_squared():
    """Same seed, same actions: the stored rewards differ by exactly w * mean(a^2)."""
    a0, r0 = _stored(_model(learning_rate=0.0))
    a1, r1 = _stored(_model(learning_rate=0.0, action_penalty=0.5))
    np.testing.assert_array_equal(a0, a1)
    assert np.abs(a0).max() > 0.1  # the check below is not vacuous
    np.testing.assert_allclose(r0 - r1, 0.5 * np.mean(np.square(a0), axis=1), rtol=1e-6, atol=1e-7)


def test_the_actor_step_is_scaled_after_the_critic_warm_up_and_the_critics_keep_theirs():
    model = _model(learning_rate=1e-3, actor_delay=2, actor_lr_scale=0.1)
    model.learn(2)  # two updates: the warm-up, actor held at 0
    assert model.actor.optimizer.param_groups[0]["lr"] == 0.0
    model.learn(3, reset_num_timesteps=False)
    assert model.actor.optimizer.param_groups[0]["lr"] == pytest.approx(1e-4)
    assert model.critic.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)


@pytest.mark.parametrize(
    "kw, text",
    [
        ({"action_penalty": -1.0}, "action_penalty = -1.0: expected a finite number >= 0"),
        ({"action_penalty": float("nan")}, "action_penalty = nan"),
        ({"actor_lr_scale": 0.0}, r"actor_lr_scale = 0.0: expected a number in \(0, 1\]"),
        ({"actor_lr_scale": 2}, "actor_lr_scale = 2"),
        ({"actor_delay": -1}, "actor_delay = -1"),
    ],
)
def test_bad_settings_are_refused_by_name(kw, text):
    with pytest.raises(ValueError, match=text):
        _model(**kw)
