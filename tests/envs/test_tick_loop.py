"""The env's per-tick Python (issue 18): the operator's inline arithmetic gives the bits of
its reference formula, and the tick loop rebuilds the stack's command only when it changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cheetah3_gym.envs.base import _same_floats
from cheetah3_gym.envs.flat import FlatEnv
from cheetah3_gym.envs.operator import operator_command
from cheetah3_gym.envs.treadmill import TreadmillEnv
from cheetah3_gym.plant.rotations import yaw_from_quaternion


def _reference_operator(qpos, vx, k, clip, x_target, y_line):
    """The operator as first written: ``yaw_from_quaternion`` and ``min(max(...))`` clips."""
    if k <= 0.0:
        return (vx, 0.0, 0.0)
    x, y = float(qpos[0]), float(qpos[1])
    yaw = yaw_from_quaternion([float(v) for v in qpos[3:7]])
    ex = 0.0 if x_target is None else x_target - x
    ey = y_line - y
    c, s = math.cos(yaw), math.sin(yaw)
    vmax, wmax = clip
    return (
        vx + min(max(k * (c * ex + s * ey), -vmax), vmax),
        min(max(k * (-s * ex + c * ey), -vmax), vmax),
        min(max(-k * yaw, -wmax), wmax),
    )


def _bits(values) -> list[str]:
    return [float(v).hex() for v in values]


def test_operator_command_gives_the_reference_formulas_bits():
    rng = np.random.default_rng(0)
    cases = 0
    for _ in range(2000):
        qpos = np.zeros(19)
        qpos[:3] = rng.normal(0.0, rng.choice([0.01, 0.5, 3.0]), 3)
        q = rng.normal(size=4)
        qpos[3:7] = q / np.linalg.norm(q)
        k = float(rng.choice([0.0, 0.5, 2.0, 10.0]))
        x_target = None if rng.random() < 0.3 else float(rng.normal())
        args = (qpos, float(rng.uniform(-1, 3)), k, (0.3, 0.3), x_target, float(rng.normal(0, 0.2)))
        assert _bits(operator_command(*args)) == _bits(_reference_operator(*args))
        cases += 1
    # Ties at the clip (the correction exactly ±0.3) and a NaN pose as min/max give them.
    qpos = np.zeros(19)
    qpos[3] = 1.0
    for y_line in (0.3, -0.3, 0.6, -0.6, 0.0, -0.0):
        args = (qpos, 1.0, 1.0, (0.3, 0.3), None, y_line)
        assert _bits(operator_command(*args)) == _bits(_reference_operator(*args))
    qpos[1] = math.nan
    args = (qpos, 1.0, 1.0, (0.3, 0.3), None, 0.0)
    out = operator_command(*args)
    assert math.isnan(out[1]) and _bits(out) == _bits(_reference_operator(*args))
    assert cases == 2000


def test_same_floats_tells_the_sign_of_zero_apart():
    assert _same_floats((0.4, 0.0, 0.0), (0.4, 0.0, 0.0))
    assert _same_floats((0.4, -0.0, 0.1), (0.4, -0.0, 0.1))
    assert not _same_floats((0.4, -0.0, 0.0), (0.4, 0.0, 0.0))
    assert not _same_floats((0.4, 0.0, 0.0), (0.4, 0.0, 1e-300))
    # NaN: one object is the same bits; two never compare equal (the command is rebuilt).
    assert _same_floats((math.nan, 0.0, 0.0), (math.nan, 0.0, 0.0))
    assert not _same_floats((float("nan"), 0.0, 0.0), (float("nan"), 0.0, 0.0))
    assert not _same_floats((0.4, 0.0, 0.0), None)


def test_the_tick_loop_reuses_the_stack_command_while_the_command_holds():
    env = FlatEnv(speed=0.5, stand_s=0.1, ramp_s=0.1)
    env.reset(seed=0)
    env.step(None)  # stand, then the ramp
    ramping = env._stack_command[2]
    for _ in range(10):
        env.step(None)
    held = env._stack_command[2]
    assert held is not ramping and held == (0.5, 0.0, 0.0, "trot")
    env.step(None)
    assert env._stack_command[2] is held  # 20 ticks on one StackCommand
    env.reset(seed=0)
    assert env._stack_command == (None, None, None)


def test_treadmill_command_follows_the_belt_speed_of_its_tick():
    env = TreadmillEnv(operator_gain=0.0, stand_s=0.1)
    env.reset(seed=0)
    for _ in range(30):
        env.step(None)
    t_last_tick = env.sim.time - env.sim.control_dt
    assert env._cmd == (env.belt_speed(t_last_tick), 0.0, 0.0)
    assert env._cmd[0] == pytest.approx(0.5 * (t_last_tick - 0.1))  # accelerating at 0.5 m/s²
    assert env._frame_velocity()[0] == -env._cmd[0]
