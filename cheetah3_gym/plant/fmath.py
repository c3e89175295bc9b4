"""Floating-point helpers for compiled kernels that must give the same bits as Python."""

from __future__ import annotations

import math

from numba import njit

_DBL_MIN = 2.2250738585072014e-308


@njit(cache=True)
def hypot2(a, b):
    """``math.hypot(a, b)`` exactly as CPython 3.11 computes it (its ``vector_norm``:
    scaling, Dekker splitting and a compensated sum, then one Newton correction), so that
    compiled code gives the same bits as the Python it replaces. Numba's own ``math.hypot``
    calls the C library's, which differs in the last bit about once in a thousand pairs
    (``tests/plant/test_fmath.py``)."""
    x0 = abs(a)
    x1 = abs(b)
    mx = x0 if x0 > x1 else x1
    if math.isinf(x0) or math.isinf(x1):
        return math.inf
    if math.isnan(x0) or math.isnan(x1):
        return math.nan
    if mx == 0.0:
        return mx
    _, e = math.frexp(mx)
    if e < -1023:
        return _DBL_MIN * hypot2(a / _DBL_MIN, b / _DBL_MIN)
    scale = math.ldexp(1.0, -e)
    T27 = 134217729.0
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    frac3 = 0.0
    for i in range(2):
        x = x0 if i == 0 else x1
        x *= scale
        t = x * T27
        hi = t - (t - x)
        lo = x - hi
        x = hi * hi
        oldcsum = csum
        csum += x
        frac1 += (oldcsum - csum) + x
        x = 2.0 * hi * lo
        oldcsum = csum
        csum += x
        frac2 += (oldcsum - csum) + x
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    x = h
    t = x * T27
    hi = t - (t - x)
    lo = x - hi
    x = -hi * hi
    oldcsum = csum
    csum += x
    frac1 += (oldcsum - csum) + x
    x = -2.0 * hi * lo
    oldcsum = csum
    csum += x
    frac2 += (oldcsum - csum) + x
    x = -lo * lo
    oldcsum = csum
    csum += x
    frac3 += (oldcsum - csum) + x
    x = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + x / (2.0 * h)) / scale
