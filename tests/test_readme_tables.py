"""The README's result tables are what the committed results files say (regenerated, never typed)."""

from __future__ import annotations

from benchmarks.readme_tables import (
    BLOCK,
    REPO,
    bench_planner,
    calibration,
    loop_effort,
    matrix,
    mpc_options,
    render,
)


def test_every_generated_block_matches_its_results_file():
    text = (REPO / "README.md").read_text()
    blocks = BLOCK.findall(text)
    assert len(blocks) >= 5
    assert render(text) == text, "README tables are stale: run python -m benchmarks.readme_tables"


def test_a_stale_table_is_detected_and_rebuilt():
    text = (REPO / "README.md").read_text()
    m = next(BLOCK.finditer(text))
    stale = text[: m.start("body")] + "| made up | 0.00 |\n" + text[m.end("body"):]
    assert render(stale) == text


def test_matrix_layout():
    row = {"scenario": "s", "k": 5, "episodes": 10, "collisions": 3, "at_fault_collisions": 1,
           "at_fault_rate": 0.1, "at_fault_ci_low": 0.018, "at_fault_ci_high": 0.404}
    results = {"config": {"primary_k": 5}, "rows": [dict(row, mode="controlled"), dict(row, mode="cv", k=5),
                                                    dict(row, mode="random", k=9)]}
    assert matrix(results).splitlines() == ["| scenario | controlled | cv |", "|---|---|---|",
                                            "| s | 1/10, 0.10 [0.02, 0.40] (3) | 1/10, 0.10 [0.02, 0.40] (3) |"]


def test_calibration_says_which_band_a_scenario_misses():
    def row(mode, n, scenario="s"):
        return {"scenario": scenario, "mode": mode, "k": 5, "episodes": 100, "collisions": n, "at_fault_collisions": n,
                "at_fault_rate": n / 100, "at_fault_ci_low": 0.0, "at_fault_ci_high": 1.0}

    rows = [row("static", 30), row("cv", 20), row("oracle", 2), row("controlled", 10), row("random", 25),
            row("static", 20, "t"), row("cv", 20, "t"), row("oracle", 5, "t"), row("random", 30, "t")]
    lines = calibration({"config": {"primary_k": 5}, "rows": rows}).splitlines()
    assert lines[0].startswith("| scenario | controlled | random | cv | static | oracle | bands (")
    assert lines[2].endswith("| met |")
    assert lines[3].endswith("| missed: static 0.20 < 0.25; oracle 0.05 > 0.03; random 0.30 outside [0.05, 0.20] |")
    no_oracle = calibration({"config": {"primary_k": 5}, "rows": [row("static", 30), row("cv", 10)]}).splitlines()
    assert no_oracle[2].endswith("| missed: cv 0.10 < 0.15 (no oracle run) |")


def test_bench_planner_rows_at_the_primary_k():
    def row(mode, k, median, causes):
        return {"scenario": "s", "mode": mode, "k": k, "episodes": 3, "solve_ms_median": median, "solve_ms_p95": 4.04,
                "fallback_rate": sum(causes.values()), "fallback_causes": causes, "soft_rate": 0.007, "stop_rate": 0.02}

    results = {"config": {"primary_k": 5}, "rows": [row("controlled", 5, 1.6, {}), row("random", 9, 1.4, {}),
                                                    row("random", 5, None, {"solver_failed": 0.01, "time_budget": 0.0})]}
    lines = bench_planner(results).splitlines()
    assert len(lines) == 4  # header, rule, the two rows at K = 5
    assert lines[2] == "| s | controlled | 5 | 3 | 1.6 / 4.0 | 0.0 % | – | 0.7 % | 2.0 % |"
    assert lines[3] == "| s | random | 5 | 3 | – / 4.0 | 1.0 % | solve 1.0 % | 0.7 % | 2.0 % |"


def test_mpc_options_takes_the_median_of_the_runs():
    def row(variant, median, p95):
        return {"table": "recorded", "variant": variant, "K": 5, "group": "all", "plans": 10, "median_ms": median,
                "p95_ms": p95, "fallback_rate": 0.1, "fallback_causes": {"solver_failed": 0.1}, "soft_rate": 0.0}

    runs = [[row("planner", m, 10 * m), row("planner, uncompiled", m, m), row("planner, both", m / 2, 5 * m)]
            for m in (4.0, 6.0, 5.0)]
    lines = mpc_options(runs).splitlines()
    assert len(lines) == 4  # header, rule, two planners (the uncompiled variant is left out)
    assert lines[2].startswith("| planner | 5 | 10 | 5.0 (4.0, 6.0, 5.0) | 50.0 (40.0, 60.0, 50.0) | 10.0 % |")
    assert lines[3].startswith("| planner, both | 5 | 10 | 2.5 (2.0, 3.0, 2.5) |")
    one = mpc_options(runs[0]).splitlines()  # one run's file: its own figures
    assert one[2].startswith("| planner | 5 | 10 | 4.0 (4.0) | 40.0 (40.0) |")
    assert "iterations" not in lines[0]  # runs that did not count them: no column
    counted = [[{**r, "iterations_mean": 2.5, "iterations_p95": 6.0} if r["variant"] == "planner" else r
                for r in run] for run in runs]
    lines = mpc_options(counted).splitlines()
    assert lines[0].endswith("| SQP iterations, mean / p95 |")
    assert lines[2].endswith("| 2.50 / 6 |") and lines[3].endswith("| – |")


def test_loop_effort_rows_per_variant():
    from benchmarks.loop_effort import summarize

    calls = [{"iterations": i, "ms": float(i), "outcome": o} for i, o in
             [(1, "plan")] * 90 + [(7, "plan")] * 5 + [(11, "soft")] * 3 + [(20, "fallback")] * 2]
    runs = [{"planner_options": {}, "all": summarize(calls)},
            {"planner_options": {"sqp_rescue_iter": 8}, "all": summarize(calls[:95])}]
    lines = loop_effort(runs).splitlines()
    # numpy's percentiles of 90 x 1, 5 x 7, 3 x 11, 2 x 20: p90 1.6, p95 7.2, p99 20 (of the first 95: 1, 2.8, 7)
    assert lines[2] == "| defaults | 100 | 1 / 2 / 7 / 20 | 10.0 % / 5.0 % / 2.0 % | 0 / 3 / 2 | 2.0 % |"
    assert lines[3].startswith("| `sqp_rescue_iter = 8` | 95 | 1 / 1 / 3 / 7 | 5.3 % / 0.0 % / 0.0 % | 0 / 0 / 0 |")
