"""Group-sequential boundaries against the published tables, and the pairs an interval width needs."""

from __future__ import annotations

import math

import pytest
from scipy import stats as sps
from statsmodels.stats.contingency_tables import mcnemar

from benchmarks.study.sequential import (
    boundary_at_look,
    constant_boundaries,
    crossing_probabilities,
    mcnemar_z,
    obf_spending,
    pairs_for_half_width,
    spending_boundaries,
)
from benchmarks.study.stats import paired_difference_interval

QUARTERS = [0.25, 0.5, 0.75, 1.0]


def test_lan_demets_obrien_fleming_matches_the_published_boundaries():
    # two-sided 0.05, O'Brien-Fleming-type spending at equally spaced looks (DeMets & Lan 1994;
    # the same numbers as gsDesign's sfLDOF and ldbounds)
    assert spending_boundaries(QUARTERS)["z"] == pytest.approx([4.3326, 2.9631, 2.3590, 2.0141], abs=2e-4)
    five = spending_boundaries([0.2, 0.4, 0.6, 0.8, 1.0])["z"]
    assert five == pytest.approx([4.8769, 3.3569, 2.6803, 2.2898, 2.0310], abs=2e-4)


def test_classical_designs_match_jennison_and_turnbull():
    # Jennison & Turnbull (2000), tables 2.1 and 2.3: C_P(K, 0.05) and C_B(K, 0.05)
    for k, c_pocock, c_obf in ((2, 2.178, 1.977), (3, 2.289, 2.004), (4, 2.361, 2.024), (5, 2.413, 2.040)):
        assert constant_boundaries(k, kind="pocock") == pytest.approx([c_pocock] * k, abs=1e-3)
        obf = constant_boundaries(k)
        assert obf[-1] == pytest.approx(c_obf, abs=1e-3)
        assert obf == pytest.approx([c_obf * math.sqrt(k / j) for j in range(1, k + 1)], abs=3e-3)
    # the classical O'Brien-Fleming design at 4 looks, to compare with the spending version above
    assert constant_boundaries(4) == pytest.approx([4.049, 2.863, 2.337, 2.024], abs=1e-3)
    with pytest.raises(ValueError):
        constant_boundaries(4, kind="haybittle")


@pytest.mark.parametrize("kind, k, inflation", [("obrien-fleming", 4, 1.024), ("pocock", 4, 1.202),
                                                ("pocock", 2, 1.110)])
def test_power_under_a_drift_matches_the_published_sample_size_inflation(kind, k, inflation):
    # J&T tables 2.2 / 2.4: the maximum information, as a multiple of the fixed design's, that gives
    # 80 % power at two-sided 0.05; the drift of the fixed design at 80 % is z_0.975 + z_0.8
    drift = (sps.norm.isf(0.025) + sps.norm.isf(0.2)) * math.sqrt(inflation)
    t = [j / k for j in range(1, k + 1)]
    assert sum(crossing_probabilities(constant_boundaries(k, kind=kind), t, drift)) == pytest.approx(0.8, abs=1.5e-3)


def test_the_boundaries_spend_exactly_the_spending_function():
    fractions = [0.18, 0.41, 0.7, 0.93]  # unequal, and the last short of full information
    res = spending_boundaries(fractions)
    spent = [obf_spending(t) for t in fractions]
    assert res["spent"] == pytest.approx(spent, rel=1e-12)
    increments = [s - p for s, p in zip(spent, [0.0] + spent[:-1])]
    assert crossing_probabilities(res["z"], fractions) == pytest.approx(increments, rel=1e-6, abs=1e-12)
    # the first look is a plain normal quantile of what it spends
    assert res["z"][0] == pytest.approx(float(sps.norm.isf(spent[0] / 2)), abs=1e-8)
    assert sum(crossing_probabilities(spending_boundaries(QUARTERS)["z"], QUARTERS)) == pytest.approx(0.05, abs=1e-9)


def test_spending_function_ends():
    assert obf_spending(0.0) == 0.0 and obf_spending(1.0) == pytest.approx(0.05)
    assert obf_spending(1.3) == pytest.approx(0.05)  # past the planned information: everything is spent
    assert spending_boundaries([1.0])["z"] == pytest.approx([1.959964], abs=1e-6)  # one look: the fixed test
    # a look so early that it has nothing to spend cannot stop the study
    tiny = spending_boundaries([0.001, 1.0])
    assert tiny["z"][0] is None and boundary_at_look(1, [0.001, 1.0]) == math.inf
    assert tiny["z"][1] == pytest.approx(1.959964, abs=1e-5)


def test_boundary_at_a_look_depends_only_on_the_looks_so_far():
    b2 = boundary_at_look(2, [0.3, 0.55, 0.8, 1.0])
    assert b2 == boundary_at_look(2, [0.3, 0.55]) == spending_boundaries([0.3, 0.55, 0.9])["z"][1]
    assert boundary_at_look(4, QUARTERS) == pytest.approx(2.0141, abs=2e-4)
    assert boundary_at_look(1, [0.25]) == pytest.approx(4.3326, abs=2e-4)  # a first look
    for bad in ([0.5, 0.4], [0.0, 1.0], [0.5, 1.2], []):
        with pytest.raises(ValueError):
            spending_boundaries(bad)
    with pytest.raises(ValueError):
        boundary_at_look(5, QUARTERS)


def test_mcnemar_z_is_the_score_statistic():
    assert mcnemar_z(9, 1) == pytest.approx(8 / math.sqrt(10))
    assert mcnemar_z(1, 9) == pytest.approx(-8 / math.sqrt(10))
    assert mcnemar_z(0, 0) == 0.0
    # its square is McNemar's chi-square without continuity correction
    assert mcnemar_z(17, 6) ** 2 == pytest.approx(mcnemar([[5, 17], [6, 40]], exact=False, correction=False).statistic)


def test_pairs_for_a_half_width():
    # a pilot with 5 % only-A and 3 % only-B pairs, for +-1 point:
    # Wald n = 1.95996^2 (0.08 - 0.02^2) / 0.01^2 = 3057.9 -> 3058
    res = pairs_for_half_width(0.05, 0.03, 0.01)
    assert res["wald_pairs"] == 3058 and res["discordance"] == pytest.approx(0.08)
    n = res["pairs"]

    def arm(m):
        lo, hi = paired_difference_interval(0.05 * m, 0.03 * m, m)
        return max(0.02 - lo, hi - 0.02)

    assert arm(n) <= 0.01 < arm(n - 1) and res["half_width_at_pairs"] == pytest.approx(arm(n))
    assert 3058 <= n <= 1.1 * 3058  # Newcombe's interval is a little wider than Wald's here
    # concordant events barely matter (the paired variance is (psi - delta^2) / n without them);
    # halving the target about quadruples the pairs
    assert abs(pairs_for_half_width(0.05, 0.03, 0.01, both=0.1)["pairs"] - n) < 0.02 * n
    assert 3.8 * n < pairs_for_half_width(0.05, 0.03, 0.005)["pairs"] < 4.2 * n
    with pytest.raises(ValueError):
        pairs_for_half_width(0.6, 0.6, 0.01)
    with pytest.raises(ValueError):
        pairs_for_half_width(0.05, 0.03, 0.0)
