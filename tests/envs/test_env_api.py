"""The policy interface shared by every task: the reference policy is the controller itself,
zero residuals change nothing, rollouts are reproducible, rewards add up, and bad input
fails clearly."""

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import cheetah3_gym.registration as registration
from cheetah3_gym.controllers.interface import StackCommand
from cheetah3_gym.controllers.locomotion import LocomotionConfig, LocomotionController
from cheetah3_gym.envs import ENV_IDS
from cheetah3_gym.envs.base import OBSERVATION_BLOCKS, RESIDUAL_MODES, REWARD_TERMS, observation_slices
from cheetah3_gym.envs.residuals import ResidualInjection
from cheetah3_gym.envs.rope_pull import RopePullEnv
from cheetah3_gym.envs.stairs import StairsEnv
from cheetah3_gym.envs.treadmill import TreadmillEnv
from cheetah3_gym.plant.simulator import Simulator

N_OBS = sum(n for _, n, _ in OBSERVATION_BLOCKS)
_TAU_MAX = np.array([230.0, 230.0, 264.5])
_FORCES = ResidualInjection("forces", 1.0, _TAU_MAX)
_NO_RESIDUAL = ResidualInjection(None, 1.0, _TAU_MAX)


def _rollout(env, seed, steps, action_fn):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    qpos = []
    for k in range(steps):
        obs, reward, terminated, truncated, info = env.step(action_fn(k))
        out.append(obs)
        qpos.append(env.data.qpos.copy())
        assert not terminated
    return np.array(out), np.array(qpos)


# --- the reference policy --------------------------------------------------------------


def test_reference_policy_is_the_controller_on_the_simulator_bit_for_bit():
    """residual=None reproduces a plain loop of the controller and simulator exactly."""
    env = StairsEnv()
    steps = 40
    _, qpos_env = _rollout(env, 7, steps, lambda k: None)
    sim_seed = env.sim.seed

    sim = Simulator(env.params, env.sim.config, spec_fn=env._build_world)
    ctrl = LocomotionController(env.loco_config, env.params)
    reading = sim.reset(seed=sim_seed, height=ctrl.config.height, knees="forward")
    ctrl.reset(reading, sim.ground_truth())
    walking = False
    qpos_ref = []
    for k in range(steps * env.ticks_per_step):
        t = sim.time
        walking = walking or t >= env.stand_s
        scale = min(1.0, (t - env.stand_s) / env.ramp_s) if walking else 0.0
        command = StackCommand(env.speed * scale, 0.0, 0.0, "trot" if walking else None)
        reading = sim.step(ctrl.step(reading, command).command)
        if (k + 1) % env.ticks_per_step == 0:
            qpos_ref.append(sim.data.qpos.copy())
    assert np.array_equal(qpos_env, np.array(qpos_ref))


@pytest.fixture(scope="module")
def rope_reference():
    """The reference's rope-pull rollout (seed 3, 60 steps), once for the residual modes."""
    return _rollout(RopePullEnv(first_pull_s=0.3), 3, 60, lambda k: None)


@pytest.fixture(scope="module")
def stairs_reference():
    """The reference's stairs rollout (seed 1, 42 steps), once for the residual modes."""
    return _rollout(StairsEnv(), 1, 42, lambda k: None)


@pytest.mark.parametrize("residual", [r for r in RESIDUAL_MODES if r is not None])
def test_zero_residual_is_bit_identical_to_the_reference(residual, rope_reference):
    steps = 60  # 1.2 s: standing, the gait start and the first swings of both leg pairs
    ref_obs, ref_q = rope_reference
    env = RopePullEnv(first_pull_s=0.3, residual=residual)
    zero = np.zeros(12, dtype=np.float32)
    obs, q = _rollout(env, 3, steps, lambda k: zero)
    assert np.array_equal(q, ref_q)
    assert np.array_equal(obs[:, :N_OBS], ref_obs)
    assert np.all(obs[:, N_OBS:] == 0.0)


