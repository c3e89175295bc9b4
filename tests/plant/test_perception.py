"""Perception figures: estimator and contact detector against the simulator's truth."""

from types import SimpleNamespace

import numpy as np
import pytest

from cheetah3_gym.plant.params import nominal_joint_angles
from cheetah3_gym.plant.perception import (
    PERCEPTION_KEYS,
    PerceptionRecorder,
    contact_events,
    match_events,
    true_foot_contacts,
)
from cheetah3_gym.plant.records import LegCommand
from cheetah3_gym.plant.simulator import SimConfig, Simulator


def test_a_bounce_at_impact_is_one_touchdown():
    c = np.zeros((300, 4), dtype=bool)
    # Leg 0: touches at 50, bounces off for 2 ticks, lands for good at 55, lifts at 155.
    c[50:53, 0] = True
    c[55:155, 0] = True
    # Leg 1: a 1-tick flicker during its stance is no lift-off.
    c[100:200, 1] = True
    c[150, 1] = False
    td, lo = contact_events(c, debounce=20)
    assert td[0].tolist() == [50] and lo[0].tolist() == [155]
    assert td[1].tolist() == [100] and lo[1].tolist() == [200]
    assert td[2].size == 0 and lo[3].size == 0


def test_events_match_one_to_one_within_the_window():
    delays, false = match_events(np.array([100, 300, 500]), np.array([95, 310, 700, 900]), window=50)
    assert delays.tolist() == [-5.0, 10.0]  # the event at 500 is missed
    assert false == 2  # 700 and 900 match nothing


def _standing_sim():
    sim = Simulator(config=SimConfig(sensor_noise=False))
    sim.reset(seed=0)
    cmd = LegCommand.joint_pd(nominal_joint_angles(height=0.45), kp=400.0, kd=10.0)
    return sim, cmd


def test_errors_are_measured_against_truth():
    """A fake estimate off by known amounts gives exactly those errors."""
    sim, cmd = _standing_sim()
    rec = PerceptionRecorder(sim.foot_geom_ids, sim.control_dt, settle_s=0.1, model=sim.model)
    d = sim.data
    for _ in range(400):
        sim.step(cmd)
        est = SimpleNamespace(
            position=d.qpos[0:3] + [0.0, 0.0, 0.02],
            velocity=d.qvel[0:3] + [0.1, 0.0, 0.0],
            rpy=np.array([np.radians(2.0), 0.0, np.radians(5.0)]),
        )
        ce = SimpleNamespace(contact=np.array([True, True, True, False]))
        rec.record(sim.time, d, est, ce)
    out = rec.finish()
    assert set(out) == set(PERCEPTION_KEYS)
    assert out["velocity_rmse_mps"] == pytest.approx(0.1, abs=1e-9)
    assert out["height_rmse_m"] == pytest.approx(0.02, abs=1e-9)
    assert out["roll_rmse_deg"] == pytest.approx(2.0, abs=0.1)  # the stand is level
    assert out["yaw_drift_deg"] == pytest.approx(5.0, abs=0.1)
    # Four feet really down, the fake detector misses the HL foot: recall 3/4, precision 1.
    assert true_foot_contacts(d, sim.foot_geom_ids).all()
    assert out["contact_precision"] == 1.0
    assert out["contact_recall"] == pytest.approx(0.75)
    assert out["touchdown_events"] == 0


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="debounce_s = -1"):
        PerceptionRecorder(np.arange(4), debounce_s=-1.0)
    with pytest.raises(ValueError, match="foot_geom_ids"):
        PerceptionRecorder(np.arange(3))


def test_tapping_the_stack_changes_nothing():
    """The perception tap reads the stack's output every tick (an env tick observer:
    nothing is patched); the run stays bit-identical."""
    from cheetah3_gym.app.runner import RunSpec, make_env, tap_perception, untap_stack

    def run(tap: bool):
        env = make_env(RunSpec(gait="trot", speed=1.0, duration=2.5, seed=3))
        env.reset(seed=3)
        rec = tap_perception(env, settle_s=0.5) if tap else None
        for _ in range(100):
            env.step(None)
        state = env.sim.data.qpos.copy(), env.sim.energy_j
        if tap:
            assert "step" not in env.controller.__dict__
            untap_stack(env)
            assert env.unwrapped._tick_observers == []
            assert rec.finish()["touchdown_events"] > 0
        env.close()
        return state

    (q_a, e_a), (q_b, e_b) = run(True), run(False)
    assert np.array_equal(q_a, q_b) and e_a == e_b
