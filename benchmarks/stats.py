"""Interval estimates and paired tests for the closed-loop benchmark.

* :func:`wilson_interval` -- Wilson score interval of a binomial rate (collision rate).
* :func:`mcnemar_exact` -- two-sided exact McNemar p-value for paired binary outcomes
  (the same seeds run with ``controlled`` and with ``random`` predictions).
* :func:`mean_interval` -- mean with a Student-t 95 % interval.
* :func:`percentile` -- a percentile that ignores NaN and keeps ``inf`` (min TTC may be inf).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats as sps

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (low, high) of ``successes`` out of ``n``; (nan, nan) for n = 0."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} outside [0, n={n}]")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # at 0/n and n/n the bound is exactly 0 or 1; float rounding would leave it just off
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p for discordant counts b (only A event) and c (only B event)."""
    n = b + c
    if n == 0:
        return 1.0
    # under H0 each discordant pair goes either way with probability 1/2
    p = 2.0 * sps.binom.cdf(min(b, c), n, 0.5)
    return float(min(1.0, p))


def paired_counts(a: Sequence[bool], b: Sequence[bool]) -> tuple[int, int]:
    """Discordant counts (a and not b, b and not a) of two paired binary sequences."""
    if len(a) != len(b):
        raise ValueError(f"paired sequences differ in length: {len(a)} vs {len(b)}")
    only_a = sum(1 for x, y in zip(a, b) if x and not y)
    only_b = sum(1 for x, y in zip(a, b) if y and not x)
    return only_a, only_b


def mean_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high) with a Student-t interval over the finite values; NaNs if none."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if x.size == 1:
        return (m, math.nan, math.nan)
    half = float(sps.t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return (m, m - half, m + half)


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) over non-NaN values (inf kept); NaN if none."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return math.nan
    if np.isinf(x).any():
        # linear interpolation turns inf - inf into NaN; take the order statistic below
        return float(np.percentile(x, q, method="lower"))
    return float(np.percentile(x, q))
