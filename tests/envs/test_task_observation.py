"""``envs.wrappers.TaskObservation``: the task's one-hot after the env's own observation,
bounds extended with [0, 1], everything else (values, rewards, infos) left as it is; bad
index or count refused by name."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from cheetah3_gym.envs.wrappers import TaskObservation


class _Box3(gym.Env):
    """Three observation values that change every step; reward and info from the action."""

    observation_space = gym.spaces.Box(
        low=np.array([-1.0, -2.0, -3.0]), high=np.array([1.0, 2.0, 3.0]), dtype=np.float64
    )
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.obs = self.np_random.uniform(-1.0, 1.0, size=3)
        return self.obs.copy(), {"reset": True}

    def step(self, action):
        self.obs = self.obs * 0.5 + 0.1 * float(action[0])
        return self.obs.copy(), float(action[1]) * 3.0, False, False, {"a": float(action[0])}


def test_one_hot_and_bounds():
    env = TaskObservation(_Box3(), 2, 4)
    space = env.observation_space
    assert space.shape == (7,) and space.dtype == np.float64
    np.testing.assert_array_equal(space.low, [-1.0, -2.0, -3.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(space.high, [1.0, 2.0, 3.0, 1.0, 1.0, 1.0, 1.0])
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[3:], [0.0, 0.0, 1.0, 0.0])
    assert space.contains(obs)


def test_the_env_is_otherwise_unchanged():
    plain, wrapped = _Box3(), TaskObservation(_Box3(), 0, 3)
    o1, i1 = plain.reset(seed=7)
    o2, i2 = wrapped.reset(seed=7)
    assert o2[:3].tobytes() == o1.tobytes() and i2 == i1
    for a in ([0.3, -1.0], [-0.7, 0.5]):
        o1, r1, t1, u1, i1 = plain.step(np.array(a))
        o2, r2, t2, u2, i2 = wrapped.step(np.array(a))
        assert o2[:3].tobytes() == o1.tobytes() and (r2, t2, u2, i2) == (r1, t1, u1, i1)
        np.testing.assert_array_equal(o2[3:], [1.0, 0.0, 0.0])
    assert wrapped.action_space == plain.action_space


@pytest.mark.parametrize(
    ("index", "count", "message"),
    [
        (4, 4, r"index = 4: expected an int in \[0, 3\]"),
        (-1, 4, r"index = -1: expected an int in \[0, 3\]"),
        (1.0, 4, r"index = 1.0: expected an int"),
        (True, 4, r"index = True: expected an int"),
        (0, 0, r"count = 0: expected an int >= 1"),
    ],
)
def test_bad_index_or_count_refused(index, count, message):
    with pytest.raises(ValueError, match=message):
        TaskObservation(_Box3(), index, count)
