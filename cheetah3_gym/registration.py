"""Registers the Gymnasium ids of the benchmark (string entry points: nothing heavy is
imported until ``gym.make``).

``import cheetah3_gym`` runs this module, and Gymnasium's module-qualified form
``gym.make("cheetah3_gym:Cheetah3/Stairs-v0")`` imports ``cheetah3_gym`` itself, so no
explicit import is needed. Every id gets ``TimeLimit`` (``max_episode_steps``: the task's
default ``episode_duration_s`` at the default 50 Hz policy rate; a test holds them equal)
and, after it, ``envs.wrappers.EpisodeMetricsInfo``, which puts the episode metrics in
``info["metrics"]`` on truncation.
"""

from __future__ import annotations

from gymnasium.envs.registration import WrapperSpec, register, registry

#: id → (entry point, max_episode_steps at 50 Hz).
ENVIRONMENTS: dict[str, tuple[str, int]] = {
    "Cheetah3/Treadmill-v0": ("cheetah3_gym.envs.treadmill:TreadmillEnv", 1275),  # 25.5 s schedule
    "Cheetah3/Stairs-v0": ("cheetah3_gym.envs.stairs:StairsEnv", 650),  # 13 s climb
    "Cheetah3/RopePull-v0": ("cheetah3_gym.envs.rope_pull:RopePullEnv", 750),  # 15 s on flat ground
    "Cheetah3/Flat-v0": ("cheetah3_gym.envs.flat:FlatEnv", 500),  # 10 s at a constant command
}

METRICS_WRAPPER = WrapperSpec(
    name="EpisodeMetricsInfo", entry_point="cheetah3_gym.envs.wrappers:EpisodeMetricsInfo", kwargs={}
)


def register_envs() -> None:
    """Register every id once (re-importing is harmless)."""
    for env_id, (entry_point, steps) in ENVIRONMENTS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point=entry_point,
            max_episode_steps=steps,
            additional_wrappers=(METRICS_WRAPPER,),
        )


register_envs()
