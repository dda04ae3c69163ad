"""Checks of a single value, written once: the config schema and the losses both call them
(plain Python: no torch, no Hydra)."""

from __future__ import annotations

import math


def check_integer(value, what: str, low: int = 1) -> None:
    """``value`` is an integer (not a bool) ``>= low``; else a ValueError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{what} must be an integer >= {low}, got {value!r}")


def check_number(value, what: str, *, low=None, high=None, strict_low=False) -> None:
    """``value`` is a finite number (not a bool) in ``[low, high]`` (``(low, high]`` with
    ``strict_low``); else a ValueError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    if low is not None and (value < low or (strict_low and value == low)):
        raise ValueError(f"{what} must be {'>' if strict_low else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ValueError(f"{what} must be <= {high}, got {value!r}")


def check_coefficient(value, what: str) -> None:
    """A loss coefficient (c2, c3, c_int) is a finite number >= 0."""
    check_number(value, what, low=0)