@pytest.mark.parametrize(
    "residual, attribute, expected",
    [
        ("forces", "forces", None),
        ("footholds", "apex", np.full(4, 0.5 * 0.05)),
        ("joint_torques", "torques", 0.5 * 0.1 * np.tile([230.0, 230.0, 264.5], 4)),
        ("gait_timing", "phase_offsets", np.full(4, 0.5 * 0.05)),
    ],
)
def test_residual_actions_reach_the_controller_scaled_and_change_the_motion(
    residual, attribute, expected, stairs_reference
):
    env = StairsEnv(residual=residual)
    half = np.full(12, 0.5, dtype=np.float32)
    _, q = _rollout(env, 1, 42, lambda k: half)  # the first swing starts at ~0.74 s
    _, q_ref = stairs_reference
    value = getattr(env.controller._residual, attribute)  # the residual the controller used
    if expected is not None:
        assert np.allclose(value, expected)
    else:
        # Heading frame → world: the vector's norm is kept, z untouched.
        assert np.allclose(np.linalg.norm(value[:, :2], axis=1), 0.5 * math.hypot(30, 30))
        assert np.allclose(value[:, 2], 0.5 * 60)
    assert not np.array_equal(q, q_ref)
    # The last action is observed.
    obs = env._observation()
    assert np.allclose(obs[observation_slices(12)["last_action"]], 0.5)


def test_actions_outside_the_box_are_clipped():
    env = StairsEnv(residual="joint_torques")
    env.reset(seed=0)
    env.step(np.full(12, 5.0, dtype=np.float32))
    assert np.allclose(env.controller._residual.torques, 0.1 * np.tile([230.0, 230.0, 264.5], 4))


def test_residual_scale_multiplies_the_bounds():
    env = StairsEnv(residual="joint_torques", residual_scale=2.0)
    env.reset(seed=0)
    env.step(np.ones(12, dtype=np.float32))
    assert np.allclose(env.controller._residual.torques, 0.2 * np.tile([230.0, 230.0, 264.5], 4))


# --- reproducibility ---------------------------------------------------------------------


def _random_actions(seed):
    rng = np.random.default_rng(seed)
    return lambda k: rng.uniform(-1, 1, 12).astype(np.float32)


def test_same_seed_same_rollout_and_different_seed_differs():
    a = RopePullEnv(residual="forces", first_pull_s=0.4, pull_duration=(0.3, 0.3))
    b = RopePullEnv(residual="forces", first_pull_s=0.4, pull_duration=(0.3, 0.3))
    oa, qa = _rollout(a, 5, 35, _random_actions(0))
    ob, qb = _rollout(b, 5, 35, _random_actions(0))
    assert np.array_equal(oa, ob) and np.array_equal(qa, qb)
    oc, _ = _rollout(b, 6, 35, _random_actions(0))
    assert not np.array_equal(oa, oc)  # noise, bias and the pulls follow the seed


def test_reset_leaks_nothing_from_the_previous_episode():
    used = RopePullEnv(residual="forces", first_pull_s=0.4, pull_duration=(0.3, 0.3))
    _rollout(used, 1, 45, _random_actions(1))  # an episode with a pull and residuals
    o1, q1 = _rollout(used, 2, 30, _random_actions(2))
    fresh = RopePullEnv(residual="forces", first_pull_s=0.4, pull_duration=(0.3, 0.3))
    o2, q2 = _rollout(fresh, 2, 30, _random_actions(2))
    assert np.array_equal(o1, o2) and np.array_equal(q1, q2)


def test_unseeded_resets_follow_the_first_seed():
    env = StairsEnv()
    env.reset(seed=11)
    o1, _ = env.reset()
    env2 = StairsEnv()
    env2.reset(seed=11)
    o2, _ = env2.reset()
    assert np.array_equal(o1, o2)


# --- observations, rewards, info ----------------------------------------------------------


