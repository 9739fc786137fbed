"""The study's pages read what the study writes: the README's answer and the results page's study and
discordance sections are built from a results object that ``benchmarks.study.analysis`` made from branch
rows (so a renamed field shows here), say "not yet run" with the command while a file is missing, and link
a figure only when the site serves it (``docs/gen/figures.py``, read by ``docs/hooks.py``)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from benchmarks.study import analysis, protocol
from benchmarks.study.analysis import RULE_REASONS
from benchmarks.study.study_report import answer as report_answer
from docs.gen import figures, study
from docs.gen.tables import render
from docs.gen.tables_answer import PRIMARY_COMMAND, answer

REPO = Path(__file__).resolve().parents[1]
PRIMARY = REPO / "benchmarks" / "protocols" / "primary.toml"
SCENARIOS = ["braking", "cut-in"]


@pytest.fixture(scope="module")
def proto():
    return protocol.load(PRIMARY, check_model=False)


def _rows(proto, n: int = 60) -> list[dict]:
    """Branch rows of every arm on ``n`` episodes of two scenarios: controlled collides less and drives
    slower than random; the slow random arm is slower still."""
    rng = np.random.default_rng(0)
    speed = {"controlled": 22.0, "random": 24.0, "inferred": 23.0, "oracle": 24.5, "cv": 23.5}
    rate = {"controlled": 0.05, "random": 0.15, "inferred": 0.1, "oracle": 0.0, "cv": 0.2}
    rows = []
    for s in SCENARIOS:
        for e in range(n):
            for arm in proto.arms:
                slow = arm.get("speed_factor", 1.0) < 1
                at_fault = bool(rng.random() < (0.08 if slow else rate[arm["mode"]]))
                rows.append({"kind": "branch", "phase": "main", "status": "ok", "scenario": s, "episode": e,
                             "event": 0, "arm": arm["name"], "at_fault": at_fault,
                             "mean_speed": speed[arm["mode"]] - (3.0 if slow else 0.0) + rng.normal(0, 0.3),
                             "tit_s2": float(rng.exponential(0.2)) + 0.3 * at_fault, "progress_m": 180.0,
                             "max_abs_jerk_mps3": 2.0, "slow_time_s": 0.0, "min_ttc_s": 2.0, "tet_s": 0.1,
                             "max_drac_mps2": 1.0, "min_gap_m": 3.0, "in_loop_min_ade_m": 1.5 + rng.random(),
                             "criticality": float(rng.uniform(0, 5)), "wall_s": 1.0, "sim_s": 0.5,
                             "predict_s": 0.1, "plan_s": 0.2})
            rows.append({"kind": "prefix", "status": "ok", "scenario": s, "episode": e, "wall_s": 12.0})
    return rows


def _plan(looks=(100, 200, 300, 400)) -> dict:
    return {"qualified": SCENARIOS, "looks": list(looks), "target_branches": looks[-1],
            "candidates": {s: {"branches": 4, "random_rate": 0.25, "oracle_rate": 0.0, "qualified": True}
                           for s in SCENARIOS}}


@pytest.fixture(scope="module")
def results(proto):
    return json.loads(json.dumps(analysis.analyse(proto, _plan(), _rows(proto), None), default=str))


def test_the_readme_answer_reads_the_fields_the_analysis_writes(results, tmp_path):
    (tmp_path / "results" / "study-primary").mkdir(parents=True)
    (tmp_path / "results/study-primary/results.json").write_text(json.dumps(results))
    block = "<!-- results: results/study-primary/results.json table=answer -->\n<!-- /results -->\n"
    text = render(block, tmp_path)
    prim = {r["k"]: r for r in results["primary"]}
    assert {3, 5} == set(prim) and all(r["n_pairs"] == 120 for r in prim.values())
    for k, r in prim.items():
        line = next(x for x in text.splitlines() if x.startswith(f"- **K = {k}**"))
        assert f"{100 * r['controlled_rate']:.1f} % of branches, against {100 * r['random_rate']:.1f} %" in line
        assert f"{100 * r['difference']:+.1f} [{100 * r['ci_low']:+.1f}, {100 * r['ci_high']:+.1f}] points" in line
        assert "(Holm " in line and "120 pairs" in line
        m = next(m for m in results["speed_matched"] if m["k"] == k)
        assert m["difference"] is not None and f"{m['controlled_speed']:.1f} m/s" in line
        assert "At equal caution" in line and "–" not in line.split("At equal caution")[1].split("points")[0]
    assert "**Interim**" in text  # 120 pairs, short of every look: no stopping reason yet
    assert "SHA-256" in text


def _stopping_reasons(proto) -> list[str]:
    """Each of the stopping rule's reasons, as benchmarks.study.analysis.stopping words it."""
    def row(lo, hi, n, z, bound):
        return {"ci_low": lo, "ci_high": hi, "n_pairs": n, "z": z, "boundary_z": bound}

    no_errors = {"branches": 10, "share": 0.0, "errored": 0}
    plan = {"looks": [100, 200]}
    reasons = [
        analysis.stopping(proto, plan, [row(-0.01, 0.01, 50, 0.1, None)] * 2, no_errors),
        analysis.stopping(proto, plan, [row(-0.2, -0.05, 120, -3.5, 2.96)] * 2, no_errors),
        analysis.stopping(proto, plan, [row(-0.2, 0.1, 250, -0.5, 2.0)] * 2, no_errors),
        analysis.stopping(proto, plan, [row(-0.2, 0.1, 50, -0.5, None)] * 2,
                          {"branches": 100, "share": 0.02, "errored": 2}),
    ]
    assert all(reasons) and len(set(reasons)) == 4, reasons
    return reasons


