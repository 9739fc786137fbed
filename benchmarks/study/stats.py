"""Interval estimates and paired tests for the closed-loop benchmark.

* :func:`wilson_interval` -- Wilson score interval of a binomial rate (collision rate).
* :func:`mcnemar_exact` -- two-sided exact McNemar p-value for paired binary outcomes
  (the same seeds run with ``controlled`` and with ``random`` predictions).
* :func:`paired_difference_interval` -- Newcombe's score interval of a paired rate difference.
* :func:`mcnemar_pairs_needed`, :func:`mcnemar_detectable` -- Connor's (1987) sample size of the
  paired comparison, and its inverse: the smallest difference detectable at n pairs;
  :func:`mcnemar_power_exact` -- the exact test's power by enumeration (to check them).
* :func:`holm` -- Holm's step-down adjustment of a family of p-values (many comparisons at once).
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


def paired_difference_interval(only_a: int, only_b: int, n: int, both: int = 0,
                               z: float = Z95) -> tuple[float, float]:
    """95 % interval of rate(A) - rate(B) over ``n`` pairs (Newcombe 1998, method 10).

    ``only_a`` / ``only_b``: the discordant pairs, ``both``: pairs with the event under both.
    Each marginal rate gets its Wilson interval; their correlation over the pairs narrows the
    difference's interval. (nan, nan) for n = 0.
    """
    neither = n - both - only_a - only_b
    if n <= 0:
        return (math.nan, math.nan)
    if min(only_a, only_b, both, neither) < 0:
        raise ValueError(f"pair counts do not add up: both={both} only_a={only_a} only_b={only_b} n={n}")
    a_events, b_events = both + only_a, both + only_b
    p1, p2 = a_events / n, b_events / n
    l1, u1 = wilson_interval(a_events, n, z)
    l2, u2 = wilson_interval(b_events, n, z)
    margins = a_events * (n - a_events) * b_events * (n - b_events)
    phi = (both * neither - only_a * only_b) / math.sqrt(margins) if margins > 0 else 0.0
    d = p1 - p2
    low = d - math.sqrt(max((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2, 0.0))
    high = d + math.sqrt(max((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2, 0.0))
    return (max(-1.0, low), min(1.0, high))


def _z(q: float) -> float:
    return float(sps.norm.ppf(q))


def mcnemar_pairs_needed(discordance: float, difference: float, power: float = 0.8, alpha: float = 0.05) -> int:
    """Pairs for a two-sided McNemar test to detect a rate ``difference`` (= p10 - p01) at ``power``.

    ``discordance`` = p10 + p01, the share of pairs whose outcomes differ (Connor 1987:
    n = (z_{1-a/2} sqrt(psi) + z_{power} sqrt(psi - delta^2))^2 / delta^2).
    """
    psi, delta = float(discordance), abs(float(difference))
    if not 0 < delta <= psi <= 1:
        raise ValueError(f"need 0 < |difference| <= discordance <= 1, got {difference}, {discordance}")
    n = (_z(1 - alpha / 2) * math.sqrt(psi) + _z(power) * math.sqrt(psi - delta * delta)) ** 2 / (delta * delta)
    return math.ceil(n - 1e-9)


def mcnemar_detectable(n: int, discordance: float, power: float = 0.8, alpha: float = 0.05) -> float:
    """The smallest rate difference that ``n`` pairs detect at ``power`` (Connor's formula solved for delta).

    A difference can be no larger than the discordance it comes with, so a candidate delta above
    the observed ``discordance`` is sized at discordance = delta (every discordant pair one way).
    NaN when not even delta = 1 is detectable.
    """
    psi = float(discordance)
    if n <= 0 or not 0 <= psi <= 1:
        return math.nan

    def needed(delta: float) -> int:
        return mcnemar_pairs_needed(max(psi, delta), delta, power, alpha)

    if needed(1.0) > n:
        return math.nan
    lo, hi = 1e-9, 1.0
    for _ in range(60):  # the pairs needed fall as delta grows: bisect
        mid = 0.5 * (lo + hi)
        if needed(mid) > n:
            lo = mid
        else:
            hi = mid
    return hi


def mcnemar_power_exact(n: int, p10: float, p01: float, alpha: float = 0.05) -> float:
    """Power of the exact two-sided McNemar test (:func:`mcnemar_exact`) at ``n`` pairs, by enumeration."""
    psi = p10 + p01
    if psi <= 0:
        return 0.0
    total = 0.0
    for d in range(1, n + 1):
        pd = sps.binom.pmf(d, n, psi)
        if pd < 1e-15:
            continue
        b = np.arange(d + 1)
        p_values = np.minimum(1.0, 2.0 * sps.binom.cdf(np.minimum(b, d - b), d, 0.5))
        total += pd * float(sps.binom.pmf(b, d, p10 / psi)[p_values <= alpha].sum())
    return total


def holm(p_values: Sequence[float | None]) -> list[float | None]:
    """Holm-adjusted p-values, in the given order (None stays None and is not counted in the family)."""
    idx = sorted((i for i, p in enumerate(p_values) if p is not None), key=lambda i: p_values[i])
    m, out, running = len(idx), list(p_values), 0.0
    for rank, i in enumerate(idx):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        out[i] = running
    return out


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