def test_observation_layout_matches_the_documented_table():
    import cheetah3_gym.envs.observations as observations

    def env_low(name):
        return (
            0.0
            if name in ("gait_phase", "scheduled_contact", "control_contact", "contact_probability")
            else -1.0
        )

    sl = observation_slices(12)
    assert sl["last_action"] == slice(N_OBS, N_OBS + 12)
    lines = observations.__doc__.splitlines()
    for name, n, bound in OBSERVATION_BLOCKS:
        s = sl[name]
        span = f"{s.start}" if n == 1 else f"{s.start}–{s.stop - 1}"
        row = [ln.split() for ln in lines if f"``{name}``" in ln and ln.startswith(span + " ")]
        assert row and row[0][2] == str(n), name  # index range, name and size as documented
        documented_bound = "0–1" if env_low(name) == 0.0 else f"±{bound:g}"
        assert row[0][-1] == documented_bound, name
    env = StairsEnv()
    for name, _, bound in OBSERVATION_BLOCKS:
        assert np.all(env.observation_space.high[sl[name]] == bound)
        assert np.all(env.observation_space.low[sl[name]] == env_low(name) * (bound if env_low(name) else 1))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (N_OBS,) and env.observation_space.contains(obs)
    for _ in range(30):
        obs, *_ = env.step(None)
    assert env.observation_space.contains(obs)
    # Standing level: gravity straight down in the body frame, height near 0.45 m.
    g = obs[sl["est_gravity_body"]]
    assert g[2] == pytest.approx(-1.0, abs=0.02)
    assert obs[sl["est_height"]][0] == pytest.approx(0.45, abs=0.05)
    assert np.all(obs[sl["control_contact"]] >= 0) and np.all(obs[sl["control_contact"]] <= 1)


def test_reward_is_the_sum_of_its_named_terms_and_info_has_ground_truth():
    env = RopePullEnv(residual="forces", first_pull_s=0.3)
    env.reset(seed=0)
    act = _random_actions(3)
    for k in range(30):
        _, reward, _, _, info = env.step(act(k))
        terms = [info[f"reward_{t}"] for t in REWARD_TERMS]
        assert reward == sum(terms)  # exactly: the same additions in the same order
        assert info["reward_survival"] == pytest.approx(0.5 * 0.02)
        assert info["reward_energy"] <= 0.0
    assert info["x_position"] == env.data.qpos[0]
    assert info["time"] == pytest.approx(0.6)


def test_reward_weights_keyword_changes_the_terms():
    env = StairsEnv(reward_weights={"survival": 2.0, "energy": 0.0})
    env.reset(seed=0)
    _, _, _, _, info = env.step(None)
    assert info["reward_survival"] == pytest.approx(2.0 * 0.02)
    assert info["reward_energy"] == 0.0
    with pytest.raises(ValueError, match="reward_weights keys \\['survive'\\]"):
        StairsEnv(reward_weights={"survive": 1.0})


# --- episode ends --------------------------------------------------------------------------


def test_a_fall_terminates_with_the_penalty_and_metrics():
    env = StairsEnv()
    env.reset(seed=0)
    env.step(None)
    # Tip the robot over by 90° about x.
    env.data.qpos[3:7] = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]
    _, reward, terminated, truncated, info = env.step(None)
    assert terminated and not truncated
    assert info["fell"] and info["termination"] == "fall"
    assert info["reward_fall"] == -10.0 and info["reward_survival"] == 0.0
    assert info["metrics"]["fell"] and not info["metrics"]["success"]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(None)


def test_a_diverged_simulation_ends_the_episode_with_a_flag():
    env = RopePullEnv(residual="joint_torques")
    env.reset(seed=0)
    env.step(np.zeros(12, dtype=np.float32))
    env.data.qvel[:] = 1e5  # blow the state up
    obs, reward, terminated, _, info = env.step(np.zeros(12, dtype=np.float32))
    assert terminated and info["diverged"] and info["termination"] == "diverged"
    assert info["metrics"]["diverged"]
    assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
    assert math.isfinite(reward)


