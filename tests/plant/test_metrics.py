"""The episode metrics recorder: one compiled call a tick from the arrays bound to it."""

import math

import numpy as np
import pytest

from cheetah3_gym.plant.metrics import _BLOCK, MetricsRecorder

NO_CONTACTS = np.zeros((0, 2), dtype=np.int32)


def _trunk():
    qpos, qvel = np.zeros(7), np.zeros(6)
    qpos[3] = 1.0  # upright
    return qpos, qvel, (qpos[0:3], qpos[3:7], qvel[0:3], qvel[3:6])


def test_record_before_bind_raises():
    rec = MetricsRecorder(40.0)
    with pytest.raises(RuntimeError, match=r"record\(\) before bind\(\)"):
        rec.record(0.0, (0.0, 0.0, 0.0), NO_CONTACTS)


def test_bind_checks_its_tuples():
    _, _, trunk = _trunk()
    with pytest.raises(ValueError, match="expected 4 trunk arrays"):
        MetricsRecorder(40.0).bind(trunk[:3], (np.zeros(3), np.zeros(3)), (False, False), 0)


def test_the_recorder_reads_the_bound_arrays_in_place_past_its_first_block():
    """Every tick reads the bound views as they are then; the rows grow past the first
    block and keep what they held."""
    qpos, qvel, trunk = _trunk()
    rec = MetricsRecorder(40.0, settle_s=0.0, control_dt=0.001)
    zero = np.zeros(3)
    rec.bind(trunk, (zero, zero), (False, False), 7)
    n = _BLOCK + 100
    for k in range(n):
        qpos[0] = 0.001 * k
        qvel[0] = 1.0
        assert rec.record(0.001 * (k + 1), (1.0, 0.0, 0.0), NO_CONTACTS) is False
    m = rec.finish(energy_j=10.0, wall_s=1.0)
    assert m.duration_s == pytest.approx(0.001 * n)
    assert m.distance_m == pytest.approx(0.001 * (n - 1))
    assert m.velocity_rmse_mps < 1e-12 and not m.fell  # (the moving average rounds)
    assert rec._buf[0, 0] == 0.001 and rec._buf[n - 1, 0] == pytest.approx(0.001 * n)


def test_a_new_frame_binding_shifts_the_velocity_and_a_trunk_contact_is_a_fall():
    qpos, qvel, trunk = _trunk()
    rec = MetricsRecorder(40.0, settle_s=0.0)
    offset, belt = np.zeros(3), np.array([-0.5, 0.0, 0.0])
    qvel[0] = 0.5
    rec.bind(trunk, (offset, np.zeros(3)), (False, False), 3)
    rec.record(0.001, (0.0, 0.0, 0.0), NO_CONTACTS)
    rec.bind(trunk, (offset, belt), (False, True), 3)
    rec.record(0.002, (0.0, 0.0, 0.0), np.array([[0, 1], [1, 2]], dtype=np.int32))
    assert rec._buf[0, 1] == 0.5 and rec._buf[1, 1] == 1.0  # relative to the belt
    assert not rec.fell
    assert rec.record(0.003, (0.0, 0.0, 0.0), np.array([[0, 3]], dtype=np.int32)) is True
    assert rec.fell and math.isclose(rec.max_tilt, 0.0)
