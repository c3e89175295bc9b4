"""Tests of the ground-plane fit and posture adjustment (paper eq. 16–18)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cheetah3_gym.controllers.posture import (
    fit_ground_plane,
    fit_ground_plane_trusted,
    plane_height,
    plane_normal,
    plane_posture,
    plane_posture_trusted,
)

FEET_XY = np.array([[0.3, -0.17], [0.3, 0.17], [-0.3, -0.17], [-0.3, 0.17]])


def _points_on(a, xy):
    return np.column_stack([xy, a[0] + a[1] * xy[:, 0] + a[2] * xy[:, 1]])


def _rot_zyx(yaw, pitch, roll):
    cz, sz = math.cos(yaw), math.sin(yaw)
    cy, sy = math.cos(pitch), math.sin(pitch)
    cx, sx = math.cos(roll), math.sin(roll)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


def test_four_points_on_a_plane_recover_it():
    rng = np.random.default_rng(0)
    for offset in (np.zeros(2), np.array([120.0, -75.0])):  # also far from the origin
        for _ in range(5):
            a = rng.normal(size=3) * [0.5, 0.3, 0.3]
            xy = FEET_XY + offset + rng.normal(scale=0.05, size=(4, 2))
            np.testing.assert_allclose(fit_ground_plane(_points_on(a, xy)), a, atol=1e-9)


def test_matches_the_papers_pseudoinverse_formula_on_noisy_footholds():
    rng = np.random.default_rng(1)
    for _ in range(10):
        p = np.column_stack([FEET_XY + rng.normal(scale=0.05, size=(4, 2)), rng.normal(scale=0.05, size=4)])
        W = np.column_stack([np.ones(4), p[:, 0], p[:, 1]])
        a_paper = np.linalg.pinv(W.T @ W) @ W.T @ p[:, 2]  # eq. (17)–(18)
        np.testing.assert_allclose(fit_ground_plane(p), a_paper, atol=1e-12)


def test_degenerate_footholds_give_finite_planes():
    # Collinear along x with a slope of 0.5: that slope is recovered, none across the line.
    line = np.array([[0.0, 0.2, 0.0], [0.2, 0.2, 0.1], [0.4, 0.2, 0.2], [0.6, 0.2, 0.3]])
    a = fit_ground_plane(line)
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, [0.0, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(plane_height(a, line[:, 0], line[:, 1]), line[:, 2], atol=1e-12)
    # All four at the same point: the horizontal plane through it.
    np.testing.assert_allclose(fit_ground_plane(np.tile([1.0, 2.0, 0.3], (4, 1))), [0.3, 0, 0], atol=1e-15)
    # Two pairs of near-duplicates (0.01 mm apart) with 1 cm height noise: no huge slope.
    p = np.array([[0.3, 0.0, 0.00], [0.3, 1e-5, 0.01], [-0.3, 0.0, 0.0], [-0.3, 1e-5, -0.01]])
    a = fit_ground_plane(p)
    assert np.all(np.isfinite(a)) and abs(a[2]) < 1e-9
    # A single foothold works too.
    np.testing.assert_allclose(fit_ground_plane([[0.0, 0.0, 0.2]]), [0.2, 0, 0])


def test_slope_in_x_pitches_nose_up_at_yaw_zero_and_rolls_at_yaw_90():
    a = np.array([0.0, 0.3, 0.0])  # rises 0.3 per m in x (16.7°)
    roll, pitch = plane_posture(a, 0.0)
    assert abs(roll) < 1e-15
    assert pitch == pytest.approx(-math.atan(0.3), abs=1e-14)  # negative = nose up
    roll, pitch = plane_posture(a, math.pi / 2)
    assert roll == pytest.approx(-math.atan(0.3), abs=1e-14)  # right side (+x) up
    assert abs(pitch) < 1e-14
    roll, pitch = plane_posture(a, math.pi)  # heading downhill
    assert pitch == pytest.approx(math.atan(0.3), abs=1e-14) and abs(roll) < 1e-14
    # The nose really goes up: body x axis climbs along the slope.
    R = _rot_zyx(0.0, *plane_posture(a, 0.0)[::-1])
    assert R[2, 0] == pytest.approx(0.3 / math.hypot(1.0, 0.3))


def test_posture_aligns_the_body_with_any_plane_and_keeps_the_heading():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a = rng.normal(size=3) * [1.0, 0.4, 0.4]
        yaw = rng.uniform(-math.pi, math.pi)
        roll, pitch = plane_posture(a, yaw)
        R = _rot_zyx(yaw, pitch, roll)
        np.testing.assert_allclose(R[:, 2], plane_normal(a), atol=1e-12)
        # Body x lies in the plane and points along the heading when seen from above.
        assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(yaw, abs=1e-12)


def test_plane_height_known_answers_and_broadcasting():
    a = [0.1, 0.2, -0.5]
    assert plane_height(a, 1.0, 2.0) == pytest.approx(0.1 + 0.2 - 1.0)
    z = plane_height(a, np.array([0.0, 1.0]), 0.0)
    np.testing.assert_allclose(z, [0.1, 0.3])
    np.testing.assert_allclose(plane_normal([0, 0, 0]), [0, 0, 1])


def test_bad_input_raises_value_error():
    with pytest.raises(ValueError, match="footholds"):
        fit_ground_plane(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="footholds"):
        fit_ground_plane([[0, 0, np.nan]] * 4)
    with pytest.raises(ValueError, match="a has shape"):
        plane_posture([0.0, 0.1], 0.0)
    with pytest.raises(ValueError, match="yaw"):
        plane_posture([0.0, 0.1, 0.0], float("nan"))
    with pytest.raises(ValueError, match="a = "):
        plane_height([0.0, np.inf, 0.0], 0.0, 0.0)


def test_the_trusted_fit_and_posture_equal_the_checked_ones_bit_for_bit():
    """The controller's unchecked calls give the checked functions' numbers to the bit."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        feet = np.column_stack([rng.uniform(-50, 50, (4, 2)), rng.normal(0.0, 0.3, 4)])
        a = fit_ground_plane_trusted(feet)
        assert np.array_equal(a, fit_ground_plane(feet))
        yaw = float(rng.uniform(-7.0, 7.0))
        a1, a2 = a[1:].tolist()
        assert plane_posture_trusted(a1, a2, yaw) == plane_posture(a, yaw)


def test_the_trusted_fit_of_non_finite_footholds_raises_the_checked_error():
    feet = np.zeros((4, 3))
    feet[2, 1] = math.nan
    with pytest.raises(ValueError, match=r"(?s)footholds = .*: expected finite values"):
        fit_ground_plane_trusted(feet)


def test_the_trusted_posture_takes_the_unit_normal_of_plane_normal_to_the_bit():
    """``plane_posture_trusted`` spells out the unit normal's arithmetic: over random
    slopes of many scales and yaws it gives the angles of the normal that ``plane_normal``
    (``np.linalg.norm``) gives, bit for bit."""
    rng = np.random.default_rng(5)
    for _ in range(3000):
        a1, a2 = (rng.normal(size=2) * 10.0 ** rng.uniform(-8.0, 1.0)).tolist()
        yaw = float(rng.uniform(-7.0, 7.0))
        n = plane_normal([0.0, a1, a2])
        c, s = math.cos(yaw), math.sin(yaw)
        nx, ny = c * n[0] + s * n[1], -s * n[0] + c * n[1]
        expected = (math.atan2(-ny, math.hypot(nx, n[2])), math.atan2(nx, n[2]))
        assert plane_posture_trusted(a1, a2, yaw) == expected
