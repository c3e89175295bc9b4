"""Checks of the environments' keywords, shared by every task: each raises ``ValueError``
naming the keyword, the bad value and what was expected, and returns the value in its
canonical form (a float, a pair of floats).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["check_bool", "check_choice", "check_number", "check_range", "is_real", "short_repr"]


def is_real(value) -> bool:
    """A real number: Python or numpy int or float, not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def check_choice(name: str, value, choices) -> None:
    """``value`` must be one of ``choices`` (names, or None)."""
    if not ((value is None or isinstance(value, str)) and value in choices):
        raise ValueError(f"{name} = {value!r}: expected one of {list(choices)}")


def check_bool(name: str, value) -> bool:
    """``value`` must be ``True`` or ``False`` (not 0, 1 or a string)."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} = {value!r}: expected True or False")
    return value


def check_number(
    name: str, value, lo: float | None = None, hi: float | None = None, lo_open: bool = False
) -> float:
    """``value`` as a float: a finite real number in [lo, hi] (``lo_open``: (lo, hi])."""
    if not is_real(value) or not math.isfinite(value):
        raise ValueError(f"{name} = {value!r}: expected a finite number")
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v <= lo)):
        raise ValueError(f"{name} = {value!r}: expected a number {'>' if lo_open else '>='} {lo}")
    if hi is not None and v > hi:
        raise ValueError(f"{name} = {value!r}: expected a number <= {hi}")
    return v


def check_range(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    """``value`` as ``(low, high)``: two real numbers with lo <= low <= high <= hi."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} = {value!r}: expected (low, high), two numbers")
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"{name} = {value!r}: expected (low, high), two numbers") from None
    if len(items) != 2 or not all(is_real(x) for x in items):
        raise ValueError(f"{name} = {value!r}: expected (low, high), two numbers")
    a, b = float(items[0]), float(items[1])
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise ValueError(f"{name} = {value!r}: expected (low, high) with {lo} <= low <= high <= {hi}")
    return a, b


def short_repr(value, limit: int = 80) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters (for error messages)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