def test_every_stopping_rule_reason_reads_as_final_and_a_pause_as_interim(proto):
    def prim(k, reason):
        return {"k": k, "n_pairs": 500, "controlled_rate": 0.05, "random_rate": 0.07, "difference": -0.02,
                "ci_low": -0.03, "ci_high": -0.01, "p": 0.001, "p_holm": 0.002, "stopped_because": reason}

    for reason in _stopping_reasons(proto):
        assert reason.startswith(RULE_REASONS)
        text = answer({"primary": [prim(3, reason), prim(5, reason)]})
        assert text.startswith(f"**Final**: the study reached its stopping rule (K = 3: {reason}")
    for pause in ("budget (resume with the same command)", "--max-branches 20"):
        text = answer({"primary": [prim(3, pause), prim(5, pause)]})
        assert text.startswith("**Interim**") and f"(paused: {pause})" in text and PRIMARY_COMMAND in text
        assert "| not yet |" in text
    text = answer({"primary": [prim(3, "not stopped (report only)"), prim(5, None)]})
    assert text.startswith("**Interim**") and "paused" not in text and "| not yet |" in text


def test_an_extrapolated_equal_caution_comparison_says_so():
    prim = {"k": 3, "n_pairs": 500, "controlled_rate": 0.05, "random_rate": 0.07, "difference": -0.02,
            "ci_low": -0.03, "ci_high": -0.01, "p": 0.001, "stopped_because": None}
    m = {"k": 3, "controlled_speed": 19.0, "random_rate_at_controlled_speed": 0.04, "difference": 0.01,
         "ci_low": -0.02, "ci_high": 0.04}
    assert "extrapolated" not in answer({"primary": [prim], "speed_matched": [dict(m, bracketed=True)]})
    assert "19.0 m/s, extrapolated beyond random's speeds" in answer(
        {"primary": [prim], "speed_matched": [dict(m, bracketed=False)]})


def test_the_study_sections_say_not_yet_run_with_their_commands(tmp_path):
    text = study.study_markdown(tmp_path)
    assert text.startswith("**Not yet run.**") and study.STUDY_COMMAND in text and "![" not in text
    text = study.discordance_markdown(tmp_path)
    assert text.startswith("**Not yet run.**") and "--out results/discordance" in text
    assert study.discordance_command().startswith("python -m benchmarks.research.discordance --scenario braking")


