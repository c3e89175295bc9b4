"""Wrappers that registration applies to every task."""

from __future__ import annotations

import math

import gymnasium as gym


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
