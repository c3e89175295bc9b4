"""The observation writer's compiled call (``envs.observations._observation_kernel``)
against its NumPy form (the blocks in one ``np.concatenate``, ``isfinite`` / ``copyto``
zeros and ``clip``), bit for bit, signed zeros included."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from cheetah3_gym.envs import observations
from cheetah3_gym.envs.constants import OBSERVATION_BLOCKS
from cheetah3_gym.envs.observations import ObservationWriter

pytestmark = pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")  # NaN and inf inputs


def numpy_observation(writer: ObservationWriter, reading, out, command, action) -> np.ndarray:
    """The observation as the writer computed it before its compiled call."""
    est = out.estimate
    R, pos = est.rotation, est.position
    stance = np.asarray(out.control_contact, dtype=bool)
    c, s = math.cos(float(est.rpy[2])), math.sin(float(est.rpy[2]))
    Rz = np.eye(3)
    Rz[0, 0], Rz[0, 1], Rz[1, 0], Rz[1, 1] = c, -s, s, c
    target = np.where(stance[:, None], est.foot_positions, out.footholds)
    obs = np.concatenate(
        (
            reading.gyro,
            reading.accel,
            reading.q,
            reading.qd,
            reading.tau,
            pos[2:3],
            R.T @ est.velocity,
            -R[2, :],
            est.omega_body,
            out.gait_phase,
            out.scheduled_contact,
            stance,
            out.contact_probability,
            command,
            (np.asarray(out.planned_forces) @ Rz).ravel(),
            ((target - pos) @ Rz).ravel(),
            action,
        ),
        dtype=np.float64,
    )
    finite = np.isfinite(obs)
    np.copyto(obs, 0.0, where=~finite)
    return np.clip(obs, writer.low, writer.high)


def _inputs(rng: np.random.Generator, scale: float):
    """A reading and a stack output of random values (``scale`` times unit normals, so
    that large scales cross the bounds), with NaN, ±inf and −0.0 sprinkled in."""

    def v(*shape):
        a = rng.normal(size=shape) * scale
        flat = a.reshape(-1)
        for special in (np.nan, np.inf, -np.inf, -0.0):
            if rng.random() < 0.3:
                flat[rng.integers(flat.size)] = special
        return a

    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    est = SimpleNamespace(
        rotation=q,
        position=v(3),
        velocity=v(3),
        rpy=np.array([0.0, 0.0, rng.uniform(-4.0, 4.0)]),
        omega_body=v(3),
        foot_positions=v(4, 3),
    )
    out = SimpleNamespace(
        estimate=est,
        control_contact=rng.random(4) < 0.5,
        scheduled_contact=rng.random(4) < 0.5,
        gait_phase=rng.uniform(-0.5, 1.5, 4),
        contact_probability=v(4),
        planned_forces=v(4, 3) * 100.0,
        footholds=v(4, 3),
    )
    reading = SimpleNamespace(gyro=v(3) * 10, accel=v(3) * 50, q=v(12), qd=v(12) * 50, tau=v(12) * 80)
    return reading, out


@pytest.mark.parametrize("action_size", [0, 12])
@pytest.mark.parametrize("scale", [1e-3, 1.0, 30.0, 1e4])
def test_compiled_observation_is_numpy_form_bit_for_bit(action_size, scale):
    writer = ObservationWriter(action_size)
    rng = np.random.default_rng(int(scale * 1000) + action_size)
    for _ in range(50):
        reading, out = _inputs(rng, scale)
        command = tuple(float(x) for x in rng.normal(size=3) * scale)
        action = rng.uniform(-1.0, 1.0, action_size)
        got = writer.write(reading, out, command, action)
        want = numpy_observation(writer, reading, out, command, action)
        assert got.dtype == np.float64 and got.shape == want.shape
        assert got.tobytes() == want.tobytes()  # bit for bit, −0.0 apart from 0.0


def test_signed_zero_and_non_finite_at_the_bounds():
    """−0.0 against a bound of 0.0 and of −1 comes out as NumPy's clip gives it; NaN and
    ±inf become 0.0 before the bounds (unit blocks have low 0.0)."""
    writer = ObservationWriter(0)
    rng = np.random.default_rng(0)
    reading, out = _inputs(rng, 1.0)
    out.gait_phase = np.array([-0.0, np.nan, np.inf, -np.inf])
    out.contact_probability = np.array([-0.0, 0.0, 2.0, -2.0])
    reading.gyro = np.array([-0.0, np.nan, 1e9])
    got = writer.write(reading, out, (-0.0, 0.0, -0.0), np.zeros(0))
    want = numpy_observation(writer, reading, out, (-0.0, 0.0, -0.0), np.zeros(0))
    assert got.tobytes() == want.tobytes()
    sl = writer.slices
    assert got[sl["gait_phase"]].tolist() == [0.0, 0.0, 0.0, 0.0]
    assert math.copysign(1.0, got[sl["gyro"]][0]) == -1.0  # −0.0 inside ±50 stays −0.0
    assert got[sl["gyro"]][2] == 50.0


def test_kernel_layout_is_the_blocks_layout():
    """The compiled call writes the ``OBSERVATION_BLOCKS`` layout: its size before the
    action is theirs, and each block lands in its slice (a block moved, resized or left
    out in the kernel fails here or in the bit-for-bit test)."""
    assert observations._KERNEL_BLOCKS_SIZE == sum(n for _, n, _ in OBSERVATION_BLOCKS)
    writer = ObservationWriter(12)
    rng = np.random.default_rng(3)
    reading, out = _inputs(rng, 1e-3)
    out.estimate.foot_positions = out.footholds = np.zeros((4, 3))
    out.estimate.position = np.zeros(3)
    action = np.linspace(-0.9, 0.9, 12)
    obs = writer.write(reading, out, (0.25, -0.5, 0.75), action)
    sl = writer.slices
    assert obs[sl["command"]].tolist() == [0.25, -0.5, 0.75]
    assert obs[sl["last_action"]].tolist() == action.tolist()
    assert (
        obs[sl["joint_torque"]].tobytes()
        == np.clip(np.nan_to_num(reading.tau, nan=0.0, posinf=0.0, neginf=0.0), -400, 400).tobytes()
    )
    assert obs[sl["control_contact"]].tolist() == out.control_contact.astype(float).tolist()