def test_time_limit_truncates_and_the_wrapper_adds_metrics():
    env = gym.make("Cheetah3/Stairs-v0", max_episode_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
    assert truncated and not terminated
    m = info["metrics"]
    assert m["termination"] == "time_limit" and m["env_steps"] == 3 and not m["fell"]
    assert m["duration_s"] == pytest.approx(0.06)


# --- registration -------------------------------------------------------------------------


def test_registered_time_limits_match_the_default_episode_lengths():
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        env = gym.make(env_id).unwrapped
        assert spec.max_episode_steps == math.ceil(env.episode_duration_s * 50 - 1e-9), env_id
        assert registration.ENVIRONMENTS[env_id][1] == spec.max_episode_steps


def test_module_qualified_make_needs_no_import():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('cheetah3_gym:Cheetah3/Stairs-v0')\n"
        "print(type(env.unwrapped).__name__, env.spec.max_episode_steps)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["StairsEnv", "650"]


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(gait="gallopp"), r"gait = 'gallopp': expected one of \[.*'trot'"),
        (dict(controller="lqr"), r"controller = 'lqr': expected one of \['mpc', 'qp'\]"),
        (dict(estimator="vicon"), r"estimator = 'vicon': expected one of \['kalman', 'ground-truth'\]"),
        (
            dict(residual="torques"),
            r"residual = 'torques': expected one of \[None, 'forces', 'footholds', 'joint_torques', "
            r"'gait_timing'\]",
        ),
        (dict(policy_rate=30.0), r"policy_rate = 30.0: expected a rate that divides"),
        (dict(render_mode="video"), r"render_mode = 'video': expected one of \[None, 'human', 'rgb_array'\]"),
        (dict(rize=0.15), r"unknown keyword\(s\) \['rize'\] for StairsEnv: expected names from \[.*'rise'"),
        (dict(rise=0.4), r"rise = 0.4: expected a number in \(0, 0.25\] m"),
        (dict(steps=0), r"steps = 0: expected an int in \[1, 30\]"),
        (dict(knees="sideways"), r"knees = 'sideways': expected one of \['forward', 'backward'\]"),
        (dict(gait=["trot"]), r"gait = \['trot'\]: expected one of \[.*'trot'"),
        (dict(stairs_width="wide"), r"stairs_width = 'wide': expected a number in \[0.6, 10\] m"),
        (dict(start_x="a"), r"start_x = 'a': expected a number in \[0.5, 10\] m"),
        (dict(steps=2.0), r"steps = 2.0: expected an int in \[1, 30\]"),
        (dict(params={}), r"params = \{\}: expected a cheetah3_gym.plant.params.Cheetah3Params or None"),
        (dict(params=0), r"params = 0: expected a cheetah3_gym.plant.params.Cheetah3Params or None"),
        (dict(params="abc"), r"params = 'abc': expected a cheetah3_gym.plant.params.Cheetah3Params or None"),
        (dict(policy_rate=0.001), r"policy_rate = 0.001: expected a number >= 1.0"),
        (
            dict(width=1920, height=1080),
            r"width = 1920: expected at most 1280 pixels \(the model's offscreen",
        ),
        (dict(height=721), r"height = 721: expected at most 720 pixels"),
    ],
)
def test_bad_keywords_fail_at_construction_naming_the_choices(kwargs, message):
    with pytest.raises(ValueError, match=message):
        StairsEnv(**kwargs)


def test_numpy_scalars_are_numbers_everywhere():
    env = StairsEnv(rise=np.float32(0.15), steps=np.int64(3), run=np.float64(0.3), speed=np.float32(0.4))
    assert env.geometry.rise == pytest.approx(0.15) and env.geometry.steps == 3
    assert type(env.geometry.rise) is float and type(env.geometry.steps) is int
    tm = TreadmillEnv(speeds=np.array([0.5, 1.0]), hold_s=np.float32(1.0))
    assert tm.speeds == (0.5, 1.0)
    rp = RopePullEnv(strength=np.array([50.0, 80.0]), speed=np.float32(0.5))
    assert rp.strength == (50.0, 80.0)


def test_stair_keywords_are_checked_and_refused_on_flat_rope_pulls():
    for kw in (dict(rise=float("nan")), dict(steps=-1), dict(run="x"), dict(rise=0.15)):
        name = next(iter(kw))
        with pytest.raises(ValueError, match=rf"^{name} = .*: applies to terrain='stairs' only"):
            RopePullEnv(**kw)
    with pytest.raises(ValueError, match=r"rise = nan: expected a number in \(0, 0.25\] m"):
        RopePullEnv(terrain="stairs", rise=float("nan"))
    with pytest.raises(ValueError, match=r"run = 'x': expected a number"):
        RopePullEnv(terrain="stairs", run="x")
    with pytest.raises(ValueError, match=r"episode_s = 20: applies to terrain='flat' only"):
        RopePullEnv(terrain="stairs", episode_s=20)
    assert RopePullEnv(terrain="stairs", rise=0.15, steps=3).geometry.steps == 3


