"""Tests of the virtual predictive support polygon (paper eq. 10–15)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cheetah3_gym.controllers.support_polygon import (
    CCW_NEXT,
    CW_NEXT,
    SupportPolygonConfig,
    predictive_support_polygon,
    support_weights,
)

ERF1 = 0.8427007929497149  # erf(1)
ERF2 = 0.9953222650189527  # erf(2)
# Legs FR, FL, HR, HL.
SQUARE = np.array([[0.3, -0.17], [0.3, 0.17], [-0.3, -0.17], [-0.3, 0.17]])
# A forward trot: stance feet FR, HL behind their hips, swing feet FL, HR at touchdown spots ahead.
TROT_FEET = np.array([[0.25, -0.17], [0.35, 0.17], [-0.25, -0.17], [-0.35, 0.17]])
TROT_CONTACT = np.array([True, False, False, True])


def _distance_to_line(p, a, b):
    d = b - a
    return abs(d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0])) / np.linalg.norm(d)


def test_neighbours_go_counterclockwise_fr_fl_hl_hr():
    # FR → FL → HL → HR → FR counterclockwise; clockwise is the inverse.
    assert list(CCW_NEXT) == [1, 3, 0, 2]
    assert all(CW_NEXT[CCW_NEXT[i]] == i for i in range(4))
    # Geometric check: each step turns counterclockwise around the centroid.
    for i in range(4):
        a, b = SQUARE[i], SQUARE[CCW_NEXT[i]]
        assert a[0] * b[1] - a[1] * b[0] > 0


def test_erf_weights_known_answers():
    # σ = 0.5/√2 makes the mid-phase arguments exactly 1 and the end arguments 2.
    s = 0.5 / math.sqrt(2.0)
    cfg = SupportPolygonConfig(sigma_c0=s, sigma_c1=s, sigma_s0=s, sigma_s1=s)
    w = support_weights([0.5, 0.0, 0.5, 1.0], [True, True, False, False], cfg)
    np.testing.assert_allclose(w, [ERF1, 0.5 * ERF2, 1.0 - ERF1, 1.0 - 0.5 * ERF2], rtol=1e-14)
    # Asymmetric σ at stance φ = 0.25: φ/(σ_c0√2) = 1 and (1 − φ)/(σ_c1√2) = 2.
    cfg2 = SupportPolygonConfig(sigma_c0=0.25 / math.sqrt(2.0), sigma_c1=0.375 / math.sqrt(2.0))
    w2 = support_weights([0.25, 0.25, 0.25, 0.25], [1, 1, 1, 1], cfg2)
    np.testing.assert_allclose(w2, 0.5 * (ERF1 + ERF2), rtol=1e-14)


def test_default_weights_are_one_mid_stance_zero_mid_swing_half_at_switches():
    w = support_weights([0.5, 0.5, 0.0, 1.0], [True, False, True, True])
    assert w[0] > 0.999 and w[1] < 1e-3
    np.testing.assert_allclose(w[2:], 0.5, atol=1e-9)
    w = support_weights([0.0, 1.0, 0.0, 1.0], [False, False, False, False])
    np.testing.assert_allclose(w, 0.5, atol=1e-9)


def test_all_feet_in_mid_stance_give_the_centroid():
    rng = np.random.default_rng(0)
    for _ in range(5):
        feet = SQUARE + rng.normal(scale=0.05, size=(4, 2))
        com, vertices = predictive_support_polygon(feet, np.full(4, 0.5), np.ones(4, bool))
        np.testing.assert_allclose(com, feet.mean(axis=0), atol=1e-12)
        # Φ ≈ 1 everywhere: the vertices sit (almost) on the feet.
        np.testing.assert_allclose(vertices, feet, atol=1e-3)


def test_sharp_weights_give_the_support_line_vertices():
    """σ = 0.05: Φ = 1 for mid-stance and ≈ 0 for mid-swing, so FR and HL are their own
    vertices and FL, HR sit at the midpoint of the FR–HL diagonal (eq. 13–14 by hand)."""
    cfg = SupportPolygonConfig(0.05, 0.05, 0.05, 0.05)
    com, v = predictive_support_polygon(TROT_FEET, np.full(4, 0.5), TROT_CONTACT, cfg)
    mid = 0.5 * (TROT_FEET[0] + TROT_FEET[3])
    np.testing.assert_allclose(v[0], TROT_FEET[0], atol=1e-8)
    np.testing.assert_allclose(v[3], TROT_FEET[3], atol=1e-8)
    np.testing.assert_allclose(v[1], mid, atol=1e-8)
    np.testing.assert_allclose(v[2], mid, atol=1e-8)
    np.testing.assert_allclose(com, mid, atol=1e-8)


def test_trot_target_moves_towards_the_next_support_diagonal():
    fr, fl, hr, hl = TROT_FEET
    dist_next, dist_now = [], []
    for phase in (0.5, 0.7, 0.85, 0.95, 0.999):
        # FR/HL near the end of stance, FL/HR near touchdown (same phase fraction).
        com, _ = predictive_support_polygon(TROT_FEET, np.full(4, phase), TROT_CONTACT)
        dist_next.append(_distance_to_line(com, fl, hr))
        dist_now.append(_distance_to_line(com, fr, hl))
    # Mid-stance: on the current support line; then steadily towards the FL–HR diagonal.
    assert dist_now[0] < 1e-3
    assert all(b < a for a, b in zip(dist_next, dist_next[1:], strict=False)), dist_next
    assert all(b > a for a, b in zip(dist_now, dist_now[1:], strict=False)), dist_now
    # At the switch both pairs weigh 0.5: halfway between the diagonals.
    assert abs(dist_next[-1] - dist_now[-1]) < 0.01 * dist_now[-1] + 1e-3


def test_target_is_continuous_through_contact_switches():
    feet = TROT_FEET
    # Stance → swing for FR/HL and swing → stance for FL/HR at the same instant.
    before, _ = predictive_support_polygon(feet, np.full(4, 1.0), TROT_CONTACT)
    after, _ = predictive_support_polygon(feet, np.zeros(4), ~TROT_CONTACT)
    np.testing.assert_allclose(after, before, atol=1e-9)
    # A whole trot cycle sampled finely: no jumps anywhere.
    period_steps = 2000
    com_prev = None
    max_step = 0.0
    for k in range(period_steps + 1):
        t = k / period_steps  # cycle fraction; each leg: 0.5 stance, 0.5 swing
        phase = np.empty(4)
        contact = np.empty(4, bool)
        for leg, offset in enumerate((0.0, 0.5, 0.5, 0.0)):
            u = (t + offset) % 1.0
            contact[leg] = u < 0.5
            phase[leg] = (u / 0.5) if u < 0.5 else (u - 0.5) / 0.5
        com, _ = predictive_support_polygon(feet, phase, contact)
        if com_prev is not None:
            max_step = max(max_step, float(np.linalg.norm(com - com_prev)))
        com_prev = com
    # Feet 0.1 m apart along x between the diagonals; 2000 samples per cycle: smooth motion
    # moves the target well under 1 mm per sample.
    assert max_step < 5e-4, max_step


def test_flight_phase_stays_defined():
    com, v = predictive_support_polygon(
        SQUARE, np.full(4, 0.5), np.zeros(4, bool), SupportPolygonConfig(0.01, 0.01, 0.01, 0.01)
    )
    assert np.all(np.isfinite(v))
    np.testing.assert_allclose(com, SQUARE.mean(axis=0), atol=1e-12)


def test_accepts_three_column_feet():
    feet3 = np.column_stack([TROT_FEET, [0.0, 0.1, -0.2, 0.3]])
    a, _ = predictive_support_polygon(feet3, np.full(4, 0.7), TROT_CONTACT)
    b, _ = predictive_support_polygon(TROT_FEET, np.full(4, 0.7), TROT_CONTACT)
    np.testing.assert_array_equal(a, b)


def test_bad_input_raises_value_error():
    with pytest.raises(ValueError, match="phase"):
        support_weights([0.5, 0.5, 1.5, 0.5], [1, 1, 1, 1])
    with pytest.raises(ValueError, match="phase"):
        support_weights([0.5, np.nan, 0.5, 0.5], [1, 1, 1, 1])
    with pytest.raises(ValueError, match="scheduled_contact"):
        support_weights([0.5] * 4, [1, 1, 1])
    with pytest.raises(ValueError, match="scheduled_contact"):
        support_weights([0.5] * 4, [1, 3, 1, 0])
    with pytest.raises(ValueError, match="foot_xy"):
        predictive_support_polygon(SQUARE[:3], [0.5] * 4, [1] * 4)
    with pytest.raises(ValueError, match="foot_xy"):
        predictive_support_polygon(np.full((4, 2), np.inf), [0.5] * 4, [1] * 4)
    with pytest.raises(ValueError, match="sigma_c0"):
        SupportPolygonConfig(sigma_c0=0.0)