def test_the_study_section_shows_the_answer_tables_and_only_the_figures_there_are(results, tmp_path):
    folder = tmp_path / "study-primary"
    folder.mkdir()
    (folder / "results.json").write_text(json.dumps(results))
    text = study.study_markdown(tmp_path)
    said = report_answer(results)
    assert f"**Answer.** {said[:1].upper()}{said[1:]}" in text
    for heading in ("Primary: at-fault collision per branch", "Safety at equal caution", "The arms"):
        assert f"#### {heading}" in text
    assert all(f"| `{s}` |" in text for s in SCENARIOS)  # candidates and strata
    assert all(f"| {name} (`" in text for name in results["paired"])
    assert "![" not in text  # no figure written yet: none linked
    shutil.copy(REPO / "results" / "figures" / "demo-cut-in-frame.png", folder / "forest.png")
    text = study.study_markdown(tmp_path)
    links = re.findall(r"!\[[^\]]*\]\(\.\./([^)]+)\)", text)
    assert links == ["figures/study-primary/forest.png"]
    assert set(links) <= set(figures.figure_uris(tmp_path))


def test_the_discordance_section_gives_the_command_that_made_its_file(tmp_path):
    r = {"scenario": "braking", "k": 3, "episodes": 10, "seed": 0, "duration_s": 20.0,
         "other_cpu_path": {"MKL_CBWR": "SSE4_2"},
         "whole_episodes": {"pairs": 10, "discordant": 3, "share": 0.3},
         "branches_default": {"pairs": 24, "discordant": 2, "share": 2 / 24},
         "branches_other_cpu_path": {"pairs": 24, "discordant": 2, "share": 2 / 24},
         "branch_outcomes_flipped": {"outcomes": 48, "flipped": 1, "share": 1 / 48}}
    (tmp_path / "discordance").mkdir()
    (tmp_path / "discordance" / "discordance.json").write_text(json.dumps(r))
    text = study.discordance_markdown(tmp_path)
    assert ("`python -m benchmarks.research.discordance --scenario braking --k 3 --episodes 10 --duration 20 "
            "--out results/discordance`") in text
    assert "| whole episodes (20 s) | 10 | 3 | 30.0 % [10.8 %, 60.3 %] |" in text  # with its Wilson interval
    assert "| event branches | 24 | 2 | 8.3 % [2.3 %, 25.8 %] |" in text
    assert "`MKL_CBWR=SSE4_2`" in text and "1 of 48 (2.1 %)" in text and "![" not in text


def test_the_site_serves_every_result_folders_figures_under_their_folder(tmp_path):
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "a.png").write_bytes(b"x")
    (tmp_path / "figures" / "notes.txt").write_text("x")
    (tmp_path / "study-primary" / "sub").mkdir(parents=True)
    for name in ("study-primary/forest.png", "study-primary/sub/b.png", "study-primary/results.json"):
        (tmp_path / name).write_bytes(b"x")
    assert set(figures.figure_uris(tmp_path)) == {"figures/a.png", "figures/notes.txt", "figures/study-primary/forest.png",
                                                  "figures/study-primary/sub/b.png"}
    for uri, path in figures.figure_uris().items():  # the real results/: every link on the pages resolves here
        assert path.is_file() and uri == figures.site_path(path)


def test_results_md_calls_an_interim_interval_that_leaves_out_0_nominal():
    row = {"k": 3, "n_pairs": 900, "controlled_rate": 0.04, "random_rate": 0.07, "difference": -0.03,
           "ci_low": -0.05, "ci_high": -0.01, "p_holm": 0.01}
    interim = report_answer({"primary": [row], "speed_matched": [], "stopped_because": None})
    assert "nominally fewer (an interim interval, not a finding) at-fault collisions" in interim
    final = report_answer({"primary": [row], "speed_matched": [], "stopped_because": "last look reached (3869 branches)"})
    assert "gave fewer at-fault collisions" in final and "nominally" not in final
