"""Input checks shared by every entry point: numbers and numeric arrays, each failure one InputError line.

``name`` is what the message calls the value (``"EgoState.speed"``, ``"highway: option density"``).
"""

from __future__ import annotations

import math
import operator
from numbers import Real

import numpy as np

from common.errors import InputError

COORD_LIMIT = 1e8  # m: a world coordinate beyond this is garbage (real map frames reach ~1e7 m)
SPEED_LIMIT = 100.0  # m/s: faster than any road vehicle


def number(value, name: str, low: float = -math.inf, high: float = math.inf, *, above: bool = False) -> float:
    """``value`` as a float: a real number, finite, in [low, high] (``above``: strictly greater than low)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InputError(f"{name}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise InputError(f"{name}: must be finite, got {value!r}")
    if x < low or (above and x == low):
        raise InputError(f"{name}: must be {'>' if above else '>='} {low:g}, got {value!r}")
    if x > high:
        raise InputError(f"{name}: must be <= {high:g}, got {value!r}")
    return x


def integer(value, name: str, low: int = 0, high: int | None = None) -> int:
    """``value`` as an int (an integral number, not a bool), in [low, high]."""
    if isinstance(value, bool):
        raise InputError(f"{name}: expected an integer, got {value!r}")
    try:
        i = operator.index(value)
    except TypeError:
        if isinstance(value, Real) and math.isfinite(value) and float(value) == int(value):
            i = int(value)
        else:
            raise InputError(f"{name}: expected an integer, got {value!r}") from None
    if i < low or (high is not None and i > high):
        raise InputError(f"{name}: must be an integer in [{low}, {'inf' if high is None else high}], got {value!r}")
    return i


def float_array(value, name: str) -> np.ndarray:
    """``value`` as a float64 array (NaN kept: the caller decides); InputError if it is not numeric."""
    if value is None:
        raise InputError(f"{name}: expected a numeric array, got None")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a numeric array, got {type(value).__name__}") from None
    return arr


def within(arr: np.ndarray, limit: float) -> np.ndarray:
    """Elementwise: finite and |x| <= limit."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(arr) & (np.abs(arr) <= limit)
