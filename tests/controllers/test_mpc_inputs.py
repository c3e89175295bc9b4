"""The MPC's re-plan inputs in one compiled call (``controllers.ground_forces.mpc_inputs``)
against their NumPy form (below, as ``GroundForces._mpc_forces`` built them): x0, the feet
relative to the CoM, the contact table and the lever arms per horizon step, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from cheetah3_gym.controllers.ground_forces import mpc_inputs
from cheetah3_gym.plant.params import GRAVITY


def mpc_inputs_numpy(state, foot_world, footholds, stance, v_ref, contact_table, dt):
    """The NumPy form of ``mpc_inputs``."""
    rpy, position, omega_world, velocity = state
    horizon = contact_table.shape[0]
    r_feet = foot_world - position
    x0 = np.concatenate([rpy, position, omega_world, velocity, [GRAVITY]])
    table = contact_table.astype(float)
    table[0] = stance
    steps = (np.arange(horizon) * dt)[:, None]
    com_pred = position[None, :] + steps * v_ref[None, :]
    feet = np.where(stance[:, None], position + r_feet, footholds)
    r_h = feet[None, :, :] - com_pred[:, None, :]
    return x0, r_feet, table, r_h


@pytest.mark.parametrize("horizon", [1, 10, 16])
def test_the_compiled_inputs_equal_the_numpy_form_bit_for_bit(horizon):
    rng = np.random.default_rng(horizon)
    for trial in range(200):
        record = rng.normal(size=43) * rng.choice([1e-3, 1.0, 50.0])
        state = (record[22:25], record[0:3], record[25:28], record[3:6])  # views, as the estimate's
        position = state[1]
        foot_world = position + rng.normal(scale=0.4, size=(4, 3))
        footholds = rng.normal(scale=0.5, size=(4, 3))
        stance = rng.random(4) < 0.5
        if trial % 7 == 0:
            stance[:] = trial % 2 == 0  # all feet down, or all in the air
        v_ref = rng.normal(size=3)
        table = rng.random((horizon, 4)) < 0.5
        dt = float(rng.choice([0.033, 0.04, 0.025 + rng.random() * 0.02]))
        got = mpc_inputs(state, foot_world, footholds, stance, v_ref, table, dt)
        want = mpc_inputs_numpy(state, foot_world, footholds, stance, v_ref, table, dt)
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape and g.dtype == w.dtype
            assert g.tobytes() == w.tobytes()
    assert got[2][0].tolist() == stance.astype(float).tolist()  # row 0: this tick's stance


def test_the_inputs_are_fresh_arrays():
    state = tuple(np.zeros(3) for _ in range(4))
    args = (np.ones((4, 3)), np.zeros((4, 3)), np.ones(4, bool), np.zeros(3), np.ones((10, 4), bool), 0.04)
    a = mpc_inputs(state, *args)
    b = mpc_inputs(state, *args)
    for u, v in zip(a, b, strict=True):
        assert not np.shares_memory(u, v)
