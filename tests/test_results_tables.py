"""The results tables of the README and the documentation are what the committed files say (regenerated, never
typed); the manifest covers every file under results/; the answer says what its file holds."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from docs.gen.tables import BLOCK, PAGES, REPO, main, render
from docs.gen.tables_answer import PRIMARY_COMMAND, answer, committed_files
from docs.gen.tables_closed_loop import bench_planner, calibration, matrix
from docs.gen.tables_speed import mpc_options

RESULTS = REPO / "results"


@pytest.mark.parametrize("page", PAGES)
def test_every_generated_block_matches_its_files(page):
    text = (REPO / page).read_text()
    assert BLOCK.findall(text), f"{page} has no generated block"
    assert render(text) == text, f"{page}: tables are stale, run python -m docs.gen.tables"


def test_a_stale_table_is_detected_and_rebuilt(capsys):
    text = (REPO / "docs/results/index.md").read_text()
    m = list(BLOCK.finditer(text))[1]
    stale = text[: m.start("body")] + "| made up | 0.00 |\n" + text[m.end("body"):]
    assert render(stale) == text
    assert main(["--check", str(REPO / "README.md")]) == 0
    assert "up to date" in capsys.readouterr().out


def test_a_block_naming_a_missing_file_is_a_one_line_error(tmp_path, capsys):
    page = tmp_path / "page.md"
    page.write_text("<!-- results: results/nothing.json table=matrix -->\n<!-- /results -->\n")
    assert main([str(page)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "results/nothing.json" in err and "does not exist" in err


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

    failed = {"solver_failed": 0.01, "time_budget": 0.0}
    results = {"config": {"primary_k": 5},
               "rows": [row("controlled", 5, 1.6, {}), row("random", 9, 1.4, {}), row("random", 5, None, failed)]}
    lines = bench_planner(results).splitlines()
    assert len(lines) == 4  # header, rule, the two rows at K = 5
    assert lines[2] == "| s | controlled | 5 | 3 | 1.6 / 4.0 | 0.0 % | – | 0.7 % | 2.0 % |"
    assert lines[3] == "| s | random | 5 | 3 | – / 4.0 | 1.0 % | solve 1.0 % | 0.7 % | 2.0 % |"


def test_mpc_options_takes_the_median_of_the_runs_and_names_variants_by_their_options():
    def row(variant, median, p95):
        return {"table": "recorded", "variant": variant, "K": 5, "group": "all", "plans": 10, "median_ms": median,
                "p95_ms": p95, "fallback_rate": 0.1, "fallback_causes": {"solver_failed": 0.1}, "soft_rate": 0.0}

    runs = [[row("planner", m, 10 * m), row("planner, uncompiled", m, m),
             row("planner, both (revision 6)", m / 2, 5 * m), row("planner of v0.1", m, m)] for m in (4.0, 6.0, 5.0)]
    lines = mpc_options(runs).splitlines()
    assert len(lines) == 4  # header, rule, two planners (the uncompiled variant and the baseline are left out)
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


# ------------------------------------------------------------------------------------------------ the answer


def _primary(k, n, c, r, lo, hi, stopped=None):
    return {"k": k, "n_pairs": n, "controlled_rate": c, "random_rate": r, "difference": c - r, "ci_low": lo,
            "ci_high": hi, "p": 0.0004 if hi < 0 else 0.41, "stopped_because": stopped}


def test_the_answer_names_the_command_while_its_file_is_missing(tmp_path):
    block = "<!-- results: results/study-primary/results.json table=answer -->\nold\n<!-- /results -->\n"
    text = render(block, tmp_path)
    assert "has not committed its results yet" in text and PRIMARY_COMMAND in text


def test_an_interim_answer_says_so_and_how_far_it_is(tmp_path):
    results = {"protocol_sha256": "f" * 64,
               "primary": [_primary(5, 800, 0.05, 0.06, -0.03, 0.01), _primary(3, 900, 0.04, 0.07, -0.05, -0.01)],
               "speed_matched": [{"k": 3, "controlled_speed": 22.3, "random_rate_at_controlled_speed": 0.055,
                                  "difference": -0.015, "ci_low": -0.04, "ci_high": 0.01}]}
    (tmp_path / "results" / "study-primary").mkdir(parents=True)
    (tmp_path / "results/study-primary/results.json").write_text(json.dumps(results))
    block = "<!-- results: results/study-primary/results.json table=answer -->\n<!-- /results -->\n"
    text = render(block, tmp_path)
    assert "**Interim**: 900 pairs at K = 3 and 800 pairs at K = 5 so far" in text and PRIMARY_COMMAND in text
    k3, k5 = (line for line in text.splitlines() if line.startswith("- **K = "))
    assert k3.startswith("- **K = 3**") and "4.0 % of branches, against 7.0 %" in k3
    assert "-3.0 [-5.0, -1.0] points" in k3 and "p < 0.001" in k3
    # an interim interval that leaves out 0 is nominal: the sequential design, not the interval, decides
    assert "nominally fewer at-fault collisions with controlled futures, which an interim interval does not " \
           "establish, before the stopping rule's first look" in k3
    assert "At equal caution" in k3 and "22.3 m/s: 5.5 %" in k3
    assert "-1.5 [-4.0, +1.0] points; no difference shown" in k3
    assert "no difference shown; the interval rules out differences beyond 3.0 points" in k5
    assert "At equal caution" not in k5  # no speed-matched row for K = 5 yet
    assert "| 3 | 900 | 4.0 % | 7.0 % | -3.0 [-5.0, -1.0] | < 0.001 | – | -1.5 [-4.0, +1.0] | not yet |" in text
    assert "SHA-256 `ffffffffffffffff…`" in text
    at_look = answer({"primary": [{**_primary(3, 1000, 0.04, 0.07, -0.05, -0.01), "z": -2.3, "boundary_z": 4.33}]})
    assert "which an interim interval does not establish: |z| 2.30 against its boundary 4.33 at this look" in at_look


def test_a_final_answer_gives_the_stopping_reasons():
    rule = "interval half-width <= 0.01 at every K"
    results = {"primary": [_primary(3, 4000, 0.06, 0.05, 0.004, 0.016, rule),
                           _primary(5, 4000, 0.05, 0.05, -0.008, 0.008, rule)]}
    text = answer(results)
    assert text.startswith(f"**Final**: the study reached its stopping rule (K = 3: {rule}; K = 5: {rule})")
    assert "more at-fault collisions with controlled futures" in text
    assert "Interim" not in text and PRIMARY_COMMAND not in text
    assert answer({"primary": []}).startswith("`results/study-primary/results.json` holds no primary comparison")


# ---------------------------------------------------------------------------------------------- the manifest


def _manifest() -> list[dict]:
    return json.loads((RESULTS / "MANIFEST.json").read_text())["entries"]


def _result_files() -> list[Path]:
    """The files under results/ that git tracks: a run still writing there, or an ignored local output, is not
    a result."""
    return committed_files(RESULTS)


def test_every_file_under_results_has_exactly_one_manifest_entry():
    entries = _manifest()
    for path in (p for p in _result_files() if not p.name.startswith("MANIFEST.")):
        rel = path.relative_to(RESULTS).as_posix()
        covering = [e["path"] for e in entries
                    if rel == e["path"] or (e["path"].endswith("/") and rel.startswith(e["path"]))]
        assert len(covering) == 1, f"results/{rel}: {len(covering)} entries in results/MANIFEST.json ({covering})"


def test_every_manifest_entry_has_its_fields_and_files():
    files = _result_files()
    for e in _manifest():
        assert e["holds"] and e["command"], e["path"]
        assert e.get("commit") or e.get("pending"), f"{e['path']}: no commit"
        path = RESULTS / e["path"]
        has_files = bool(committed_files(path)) if e["path"].endswith("/") and path.is_dir() else path in files
        if e.get("pending"):
            assert not has_files, f"results/MANIFEST.json: {e['path']} has files now; drop its \"pending\""
        else:
            assert has_files, f"results/MANIFEST.json: {e['path']} does not exist"


def test_results_and_figures_stay_small_and_episode_stores_compressed():
    files = _result_files()
    assert not [p for p in files if p.name.endswith(".jsonl")], "compress episode stores (.jsonl.gz)"
    stores = [p for p in files if p.name.endswith(".jsonl.gz")]
    assert sum(p.stat().st_size for p in files if p not in stores) < 10e6
    # the stores are the runs' own record (a study's grows by about 2 kB a branch: the primary study's rule
    # allows 3,869 branches, about 8 MB): each within its own bound, not in the results' budget
    assert all(p.stat().st_size < 15e6 for p in stores) and sum(p.stat().st_size for p in stores) < 20e6


def test_the_readme_links_and_images_resolve():
    text = (REPO / "README.md").read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    assert "results/figures/demo-cut-in-frame.png" in targets
    missing = [t for t in targets if not t.startswith("http") and not (REPO / t).exists()]
    assert not missing, f"README.md links to missing files: {missing}"
    assert len(text.splitlines()) <= 250
