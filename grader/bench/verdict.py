"""A floor's cell in bench.md: the measured number rounded towards the verdict, so the shown number never
contradicts it (4.97 against ">= 5" is shown 4.9, not 5.0, next to "missed")."""

from __future__ import annotations

import math


def shown(value: float, *, at_most: bool, digits: int) -> str:
    """`value` with `digits` decimals, rounded up for an "at most" floor and down for an "at least" one."""
    scale = 10 ** digits
    rounded = (math.ceil if at_most else math.floor)(round(value * scale, 6)) / scale
    return f"{rounded:.{digits}f}"


def word(met: bool) -> str:
    """A floor's verdict as bench.md writes it."""
    return "met" if met else "**missed**"


def verdict(value: float, target: float, *, at_most: bool) -> str:
    return word(value <= target if at_most else value >= target)
