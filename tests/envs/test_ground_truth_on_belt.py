"""The ground-truth estimator ablation on the treadmill: the controller must see its state
relative to the belt (as the Kalman filter's leg odometry does), not the world."""

import gymnasium as gym
import numpy as np
import pytest

import cheetah3_gym  # noqa: F401  (registers the ids)


def _run(estimator: str):
    env = gym.make(
        "Cheetah3/Treadmill-v0", estimator=estimator, speeds=(1.0,), hold_s=3.0, sensor_noise=False
    )
    env.reset(seed=0)
    info = {}
    for _ in range(200):  # 4 s: stand, ramp, 1 m/s on the belt
        _, _, terminated, truncated, info = env.step(np.zeros(0, dtype=np.float32))
        if terminated or truncated:
            break
    env.close()
    return info


@pytest.fixture(scope="module")
def ground_truth_run():
    """The ground-truth estimator's run, once for both tests (the same seed: the same run)."""
    return _run("ground-truth")


def test_ground_truth_estimator_keeps_the_robot_on_the_belt(ground_truth_run):
    info = ground_truth_run
    # In the world frame the robot would chase 1 m/s over ground and leave the 4 m belt.
    assert info["termination"] in ("", "success"), info["termination"]
    assert abs(info["x_velocity"] - 1.0) < 0.3, info["x_velocity"]


def test_ground_truth_and_kalman_agree_on_the_belt_speed(ground_truth_run):
    gt, kf = ground_truth_run, _run("kalman")
    assert abs(gt["x_position"] - kf["x_position"]) < 0.5, (gt["x_position"], kf["x_position"])
