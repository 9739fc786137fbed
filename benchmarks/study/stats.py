"""Interval estimates and paired tests for the closed-loop benchmark and the branched study.

Rates and paired binary endpoints (at-fault collision per episode or branch):

* :func:`wilson_interval` -- Wilson score interval of a binomial rate (statsmodels).
* :func:`mcnemar_exact` -- two-sided exact McNemar p of paired binary outcomes (statsmodels).
* :func:`paired_difference_interval` -- Newcombe's score interval of a paired rate difference.
* :func:`paired_binary` -- one paired comparison: rates, difference, Newcombe interval, exact p.
* :func:`stratified_paired_binary` -- the same pooled over strata (scenarios).
* :func:`mcnemar_pairs_needed`, :func:`mcnemar_detectable` -- Connor's (1987) sample size of the
  paired comparison (statsmodels' normal power), and its inverse: the smallest difference that
  n pairs detect; :func:`mcnemar_power_exact` -- the exact test's power by enumeration.
* :func:`holm` -- Holm's step-down adjustment of a family of p-values (statsmodels).

Continuous endpoints:

* :func:`mean_interval` -- mean with a Student-t 95 % interval.
* :func:`paired_continuous` -- a paired continuous endpoint (TIT, speed): Wilcoxon signed-rank p
  and a seeded bootstrap interval of the mean paired difference (scipy).
* :func:`rate_at_speed` -- a rate interpolated at a target mean speed between (speed, rate)
  cells, with a seeded bootstrap interval (safety at equal caution).
* :func:`percentile` -- a percentile that ignores NaN and keeps ``inf`` (min TTC may be inf).

The ``dict`` results hold plain floats, ints and None (for NaN / inf): they go to JSON as they are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from scipy import stats as sps
from statsmodels.stats.contingency_tables import mcnemar as _sm_mcnemar
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.power import normal_sample_size_one_tail
from statsmodels.stats.proportion import proportion_confint

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def _json(x: float | None) -> float | None:
    """A plain float, or None for None / NaN / inf (JSON has neither)."""
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def _z_of(level: float) -> float:
    """The two-sided normal quantile of a confidence ``level`` (0.95 -> 1.96)."""
    if not 0 < level < 1:
        raise ValueError(f"level={level} outside (0, 1)")
    return float(sps.norm.isf((1 - level) / 2))


def wilson_interval(successes: float, n: float, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (low, high) of ``successes`` out of ``n``; (nan, nan) for n = 0.

    Counts may be expected (fractional) counts, as in :func:`benchmarks.study.sequential.pairs_for_half_width`.
    """
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= successes <= n:
        raise ValueError(f"successes={successes} outside [0, n={n}]")
    lo, hi = proportion_confint(successes, n, alpha=2 * float(sps.norm.sf(z)), method="wilson")
    # at 0/n and n/n the bound is exactly 0 or 1; float rounding would leave it just off
    lo = 0.0 if successes == 0 else max(0.0, float(lo))
    hi = 1.0 if successes == n else min(1.0, float(hi))
    return (lo, hi)


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p for discordant counts b (only A event) and c (only B event).

    Under H0 each discordant pair goes either way with probability 1/2: the binomial test of b
    out of b + c (statsmodels' ``mcnemar(exact=True)``, = ``scipy.stats.binomtest(b, b + c)``).
    """
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    if b + c == 0:
        return 1.0
    return float(min(1.0, _sm_mcnemar([[0, b], [c, 0]], exact=True).pvalue))


def paired_counts(a: Sequence[bool], b: Sequence[bool]) -> tuple[int, int]:
    """Discordant counts (a and not b, b and not a) of two paired binary sequences."""
    if len(a) != len(b):
        raise ValueError(f"paired sequences differ in length: {len(a)} vs {len(b)}")
    only_a = sum(1 for x, y in zip(a, b) if x and not y)
    only_b = sum(1 for x, y in zip(a, b) if y and not x)
    return only_a, only_b


def paired_difference_interval(only_a: float, only_b: float, n: float, both: float = 0,
                               z: float = Z95) -> tuple[float, float]:
    """95 % interval of rate(A) - rate(B) over ``n`` pairs (Newcombe 1998, method 10).

    ``only_a`` / ``only_b``: the discordant pairs, ``both``: pairs with the event under both.
    Each marginal rate gets its Wilson interval; their correlation over the pairs narrows the
    difference's interval. The correlation phi = (AD - BC) / sqrt(margins) is continuity-corrected
    as in the paper, AD - BC -> max(AD - BC - n/2, 0) when positive, which reproduces its table.
    (nan, nan) for n = 0.

    Written here by hand: statsmodels gives Newcombe's interval for independent samples
    (``confint_proportions_2indep(method="newcomb")``) but not the paired one; the Wilson
    intervals inside come from statsmodels.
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
    cross = both * neither - only_a * only_b
    if cross > 0:  # Newcombe's continuity correction of a positive correlation
        cross = max(cross - n / 2, 0.0)
    phi = cross / math.sqrt(margins) if margins > 0 else 0.0
    d = p1 - p2
    low = d - math.sqrt(max((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2, 0.0))
    high = d + math.sqrt(max((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2, 0.0))
    return (max(-1.0, low), min(1.0, high))


def _table(a: Sequence[bool], b: Sequence[bool]) -> dict:
    """The paired 2x2 counts of two binary sequences."""
    if len(a) != len(b):
        raise ValueError(f"paired sequences differ in length: {len(a)} vs {len(b)}")
    only_a, only_b = paired_counts(a, b)
    both = sum(1 for x, y in zip(a, b) if x and y)
    return {"n_pairs": len(a), "both": both, "only_a": only_a, "only_b": only_b}


def _from_table(t: dict, level: float) -> dict:
    """Rates, difference, Newcombe interval and exact McNemar p of a paired 2x2 count table."""
    n, both, only_a, only_b = t["n_pairs"], t["both"], t["only_a"], t["only_b"]
    lo, hi = paired_difference_interval(only_a, only_b, n, both, _z_of(level))
    rate = (lambda k: _json(k / n)) if n else (lambda k: None)
    return {**t, "a_events": both + only_a, "b_events": both + only_b, "a_rate": rate(both + only_a),
            "b_rate": rate(both + only_b), "difference": rate(only_a - only_b),
            "discordance": rate(only_a + only_b), "ci_low": _json(lo), "ci_high": _json(hi),
            "p": mcnemar_exact(only_a, only_b)}


def paired_binary(a: Sequence[bool], b: Sequence[bool], level: float = 0.95) -> dict:
    """Paired comparison of a binary endpoint under A and B, pair i being the same branch in both.

    Returns ``n_pairs``, the counts (``both``, ``only_a``, ``only_b``, ``a_events``, ``b_events``),
    ``a_rate``, ``b_rate``, ``difference`` (= a_rate - b_rate), ``discordance``, Newcombe's
    interval ``ci_low`` / ``ci_high`` and the exact McNemar ``p``. Rates are None without pairs.
    """
    return _from_table(_table(a, b), level)


def stratified_paired_binary(strata: Mapping[str, tuple[Sequence[bool], Sequence[bool]]],
                             level: float = 0.95) -> dict:
    """A paired binary comparison pooled over strata (scenarios): ``{name: (a, b)}``.

    The pooled difference weighs each stratum's difference by its pair count,
    sum_s (n_s / N) d_s = (sum only_a - sum only_b) / N. Its interval is Newcombe's on the pooled
    counts: the pooled table's variance (psi - d^2) / N is never below the stratified one,
    (psi - sum_s w_s d_s^2) / N, so the interval is, if anything, a little wide.
    The exact test is McNemar's conditional test pooled over strata: given the discordant pairs,
    each goes either way with probability 1/2 in every stratum under H0, so the pooled only-A
    count is binomial(pooled discordant, 1/2) -- the exact McNemar test on the pooled counts.

    Returns :func:`paired_binary`'s fields for the pool, ``weighting`` and ``strata``: one dict
    per stratum (its own fields plus ``stratum`` and ``weight``), in the given order.
    """
    tables = {name: _table(a, b) for name, (a, b) in strata.items()}
    pooled = {k: sum(t[k] for t in tables.values()) for k in ("n_pairs", "both", "only_a", "only_b")}
    total = pooled["n_pairs"]
    rows = [{"stratum": name, "weight": _json(t["n_pairs"] / total) if total else None, **_from_table(t, level)}
            for name, t in tables.items()]
    return {**_from_table(pooled, level), "weighting": "pairs", "strata": rows}


def mcnemar_pairs_needed(discordance: float, difference: float, power: float = 0.8, alpha: float = 0.05) -> int:
    """Pairs for a two-sided McNemar test to detect a rate ``difference`` (= p10 - p01) at ``power``.

    ``discordance`` = p10 + p01, the share of pairs whose outcomes differ (Connor 1987:
    n = (z_{1-a/2} sqrt(psi) + z_{power} sqrt(psi - delta^2))^2 / delta^2): statsmodels' one-tail
    normal sample size at alpha / 2, with sd sqrt(psi) under H0 and sqrt(psi - delta^2) under H1.
    """
    psi, delta = float(discordance), abs(float(difference))
    if not 0 < delta <= psi <= 1:
        raise ValueError(f"need 0 < |difference| <= discordance <= 1, got {difference}, {discordance}")
    n = float(normal_sample_size_one_tail(delta, power, alpha / 2, std_null=math.sqrt(psi),
                                          std_alternative=math.sqrt(psi - delta * delta)))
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
    """Power of the exact two-sided McNemar test (:func:`mcnemar_exact`) at ``n`` pairs, by enumeration.

    Written here by hand (scipy's binomial pmf / cdf inside): neither scipy nor statsmodels gives
    the exact test's power; statsmodels' power module is normal-approximate.
    """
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
    """Holm-adjusted p-values, in the given order (None stays None and is not counted in the family).

    statsmodels' ``multipletests(method="holm")``; a hypothesis is rejected at level alpha when
    its adjusted p is <= alpha.
    """
    idx = [i for i, p in enumerate(p_values) if p is not None]
    out = list(p_values)
    if idx:
        adjusted = multipletests([float(p_values[i]) for i in idx], method="holm")[1]
        for i, p in zip(idx, adjusted):
            out[i] = float(p)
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
    sem = float(sps.sem(x))
    if sem == 0:  # constant values: scipy refuses a zero scale
        return (m, m, m)
    lo, hi = sps.t.interval(level, x.size - 1, loc=m, scale=sem)
    return (m, float(lo), float(hi))


def paired_continuous(a: Sequence[float | None], b: Sequence[float | None], level: float = 0.95,
                      n_resamples: int = 9999, seed: int = 0) -> dict:
    """Paired comparison of a continuous endpoint (TIT, mean speed) under A and B, pair i in both.

    Pairs where either value is None or not finite are left out (counted in ``n_dropped``).
    ``p`` is the two-sided Wilcoxon signed-rank test of the differences a - b (scipy; zero
    differences are dropped, exact below 50 non-zero pairs). ``ci_low`` / ``ci_high`` are the BCa
    bootstrap interval of the mean difference (``scipy.stats.bootstrap``, seeded by ``seed``: the
    same input gives the same interval). Constant differences give a zero-width interval and,
    all zero, p = 1.
    """
    if len(a) != len(b):
        raise ValueError(f"paired sequences differ in length: {len(a)} vs {len(b)}")
    pairs = [(float(x), float(y)) for x, y in zip(a, b)
             if x is not None and y is not None and math.isfinite(x) and math.isfinite(y)]
    out = {"n_pairs": len(pairs), "n_dropped": len(a) - len(pairs), "a_mean": None, "b_mean": None,
           "difference": None, "median_difference": None, "ci_low": None, "ci_high": None, "p": None}
    if not pairs:
        return out
    x, y = np.array(pairs).T
    d = x - y
    out.update(a_mean=_json(x.mean()), b_mean=_json(y.mean()), difference=_json(d.mean()),
               median_difference=_json(float(np.median(d))))
    if np.all(d == d[0]):
        out.update(ci_low=_json(d[0]), ci_high=_json(d[0]), p=1.0 if d[0] == 0 else _wilcoxon(d))
        return out
    res = sps.bootstrap((d,), np.mean, n_resamples=n_resamples, confidence_level=level, method="BCa",
                        rng=np.random.default_rng(seed))
    out.update(ci_low=_json(res.confidence_interval.low), ci_high=_json(res.confidence_interval.high),
               p=_wilcoxon(d))
    return out


def _wilcoxon(d: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p of paired differences (1.0 when all are zero)."""
    if not np.any(d != 0):
        return 1.0
    return float(sps.wilcoxon(d, zero_method="wilcox").pvalue)


def _interpolate(speeds: np.ndarray, values: np.ndarray, at: float) -> float:
    """Linear interpolation of values at speed ``at`` through the points; the end segments extend it.

    Cells with the same mean speed are averaged into one point.
    """
    xs, inv = np.unique(speeds, return_inverse=True)
    ys = np.bincount(inv, weights=values) / np.bincount(inv)
    if xs.size == 1:
        return float(ys[0])
    i = int(np.clip(np.searchsorted(xs, at), 1, xs.size - 1))
    return float(ys[i - 1] + (ys[i] - ys[i - 1]) * (at - xs[i - 1]) / (xs[i] - xs[i - 1]))


def rate_at_speed(cells: Sequence[Sequence[tuple[float, float]]], target_speed: float | None = None,
                  reference: Sequence[tuple[float, float]] | None = None, level: float = 0.95,
                  n_resamples: int = 2000, seed: int = 0, paired: bool = False) -> dict:
    """A rate (or any mean) interpolated at a target mean speed, with a seeded bootstrap interval.

    ``cells``: two or more cells (e.g. ``random`` at several speed factors), each a list of
    (mean_speed, value) rows, one per branch, value the at-fault bit (or TIT). Each cell is one
    point (its mean speed, its mean value); the estimate is the straight line between the two
    cells whose mean speeds bracket the target (beyond the outer cells, the end segment extended:
    then ``bracketed`` is False).

    The target is ``target_speed``, or the mean speed of ``reference`` (rows of the same form, e.g.
    ``controlled``): then ``reference_speed``, ``reference_value`` and ``difference`` (reference's
    mean value minus the interpolated one) come too. The interval is the percentile bootstrap
    (``scipy.stats.bootstrap``, seeded by ``seed``) resampling branches within each cell and within
    the reference; ``paired=True`` draws the same branch indices in every cell (row i of each cell
    and of the reference being the same branch, all of one length), which keeps their correlation.
    ``outside_share``: the share of resamples whose target fell outside the cells' speeds.
    """
    if (target_speed is None) == (reference is None):
        raise ValueError("give exactly one of target_speed and reference")
    groups = [np.asarray(c, dtype=float).reshape(-1, 2) for c in cells]
    if len(groups) < 2 or any(g.shape[0] == 0 for g in groups):
        raise ValueError(f"need at least 2 non-empty cells, got sizes {[g.shape[0] for g in groups]}")
    if reference is not None:
        groups.append(np.asarray(reference, dtype=float).reshape(-1, 2))
        if groups[-1].shape[0] == 0:
            raise ValueError("the reference has no rows")
    if paired and len({g.shape[0] for g in groups}) != 1:
        raise ValueError(f"paired cells need one length, got {[g.shape[0] for g in groups]}")
    if not all(np.isfinite(g).all() for g in groups):
        raise ValueError("speeds and values must be finite")
    n_cells = len(cells)

    def estimate(*idx: np.ndarray) -> np.ndarray:
        means = np.array([g[i].mean(axis=0) for g, i in zip(groups, idx)])
        at = float(target_speed) if reference is None else means[n_cells, 0]
        inside = means[:n_cells, 0].min() <= at <= means[:n_cells, 0].max()
        rate = _interpolate(means[:n_cells, 0], means[:n_cells, 1], at)
        diff = means[n_cells, 1] - rate if reference is not None else 0.0
        return np.array([rate, diff, float(not inside)])

    point = estimate(*(np.arange(g.shape[0]) for g in groups))
    res = sps.bootstrap(tuple(np.arange(g.shape[0]) for g in groups), estimate, n_resamples=n_resamples,
                        vectorized=False, paired=paired, confidence_level=level, method="percentile",
                        rng=np.random.default_rng(seed))
    lo, hi = res.confidence_interval.low, res.confidence_interval.high
    out = {"target_speed": _json(float(target_speed) if reference is None else groups[-1][:, 0].mean()),
           "rate": _json(point[0]), "ci_low": _json(lo[0]), "ci_high": _json(hi[0]),
           "bracketed": not bool(point[2]), "outside_share": _json(float(res.bootstrap_distribution[2].mean())),
           "cells": [{"n": int(g.shape[0]), "mean_speed": _json(g[:, 0].mean()), "rate": _json(g[:, 1].mean())}
                     for g in groups[:n_cells]]}
    if reference is not None:
        out.update(reference_speed=out["target_speed"], reference_value=_json(groups[-1][:, 1].mean()),
                   difference=_json(point[1]), difference_ci_low=_json(lo[1]), difference_ci_high=_json(hi[1]))
    return out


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