def test_flat_commands_stay_within_what_the_controller_follows():
    from cheetah3_gym.envs.flat import FlatEnv

    for kw, message in [
        (dict(speed=100.0), r"speed = 100.0: expected a number <= 3.0"),
        (dict(speed=-2.0), r"speed = -2.0: expected a number >= -1.0"),
        (dict(lateral=1.5), r"lateral = 1.5: expected a number <= 1.0"),
        (dict(yaw_rate=-3.5), r"yaw_rate = -3.5: expected a number >= -3.14"),
        (dict(push_n=1e9), r"push_n = 1000000000.0: expected a number <= 1000.0"),
        (dict(push_n=50.0, push_time=50.0, duration_s=5.0), r"push_time = 50.0: the 0.2 s push must end"),
        (dict(gait_schedule=((20.0, "bound"),), duration_s=10.0), r"gait_schedule = .*in \[0, duration_s\)"),
        (dict(gait_schedule="trot"), r"gait_schedule = 'trot': expected \(\(time s, gait\), ...\)"),
        (dict(gait_schedule=((1.0, "galop"),)), r"gait_schedule = .*gaits from \["),
    ]:
        with pytest.raises(ValueError, match=message):
            FlatEnv(**kw)
    env = FlatEnv(
        speed=-1.0,
        lateral=1.0,
        yaw_rate=math.pi,
        push_n=80.0,
        push_time=4.0,
        duration_s=5.0,
        gait_schedule=[(2.0, "pace"), (1.0, "bound")],
    )
    assert env.gait_schedule == ((1.0, "bound"), (2.0, "pace"))


def test_text_is_not_a_sequence_of_numbers():
    # "12" would read as (1.0, 2.0) if iterated.
    with pytest.raises(ValueError, match=r"speeds = '12': expected a non-empty sequence of belt speeds"):
        TreadmillEnv(speeds="12")
    with pytest.raises(ValueError, match=r"strength = '12': expected \(low, high\), two numbers"):
        RopePullEnv(strength="12")
    with pytest.raises(ValueError, match=r"pull_duration = \(True, 0.5\): expected \(low, high\), two"):
        RopePullEnv(pull_duration=(True, 0.5))
    with pytest.raises(ValueError, match=r"interval = \(1.0, 2.0, 3.0\): expected \(low, high\)"):
        RopePullEnv(interval=(1.0, 2.0, 3.0))


def test_episode_metrics_before_the_first_reset_says_so():
    for cls in (TreadmillEnv, StairsEnv, RopePullEnv):
        env = cls()
        with pytest.raises(RuntimeError, match=r"episode_metrics\(\) before the first reset\(\)"):
            env.episode_metrics()
        env.reset(seed=0)
        assert env.episode_metrics()["env_steps"] == 0


def test_time_limit_follows_the_task_settings_under_gym_make():
    # The rope pull on the stairs lasts the climb's limit plus 3 s: 16 s, 800 steps.
    env = gym.make("Cheetah3/RopePull-v0", terrain="stairs")
    assert env.unwrapped.episode_duration_s == 16.0
    assert env.spec.max_episode_steps == 800
    env.reset(seed=0)
    env.env._elapsed_steps = 799  # (skip the walk) the next step is the last
    _, _, terminated, truncated, info = env.step(None)
    assert truncated and not terminated and info["metrics"]["termination"] == "time_limit"
    assert gym.make("Cheetah3/RopePull-v0").spec.max_episode_steps == 750
    assert gym.make("Cheetah3/Treadmill-v0", speeds=(0.5,), hold_s=1.0).spec.max_episode_steps == 125
    assert gym.make("Cheetah3/Stairs-v0", policy_rate=100.0).spec.max_episode_steps == 1300

    # An explicit limit stays, and so does "no limit".
    def limit(**kw):
        return gym.make("Cheetah3/RopePull-v0", terrain="stairs", **kw).spec.max_episode_steps

    assert limit(max_episode_steps=300) == 300 and limit(max_episode_steps=-1) is None
    # The spec remakes the same limit.
    assert gym.make(env.spec).spec.max_episode_steps == 800


def test_bad_task_keywords_of_the_other_tasks():
    with pytest.raises(ValueError, match=r"terrain = 'ice': expected one of \['flat', 'stairs'\]"):
        RopePullEnv(terrain="ice")
    with pytest.raises(ValueError, match=r"strength = \(200, 100\): expected \(low, high\)"):
        RopePullEnv(strength=(200, 100))
    with pytest.raises(ValueError, match=r"speeds = \(\): expected a non-empty sequence"):
        TreadmillEnv(speeds=())
    with pytest.raises(ValueError, match=r"belt_width = 0.3: expected"):
        TreadmillEnv(belt_width=0.3)


