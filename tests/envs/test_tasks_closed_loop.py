"""Whole episodes of the reference controller on the default tasks (slow: run with
``pytest -m slow tests/envs``). The stairs threshold is the acceptance criterion of the
task; the others are floors below the rates the defaults were calibrated to
(benchmarks/calibrate_tasks.py; treadmill 80 %, rope pulls 85 % flat and 77 % on stairs),
so that a controller change that costs a task its calibration shows here."""

import pytest

from cheetah3_gym.envs.runner import run_task

pytestmark = pytest.mark.slow


def test_reference_controller_climbs_the_default_stairs_in_8_of_10_seeds():
    out = run_task("stairs", episodes=10, seed=0)
    assert out["success_rate"] >= 0.8, [e["termination"] for e in out["episodes"]]


def test_reference_controller_survives_the_default_treadmill_sweep():
    # v1's 64 episodes put the reference at 67 % [55, 77] on the sweep; 4 of 8 or more holds
    # with probability 0.92 at that rate and 0.41 at 40 %, so a real loss of calibration shows.
    out = run_task("treadmill", episodes=8, seed=0)
    assert out["success_rate"] >= 0.5, [e["termination"] for e in out["episodes"]]
    assert out["velocity_rmse_mps"] < 0.3


def test_reference_controller_survives_most_rope_pulls_on_flat_ground():
    out = run_task("rope-pull", episodes=5, seed=0)
    assert out["success_rate"] >= 0.6, [e["termination"] for e in out["episodes"]]
    assert out["pulls"] >= 3


def test_reference_controller_climbs_while_pulled():
    out = run_task("rope-pull", episodes=5, seed=0, terrain="stairs")
    assert out["success_rate"] >= 0.6, [e["termination"] for e in out["episodes"]]
