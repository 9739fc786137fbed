"""How the study's reports write numbers: one formatter each for a value, a fraction, percentage points and
a p-value, shared by ``results.md`` and the generated docs pages. ``None`` is written as an en dash."""

from __future__ import annotations

DASH = "–"


def num(x: float | None, nd: int = 3, sign: bool = False) -> str:
    """``x`` with ``nd`` decimals (and its sign with ``sign``)."""
    if x is None:
        return DASH
    return f"{x:+.{nd}f}" if sign else f"{x:.{nd}f}"


def pct(x: float | None) -> str:
    """A fraction as a percentage: 0.0391 -> ``3.9 %``."""
    return DASH if x is None else f"{100 * x:.1f} %"


def pts(x: float | None) -> str:
    """A difference of fractions as signed percentage points: -0.0251 -> ``-2.5``."""
    return DASH if x is None else f"{100 * x:+.1f}"


def p_value(p: float | None) -> str:
    """A p-value with three decimals, or ``< 0.001``."""
    if p is None:
        return DASH
    return f"{p:.3f}" if p >= 0.001 else "< 0.001"
