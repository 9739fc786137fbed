"""Benchmark statistics against known values, and the aggregation of episode rows."""

from __future__ import annotations

import math

import pytest

from benchmarks.study.report import build_results, csv_text, markdown, summary_table, write_all
from benchmarks.study.stats import mcnemar_exact, mean_interval, paired_counts, percentile, wilson_interval


def test_wilson_known_values():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.23659, abs=1e-4) and hi == pytest.approx(0.76341, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(0.72247, abs=1e-4)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(11, 10)


def test_mcnemar_exact_known_tables():
    # b=1, c=8: 2 * P(X <= 1 | n=9, p=1/2) = 2 * 10 / 512
    assert mcnemar_exact(1, 8) == pytest.approx(0.0390625)
    assert mcnemar_exact(8, 1) == pytest.approx(0.0390625)
    assert mcnemar_exact(0, 5) == pytest.approx(0.0625)
    assert mcnemar_exact(3, 3) == 1.0
    assert mcnemar_exact(0, 0) == 1.0
    # b=2, c=10: 2 * (1 + 12 + 66) / 4096
    assert mcnemar_exact(2, 10) == pytest.approx(2 * 79 / 4096)


def test_paired_counts_and_means():
    assert paired_counts([1, 1, 0, 0, 1], [1, 0, 1, 0, 0]) == (2, 1)
    m, lo, hi = mean_interval([1.0, 2.0, 3.0])
    assert m == 2.0 and lo == pytest.approx(2 - 4.302653 / math.sqrt(3), abs=1e-5) and hi > 2
    assert percentile([1.0, 2.0, math.inf], 50) == 2.0
    assert percentile([1.0, 2.0, 3.0, 4.0, 5.0], 50) == 3.0


def _row(scenario, mode, k, episode, collision, **kw):
    row = {"key": f"{scenario}|{mode}|k{k}|e{episode}", "status": "ok", "scenario": scenario, "mode": mode,
           "k": k, "episode": episode, "collision": collision, "collision_with_style": "aggressive" if collision
           else None, "offroad": False, "progress_m": 100.0 + episode, "mean_speed": 20.0, "min_ttc_s": None,
           "min_distance_m": 5.0, "near_miss": collision, "near_miss_events": int(collision), "jerk_rms": 1.0,
           "plans": 10, "fallbacks": 1, "solve_ms": [10.0] * 10, "predict_ms": [2.0] * 2,
           "aggressiveness_met": 0.5, "dominant_style": "normal", "checkpoint": None,
           "collision_kind": "front" if collision else None, "at_fault": collision}
    row.update(kw)
    return row


def test_aggregate_rows_and_paired(tmp_path):
    ctl = [True, False, False, False, False, False, False, False, False, False]
    rnd = [True, True, True, True, True, False, False, False, False, False]
    rows = [_row("highway", "controlled", 5, e, c) for e, c in enumerate(ctl)]
    rows += [_row("highway", "random", 5, e, c) for e, c in enumerate(rnd)]
    rows.append({"key": "highway|cv|k5|e0", "status": "error", "scenario": "highway", "mode": "cv", "k": 5,
                 "episode": 0, "error": "boom"})
    res = build_results({"primary_k": 5, "seed": 0, "episodes": 10}, rows, ["highway"])
    by = {(r["mode"], r["k"]): r for r in res["rows"]}
    r = by[("random", 5)]
    assert (r["episodes"], r["collisions"], r["collision_rate"]) == (10, 5, 0.5)
    assert r["collision_ci_low"] == pytest.approx(0.2366, abs=1e-4)
    assert r["fallback_rate"] == 0.1 and r["solve_ms_median"] == 10.0 and r["min_ttc_s_p5"] is None
    assert by[("cv", 5)]["episodes"] == 0 and by[("cv", 5)]["errors"] == 1
    (p,) = res["paired"]
    assert (p["pairs"], p["controlled_only"], p["random_only"]) == (10, 0, 4)
    assert p["controlled_minus_random"] == pytest.approx(-0.4)
    assert p["mcnemar_p"] == pytest.approx(0.125)
    assert "| highway | random | 5 | 10 | 0 | 5/10, 0.50 [0.24, 0.76] | 5/10, 0.50 [0.24, 0.76] |" in markdown(res)
    assert r["at_fault_collisions"] == 5 and r["collision_kinds"] == {"front": 5}
    summary = summary_table(res).splitlines()
    assert summary[0] == "at-fault collisions at K = 5 (n/N)" and "5/10" in summary[2] and "1/10" in summary[2]

    assert csv_text(res["rows"]).splitlines()[0].startswith("scenario,mode,k,episodes")
    files = {"results.json", "results.csv", "results.md", "collision_rate.png", "safety_vs_progress.png"}
    written = write_all(tmp_path, res)
    assert all(p.stat().st_size > 0 for p in written) and {p.name for p in written} == files  # one K: no K plot
    only_errors = build_results({"primary_k": 5}, [rows[-1]], ["highway"])  # nothing to plot: still written
    assert {p.name for p in write_all(tmp_path / "errors", only_errors)} == files
    # controlled and random at a second K: a K sweep, and its plot
    swept = rows + [_row("highway", mode, 3, e, False) for mode in ("controlled", "random") for e in range(3)]
    written = write_all(tmp_path / "sweep", build_results({"primary_k": 5}, swept, ["highway"]))
    assert {p.name for p in written} == files | {"collision_vs_k.png"}
    assert all(p.stat().st_size > 0 for p in written)
    # the same folder without the sweep: the stale K plot is removed, not left to mislead
    write_all(tmp_path / "sweep", res)
    assert not (tmp_path / "sweep" / "collision_vs_k.png").exists()


def test_at_fault_counts_drive_the_paired_test():
    # controlled: 3 collisions, none its fault (rear-ended); random: 3 at fault, on other seeds
    rows = [_row("s", "controlled", 5, e, e < 3, at_fault=False, collision_kind="rear" if e < 3 else None)
            for e in range(6)]
    rows += [_row("s", "random", 5, e, e >= 3) for e in range(6)]
    res = build_results({"primary_k": 5}, rows, ["s"])
    by = {r["mode"]: r for r in res["rows"]}
    assert (by["controlled"]["collisions"], by["controlled"]["at_fault_collisions"]) == (3, 0)
    assert by["controlled"]["collision_kinds"] == {"rear (not at fault)": 3}
    assert by["random"]["at_fault_rate"] == 0.5 and by["random"]["at_fault_ci_low"] == pytest.approx(0.1876, abs=1e-4)
    (p,) = res["paired"]
    assert (p["controlled_at_fault"], p["random_at_fault"], p["controlled_only"], p["random_only"]) == (0, 3, 0, 3)
    assert (p["controlled_collisions"], p["random_collisions"]) == (3, 3)


def test_fallback_causes_are_shares_of_all_plans():
    """Each cause's share of the cell's plans, 'soft' plans and 'stop' plans apart (they are plans, not fallbacks)."""
    statuses = [{"ok": 7, "solver_failed": 1, "soft": 1, "infeasible_start": 1}, {"ok": 8, "time_budget": 1, "stop": 1}]
    rows = [_row("highway", "random", 5, e, False, plan_statuses=s) for e, s in enumerate(statuses)]
    res = build_results({"primary_k": 5, "seed": 0, "episodes": 2}, rows, ["highway"])
    (r,) = res["rows"]
    assert r["fallback_causes"] == {"infeasible_start": 0.05, "solver_failed": 0.05, "time_budget": 0.05}
    assert r["soft_rate"] == 0.05 and r["stop_rate"] == 0.05
    assert "0.100 (start 0.050, solve 0.050, time 0.050)" in markdown(res)
