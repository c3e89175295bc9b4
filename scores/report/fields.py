"""What every part of the report reads of a checked card (its name, split, kind, probability
of improvement) and a submitter's text made safe to show (:func:`_clean`)."""

from __future__ import annotations

import math
import re
from typing import Any

from cheetah3_gym.scores.card import PUBLIC_SPLIT
from cheetah3_gym.scores.entries import MIN_RECIPE_RUNS
from cheetah3_gym.scores.safety import clean_text

_SURROGATE = re.compile("[\ud800-\udfff]")


def _clean(text: Any) -> str:
    """A submitter's text made safe to show: a string (lone surrogates replaced) without
    control characters, on one line."""
    s = text if isinstance(text, str) else str(text)
    return clean_text(_SURROGATE.sub("\ufffd", s))


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _finite(x, default: float = -math.inf) -> float:
    return float(x) if _number(x) and math.isfinite(x) else default


def _name(c: dict) -> str:
    return (c.get("submission") or {}).get("name") or c["entry"]["name"]


def _split(c: dict) -> dict:
    return c.get("split") or PUBLIC_SPLIT


def _private(c: dict) -> bool:
    return _split(c).get("kind") == "private"


def _recipe(c: dict) -> bool:
    return c["entry"].get("kind") == "recipe" and int(c.get("n_runs", 1)) >= MIN_RECIPE_RUNS


def _poi(c: dict, task: str | None = None) -> dict | None:
    board = c.get("board")
    if board is not None:
        return board["probability_of_improvement"] if task is None else board["tasks"][task]
    src = c["overall"] if task is None else c["tasks"][task]
    return src.get("probability_of_improvement")
