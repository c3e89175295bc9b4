"""Property-based fuzzing of the environments' front door (hypothesis, bounded in time).

Random constructor keywords of every kind (plausible values, values just out of bounds,
and wild ones: NaN, infinities, huge numbers, text, bytes, complex numbers, containers,
objects, numpy scalars and arrays, unknown names) on every task and residual mode: each
construction either works, and then resets and steps with finite observations and
rewards, or raises ``ValueError`` whose message names one of the keywords given.
Random actions (non-finite, huge, wrong-typed, wrong-shaped) on every task and residual
mode: each step either works with a finite observation and reward or raises
``ValueError`` naming the action, and after a refused step the environment steps on.

The examples are derandomized (the same ones every run, so CI cannot flake) and few
enough for the default run (50 constructions and 30 action sequences: about 15 s here).
"""

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from cheetah3_gym.controllers.locomotion import LocomotionConfig
from cheetah3_gym.envs.base import RESIDUAL_MODES, RewardWeights
from cheetah3_gym.envs.flat import FlatEnv
from cheetah3_gym.envs.rope_pull import RopePullEnv
from cheetah3_gym.envs.stairs import StairsEnv
from cheetah3_gym.envs.treadmill import TreadmillEnv
from cheetah3_gym.plant.params import Cheetah3Params
from cheetah3_gym.plant.simulator import Randomization

TASKS = {"treadmill": TreadmillEnv, "stairs": StairsEnv, "rope-pull": RopePullEnv, "flat": FlatEnv}
FUZZ = dict(
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

_STAIRS = {
    "rise": ([0.1, 0.25, np.float32(0.15)], [0.26, 0.0]),
    "run": ([0.15, 0.3, np.float64(0.3)], [0.1, 1.01]),
    "steps": ([1, 2, np.int64(2)], [31, 0, 2.0]),
}
#: Per keyword: (valid values, values just outside what it takes); wild ones come on top.
VALUES: dict[str, tuple[list, list]] = {
    "controller": (["mpc", "qp"], ["lqr", ["mpc"]]),
    "gait": (["trot", "bound", "stand", "pace"], ["gallopp", ["trot"]]),
    "estimator": (["kalman", "ground-truth"], ["vicon"]),
    "contact_detection": ([True, False], [1, "yes"]),
    "knees": (["forward", "backward"], ["sideways"]),
    "residual_scale": ([0.5, 2.0, 10.0], [0.0, 11.0]),
    "policy_rate": ([25, 50.0, 100, 1000], [30, 0.5, 0.001, 2000]),
    "stand_s": ([0.0, 0.02, 10.0], [11.0, -0.1]),
    "ramp_s": ([0.0, 0.5], [-0.1, 10.5]),
    "operator_gain": ([0.0, 0.5, 10.0], [-1.0]),
    "sensor_noise": ([True, False], ["false", 0]),
    "randomization": (
        [None, Randomization(), Randomization(friction=(0.5, 1.0))],
        [{"friction": (0.5, 1.0)}],
    ),
    "reward_weights": (
        [None, RewardWeights(), {"survival": 2.0}],
        [{"survive": 1.0}, {"energy": -1.0}, {"tracking_sigma": 0.0}, {1: 2.0}],
    ),
    "render_mode": ([None, "rgb_array"], ["video"]),
    "width": ([16, 64, 1280], [1281, 15, 640.0]),
    "height": ([16, 48, 720], [721]),
    "params": ([None, Cheetah3Params()], [{}, 0, "abc"]),
    "stairs_width": ([0.6, 2.0], [0.5, "wide"]),
    "speed": ([0.05, 0.5, 2.0], [2.1, -0.5]),
    "start_x": ([0.5, 10.0], [0.4, "a"]),
    "speeds": ([(0.5,), (0.0, 3.0), 1.0, np.array([1.0, 1.5])], [(), "12", (3.1,), [0.5, "1"]]),
    "hold_s": ([0.5, 600.0], [0.0, 601.0]),
    "belt_acceleration": ([0.5, 10.0], [0.0]),
    "belt_length": ([1.0, 100.0], [0.5]),
    "belt_width": ([0.6, 20.0], [0.5]),
    "terrain": (["flat", "stairs"], ["ice"]),
    "strength": (
        [(0.0, 1.0), (100.0, 200.0), (0.0, 2000.0)],
        [(200.0, 100.0), "12", (0.0, 2001.0), (1, 2, 3)],
    ),
    "pull_duration": ([(0.01, 10.0), (0.2, 0.6)], [(0.0, 1.0)]),
    "interval": ([(0.0, 100.0), (1.0, 2.0)], [(-1.0, 1.0)]),
    "first_pull_s": ([0.0, 0.04, 1000.0], [1001.0]),
    "elevation_deg": ([(-60.0, 89.0), (0.0, 30.0)], [(0.0, 90.0)]),
    "rope_length": ([0.3, 10.0], [0.2]),
    "episode_s": ([1.0, 3600.0], [0.0, 3601.0]),
    "lateral": ([0.0, 0.5, -1.0], [1.5, -2.0]),
    "yaw_rate": ([0.0, 1.0, -3.0], [3.5]),
    "duration_s": ([0.5, 10.0, 3600.0], [0.0, -1.0, 3601.0]),
    "push_n": ([0.0, 300.0, -1000.0], [1001.0, 1e9]),
    "push_time": ([0.0, 0.1, 5.0], [-1.0, 50.0]),
    "push_duration": ([0.0, 0.2, 10.0], [-0.1, 11.0]),
    "gait_schedule": (
        [(), ((1.0, "bound"),), [(0.5, "pace"), (2.0, "trot")]],
        ["trot", ((1.0, "galop"),), ((20.0, "bound"),), ((True, "bound"),), ((1.0,),)],
    ),
    "settle_s": ([0.0, 3.0], [-1.0]),
    "locomotion_config": (
        [None, LocomotionConfig(), LocomotionConfig(controller="qp")],
        ["mpc", {}, LocomotionConfig(estimator="ground-truth")],
    ),
    **_STAIRS,
}

WILD = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.binary(max_size=4),
    st.complex_numbers(max_magnitude=10.0),
    st.lists(st.floats(-10.0, 10.0), max_size=4).map(tuple),
    st.tuples(st.floats(allow_nan=True), st.floats(allow_nan=True)),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.sampled_from(
        [
            np.float32(0.15),
            np.int64(3),
            np.nan,
            np.inf,
            -1e300,
            np.array([0.5, 1.0]),
            object(),
            float,
            np.bool_(True),
        ]
    ),
)


