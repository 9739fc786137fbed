"""Paired binary comparisons: Newcombe's published examples, the stratified pool, Holm, JSON-safe results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats as sps

from benchmarks.study.stats import (
    holm,
    mcnemar_exact,
    paired_binary,
    paired_difference_interval,
    stratified_paired_binary,
)


def _pairs(both: int, only_a: int, only_b: int, neither: int) -> tuple[list[bool], list[bool]]:
    a = [True] * both + [True] * only_a + [False] * only_b + [False] * neither
    b = [True] * both + [False] * only_a + [True] * only_b + [False] * neither
    return a, b


@pytest.mark.parametrize("both, only_a, only_b, neither, low, high", [
    # Newcombe (1998), Statistics in Medicine 17:2635, the worked examples of method 10
    (36, 12, 2, 0, 0.0569, 0.3404),
    (18, 12, 2, 18, 0.0562, 0.3290),
    (53, 0, 0, 1, -0.0729, 0.0729),
    (0, 30, 0, 0, 0.8395, 1.0),
])
def test_newcombe_interval_reproduces_the_papers_examples(both, only_a, only_b, neither, low, high):
    n = both + only_a + only_b + neither
    assert paired_difference_interval(only_a, only_b, n, both) == pytest.approx((low, high), abs=1e-4)


def test_paired_binary_by_hand():
    a, b = _pairs(36, 12, 2, 0)
    res = paired_binary(a, b)
    assert (res["n_pairs"], res["both"], res["only_a"], res["only_b"]) == (50, 36, 12, 2)
    assert (res["a_events"], res["b_events"]) == (48, 38)
    assert res["a_rate"] == pytest.approx(0.96) and res["b_rate"] == pytest.approx(0.76)
    assert res["difference"] == pytest.approx(0.2) and res["discordance"] == pytest.approx(0.28)
    assert (res["ci_low"], res["ci_high"]) == pytest.approx((0.0569, 0.3404), abs=1e-4)
    # exact McNemar: 2 P(X <= 2 | 14, 1/2) = 2 (1 + 14 + 91) / 2^14
    assert res["p"] == pytest.approx(2 * 106 / 2 ** 14)
    # a wider level widens the interval
    wide = paired_binary(a, b, level=0.99)
    assert wide["ci_low"] < res["ci_low"] and wide["ci_high"] > res["ci_high"]
    json.dumps(res, allow_nan=False)


def test_paired_binary_edges():
    empty = paired_binary([], [])
    assert empty["n_pairs"] == 0 and empty["difference"] is None and empty["ci_low"] is None and empty["p"] == 1.0
    json.dumps(empty, allow_nan=False)
    with pytest.raises(ValueError):
        paired_binary([True], [True, False])


def test_exact_mcnemar_is_the_binomial_test():
    for b, c in ((1, 8), (5, 5), (0, 17), (23, 9), (120, 95)):
        assert mcnemar_exact(b, c) == pytest.approx(sps.binomtest(b, b + c, 0.5).pvalue, rel=1e-12)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 3)


def test_stratified_pool_weighs_strata_by_pairs():
    # stratum s1: 10 pairs, difference -0.3; s2: 30 pairs, difference +0.1
    # pooled: (10 * -0.3 + 30 * 0.1) / 40 = 0, and 3 discordant pairs each way -> p = 1
    res = stratified_paired_binary({"s1": _pairs(0, 0, 3, 7), "s2": _pairs(1, 3, 0, 26)})
    s1, s2 = res["strata"]
    assert (s1["stratum"], s1["weight"], s1["difference"]) == ("s1", 0.25, pytest.approx(-0.3))
    assert (s2["stratum"], s2["weight"], s2["difference"]) == ("s2", 0.75, pytest.approx(0.1))
    assert res["difference"] == pytest.approx(0.0) and res["p"] == 1.0 and res["n_pairs"] == 40
    assert res["weighting"] == "pairs" and res["ci_low"] < 0 < res["ci_high"]
    json.dumps(res, allow_nan=False)


def test_stratified_exact_test_pools_the_discordant_pairs():
    # each stratum alone is not significant: 5-0 (p 1/16) and 4-0 (p 1/8); pooled 9-0: p = 2 / 2^9
    res = stratified_paired_binary({"cut-in": _pairs(2, 5, 0, 13), "braking": _pairs(0, 4, 0, 36)})
    assert [s["p"] for s in res["strata"]] == pytest.approx([0.0625, 0.125])
    assert res["p"] == pytest.approx(2 / 2 ** 9)
    assert res["difference"] == pytest.approx(9 / 60)
    # the pool's interval is Newcombe's on the pooled counts
    assert (res["ci_low"], res["ci_high"]) == pytest.approx(paired_difference_interval(9, 0, 60, 2))


def test_stratified_pool_is_no_narrower_than_the_stratified_variance():
    # the pooled table's variance (psi - d^2) / N is at least the stratified (psi - sum w d_s^2) / N,
    # so the pooled Newcombe interval is at least about as wide as the stratified Wald interval
    rng = np.random.default_rng(3)
    strata = {}
    for name, (pa, pb) in {"s1": (0.02, 0.10), "s2": (0.15, 0.05), "s3": (0.08, 0.08)}.items():
        cell = rng.choice(3, size=400, p=[pa, pb, 1 - pa - pb])
        strata[name] = (list(cell == 0), list(cell == 1))
    res = stratified_paired_binary(strata)
    n = res["n_pairs"]
    var = sum((s["n_pairs"] / n) ** 2 * (s["discordance"] - s["difference"] ** 2) / s["n_pairs"] for s in res["strata"])
    assert res["ci_high"] - res["ci_low"] >= 0.98 * 2 * 1.959964 * math.sqrt(var)


def test_holm_hand_computed():
    # sorted 0.001, 0.02, 0.5 (m = 3, None left out): x3, x2, x1 = 0.003, 0.04, 0.5
    assert holm([0.02, 0.5, None, 0.001]) == pytest.approx([0.04, 0.5, None, 0.003])
    # Holm rejects both at 0.05 where Bonferroni (0.04, 0.06) keeps the second: 0.02 x 2, then 0.03 x 1
    # raised to the running max
    assert holm([0.02, 0.03]) == pytest.approx([0.04, 0.04])
    assert holm([0.04, 0.03]) == pytest.approx([0.06, 0.06])
    assert holm([0.9, 0.8]) == [1.0, 1.0]  # capped at 1
    assert holm([]) == [] and holm([None]) == [None]
