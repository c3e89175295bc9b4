"""The three tasks' worlds and rules: the belt moves what stands on it, the stairs have the
documented geometry and success rule, the rope pulls along itself when and how the
schedule says."""

import math

import mujoco
import numpy as np
import pytest

from cheetah3_gym.envs.rope_pull import RopePullEnv
from cheetah3_gym.envs.stairs import StairsEnv
from cheetah3_gym.envs.terrain import StairsGeometry, TreadmillGeometry
from cheetah3_gym.envs.treadmill import TreadmillEnv, piecewise_linear

# --- treadmill ------------------------------------------------------------------------------


def test_belt_schedule_ramps_between_speeds_and_holds_them():
    env = TreadmillEnv(speeds=(0.5, 1.0), hold_s=2.0, belt_acceleration=0.5, stand_s=0.5)
    # stand 0.5 s, ramp 1 s to 0.5, hold 2 s, ramp 1 s to 1.0, hold 2 s.
    assert env.episode_duration_s == pytest.approx(6.5)
    assert env.belt_speed(0.4) == 0.0
    assert env.belt_speed(1.0) == pytest.approx(0.25)
    assert env.belt_speed(2.0) == pytest.approx(0.5)
    assert env.belt_speed(4.0) == pytest.approx(0.75)
    assert env.belt_speed(6.0) == pytest.approx(1.0)
    assert env.belt_speed(60.0) == pytest.approx(1.0)


def test_belt_schedule_interpolates_as_np_interp_bit_for_bit():
    """The belt speed's plain-Python interpolation equals ``np.interp`` exactly: between,
    at and beyond breakpoints, with repeated breakpoints (a zero stand, equal speeds)."""
    rng = np.random.default_rng(0)
    xs = [0.0, 0.0, 0.5, 1.5, 1.5, 3.0, 3.0 + 1e-12, 7.25]
    ys = [0.0, 0.0, 0.0, 0.7, 0.7, 1.3, 2.9, 2.9]
    grid = np.concatenate([rng.uniform(-1.0, 8.0, 2000), xs, np.arange(0.0, 7.5, 0.001), [np.inf, -np.inf]])
    for x in grid.tolist():
        assert piecewise_linear(x, xs, ys) == float(np.interp(x, xs, ys)), x
    assert math.isnan(piecewise_linear(math.nan, xs, ys))


def _standing_still_on(env):
    """Command zero instead of the belt speed: the robot stands still on the belt."""
    env._command = lambda t: (0.0, 0.0, 0.0)
    return env


def test_belt_carries_a_standing_robot_backwards_at_the_belt_speed():
    """The surface velocity moves what stands on the belt: friction carries the feet, and
    a robot told to stand still relative to them goes along toward −x."""
    env = _standing_still_on(TreadmillEnv(gait="stand", speeds=(0.4,), belt_acceleration=2.0, stand_s=0.1))
    env.reset(seed=0)
    for _ in range(60):
        _, _, terminated, _, info = env.step(None)
        assert not terminated
    assert env.data.qvel[0] == pytest.approx(-0.4, abs=0.08)
    assert info["x_position"] < -0.25
    # Velocity relative to the belt is what the rewards and metrics use.
    assert info["x_velocity"] == pytest.approx(env.data.qvel[0] + 0.4, abs=1e-4)  # heading frame


def test_walking_at_the_belt_speed_keeps_the_robot_in_place():
    env = TreadmillEnv(speeds=(0.5,), hold_s=2.0)
    env.reset(seed=1)
    for _ in range(150):  # 3 s: stand, belt ramp, 1.5 s at 0.5 m/s
        _, _, terminated, _, info = env.step(None)
        assert not terminated, info["termination"]
    m = env.episode_metrics()
    assert abs(info["x_position"]) < 0.4  # the world position barely moves
    assert m["belt_distance_m"] > 0.9  # ... while the belt ran about a metre
    assert m["distance_m"] > 0.8  # and the robot walked it, relative to the belt
    assert abs(m["speed_error_at_0.5"]) < 0.15


