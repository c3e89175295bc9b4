"""The ``gait_timing`` residual mode (``envs.residuals``): its action's scaling, its
clamps under extreme actions on a flat trot, and its refusals of bad actions."""

import numpy as np
import pytest

from cheetah3_gym.envs.flat import FlatEnv
from cheetah3_gym.envs.residuals import ResidualInjection

_TAU_MAX = np.array([230.0, 230.0, 264.5])
_TIMING = ResidualInjection("gait_timing", 1.0, _TAU_MAX)


def test_an_action_scales_to_offsets_swing_scales_and_apex_in_no_frame():
    inj = ResidualInjection("gait_timing", 2.0, _TAU_MAX)
    a = np.linspace(-1.0, 1.0, 12)
    r = inj.residual(a, yaw=1.0)  # times and heights: the heading does not enter
    assert np.array_equal(r.phase_offsets, a[:4] * 0.05 * 2.0)
    assert np.array_equal(r.swing_scale, a[4:8] * 0.1 * 2.0)
    assert np.array_equal(r.apex, a[8:] * 0.05 * 2.0)
    assert not (r.forces.any() or r.footholds.any() or r.torques.any())
    zero = inj.residual(-np.zeros(12), yaw=0.3)
    assert all(np.signbit(v).sum() == 0 for v in (zero.phase_offsets, zero.swing_scale, zero.apex))


@pytest.mark.parametrize(
    "action",
    [
        np.ones(12),  # every entry at its bound, ×10: ±0.5 cycle, ±1 swing, +0.5 m apex
        np.r_[-np.ones(8), np.zeros(4)],  # earlier touchdowns, shorter swings
    ],
)
def test_extreme_actions_are_clamped_keep_two_legs_down_and_the_trot_up(action):
    # Measured: with the apex entries at -1 (or alternating) x 10, -0.5 m of swing apex,
    # the robot falls within 1.5 s, as with the footholds mode's same apex; the timing
    # entries alone, apex 0, never fell in 2 s (four sign patterns tried).
    env = FlatEnv(residual="gait_timing", residual_scale=10.0)
    env.reset(seed=0)
    fewest = []
    env.add_tick_observer(lambda reading, out: fewest.append(int(out.scheduled_contact.sum())))
    for _ in range(125):  # 0.5 s standing, then 2 s of trot
        _, _, terminated, _, info = env.step(action.astype(np.float32))
        assert not terminated
    assert min(fewest) >= 2
    gait = env.controller.gait
    assert info["gait_timing_clamps"] == gait.timing_clamps > 0
    d, k = gait.timing_residual
    assert np.all(np.abs(d) <= 0.25) and np.all(np.abs(k) <= 0.25)


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(12) + 0.5j, r"expected real numbers .*, got dtype complex128"),
        ([True] * 12, r"expected real numbers \(int or float\), got dtype bool"),
        (None, r"action = None: expected an array of shape \(12,\) for residual='gait_timing'"),
        (np.zeros(8), r"action has shape \(8,\): expected \(12,\) for residual='gait_timing'"),
        (np.full(12, np.nan), r"holds NaN or infinite values"),
    ],
)
def test_bad_actions_are_refused_as_in_the_other_modes(action, message):
    with pytest.raises(ValueError, match=message):
        _TIMING.action_array(action)
