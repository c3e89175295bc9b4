"""Keyword values written as text: ``cheetah3 run --set KEY=VALUE`` and
``benchmarks/calibrate_tasks.py --set/--grid`` read them with the same rules.

=================================  ====================================================
text                               value
=================================  ====================================================
``true``, ``false``                ``True``, ``False`` (any case)
``none``, ``null``                 ``None``
``4``, ``-2``                      ``int``
``0.15``, ``1e3``, ``.5``          ``float`` (``nan`` and ``inf`` are refused: no task
                                   keyword takes them)
``60,120`` or ``60:120``           a tuple of values (a range (low, high), a list of belt
                                   speeds, ...); one separator kind per value; every
                                   element must be present (``1,,2`` is refused)
anything else                      the text itself (``bound``, ``stairs``)
=================================  ====================================================

Errors raise ``ValueError`` naming the text and what was expected; the command line turns
them into one line and exit code 2. Whether a value suits its keyword (a range, a number in
bounds, a known gait) is for the environment to say, which names the keyword.
"""

from __future__ import annotations

import math
import re

__all__ = ["parse_value", "parse_setting", "parse_numbers", "parse_grid"]

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_BOOLS = {"true": True, "false": False}
_NONES = ("none", "null")


def _parse_number(text: str) -> int | float | None:
    """An int or a finite float, or None when ``text`` is not a number."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        v = float(text)
    except ValueError:
        return None
    if not math.isfinite(v):
        raise ValueError(f"{text!r}: expected a finite number")
    return v


def _parse_scalar(text: str, whole: str):
    t = text.strip()
    if not t:
        raise ValueError(f"{whole!r}: empty element: expected a value between the separators")
    low = t.lower()
    if low in _BOOLS:
        return _BOOLS[low]
    if low in _NONES:
        return None
    n = _parse_number(t)
    return t if n is None else n


def parse_value(text: str):
    """The value that ``text`` stands for (module docstring)."""
    if not isinstance(text, str):
        raise ValueError(f"{text!r}: expected text")
    t = text.strip()
    if not t:
        raise ValueError(f"{text!r}: expected a value (empty text)")
    has_comma, has_colon = "," in t, ":" in t
    if has_comma and has_colon:
        raise ValueError(f"{text!r}: expected one separator kind in a tuple (',' or ':'), not both")
    if has_comma or has_colon:
        return tuple(_parse_scalar(p, text) for p in t.split("," if has_comma else ":"))
    return _parse_scalar(t, text)


def parse_setting(text: str) -> tuple[str, object]:
    """``"rise=0.15"`` → ``("rise", 0.15)``. Dashes in the key read as underscores
    (``hold-s=2`` → ``hold_s``)."""
    if "=" not in text:
        raise ValueError(f"{text!r}: expected KEY=VALUE, e.g. rise=0.15")
    key, value = text.split("=", 1)
    key = key.strip().replace("-", "_")
    if not _KEY.match(key):
        raise ValueError(f"{text!r}: expected KEY=VALUE with a keyword name as KEY, e.g. rise=0.15")
    return key, parse_value(value)


def parse_grid(text: str) -> tuple[str, list]:
    """``"strength=60:120,100:200"`` → ``("strength", [(60, 120), (100, 200)])``: commas
    separate the values, so a tuple inside a grid is written with colons."""
    if "=" not in text:
        raise ValueError(f"{text!r}: expected KEY=V1,V2,..., e.g. steps=4,6")
    key, values = text.split("=", 1)
    key = key.strip().replace("-", "_")
    if not _KEY.match(key):
        raise ValueError(f"{text!r}: expected KEY=V1,V2,... with a keyword name as KEY")
    out = []
    for part in values.split(","):
        if not part.strip():
            raise ValueError(f"{text!r}: empty element: expected a value between the commas")
        out.append(parse_value(part))
    return key, out


def parse_numbers(
    text: str, name: str, *, min_count: int = 1, max_count: int | None = None
) -> tuple[float, ...]:
    """``"0.5,1.0,1.5"`` (or with ``:``) → ``(0.5, 1.0, 1.5)``: finite numbers, for an
    option ``name`` such as ``--speeds``."""
    what = f"{min_count}" if max_count == min_count else f"{min_count} or more"
    if max_count is not None and max_count != min_count:
        what = f"{min_count} to {max_count}"
    expected = f"expected {what} comma-separated numbers"
    try:
        value = parse_value(text)
    except ValueError as exc:
        raise ValueError(f"{name} {exc}") from None
    items = value if isinstance(value, tuple) else (value,)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
        raise ValueError(f"{name} {text!r}: {expected}")
    if len(items) < min_count or (max_count is not None and len(items) > max_count):
        raise ValueError(f"{name} {text!r}: {expected}, got {len(items)}")
    return tuple(float(v) for v in items)
