"""The gait-timing clamps in one compiled call (``controllers.gait._apply_timing_kernel``)
against their Python form (below, as ``GaitScheduler._apply_timing`` had it): the same
residual in use and the same clamps, bit for bit, over schedules with contact events,
gait changes and requests that clip, shrink and get dropped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cheetah3_gym.controllers import gait as gait_mod
from cheetah3_gym.controllers.gait import (
    TIMING_OFFSET_MAX,
    GaitScheduler,
    _fewest_in_stance,
    gait_clock_state,
)

_OFF_OLD, _OFF_DELTA, _SF_NEW, _OFF_RES, _SWING_RES = (
    gait_mod._OFF_OLD,
    gait_mod._OFF_DELTA,
    gait_mod._SF_NEW,
    gait_mod._OFF_RES,
    gait_mod._SWING_RES,
)
_PER_OLD, _PER_NEW, _T0, _TAU, _T = (
    gait_mod._PER_OLD,
    gait_mod._PER_NEW,
    gait_mod._T0,
    gait_mod._TAU,
    gait_mod._T,
)


def fewest_in_stance_python(offsets: np.ndarray, stance_fraction: np.ndarray, min_gap: float) -> int:
    """The Python form of ``_fewest_in_stance``."""
    off = offsets % 1.0
    sf = np.minimum(stance_fraction, 1.0)
    b = np.sort(np.concatenate([off, (off + sf) % 1.0]))
    gap = np.diff(np.append(b, b[0] + 1.0))
    mid = (b + 0.5 * gap)[gap >= min_gap] % 1.0
    if mid.size == 0:
        mid = b[:1]
    stance = ((mid[None, :] - off[:, None]) % 1.0) < sf[:, None]
    return int(stance.sum(axis=0).min())


def apply_timing_python(s: GaitScheduler) -> int:
    """The Python form of ``GaitScheduler._apply_timing`` on ``s``."""
    fs = s._fs
    d_req, k_req = s._timing_request
    lo, hi = s.swing_scale_limits()
    d = np.clip(d_req, -TIMING_OFFSET_MAX, TIMING_OFFSET_MAX)
    k = np.clip(k_req, lo, hi)
    clamps = int(np.count_nonzero(d != d_req) + np.count_nonzero(k != k_req))
    need = s.gait.min_stance_legs
    if need == 0 or not (d.any() or k.any()):
        fs[_OFF_RES], fs[_SWING_RES] = d, k
        return clamps
    period = max(s._clock[_PER_OLD], s._clock[_PER_NEW])
    blend_left = max(0.0, s._clock[_T0] + s._clock[_TAU] - s._clock[_T])
    horizon = int(math.ceil((3.0 * period + blend_left) / s.dt))
    fs[_OFF_RES] = 0.0
    fs[_SWING_RES] = 0.0
    need = min(need, int(s.contact_table(horizon, s.dt).sum(axis=1).min()))
    target_off = fs[_OFF_OLD] + fs[_OFF_DELTA]
    target_sf = fs[_SF_NEW]
    min_gap = s.dt / period
    for alpha in (1.0, 0.5, 0.25):
        fs[_OFF_RES], fs[_SWING_RES] = alpha * d, alpha * k
        steady = fewest_in_stance_python(
            target_off + alpha * d, target_sf - (1.0 - target_sf) * alpha * k, min_gap
        )
        if steady >= need and int(s.contact_table(horizon, s.dt).sum(axis=1).min()) >= need:
            return clamps + (alpha < 1.0)
    fs[_OFF_RES] = 0.0
    fs[_SWING_RES] = 0.0
    return clamps + 1


def clone(s: GaitScheduler) -> GaitScheduler:
    """An independent copy of the scheduler's state (the config and params shared)."""
    c = GaitScheduler.__new__(GaitScheduler)
    c.__dict__.update(s.__dict__)
    c.state, c.kernel_state = gait_clock_state()
    for mine, copy in zip(s.state, c.state, strict=True):
        copy[...] = mine
    t = c.state
    c._clock, c._fs, c._bs, c._st = t.clock, t.segments, t.flags, t.contact_state
    c._out, c._control, c._shat = t.outputs, t.control, t.estimate
    return c