def test_bad_actions_raise_clear_errors():
    env = StairsEnv(residual="forces")
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(12))
    env.reset(seed=0)
    bad = np.zeros(12)
    bad[4] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step(bad)
    with pytest.raises(ValueError, match=r"action has shape \(3,\): expected \(12,\)"):
        env.step(np.zeros(3))
    ref = StairsEnv()
    ref.reset(seed=0)
    with pytest.raises(ValueError, match="residual=None takes no action"):
        ref.step(np.zeros(12))
    ref.step(np.zeros(0))  # empty actions and None are fine
    ref.step(None)
    ref.step([])


@pytest.mark.parametrize(
    "action, message",
    [
        (
            np.zeros(12) + 0.5j,
            r"action = array\(\[0\.\+0\.5j.*expected real numbers .*, got dtype complex128",
        ),
        (["a"] * 12, r"action = \['a', 'a'.*expected real numbers \(int or float\), got dtype <U1"),
        ([True] * 12, r"action = \[True, True.*expected real numbers \(int or float\), got dtype bool"),
        ("0.1", r"action = '0.1': expected real numbers"),
        (None, r"action = None: expected an array of shape \(12,\) for residual='forces'"),
        ([[0.0] * 6, [0.0] * 5], r"action = \[\[0.0, .*: expected an array of real numbers of shape \(12,\)"),
        (np.zeros((12, 1)), r"action has shape \(12, 1\): expected \(12,\) for residual='forces'"),
        (np.zeros(12, dtype=object), r"expected real numbers \(int or float\), got dtype object"),
        (np.full(12, np.inf, dtype=np.float32), r"holds NaN or infinite values"),
    ],
)
def test_actions_must_be_real_numbers_of_the_declared_shape(action, message):
    with pytest.raises(ValueError, match=message):
        _FORCES.action_array(action)


def test_every_form_of_an_action_gives_the_same_clipped_float64_array():
    """The fast path (a float array of the declared shape) and the checked path (lists,
    ints, other dtypes) agree bit for bit; the caller's array is never changed."""
    action = np.linspace(-1.5, 1.5, 12, dtype=np.float32)
    kept = action.copy()
    a = _FORCES.action_array(action)
    assert a.dtype == np.float64 and a.max() == 1.0 and a.min() == -1.0
    assert np.array_equal(action, kept)
    assert np.array_equal(a, _FORCES.action_array(action.tolist()))
    assert np.array_equal(a, _FORCES.action_array(action.astype(np.float64)))
    assert np.array_equal(_FORCES.action_array(np.ones(12, dtype=np.int64)), np.ones(12))


def test_a_refused_action_leaves_the_env_as_it_was():
    env = StairsEnv(residual="forces")
    env.reset(seed=0)
    env.step(np.zeros(12, dtype=np.float32))
    q = env.data.qpos.copy()
    with pytest.raises(ValueError, match="got dtype complex128"):
        env.step(np.zeros(12) + 0.5j)
    assert np.array_equal(env.data.qpos, q)  # refused before anything moved
    obs, reward, *_ = env.step(np.zeros(12, dtype=np.int64))  # ints are numbers; still usable
    assert np.isfinite(obs).all() and math.isfinite(reward)


@pytest.mark.parametrize("action", [[[]], np.zeros((0, 5)), 0.0, np.zeros(1), np.zeros(0, dtype=complex)])
def test_the_reference_policy_takes_no_action(action):
    with pytest.raises(ValueError, match=r"action.*residual=None takes no action|expected real numbers"):
        _NO_RESIDUAL.action_array(action)
    assert _NO_RESIDUAL.action_array(None) is None
    assert _NO_RESIDUAL.action_array(np.zeros(0, dtype=np.float32)) is None


# --- tick observers ----------------------------------------------------------------------


