"""Paired continuous endpoints (Wilcoxon, seeded bootstrap) and the rate at a target speed."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats as sps

from benchmarks.study.stats import mean_interval, paired_continuous, rate_at_speed


def test_wilcoxon_exact_by_hand():
    # 5 positive differences: the two-sided exact p is 2 / 2^5
    res = paired_continuous([11.0, 12, 13, 14, 15], [10.0] * 5)
    assert res["p"] == pytest.approx(2 / 32) and res["difference"] == pytest.approx(3.0)
    # differences 1, -2, 3, 4, 5: W- = 2; subsets of ranks with sum <= 2: {}, {1}, {2} -> 2 * 3 / 32
    res = paired_continuous([1.0, -2, 3, 4, 5], [0.0] * 5)
    assert res["p"] == pytest.approx(6 / 32)
    assert res["median_difference"] == 3.0 and (res["a_mean"], res["b_mean"]) == (2.2, 0.0)
    # a zero difference is dropped from the signed-rank test (and kept in the mean)
    res = paired_continuous([1.0, -2, 3, 4, 5, 7], [0.0] * 5 + [7.0])
    assert res["p"] == pytest.approx(6 / 32) and res["n_pairs"] == 6 and res["difference"] == pytest.approx(11 / 6)


def test_bootstrap_interval_is_seeded_and_agrees_with_t_on_a_normal_sample():
    rng = np.random.default_rng(11)
    a = rng.normal(1.0, 2.0, 400)
    b = a - rng.normal(0.3, 1.0, 400)
    first = paired_continuous(a, b, seed=5)
    assert paired_continuous(list(a), list(b), seed=5) == first  # the same seed: the same interval
    other = paired_continuous(a, b, seed=6)
    assert other["ci_low"] != first["ci_low"] and other["ci_low"] == pytest.approx(first["ci_low"], abs=0.01)
    m, lo, hi = mean_interval(a - b)
    assert first["difference"] == pytest.approx(m)
    half = (hi - lo) / 2
    assert abs(first["ci_low"] - lo) < 0.1 * half and abs(first["ci_high"] - hi) < 0.1 * half
    assert first["p"] == pytest.approx(sps.wilcoxon(a - b).pvalue)
    wide = paired_continuous(a, b, level=0.99, seed=5)
    assert wide["ci_low"] < first["ci_low"] and wide["ci_high"] > first["ci_high"]


def test_paired_continuous_drops_missing_pairs_and_stays_json_safe():
    res = paired_continuous([1.0, None, math.inf, 2.0, 4.0], [0.5, 1.0, 1.0, math.nan, 1.0])
    assert (res["n_pairs"], res["n_dropped"]) == (2, 3) and res["difference"] == pytest.approx(1.75)
    json.dumps(res, allow_nan=False)
    same = paired_continuous([2.0, 3.0, 4.0], [2.0, 3.0, 4.0])
    assert (same["difference"], same["ci_low"], same["ci_high"], same["p"]) == (0.0, 0.0, 0.0, 1.0)
    shift = paired_continuous([3.0, 4.0, 5.0], [2.0, 3.0, 4.0])  # constant difference: zero width
    assert (shift["ci_low"], shift["ci_high"]) == (1.0, 1.0) and shift["p"] == pytest.approx(0.25)
    none = paired_continuous([None], [1.0])
    assert none["n_pairs"] == 0 and none["difference"] is None
    json.dumps(none, allow_nan=False)
    with pytest.raises(ValueError):
        paired_continuous([1.0], [1.0, 2.0])


def _cell(speed: float, n: int, events: int) -> list[tuple[float, float]]:
    """n branches around ``speed`` (+-1 m/s, mean exactly speed), the first ``events`` at fault."""
    return [(speed + (1.0 if i % 2 else -1.0), float(i < events)) for i in range(n)]


def test_rate_at_speed_by_hand():
    slow, fast = _cell(20.0, 10, 1), _cell(25.0, 10, 3)  # (20 m/s, 0.1) and (25 m/s, 0.3)
    # at 22 m/s: 0.1 + (22 - 20) / (25 - 20) * (0.3 - 0.1) = 0.18
    res = rate_at_speed([fast, slow], target_speed=22.0)
    assert res["rate"] == pytest.approx(0.18) and res["bracketed"] and res["target_speed"] == 22.0
    assert [c["mean_speed"] for c in res["cells"]] == [25.0, 20.0]
    assert res["ci_low"] <= 0.18 <= res["ci_high"] and 0 <= res["outside_share"] <= 1
    assert rate_at_speed([fast, slow], target_speed=22.0) == res  # seeded
    # beyond the cells the end segment extends: at 30 m/s, 0.1 + 2 * 0.2 = 0.5, flagged
    out = rate_at_speed([slow, fast], target_speed=30.0)
    assert out["rate"] == pytest.approx(0.5) and not out["bracketed"]
    # three cells: the two that bracket the target decide (here 25 and 30 m/s)
    res3 = rate_at_speed([slow, fast, _cell(30.0, 10, 7)], target_speed=27.0)
    assert res3["rate"] == pytest.approx(0.3 + 0.4 * 0.4)
    json.dumps(res, allow_nan=False)


def test_rate_at_the_reference_speed_and_the_difference():
    slow, fast = _cell(20.0, 10, 1), _cell(25.0, 10, 3)
    reference = [(22.0, 0.0)] * 10  # drives at 22 m/s, never at fault
    res = rate_at_speed([slow, fast], reference=reference)
    assert res["reference_speed"] == 22.0 and res["reference_value"] == 0.0
    assert res["rate"] == pytest.approx(0.18) and res["difference"] == pytest.approx(-0.18)
    assert res["difference_ci_low"] <= -0.18 <= res["difference_ci_high"]
    json.dumps(res, allow_nan=False)


def test_constant_cells_give_a_zero_width_interval():
    slow = [(20.0, 0.0)] * 8
    fast = [(30.0, 1.0)] * 8
    res = rate_at_speed([slow, fast], target_speed=24.0)
    assert res["rate"] == pytest.approx(0.4) and res["ci_low"] == pytest.approx(0.4) == res["ci_high"]


def test_paired_resampling_keeps_the_branches_together():
    # the same hard branches are at fault in every cell: the rate at any speed equals the reference's
    hard = [float(i < 6) for i in range(20)]
    slow = [(20.0, v) for v in hard]
    fast = [(30.0, v) for v in hard]
    reference = [(25.0, v) for v in hard]
    paired = rate_at_speed([slow, fast], reference=reference, paired=True)
    assert paired["difference"] == 0.0 and paired["difference_ci_low"] == paired["difference_ci_high"] == 0.0
    apart = rate_at_speed([slow, fast], reference=reference)  # resampled apart: the correlation is lost
    assert apart["difference_ci_high"] - apart["difference_ci_low"] > 0.2
    with pytest.raises(ValueError):
        rate_at_speed([slow, fast[:10]], target_speed=25.0, paired=True)


def test_rate_at_speed_bad_input():
    cell = _cell(20.0, 4, 1)
    for kwargs in ({"cells": [cell]}, {"cells": [cell, []]}, {"cells": [cell, cell], "reference": cell},
                   {"cells": [cell, [(math.nan, 0.0)]]}):
        kwargs.setdefault("target_speed", 20.0)
        with pytest.raises(ValueError):
            rate_at_speed(**kwargs)
    with pytest.raises(ValueError):
        rate_at_speed([cell, cell])  # neither a target nor a reference
