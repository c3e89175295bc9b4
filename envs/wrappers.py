"""Wrappers that registration applies to every task."""

from __future__ import annotations

import gymnasium as gym


class EpisodeMetricsInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Puts the episode's scoring metrics in ``info["metrics"]`` when an episode is
    truncated (the environment adds them itself on termination). Registration places it
    after ``TimeLimit``, which the environment cannot see."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if (terminated or truncated) and "metrics" not in info:
            info["metrics"] = self.env.unwrapped.episode_metrics()
        return obs, reward, terminated, truncated, info