def test_tick_observers_see_every_tick_until_the_next_reset_and_change_nothing():
    env = StairsEnv(policy_rate=100.0)  # 10 ticks a step
    ref = StairsEnv(policy_rate=100.0)
    env.reset(seed=2)
    ref.reset(seed=2)
    seen = []
    env.add_tick_observer(lambda reading, out: seen.append((reading.time, env.sim.time, out)))
    for _ in range(3):
        obs, *_ = env.step(None)
        obs_ref, *_ = ref.step(None)
    assert np.array_equal(obs, obs_ref) and np.array_equal(env.data.qpos, ref.data.qpos)
    assert len(seen) == 30
    # Called before the simulator moves on: the reading's instant is the simulator's.
    assert all(t_reading == t_sim for t_reading, t_sim, _ in seen)
    assert seen[-1][2] is env._out
    assert "step" not in vars(env.controller)  # an observer, not a patched method
    env.reset(seed=2)  # a fresh controller: the observers of the last episode are gone
    env.step(None)
    assert len(seen) == 30
    fn = seen.append
    env.add_tick_observer(fn)
    env.remove_tick_observer(fn)
    with pytest.raises(ValueError, match="not an observer of this environment"):
        env.remove_tick_observer(fn)
    with pytest.raises(ValueError, match="expected a callable fn"):
        env.add_tick_observer(None)


def test_policy_rate_sets_the_ticks_per_step():
    env = StairsEnv(policy_rate=100.0)
    assert env.ticks_per_step == 10 and env.dt == pytest.approx(0.01)
    assert env.metadata["render_fps"] == 100
    env.reset(seed=0)
    _, _, _, _, info = env.step(None)
    assert info["time"] == pytest.approx(0.01)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(controller="qp"),
        dict(estimator="ground-truth"),
        dict(knees="backward", contact_detection=False),
        dict(gait="bound", sensor_noise=False),
    ],
)
def test_controller_options_run(kwargs):
    env = RopePullEnv(residual="forces", **kwargs)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, reward, terminated, _, info = env.step(np.zeros(12, dtype=np.float32))
        assert not terminated and math.isfinite(reward)
    assert env.observation_space.contains(obs)
    assert env.controller.config.controller == kwargs.get("controller", "mpc")


def test_an_env_takes_a_locomotion_config_for_ablations():
    cfg = LocomotionConfig(controller="qp", stance_kd=0.0, plane_interval=5)
    env = RopePullEnv(locomotion_config=cfg)
    assert env.controller_name == "qp"
    c = env.controller.config
    assert (c.controller, c.stance_kd, c.plane_interval, c.gait) == ("qp", 0.0, 5, "stand")
    env.reset(seed=0)
    for _ in range(40):
        env.step(None)
    ref = RopePullEnv(controller="qp")
    ref.reset(seed=0)
    for _ in range(40):
        ref.step(None)
    assert not np.array_equal(env.data.qpos, ref.data.qpos)  # the ablation acts
    with pytest.raises(
        ValueError, match="estimator = 'ground-truth' but locomotion_config.estimator = 'kalman'"
    ):
        RopePullEnv(estimator="ground-truth", locomotion_config=cfg)
    with pytest.raises(
        ValueError, match="locomotion_config = .*expected a controllers.locomotion.LocomotionConfig"
    ):
        RopePullEnv(locomotion_config={"controller": "qp"})


def test_domain_randomisation_follows_the_seed():
    from cheetah3_gym.plant.simulator import Randomization

    env = StairsEnv(randomization=Randomization(friction=(0.5, 1.0), payload_mass=(0.0, 5.0)))
    env.reset(seed=1)
    f1, m1 = env.sim.friction, env.sim.payload_mass
    env.reset(seed=1)
    assert (env.sim.friction, env.sim.payload_mass) == (f1, m1)
    env.reset(seed=2)
    assert env.sim.friction != f1 and 0.5 <= env.sim.friction <= 1.0
    with pytest.raises(ValueError, match="expected a cheetah3_gym.plant.simulator.Randomization"):
        StairsEnv(randomization={"friction": (0.5, 1.0)})


@pytest.mark.parametrize(
    "cls",
    [
        TreadmillEnv,
        StairsEnv,
        # Slow: test_reset_leaks_nothing_from_the_previous_episode holds the rope pull's reset.
        pytest.param(RopePullEnv, marks=pytest.mark.slow),
    ],
)
def test_every_task_resets_without_leaks(cls):
    """A used environment (an episode that moved the belt, pulled the rope, stepped up)
    starts the next episode exactly like a fresh one."""
    kw = dict(first_pull_s=0.3) if cls is RopePullEnv else {}
    used = cls(**kw)
    _rollout(used, 0, 70, lambda k: None)
    _, q1 = _rollout(used, 1, 10, lambda k: None)
    _, q2 = _rollout(cls(**kw), 1, 10, lambda k: None)
    assert np.array_equal(q1, q2)
