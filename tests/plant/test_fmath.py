"""The compiled hypot gives Python's bits (the controller's compiled command filter and the
episode recorder rely on it to reproduce the Python forms they replaced)."""

import math

import numpy as np

from cheetah3_gym.plant.fmath import hypot2


def test_hypot2_equals_pythons_math_hypot_to_the_bit():
    rng = np.random.default_rng(0)
    n = 100_000
    xs = rng.standard_normal(n) * 10.0 ** rng.integers(-8, 4, n)
    ys = rng.standard_normal(n) * 10.0 ** rng.integers(-8, 4, n)
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        assert hypot2(x, y) == math.hypot(x, y), (x, y)


def test_hypot2_edge_cases():
    for x, y in [(0.0, 0.0), (-0.0, 5.0), (3.0, -4.0), (1e-310, 1e-311), (5e-324, 0.0), (1e308, 1e308)]:
        assert hypot2(x, y) == math.hypot(x, y)
    assert hypot2(math.inf, math.nan) == math.inf
    assert math.isnan(hypot2(1.0, math.nan))