@st.composite
def constructions(draw):
    """(task, residual, keywords): one to three keywords of the task, valid, just outside
    or wild, now and then an unknown name."""
    task = draw(st.sampled_from(sorted(TASKS)))
    residual = draw(st.sampled_from(RESIDUAL_MODES))
    names = sorted(TASKS[task].valid_keywords() - {"residual"})
    chosen = draw(st.lists(st.sampled_from(names), min_size=1, max_size=3, unique=True))
    kw = {}
    for name in chosen:
        valid, near = VALUES[name]
        kind = draw(st.integers(0, 9))  # 6 in 10 valid, 2 just outside, 2 wild
        kw[name] = draw(st.sampled_from(valid) if kind < 6 else st.sampled_from(near) if kind < 8 else WILD)
    if draw(st.integers(0, 9)) == 0:
        kw[draw(st.sampled_from(["rize", "sped", "noise", "Residual"]))] = draw(WILD)
    return task, residual, kw


def _finite_step(env, action):
    obs, reward, terminated, truncated, _ = env.step(action)
    assert obs.shape == env.observation_space.shape and np.isfinite(obs).all()
    assert env.observation_space.contains(obs)
    assert isinstance(reward, float) and math.isfinite(reward)
    return terminated or truncated


def _zero_action(env):
    return None if env.residual is None else np.zeros(env.action_size, dtype=np.float32)


def test_every_keyword_has_fuzz_values():
    for cls in TASKS.values():
        assert cls.valid_keywords() - {"residual"} <= set(VALUES), cls.__name__


@settings(max_examples=50, **FUZZ)
@given(constructions(), st.integers(0, 2**31 - 1))
def test_random_keywords_work_or_raise_a_value_error_naming_one(case, seed):
    task, residual, kw = case
    try:
        env = TASKS[task](residual=residual, **kw)
    except ValueError as exc:
        msg = str(exc)
        assert any(re.search(rf"\b{name}\b", msg) for name in kw), f"{msg!r} names none of {sorted(kw)}"
        event("refused")
        return
    event("constructed")
    try:
        obs, _ = env.reset(seed=seed)
        assert np.isfinite(obs).all() and env.observation_space.contains(obs)
        for _ in range(3):
            if _finite_step(env, _zero_action(env)):
                env.reset()
        assert isinstance(env.episode_metrics(), dict)
    finally:
        env.close()


_ENVS: dict = {}


def _env(task, residual):
    """One environment per task and residual mode, kept for the whole test."""
    key = (task, residual)
    if key not in _ENVS:
        env = TASKS[task](residual=residual)
        env.reset(seed=0)
        _ENVS[key] = env
    return _ENVS[key]


_SIZES = st.sampled_from([0, 1, 3, 11, 12, 13, 24])
ACTIONS = st.one_of(
    # The right shape, any float (NaN, infinities, huge), float32 or float64.
    hnp.arrays(
        st.sampled_from([np.float32, np.float64]),
        12,
        elements=st.floats(allow_nan=True, allow_infinity=True, width=32),
    ),
    hnp.arrays(np.float64, 12, elements=st.floats(-1.0, 1.0)),
    # Other dtypes and shapes.
    hnp.arrays(st.sampled_from([np.int64, np.int8, np.bool_, np.complex128, np.float16]), _SIZES),
    hnp.arrays(np.float64, st.tuples(_SIZES, st.sampled_from([0, 1, 5])), elements=st.floats(-2.0, 2.0)),
    # Python values.
    st.lists(
        st.one_of(
            st.floats(allow_nan=True),
            st.integers(-(10**30), 10**30),
            st.booleans(),
            st.text(max_size=2),
            st.none(),
        ),
        max_size=13,
    ),
    st.lists(st.lists(st.floats(-1.0, 1.0), max_size=3), max_size=3),
    st.none(),
    st.floats(allow_nan=True),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=1.0),
    st.just({"a": 1}),
    st.just(object()),
)


@settings(max_examples=30, **FUZZ)
@given(
    st.sampled_from(sorted(TASKS)), st.sampled_from(RESIDUAL_MODES), st.lists(ACTIONS, min_size=1, max_size=4)
)
def test_random_actions_work_or_raise_a_value_error_naming_the_action(task, residual, actions):
    env = _env(task, residual)
    for action in actions:
        try:
            ended = _finite_step(env, action)
            event("action taken")
        except ValueError as exc:
            assert "action" in str(exc), str(exc)
            event("action refused")
            # Refused: the environment is left as it was and steps on.
            ended = _finite_step(env, _zero_action(env))
        if ended:
            env.reset()


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    for env in _ENVS.values():
        env.close()
    _ENVS.clear()
