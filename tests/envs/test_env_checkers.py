"""Gymnasium's environment checker on every id and every residual mode, with no warnings at all;
stable-baselines3's checker too where it is installed (the ``train`` extra: the test extra
stays free of torch)."""

import warnings

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import (
    check_action_space,
    check_observation_space,
    env_render_passive_checker,
    env_reset_passive_checker,
    env_step_passive_checker,
)

import cheetah3_gym.registration  # noqa: F401
from cheetah3_gym.envs import ENV_IDS
from cheetah3_gym.envs.base import RESIDUAL_MODES
from cheetah3_gym.envs.rendering import has_display


def _caught(check, env):
    """The warnings ``check(env)`` raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check(env)
    env.close()
    return [str(w.message) for w in caught]


def _gymnasium_check(env):
    # Without a display the "human" mode cannot open a window: the render modes are
    # checked separately (rgb_array below) and where a display exists.
    check_env(env.unwrapped, skip_render_check=not has_display())


# The full checker (about 2 s a case here) in the default run on the flat task without a
# residual (an empty action space) and on the stairs with one residual mode (a 12-box, the
# other modes' space): the tasks share the spaces and the step of the base env. The other
# ids, the other residual modes and the rope pull on stairs run the full checker as slow
# tests; in the default run test_every_residual_mode_passes_the_passive_checks checks each
# one's spaces, reset and step, and tests/envs/test_env_api.py their seeding
# (test_same_seed_same_rollout_and_different_seed_differs, test_every_task_resets_without_leaks).
_CASES = [
    (env_id, None) if env_id == "Cheetah3/Flat-v0" else pytest.param(env_id, None, marks=pytest.mark.slow)
    for env_id in ENV_IDS
] + [
    ("Cheetah3/Stairs-v0", "forces"),
    *(
        pytest.param("Cheetah3/Stairs-v0", residual, marks=pytest.mark.slow)
        for residual in RESIDUAL_MODES
        if residual not in (None, "forces")
    ),
]


@pytest.mark.parametrize("env_id, residual", _CASES)
def test_gymnasium_checker_passes_without_warnings(env_id, residual):
    assert _caught(_gymnasium_check, gym.make(env_id, residual=residual)) == []


@pytest.mark.slow  # the passive checks of test_every_residual_mode_passes_the_passive_checks hold it
def test_rope_pull_on_stairs_passes_the_checker():
    env = gym.make("Cheetah3/RopePull-v0", terrain="stairs", residual="footholds")
    assert _caught(_gymnasium_check, env) == []


def _passive_checks(env):
    """Gymnasium's passive checks (those ``gym.make`` wraps every env in, here made to
    warn): the spaces, a seeded reset and a step with a sampled action."""
    env = env.unwrapped
    check_observation_space(env.observation_space)
    check_action_space(env.action_space)
    env.action_space.seed(0)
    obs, _ = env_reset_passive_checker(env, seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env_step_passive_checker(env, env.action_space.sample())
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize(
    "env_id, kwargs",
    [("Cheetah3/Stairs-v0", {"residual": r}) for r in RESIDUAL_MODES]
    + [(env_id, {}) for env_id in ENV_IDS if env_id not in ("Cheetah3/Flat-v0", "Cheetah3/Stairs-v0")]
    + [("Cheetah3/RopePull-v0", {"terrain": "stairs", "residual": "footholds"})],
)
def test_every_residual_mode_passes_the_passive_checks(env_id, kwargs):
    assert _caught(_passive_checks, gym.make(env_id, **kwargs)) == []


@pytest.mark.parametrize(
    "residual",
    [
        None,
        "forces",
        # Slow: the same 12-box action space as "forces" (the API checks are the same).
        *(pytest.param(r, marks=pytest.mark.slow) for r in RESIDUAL_MODES if r not in (None, "forces")),
    ],
)
def test_stable_baselines3_checker_passes_without_warnings(residual):
    """Its checks are of the spaces and the API, which the tasks share: an empty action
    space (residual=None) and a residual mode's on one task (the other modes, slow, share
    that action space)."""
    env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make("Cheetah3/Stairs-v0", residual=residual)
    assert _caught(lambda e: env_checker.check_env(e.unwrapped, warn=True), env) == []


def test_rgb_array_render_passes_the_passive_checker():
    env = gym.make("Cheetah3/RopePull-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frame = env_render_passive_checker(env.unwrapped)
    env.close()
    assert [str(w.message) for w in caught] == []
    assert frame.shape == (120, 160, 3) and frame.dtype.name == "uint8"
    assert frame.std() > 5.0  # a picture, not a blank buffer


def test_rendering_does_not_change_the_rollout():
    import numpy as np

    from cheetah3_gym.envs.rope_pull import RopePullEnv

    seen = RopePullEnv(render_mode="rgb_array", width=64, height=48, first_pull_s=0.2)
    blind = RopePullEnv(first_pull_s=0.2)
    seen.reset(seed=3)
    blind.reset(seed=3)
    for _ in range(15):
        seen.step(None)
        seen.render()
        blind.step(None)
    assert np.array_equal(seen.data.qpos, blind.data.qpos)
    assert np.array_equal(seen.data.qvel, blind.data.qvel)
    seen.close()
    seen.close()  # closing twice is fine
