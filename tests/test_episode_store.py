"""episodes.jsonl survives a torn last line and does not pile up retried error rows."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from benchmarks.engine.store import open_store, read_jsonl

HASHES = {"a|cv|k1|e0": "h0", "a|cv|k1|e1": "h1", "a|cv|k1|e2": "h2"}


def _write(path, rows, tail=""):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + tail)


def test_resume_repairs_a_torn_tail_and_drops_errors_it_retries(tmp_path):
    path = tmp_path / "episodes.jsonl"
    ok = {"key": "a|cv|k1|e0", "status": "ok", "spec_hash": "h0", "collision": False}
    stale = {"key": "a|cv|k1|e1", "status": "ok", "spec_hash": "OTHER", "collision": True}  # another spec
    err = {"key": "a|cv|k1|e2", "status": "error", "spec_hash": "h2", "error": "boom"}
    foreign = {"key": "b|cv|k1|e0", "status": "ok", "spec_hash": "x"}  # not in this run: kept untouched
    _write(path, [ok, stale, err, foreign], tail='{"key": "a|cv|k1|e1", "status": "o')  # killed mid-write
    with pytest.warns(UserWarning, match="unreadable row"):
        store, done = open_store(path, HASHES, resume=True)
    assert list(done) == ["a|cv|k1|e0"]
    store({"key": "a|cv|k1|e2", "status": "ok", "collision": True})
    store.close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no torn line is left
        rows = read_jsonl(path)
    assert [(r["key"], r["status"]) for r in rows] == [
        ("a|cv|k1|e0", "ok"), ("b|cv|k1|e0", "ok"), ("a|cv|k1|e2", "ok")]
    assert rows[-1]["spec_hash"] == "h2"


def test_a_fresh_run_keeps_the_old_file_aside(tmp_path):
    path = tmp_path / "episodes.jsonl"
    _write(path, [{"key": "a|cv|k1|e0", "status": "ok", "spec_hash": "h0"}])
    store, done = open_store(path, HASHES, resume=False)
    store.close()
    assert done == {} and path.read_text() == ""
    assert read_jsonl(tmp_path / "episodes.jsonl.prev")[0]["key"] == "a|cv|k1|e0"


def test_compare_runs_names_the_differing_fields_and_ignores_timings():
    from benchmarks.study.compare import differences

    a = [{"key": "s|cv|k1|e0", "collision": False, "wall_s": 1.0}, {"key": "s|cv|k1|e1", "collision": True}]
    b = [{"key": "s|cv|k1|e0", "collision": True, "wall_s": 2.0}, {"key": "s|cv|k1|e2", "collision": True}]
    assert differences(a, b) == ["s|cv|k1|e1: only in the first run", "s|cv|k1|e2: only in the second run",
                                 "s|cv|k1|e0 collision: False != True"]
    assert differences(a[:1], [dict(a[0], wall_s=9.0)]) == []


def test_paired_comparison_counts_discordant_at_fault_pairs_and_fallbacks(tmp_path):
    from benchmarks.study.compare import paired
    from benchmarks.study.plots import plot_paired_runs
    from docs.gen.tables_closed_loop import planner_ab

    def row(sc, e, at_fault, fallbacks, k=5, ms=None):
        return {"key": f"{sc}|random|k{k}|e{e}", "status": "ok", "scenario": sc, "k": k, "at_fault": at_fault,
                "fallbacks": fallbacks, "plans": 10, "solve_ms": ms}

    a = [row("cut-in", 0, True, 2), row("cut-in", 1, True, 2), row("highway", 0, False, 0)]
    b = [row("cut-in", 0, False, 1), row("cut-in", 1, True, 0), row("highway", 0, False, 0),
         row("highway", 1, True, 0)]  # only in b: not a pair
    res = paired(a, b)
    cut, total = res["rows"][0], res["total"]
    assert (cut["pairs"], cut["first_at_fault"], cut["second_at_fault"]) == (2, 2, 1)
    assert (total["pairs"], total["only_first"], total["only_second"], total["mcnemar_p"]) == (3, 1, 0, 1.0)
    assert (cut["first_fallback_rate"], cut["second_fallback_rate"]) == (0.2, 0.05)
    assert "| **all** | 3 | 2/3 [" in planner_ab(res)
    assert res["total"]["first_solve_ms_p95"] is None  # runs without the plans' solve times
    # the solve times of every plan, pooled per scenario, per group (default / hard scenarios) and in all
    a = [row("cut-in", 0, False, 0, ms=[1.0] * 19 + [30.0]), row("highway", 0, False, 0, ms=[2.0, 4.0])]
    b = [row("cut-in", 0, False, 0, ms=[1.0] * 20), row("highway", 0, False, 0, ms=[3.0, 3.0])]
    timed = paired(a, b)
    assert [g["scenario"] for g in timed["groups"]] == ["default scenarios", "hard scenarios"]
    hard, default = timed["groups"][1], timed["groups"][0]
    assert (hard["first_solve_ms_median"], hard["first_solve_ms_p95"], hard["second_solve_ms_p95"]) == (1.0, 2.45, 1.0)
    assert (default["first_solve_ms_median"], default["second_solve_ms_median"]) == (3.0, 3.0)
    assert timed["total"]["first_solve_ms_p95"] == round(float(np.percentile([1.0] * 19 + [30.0, 2.0, 4.0], 95)), 2)
    assert "| hard scenarios | 1 |" in planner_ab(timed) and "1.0 / 2.5 |" in planner_ab(timed)
    two_k = paired(a + [row("cut-in", 0, False, 0, k=9)], b + [row("cut-in", 0, True, 0, k=9)])
    assert [r["scenario"] for r in two_k["rows"]] == ["cut-in, K = 5", "cut-in, K = 9", "highway, K = 5"]
    png = plot_paired_runs(res, tmp_path / "paired.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_runs_of_other_seeds_are_pooled_as_distinct_episodes(tmp_path):
    """``compare_runs A,A2 B,B2``: the runs of two base seeds share their keys; pooled, every episode is its
    own pair (keyed by its episode seed too), so 2 + 2 episodes make 4 pairs, not 2."""
    from benchmarks.study.compare import load_side, paired

    def write(name, seed, at_fault):
        path = tmp_path / name / "episodes.jsonl"
        path.parent.mkdir()
        path.write_text("".join(json.dumps({"key": f"cut-in|random|k5|e{e}", "status": "ok", "scenario": "cut-in",
                                            "k": 5, "seed": seed * 100 + e, "at_fault": f, "fallbacks": 0,
                                            "plans": 10}) + "\n" for e, f in enumerate(at_fault)))
        return str(path.parent)

    first = ",".join([write("a0", 0, [True, False]), write("a1", 1, [False, False])])
    second = ",".join([write("b0", 0, [True, False]), write("b1", 1, [True, False])])
    assert len(load_side(first)) == 4 and len({r["key"] for r in load_side(first)}) == 4
    total = paired(load_side(first), load_side(second))["total"]
    assert (total["pairs"], total["first_at_fault"], total["second_at_fault"], total["only_second"]) == (4, 1, 2, 1)
    assert len(load_side(first.split(",")[0])) == 2  # one run: its own keys
