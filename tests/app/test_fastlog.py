"""The compiled tick encoder's pieces against what they replace."""

import gymnasium as gym
import mujoco
import numpy as np

import cheetah3_gym.registration  # noqa: F401 (the ids)
from cheetah3_gym.app.fastlog import _contact_force


def test_the_compiled_contact_force_is_mj_contact_force_bit_for_bit():
    env = gym.make("Cheetah3/Stairs-v0")
    env.reset(seed=0)
    for _ in range(3):
        env.step(None)
    base = env.unwrapped
    m, d = base.sim.model, base.sim.data
    c = d.contact
    assert d.ncon >= 4  # the stand: four feet down
    pyramidal = m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert pyramidal  # the model's cone: the decoding under test
    for i in range(d.ncon):
        want, got = np.zeros(6), np.zeros(6)
        mujoco.mj_contactForce(m, d, i, want)
        _contact_force(d.efc_force, c.efc_address[i], c.dim[i], c.friction[i], pyramidal, got)
        assert want.tobytes() == got.tobytes(), i
        assert abs(want[0]) > 0 or c.efc_address[i] < 0
        # An elliptic cone's force is its rows as they are.
        _contact_force(d.efc_force, c.efc_address[i], c.dim[i], c.friction[i], False, got)
        adr, dim = c.efc_address[i], c.dim[i]
        assert np.array_equal(got[:dim], d.efc_force[adr : adr + dim]) and not got[dim:].any()
