"""Wrappers: the ones registration applies to every task, and the task one-hot that a
protocol with ``observe_task`` (and multi-task training with ``observe_task``) appends."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np


def nominal_episode_steps(env: gym.Env) -> int:
    """Env steps of the task's nominal episode at its policy rate (``episode_duration_s``)."""
    base = env.unwrapped
    return int(math.ceil(base.episode_duration_s * base.policy_rate - 1e-9))


class EpisodeMetricsInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Puts the episode's scoring metrics in ``info["metrics"]`` when an episode is
    truncated (the environment adds them itself on termination). Registration places it
    after ``TimeLimit``, which the environment cannot see.

    It also keeps that time limit in step with the task's settings: the registered
    ``max_episode_steps`` is the length of the task's default episode, so when keywords
    change the length (``RopePull-v0`` with ``terrain="stairs"``, a treadmill schedule, a
    policy rate) and the ``TimeLimit`` below still holds the registered number, it is set
    to the task's own length (``episode_duration_s × policy_rate``). A
    ``max_episode_steps`` given to ``gym.make`` (other than the registered number) is
    left as it is, and so is ``max_episode_steps=-1`` (no limit)."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        limit = env if isinstance(env, gym.wrappers.TimeLimit) else None
        spec = env.unwrapped.spec
        if limit is not None and spec is not None:
            from cheetah3_gym.registration import ENVIRONMENTS

            registered = ENVIRONMENTS.get(spec.id, (None, None))[1]
            steps = nominal_episode_steps(env)
            if limit._max_episode_steps == registered and steps != registered:
                limit._max_episode_steps = steps
                limit._cached_spec = None

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if (terminated or truncated) and "metrics" not in info:
            info["metrics"] = self.env.unwrapped.episode_metrics()
        return obs, reward, terminated, truncated, info


class TaskObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Appends a one-hot of the task to the observation: ``count`` values, 1.0 at ``index``
    and 0.0 elsewhere, after the environment's own values (which are left bit for bit as
    they are, as are rewards, infos and the action space). The observation ``Box`` is
    extended with bounds [0, 1] for the new entries, in the environment's dtype.

    Why: one policy scored on several tasks gets no task identity from the proprioceptive
    observation, and a multi-task residual then trades one task's gain against another's
    loss (``training/RESULTS.md``). A protocol that sets ``observe_task`` (``v2``) gives the
    policy the task through its observation, never a side channel: the scorer wraps task
    ``i`` of the protocol's ``count`` tasks with ``TaskObservation(env, i, count)``, and
    ``training.multitask.MultiTaskEnv(observe_task=True)`` builds the same layout."""

    def __init__(self, env: gym.Env, index: int, count: int):
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(
                f"TaskObservation: count = {count!r}: expected an int >= 1 (the number of tasks)"
            )
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < count:
            raise ValueError(
                f"TaskObservation: index = {index!r}: expected an int in [0, {count - 1}] (the task's "
                f"place among {count} tasks)"
            )
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"TaskObservation: observation space {space}: expected a one-dimensional Box")
        gym.utils.RecordConstructorArgs.__init__(self, index=int(index), count=int(count))
        gym.ObservationWrapper.__init__(self, env)
        self.index = int(index)
        self.count = int(count)
        self.one_hot = np.zeros(self.count, dtype=space.dtype)
        self.one_hot[self.index] = 1.0
        self.observation_space = gym.spaces.Box(
            low=np.concatenate([space.low, np.zeros(self.count, dtype=space.dtype)]),
            high=np.concatenate([space.high, np.ones(self.count, dtype=space.dtype)]),
            dtype=space.dtype,
        )

    def observation(self, observation):
        # No cast: the env's values stay as they are (0 and 1 are exact in any float type).
        return np.concatenate([np.asarray(observation), self.one_hot])
