"""Input checks of the estimator's Python entry points (the compiled steps take checked
inputs): clear errors naming the bad value."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ----------------------------------------------------------------------------------------
# Input checks
# ----------------------------------------------------------------------------------------


def _as_array(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a float array of shape {shape}, got {value!r}") from exc
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}")
    return arr


@njit(cache=True)
def _first_bad(gyro, accel, p_rel, v_rel, trust, height, htrust):
    """0 when every input is finite and the weights lie in [0, 1]; else the culprit's code."""
    for k in range(3):
        if not math.isfinite(gyro[k]):
            return 1
    for k in range(3):
        if not math.isfinite(accel[k]):
            return 2
    for i in range(4):
        for k in range(3):
            if not math.isfinite(p_rel[i, k]):
                return 3
    for i in range(4):
        for k in range(3):
            if not math.isfinite(v_rel[i, k]):
                return 4
    for i in range(4):
        if not (trust[i] >= 0.0 and trust[i] <= 1.0):
            return 5
    for i in range(4):
        if not math.isfinite(height[i]):
            return 6
    for i in range(4):
        if not (htrust[i] >= 0.0 and htrust[i] <= 1.0):
            return 7
    return 0


@njit(cache=True)
def _finite3(v):
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


_BAD_NAMES = {
    1: ("gyro", "finite"),
    2: ("accel", "finite"),
    3: ("p_rel_body", "finite"),
    4: ("v_rel_body", "finite"),
    5: ("trust", "in [0, 1]"),
    6: ("contact_height", "finite"),
    7: ("height_trust", "in [0, 1]"),
}


def _raise_bad(code: int, values: dict) -> None:
    name, what = _BAD_NAMES[code]
    raise ValueError(f"{name} must be {what}, got {values[name]!r}")


def _check_all(gyro, accel, p_rel_body, v_rel_body, trust, contact_height, height_trust, default_height):
    g = _as_array(gyro, (3,), "gyro")
    a = _as_array(accel, (3,), "accel")
    pr = _as_array(p_rel_body, (4, 3), "p_rel_body")
    vr = _as_array(v_rel_body, (4, 3), "v_rel_body")
    tr = _as_array(trust, (4,), "trust")
    h = default_height if contact_height is None else _as_array(contact_height, (4,), "contact_height")
    ht = tr if height_trust is None else _as_array(height_trust, (4,), "height_trust")
    code = _first_bad(g, a, pr, vr, tr, h, ht)
    if code:
        _raise_bad(
            code,
            {
                "gyro": gyro,
                "accel": accel,
                "p_rel_body": p_rel_body,
                "v_rel_body": v_rel_body,
                "trust": trust,
                "contact_height": contact_height,
                "height_trust": height_trust,
            },
        )
    return g, a, pr, vr, tr, h, ht
