"""Tests for the command → reference filter (paper Sec. III)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cheetah3_gym.controllers.command import CommandConfig, CommandFilter, Reference

DT = 0.001


def follow(f: CommandFilter, cmd, seconds, p=None, yaw=None, track=True):
    """Run the filter; the estimate follows the reference exactly when ``track`` (else it
    stays at ``p``/``yaw``). Returns the list of references."""
    p = np.zeros(3) if p is None else np.asarray(p, float)
    yaw = 0.0 if yaw is None else yaw
    refs = []
    for _ in range(int(round(seconds / DT))):
        r = f.update(*cmd, DT, yaw, p)
        refs.append(r)
        if track:
            p = np.array([*r.position_xy, 0.45])
            yaw = r.yaw
    return refs


def test_first_update_anchors_at_the_estimate():
    f = CommandFilter()
    r = f.update(0.0, 0.0, 0.0, DT, 0.3, np.array([1.0, 2.0, 0.45]))
    assert isinstance(r, Reference)
    np.testing.assert_allclose(r.position_xy, [1.0, 2.0])
    assert r.yaw == pytest.approx(0.3) and r.yaw_rate == 0.0
    np.testing.assert_allclose(r.velocity_world, 0.0)


def test_step_command_is_rate_limited_then_reaches_the_command():
    cfg = CommandConfig()
    f = CommandFilter(cfg)
    refs = follow(f, (1.0, 0.5, 1.0), 2.0)
    vx = np.array([r.velocity_body[0] for r in refs])
    vy = np.array([r.velocity_body[1] for r in refs])
    wz = np.array([r.yaw_rate for r in refs])
    assert np.all(np.abs(np.diff(vx)) <= cfg.max_acceleration * DT + 1e-12)
    assert np.all(np.abs(np.diff(vy)) <= cfg.max_lateral_acceleration * DT + 1e-12)
    assert np.all(np.abs(np.diff(wz)) <= cfg.max_yaw_acceleration * DT + 1e-12)
    assert np.all(np.diff(vx) >= 0)  # monotone, no overshoot
    assert vx.max() <= 1.0 + 1e-12
    # the ramp runs at the acceleration limit: 0.5 m/s after ≈ 1/3 s
    assert vx[332] == pytest.approx(0.5, abs=0.01)
    assert vx[-1] == pytest.approx(1.0, abs=1e-3)
    assert vy[-1] == pytest.approx(0.5, abs=1e-3)
    assert wz[-1] == pytest.approx(1.0, abs=1e-3)


def test_limits_clip_the_command():
    cfg = CommandConfig()
    f = CommandFilter(cfg)
    refs = follow(f, (10.0, -5.0, -20.0), 6.0)
    r = refs[-1]
    np.testing.assert_allclose(r.command, [cfg.max_forward_speed, -cfg.max_lateral_speed, -cfg.max_yaw_rate])
    assert r.velocity_body[0] == pytest.approx(cfg.max_forward_speed, abs=1e-3)
    assert r.velocity_body[1] == pytest.approx(-cfg.max_lateral_speed, abs=1e-3)
    assert r.yaw_rate == pytest.approx(-cfg.max_yaw_rate, abs=1e-3)
    f.reset()
    r = follow(f, (-10.0, 0.0, 0.0), 3.0)[-1]
    assert r.velocity_body[0] == pytest.approx(-cfg.max_backward_speed, abs=1e-3)


def test_yaw_integrates_the_yaw_rate_and_velocity_turns_with_it():
    f = CommandFilter(CommandConfig(smoothing_time_constant=0.0))
    refs = follow(f, (1.0, 0.0, 0.5), 3.0)
    yaw = np.array([r.yaw for r in refs])
    wz = np.array([r.yaw_rate for r in refs])
    # trapezoidal integral of the yaw rate
    expected = np.concatenate([[0.5 * DT * wz[0]], 0.5 * DT * (wz[1:] + wz[:-1])]).cumsum()
    np.testing.assert_allclose(yaw, expected, atol=1e-12)
    assert yaw[-1] == pytest.approx(0.5 * 3.0 - 0.5 * 0.5 * (0.5 / 3.0), abs=2e-3)  # ramp lost
    for r in refs[::250]:
        vb = r.velocity_body
        c, s = math.cos(r.yaw), math.sin(r.yaw)
        np.testing.assert_allclose(
            r.velocity_world[:2], [c * vb[0] - s * vb[1], s * vb[0] + c * vb[1]], atol=1e-12
        )
    # positions integrate the world velocity
    p = np.array([r.position_xy for r in refs])
    v = np.array([r.velocity_world[:2] for r in refs])
    np.testing.assert_allclose(np.diff(p, axis=0), 0.5 * DT * (v[1:] + v[:-1]), atol=1e-12)


def test_position_and_yaw_stay_near_a_stuck_robot():
    cfg = CommandConfig()
    f = CommandFilter(cfg)
    p_stuck = np.array([0.5, -0.2, 0.45])
    refs = follow(f, (1.0, 0.3, 1.0), 3.0, p=p_stuck, yaw=0.1, track=False)
    d = np.array([np.linalg.norm(r.position_xy - p_stuck[:2]) for r in refs])
    assert d.max() <= cfg.max_position_error + 1e-12
    assert d[-1] == pytest.approx(cfg.max_position_error)
    yaw_err = np.array([r.yaw - 0.1 for r in refs])
    assert np.abs(yaw_err).max() <= cfg.max_yaw_error + 1e-12
    # the velocity reference is not affected by the clamp
    assert refs[-1].velocity_body[0] == pytest.approx(1.0, abs=1e-3)


def test_yaw_is_expressed_next_to_a_wrapped_estimate():
    f = CommandFilter()
    f.update(0.0, 0.0, 0.0, DT, math.pi - 0.01, np.zeros(2))
    # the estimator wraps its yaw to [-π, π): the reference follows without a 2π jump
    r = f.update(0.0, 0.0, 0.0, DT, -math.pi + 0.005, np.zeros(2))
    assert abs(r.yaw - (-math.pi + 0.005)) < 0.2


def test_trajectory_is_consistent_with_the_velocities():
    f = CommandFilter()
    follow(f, (0.8, 0.2, 0.6), 0.5)  # mid-ramp
    dt_mpc, n = 0.033, 16
    traj = f.trajectory(n, dt_mpc, height=0.45, roll=0.02, pitch=-0.05, first_step=0)
    assert traj.shape == (n, 12)
    np.testing.assert_allclose(traj[:, 0], 0.02)
    np.testing.assert_allclose(traj[:, 1], -0.05)
    np.testing.assert_allclose(traj[:, 5], 0.45)
    np.testing.assert_allclose(traj[:, [6, 7, 11]], 0.0)
    np.testing.assert_allclose(traj[0, 2], f.yaw)
    np.testing.assert_allclose(traj[0, 3:5], f.position_xy)
    # yaw and position integrate ω_z and v (trapezoid), ramps respect the limits
    np.testing.assert_allclose(np.diff(traj[:, 2]), 0.5 * dt_mpc * (traj[1:, 8] + traj[:-1, 8]), atol=1e-12)
    np.testing.assert_allclose(
        np.diff(traj[:, 3:5], axis=0), 0.5 * dt_mpc * (traj[1:, 9:11] + traj[:-1, 9:11]), atol=1e-12
    )
    cfg = f.config
    assert np.all(np.abs(np.diff(traj[:, 8])) <= cfg.max_yaw_acceleration * dt_mpc + 1e-12)
    speed_body = np.hypot(traj[:, 9], traj[:, 10])
    assert np.all(np.diff(speed_body) >= -1e-12)  # still accelerating toward the command
    assert traj[-1, 8] == pytest.approx(0.6, abs=0.02)
    # body-frame velocity: rotate back by the reference yaw
    c, s = np.cos(traj[:, 2]), np.sin(traj[:, 2])
    vxb = c * traj[:, 9] + s * traj[:, 10]
    vyb = -s * traj[:, 9] + c * traj[:, 10]
    assert np.all(vxb <= 0.8 + 1e-9) and np.all(vyb <= 0.2 + 1e-9)
    # first_step = 1 is the same trajectory shifted by one step
    traj1 = f.trajectory(n - 1, dt_mpc, height=0.45, roll=0.02, pitch=-0.05)
    np.testing.assert_allclose(traj1, traj[1:], atol=1e-12)


def test_trajectory_matches_the_filter_run_at_the_mpc_rate():
    f = CommandFilter()
    g = CommandFilter()
    f.update(1.0, 0.0, 0.4, 0.033, 0.0, np.zeros(2))
    g.update(1.0, 0.0, 0.4, 0.033, 0.0, np.zeros(2))
    traj = f.trajectory(10, 0.033, height=0.45, first_step=1)
    p, yaw = g.position_xy, g.yaw
    for k in range(10):
        r = g.update(1.0, 0.0, 0.4, 0.033, yaw, np.array([*p, 0.45]))
        p, yaw = r.position_xy, r.yaw
        np.testing.assert_allclose(traj[k, 2:5], [r.yaw, *r.position_xy], atol=1e-12)
        np.testing.assert_allclose(traj[k, 9:11], r.velocity_world[:2], atol=1e-12)


def test_constant_command_settled_gives_a_straight_line():
    f = CommandFilter()
    follow(f, (1.0, 0.0, 0.0), 3.0)
    traj = f.trajectory(10, 0.05, height=0.45)
    np.testing.assert_allclose(traj[:, 9], 1.0, atol=1e-3)
    np.testing.assert_allclose(np.diff(traj[:, 3]), 0.05, atol=1e-4)
    np.testing.assert_allclose(traj[:, 4], traj[0, 4])


def test_bad_inputs_raise():
    f = CommandFilter()
    with pytest.raises(ValueError, match="cmd_vx"):
        f.update(float("nan"), 0, 0, DT, 0, np.zeros(3))
    with pytest.raises(ValueError, match="dt"):
        f.update(0, 0, 0, 0.0, 0, np.zeros(3))
    with pytest.raises(ValueError, match="p_est"):
        f.update(0, 0, 0, DT, 0, np.zeros(4))
    with pytest.raises(ValueError, match="yaw_est"):
        f.update(0, 0, 0, DT, float("inf"), np.zeros(3))
    with pytest.raises(ValueError, match="horizon"):
        f.trajectory(0, 0.03, 0.45)
    with pytest.raises(ValueError, match="height"):
        f.trajectory(5, 0.03, float("nan"))
    with pytest.raises(ValueError, match="max_acceleration"):
        CommandConfig(max_acceleration=0.0)
    with pytest.raises(ValueError, match="max_forward_speed"):
        CommandConfig(max_forward_speed=-1.0)