def _request(rng: np.random.Generator, size: float) -> tuple[np.ndarray, np.ndarray]:
    d = rng.uniform(-size, size, 4)
    k = rng.uniform(-size, size, 4)
    d[rng.random(4) < 0.2] = 0.0  # some legs asked nothing
    k[rng.random(4) < 0.2] = 0.0
    return d, k


@pytest.mark.parametrize(
    ("gaits", "size"),
    [(("trot",), 0.1), (("trot",), 0.6), (("walk", "trot"), 0.4), (("pace", "bound", "trot"), 0.3)],
)
def test_the_compiled_clamps_equal_the_python_form_bit_for_bit(gaits, size):
    rng = np.random.default_rng(7)
    s = GaitScheduler(gaits[0], dt=0.001)
    shrunk = clipped = 0
    for n in range(1500):
        if n % 500 == 250 and len(gaits) > 1:  # a change mid-run: blending, new limits
            s.set_gait(gaits[(n // 500 + 1) % len(gaits)])
        # The schedule with some contact events: feet early, late or slipping at random.
        shat = s.scheduled_contact ^ (rng.random(4) < 0.03)
        s.step(shat)
        if n % 20 == 5:
            s._timing_request = _request(rng, size)
            ref = clone(s)
            want = apply_timing_python(ref)
            got = s._apply_timing()
            assert got == want
            assert type(got) is int
            assert s._fs.tobytes() == ref._fs.tobytes()
            assert s.state.clock.tobytes() == ref.state.clock.tobytes()
            assert s._bs.tobytes() == ref._bs.tobytes() and s._st.tobytes() == ref._st.tobytes()
            s._refresh()
            clipped += got > 0
            shrunk += bool(np.any(s._fs[_OFF_RES] != np.clip(s._timing_request[0], -0.25, 0.25)))
    assert clipped > 0  # the requests did clip, shrink or get dropped
    if size >= 0.4 and gaits[0] != "bound":
        assert shrunk > 0


def test_a_zero_request_after_a_held_one_is_the_python_forms_zeros():
    s = GaitScheduler("trot", dt=0.001)
    for _ in range(700):
        s.step()
    s.set_timing([0.05, 0.0, -0.05, 0.0], [-0.2] * 4)
    for _ in range(30):
        s.step()
    s._timing_request = (np.zeros(4), np.zeros(4))
    ref = clone(s)
    assert s._apply_timing() == apply_timing_python(ref) == 0
    assert s._fs.tobytes() == ref._fs.tobytes()
    assert not s._fs[_OFF_RES:].any()


def test_fewest_in_stance_equals_the_python_form():
    rng = np.random.default_rng(3)
    cases = [
        (np.array([0.0, 0.5, 0.5, 0.0]), np.full(4, 0.5), 0.002),  # trot: exact ties
        (np.array([0.25, 0.0, 0.75, 0.5]), np.full(4, 0.8), 0.0008),  # walk
        (np.array([0.0, 0.0, 0.0, 0.0]), np.full(4, 1.0), 0.002),  # standing: one boundary pair
        (np.array([0.0, 0.0, 0.0, 0.0]), np.full(4, 1.3), 0.002),  # stance fractions above 1
        (np.array([0.1, 0.1, 0.1, 0.1]), np.full(4, 0.4), 2.0),  # every gap below min_gap
        (np.array([-0.3, 1.2, 0.5, -1.0]), np.array([0.5, 0.45, 0.55, 0.6]), 0.001),
    ]
    for _ in range(300):
        cases.append((rng.uniform(-1.5, 1.5, 4), rng.uniform(0.0, 1.2, 4), rng.uniform(0.0, 0.05)))
    for off, sf, gap in cases:
        assert _fewest_in_stance(off, sf, gap) == fewest_in_stance_python(off, sf, gap), (off, sf, gap)
