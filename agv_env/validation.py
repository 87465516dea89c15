"""Checks of user-given values, one error format everywhere: ``{name} must be {what}, got
{value!r}`` (and ``unknown {name} {value!r}; valid choices: ...`` for a choice), raised as
``ValueError`` before anything is built.

>>> positive("horizon", 20)
20.0
>>> positive("horizon", -1.0)
Traceback (most recent call last):
ValueError: horizon must be a finite number > 0, got -1.0
>>> choice("action_mode", "torque", ("voltage", "setpoint", "ideal"))
Traceback (most recent call last):
ValueError: unknown action_mode 'torque'; valid choices: voltage, setpoint, ideal
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = ["choice", "finite", "integer", "nonnegative", "positive"]


def _number(value: Any) -> float:
    """``value`` as a float, NaN for anything that is not a real number (bools included)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return math.nan
    return float(value)


def _check(name: str, value: Any, ok: Any, what: str, unit: str) -> float:
    out = _number(value)
    if not (math.isfinite(out) and ok(out)):
        raise ValueError(f"{name} must be {what}{' ' + unit if unit else ''}, got {value!r}")
    return out


def finite(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float; it must be a finite number (not a bool)."""
    return _check(name, value, lambda v: True, "a finite number", unit)


def positive(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float; it must be a finite number > 0 (``unit`` is named in the error)."""
    return _check(name, value, lambda v: v > 0, "a finite number > 0", unit)


def nonnegative(name: str, value: Any, unit: str = "") -> float:
    """``value`` as a float; it must be a finite number >= 0."""
    return _check(name, value, lambda v: v >= 0, "a finite number >= 0", unit)


def integer(name: str, value: Any, low: int, high: int | None = None) -> int:
    """``value`` as an int; it must be an integer (not a bool) in ``[low, high]``."""
    ok = not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= low \
        and (high is None or value <= high)
    if not ok:
        what = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


def choice(name: str, value: Any, valid: Iterable[str]) -> str:
    """``value``; it must be one of ``valid``."""
    options = tuple(valid)
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"unknown {name} {value!r}; valid choices: {', '.join(options)}")
    return value