def test_leaving_the_belt_terminates():
    env = _standing_still_on(
        TreadmillEnv(gait="stand", speeds=(1.0,), belt_acceleration=5.0, belt_length=1.2, stand_s=0.1)
    )
    env.reset(seed=0)
    for _ in range(100):
        _, _, terminated, _, info = env.step(None)
        if terminated:
            break
    assert terminated and info["termination"] == "off_belt"
    assert not info["metrics"]["success"] and not info["fell"]
    assert info["x_position"] < -0.6  # off the back end of the 1.2 m belt
    assert not TreadmillGeometry(length=1.2).contains(info["x_position"], info["y_position"])


# --- stairs ---------------------------------------------------------------------------------


def _ray_height(model, data, x, y=0.0):
    geomid = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(model, data, np.array([x, y, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    return 5.0 - dist


@pytest.mark.parametrize("rise, run, steps", [(0.178, 0.279, 4), (0.10, 0.30, 2), (0.20, 0.25, 6)])
def test_stairs_are_built_as_documented(rise, run, steps):
    env = StairsEnv(rise=rise, run=run, steps=steps)
    g = env.geometry
    mujoco.mj_forward(env.model, env.data)
    assert _ray_height(env.model, env.data, g.start_x - 0.05) == pytest.approx(0.0, abs=1e-9)
    for k in range(steps):
        x = g.start_x + (k + 0.5) * run
        assert _ray_height(env.model, env.data, x) == pytest.approx((k + 1) * rise, abs=1e-9)
        assert g.surface_height(x) == pytest.approx((k + 1) * rise)
    assert _ray_height(env.model, env.data, g.platform_x + 0.7) == pytest.approx(steps * rise, abs=1e-9)
    assert g.platform_x == pytest.approx(0.8 + steps * run)


def test_standing_on_the_platform_is_success():
    env = StairsEnv()
    env.reset(seed=0)
    g = env.geometry
    d = env.data
    # Move the standing robot onto the platform (feet on its surface).
    d.qpos[0] += g.platform_x + 0.6
    d.qpos[2] += g.platform_z
    mujoco.mj_forward(env.model, d)
    _, reward, terminated, _, info = env.step(None)
    assert terminated and info["termination"] == "success" and info["success"]
    assert info["reward_success"] == 10.0
    m = info["metrics"]
    assert m["success"] and m["steps_climbed"] == g.steps and m["time_to_success_s"] == pytest.approx(0.02)


def test_stairs_start_blind_and_reward_progress():
    env = StairsEnv()
    obs, _ = env.reset(seed=0)
    flat = StairsEnv(steps=1, rise=0.05)
    obs_flat, _ = flat.reset(seed=0)
    # Nothing about the staircase is observed: the same seed on other stairs starts the same.
    assert np.array_equal(obs, obs_flat)
    total = 0.0
    for _ in range(60):
        _, _, _, _, info = env.step(None)
        total += info["reward_progress"]
    assert total == pytest.approx(2.0 * (info["x_position"] - 0.0), abs=0.02)
    assert total > 0.0


def test_stairs_geometry_rejects_bad_values():
    with pytest.raises(ValueError, match=r"run = 0.1: expected a number in \[0.15, 1.0\] m"):
        StairsGeometry(run=0.1)
    with pytest.raises(ValueError, match=r"rise = -0.1: expected"):
        StairsGeometry(rise=-0.1)


# --- rope -----------------------------------------------------------------------------------


def test_rope_tension_profile_rises_holds_and_falls():
    env = RopePullEnv(first_pull_s=1.0, strength=(100.0, 100.0), pull_duration=(0.6, 0.6))
    env.reset(seed=0)
    assert env.tension_profile(0.99) == 0.0
    assert env.tension_profile(1.05) == pytest.approx(50.0)
    assert env.tension_profile(1.3) == pytest.approx(100.0)
    assert env.tension_profile(1.55) == pytest.approx(50.0)
    assert env.tension_profile(1.6) == 0.0


def test_rope_pulls_the_trunk_toward_the_anchor():
    env = RopePullEnv(
        gait="stand",
        speed=0.0,
        first_pull_s=0.3,
        strength=(150.0, 150.0),
        pull_duration=(0.5, 0.5),
        elevation_deg=(0.0, 0.0),
    )
    env.reset(seed=4)
    m, d = env.model, env.data
    opt = mujoco.MjvOption()
    env._render_option(opt)
    assert not opt.tendongroup[3] and not opt.geomgroup[3]  # hidden while slack
    for _ in range(25):  # to t = 0.5 s, inside the pull
        env.step(None)
    _, _, az, _ = env._pull[1:]
    env._render_option(opt)
    assert opt.tendongroup[3] and opt.geomgroup[3]  # drawn while it pulls
    assert d.ctrl[env._act_id] == pytest.approx(150.0)
    # The tendon actuator pulls: negative force, along the rope from the trunk to the anchor.
    assert d.actuator_force[env._act_id] == pytest.approx(-150.0)
    mujoco.mj_kinematics(m, d)
    rope = d.mocap_pos[env._anchor_mocap] - d.site_xpos[env._attach_site]
    assert rope[:2] / np.linalg.norm(rope[:2]) == pytest.approx([math.cos(az), math.sin(az)], abs=0.05)
    for _ in range(10):
        env.step(None)
    shift = d.qpos[:2] - 0.0
    assert shift @ np.array([math.cos(az), math.sin(az)]) > 0.01  # moved toward the anchor
    for _ in range(20):  # past the pull's end
        _, _, _, _, info = env.step(None)
    env._render_option(opt)
    assert d.ctrl[env._act_id] == 0.0 and not opt.tendongroup[3]
    met = env.episode_metrics()
    assert met["pulls"] == 1 and met["pulls_completed"] == 1
    assert met["impulse_ns"] == pytest.approx(150.0 * (0.5 - 0.1), rel=0.02)  # the raised-cosine edges
    assert met["max_tension_n"] == pytest.approx(150.0)


def test_pull_schedule_follows_the_seed():
    env = RopePullEnv()
    env.reset(seed=1)
    p1 = env._pull
    env.reset(seed=1)
    assert env._pull == p1
    env.reset(seed=2)
    assert env._pull != p1
    assert 105.0 <= p1[2] <= 205.0 and 0.2 <= p1[1] <= 0.6 and p1[0] == 2.5
    stairs = RopePullEnv(terrain="stairs")
    assert stairs.strength == (40.0, 120.0) and stairs.interval == (2.5, 4.0)
    assert stairs.operator_gain == 0.5 and env.operator_gain == 0.0 and env.interval == (1.5, 3.0)


def test_operator_steers_back_to_the_centre_line_from_the_true_pose():
    """The joystick operator (envs.operator, the env's _operator): off (gain 0) the command is the task's
    own; on, a trunk displaced to y = +0.5 m and turned by +0.2 rad gets a rightward and a
    clockwise correction, each clipped to 0.3, and nothing changes at the centre line."""
    assert TreadmillEnv().operator_gain == 0.5
    env = StairsEnv()
    assert env.operator_gain == 0.0
    env.reset(seed=0)
    assert env._operator(0.4) == (0.4, 0.0, 0.0)
    env = StairsEnv(operator_gain=0.5)
    env.reset(seed=0)
    d = env.data
    d.qpos[1] = 0.0
    d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    assert env._operator(0.4) == pytest.approx((0.4, 0.0, 0.0))
    d.qpos[1] = 0.5
    d.qpos[3:7] = (math.cos(0.1), 0.0, 0.0, math.sin(0.1))  # yaw +0.2 rad
    vx, vy, wz = env._operator(0.4)
    assert wz == pytest.approx(-0.1)
    assert vy == pytest.approx(-0.25 * math.cos(0.2))
    assert vx == pytest.approx(0.4 - 0.25 * math.sin(0.2))
    d.qpos[1] = 5.0
    assert env._operator(0.4)[1] == pytest.approx(-0.3)
    with pytest.raises(ValueError, match="operator_gain"):
        StairsEnv(operator_gain=-1.0)


def test_rope_on_stairs_keeps_the_stairs_success_rule():
    env = RopePullEnv(terrain="stairs")
    assert env.episode_duration_s == StairsEnv().episode_duration_s + 3.0
    env.reset(seed=0)
    g = env.geometry
    env.data.qpos[0] += g.platform_x + 0.6
    env.data.qpos[2] += g.platform_z
    mujoco.mj_forward(env.model, env.data)
    _, _, terminated, _, info = env.step(None)
    assert terminated and info["termination"] == "success"
    assert info["metrics"]["success"] and "pulls" in info["metrics"]
