"""`prefcvae study`: its power calculation against textbook cases, and chunked resume giving identical episodes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks import cli
from benchmarks.engine.store import read_jsonl
from benchmarks.study.compare import differences
from benchmarks.study.stats import (
    mcnemar_detectable,
    mcnemar_pairs_needed,
    mcnemar_power_exact,
    paired_difference_interval,
    wilson_interval,
)


def test_pairs_needed_textbook_case():
    # Connor (1987) as worked in Chow, Shao & Wang, Sample Size Calculations in Clinical Research (McNemar's
    # test): p10 = 0.5, p01 = 0.2, alpha 0.05 two-sided, 80 % power -> n = 59
    # by hand: psi = 0.7, delta = 0.3: (1.95996 * 0.83666 + 0.84162 * 0.78102)^2 / 0.09 = 58.6 -> 59
    assert mcnemar_pairs_needed(0.7, 0.3) == 59
    assert mcnemar_pairs_needed(0.7, -0.3) == 59  # two-sided: the sign does not matter
    # more power, a smaller alpha or a smaller effect all need more pairs
    assert mcnemar_pairs_needed(0.7, 0.3, power=0.9) > 59
    assert mcnemar_pairs_needed(0.7, 0.3, alpha=0.01) > 59
    assert mcnemar_pairs_needed(0.7, 0.2) > 59
    with pytest.raises(ValueError):
        mcnemar_pairs_needed(0.1, 0.2)  # a difference larger than the discordance is impossible


def test_connor_sample_size_gives_the_exact_tests_power():
    # the exact McNemar test (what the report uses) at Connor's n: close to the 80 % asked (it is a
    # little conservative), and the power grows with n
    for p10, p01 in ((0.5, 0.2), (0.105, 0.045)):
        n = mcnemar_pairs_needed(p10 + p01, p10 - p01)
        assert 0.74 <= mcnemar_power_exact(n, p10, p01) <= 0.86
        assert mcnemar_power_exact(2 * n, p10, p01) > 0.95
        assert mcnemar_power_exact(n // 4, p10, p01) < 0.5
    assert mcnemar_power_exact(50, 0.1, 0.1) <= 0.05  # no effect: the rejection rate is at most alpha


def test_detectable_difference_inverts_the_sample_size():
    for psi, delta in ((0.7, 0.3), (0.15, 0.05), (0.05, 0.03)):
        n = mcnemar_pairs_needed(psi, delta)
        mde = mcnemar_detectable(n, psi)
        assert mde <= delta + 1e-9 and mcnemar_pairs_needed(psi, mde) <= n
        assert mcnemar_pairs_needed(psi, 0.97 * mde) > n  # and it is the smallest
    # few discordant pairs: a larger difference brings its own discordance (every discordant pair one way)
    for n, psi in ((30, 4 / 30), (300, 0.0)):
        mde = mcnemar_detectable(n, psi)
        assert mde > psi and mcnemar_pairs_needed(mde, mde) <= n < mcnemar_pairs_needed(0.97 * mde, 0.97 * mde)
    # e.g. 30 pairs with 4 discordant: no difference larger than ~0.24 goes unseen at 80 % power
    assert 0.2 < mcnemar_detectable(30, 4 / 30) < 0.3
    assert math.isnan(mcnemar_detectable(3, 0.01))  # 3 pairs detect nothing


def test_paired_difference_interval_covers_at_its_level():
    # Newcombe's method 10 is built to hold about 95 % coverage: check it by simulation
    rng = np.random.default_rng(0)
    n, p = 60, {"both": 0.05, "only_a": 0.04, "only_b": 0.10}
    truth = p["only_a"] - p["only_b"]
    hits = 0
    reps = 1500
    for _ in range(reps):
        cell = rng.choice(4, size=n, p=[p["both"], p["only_a"], p["only_b"], 1 - sum(p.values())])
        both, only_a, only_b = (int((cell == i).sum()) for i in range(3))
        lo, hi = paired_difference_interval(only_a, only_b, n, both)
        assert lo <= (only_a - only_b) / n <= hi
        hits += lo <= truth <= hi
    assert 0.92 <= hits / reps <= 0.985


def test_paired_difference_interval_edges():
    # without a discordant pair the interval straddles 0 and narrows with n
    lo, hi = paired_difference_interval(0, 0, 20)
    lo2, hi2 = paired_difference_interval(0, 0, 200)
    assert lo < 0 < hi and hi2 - lo2 < hi - lo
    # perfectly correlated pairs (no discordance, events under both) are tighter than independent marginals
    lo3, hi3 = paired_difference_interval(0, 0, 40, both=10)
    w_lo, w_hi = wilson_interval(10, 40)
    assert hi3 - lo3 < 2 * (w_hi - w_lo)
    assert paired_difference_interval(10, 0, 10) == pytest.approx((paired_difference_interval(10, 0, 10)[0], 1.0))
    with pytest.raises(ValueError):
        paired_difference_interval(5, 6, 10, both=2)


STUDY = ["study", "--scenarios", "highway", "--modes", "cv,controlled", "--duration", "1", "--workers", "2",
         "--no-progress"]


@pytest.mark.slow
def test_chunked_resume_gives_identical_episodes(tmp_path):
    # in one go, in chunks of one pair, and stopped after one pair then resumed: the same episodes
    assert cli.main(STUDY + ["--pairs", "2", "--chunk", "2", "--out", str(tmp_path / "a")]) == 0
    assert cli.main(STUDY + ["--pairs", "1", "--out", str(tmp_path / "b")]) == 0
    first = read_jsonl(tmp_path / "b" / "episodes.jsonl")
    assert len(first) == 5  # cv once, controlled at K = 1, 3, 5, 9
    assert cli.main(STUDY + ["--pairs", "2", "--chunk", "1", "--out", str(tmp_path / "b")]) == 0
    a, b = (read_jsonl(tmp_path / x / "episodes.jsonl") for x in "ab")
    assert len(a) == len(b) == 10
    assert differences(a, b) == []
    assert [r for r in b if r["episode"] == 0] == first  # resumed: the first pair was not rerun
    res = json.loads((tmp_path / "b" / "results.json").read_text())
    assert res["config"]["study"]["pairs_run"] == 2 and res["config"]["study"]["sized_by"] == "--pairs"
    assert {r["k"] for r in res["rows"] if r["mode"] == "controlled"} == {1, 3, 5, 9}


@pytest.mark.slow
def test_study_sizes_itself_from_a_pilot(tmp_path, capsys):
    out = tmp_path / "s"
    args = ["study", "--scenarios", "highway", "--modes", "controlled,random", "--duration", "1", "--workers", "2",
            "--no-progress", "--pilot", "1", "--max-pairs", "2", "--out", str(out)]
    assert cli.main(args) == 0
    err = capsys.readouterr().err
    assert "pilot chunk, 1 pairs" in err and "power analysis" in err
    study = json.loads((out / "results.json").read_text())["config"]["study"]
    assert study["sized_by"] == "power analysis" and 1 <= study["target_pairs"] <= 2
    assert [c["scenario"] for c in study["power_analysis"]] == ["highway"]
    # run again: the pilot is not repeated
    assert cli.main(args) == 0
    assert "pilot chunk" not in capsys.readouterr().err


@pytest.mark.parametrize("flag,value", [("--pairs", "0"), ("--chunk", "0"), ("--pilot", "-1"), ("--budget-min", "0")])
def test_bad_study_arguments_are_one_line_errors(tmp_path, capsys, flag, value):
    assert cli.main(["study", "--out", str(tmp_path), flag, value]) == 2
    assert flag in capsys.readouterr().err


def _rows(at_fault_c: list[bool], at_fault_r: list[bool]) -> list[dict]:
    rows = []
    for mode, flags in (("controlled", at_fault_c), ("random", at_fault_r)):
        for e, f in enumerate(flags):
            rows.append({"key": f"cut-in|{mode}|k5|e{e}", "status": "ok", "scenario": "cut-in", "mode": mode, "k": 5,
                         "episode": e, "at_fault": f, "collision": f})
    return rows


def test_a_rerun_that_flips_episodes_is_checked_for_its_conclusion():
    from benchmarks.study.compare import conclusions

    n = 40
    base = _rows([False] * n, [True] * 12 + [False] * (n - 12))  # random collides 12 times more: significant
    flipped = _rows([True] + [False] * (n - 1), [True] * 11 + [False] * (n - 11))  # two episodes flip
    (c,) = conclusions(base, flipped)
    assert c["pairs"] == n and c["first"][3] < 0.05 and c["second"][3] < 0.05 and c["same_conclusion"]
    tie = _rows([False] * n, [True] * 2 + [False] * (n - 2))  # ten flips turn it into a tie
    (c,) = conclusions(base, tie)
    assert not c["same_conclusion"]
    from benchmarks.study.compare import rerun_check

    check = rerun_check(base, flipped)
    assert (check["episodes"], check["episodes_changed"], check["at_fault_flipped"], check["conclusions_changed"]) == (
        2 * n, 2, 2, 0)
    assert sorted(check["flipped"]) == ["cut-in|controlled|k5|e0", "cut-in|random|k5|e11"]
    assert rerun_check(base, tie)["conclusions_changed"] == 1


def test_holm_adjustment_textbook_case():
    from benchmarks.study.stats import holm

    # sorted 0.005, 0.01, 0.03, 0.04 -> x4, x3, x2, x1 = 0.02, 0.03, 0.06, 0.04 -> running max 0.02, 0.03, 0.06, 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, None, 0.9]) == [1.0, None, 1.0]  # None is not in the family (m = 2): 0.5 x 2, then the max
    assert holm([0.3, None]) == [0.3, None]  # a family of one: unadjusted


def test_comparisons_pool_the_scenarios_pair_by_pair():
    from benchmarks.study.report import POOLED, comparison_rows, group

    a = _rows([True, False, False], [False, False, True])
    b = [{**r, "scenario": "braking", "key": r["key"].replace("cut-in", "braking")}
         for r in _rows([False, False, False], [True, True, False])]
    rows = comparison_rows(group(a + b))
    pooled = next(r for r in rows if r["scenario"] == POOLED and r["a"] == "controlled")
    # 6 pairs: the braking episodes pair with braking, never with cut-in's same index
    assert (pooled["pairs"], pooled["a_at_fault"], pooled["b_at_fault"], pooled["only_a"], pooled["only_b"]) == (
        6, 1, 3, 1, 3)
    assert rows[-1]["scenario"] == POOLED and all(r["p_holm"] >= r["mcnemar_p"] for r in rows)
