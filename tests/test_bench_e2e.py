"""End to end: real simulators, real predictor checkpoint, real CasADi MPC, a few steps each."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.cli import main
from benchmarks.engine.store import read_jsonl
from benchmarks.study import report
from common.modes import NAMES as MODES

pytestmark = pytest.mark.slow

ROW_FIELDS = ["scenario", "mode", "k", "episodes", "collisions", "collision_rate", "collision_ci_low",
              "collision_ci_high", "mean_speed", "progress_m", "min_ttc_s_p5", "near_miss_rate",
              "offroad_rate", "jerk_rms", "solve_ms_median", "solve_ms_p95", "fallback_rate",
              "predict_ms_median", "stop_rate", "min_ttc_s_median", "tet_s", "tit_s2", "max_drac_mps2", "min_gap_m",
              "impact_speed_mps", "in_loop_min_ade_m", "max_abs_jerk_mps3", "slow_time_s"]
EPISODE_FIELDS = ["collision", "collision_time_s", "collision_with", "offroad", "progress_m", "mean_speed",
                  "min_ttc_s", "min_distance_m", "near_miss_events", "jerk_rms", "solve_ms_median", "solve_ms_p95",
                  "fallbacks", "predict_ms_median", "styles_met", "dominant_style", "tet_s", "tit_s2",
                  "max_drac_mps2", "min_gap_m", "impact_speed_mps", "max_abs_jerk_mps3", "slow_time_s",
                  "in_loop_min_ade_m"]
# what the simulator + planner decide (timings excluded: they are measurements of the machine)
OUTCOME_FIELDS = ["steps", "collision", "collision_with", "offroad", "progress_m", "mean_speed", "min_ttc_s",
                  "min_distance_m", "near_miss_events", "jerk_rms", "fallbacks", "styles_met"]


def _bench(out: Path, *extra: str) -> int:
    return main(["bench", "--out", str(out), "--no-progress", *extra])


def test_every_backend_and_mode_writes_all_outputs(tmp_path):
    out = tmp_path / "bench"
    rc = _bench(out, "--scenarios", "highway,sumo-highway", "--modes", ",".join(MODES), "--episodes", "1",
                "--max-steps", "6", "--k", "3",
                "--workers", "2", "--no-k-sweep", "--record")
    assert rc == 0
    for name in ("results.json", "results.csv", "results.md", "episodes.jsonl", "collision_rate.png",
                 "safety_vs_progress.png"):
        assert (out / name).stat().st_size > 0, name
    assert not (out / "collision_vs_k.png").exists()  # no K sweep: no figure (not an empty one)
    res = json.loads((out / "results.json").read_text())
    assert set(res) >= {"config", "rows", "paired", "by_style"}
    assert res["config"]["checkpoints"]["highway"] and res["config"]["versions"]["casadi"]
    cells = {(r["scenario"], r["mode"]) for r in res["rows"]}
    assert cells == {(s, m) for s in ("highway", "sumo-highway") for m in MODES}
    for r in res["rows"]:
        assert set(ROW_FIELDS) <= set(r), set(ROW_FIELDS) - set(r)
        assert r["episodes"] == 1 and r["errors"] == 0, r
        assert r["solve_ms_median"] > 0 and r["mean_speed"] > 0
    assert {(p["scenario"], p["k"]) for p in res["paired"]} == {("highway", 3), ("sumo-highway", 3)}
    assert all(p["pairs"] == 1 and 0 <= p["mcnemar_p"] <= 1 for p in res["paired"])
    rows = read_jsonl(out / "episodes.jsonl")
    assert len(rows) == 2 * len(MODES) and all(r["status"] == "ok" and r["steps"] <= 6 for r in rows)
    for r in rows:
        assert set(EPISODE_FIELDS) <= set(r)
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert set(ROW_FIELDS) <= set(header)
    assert header == report.ROW_FIELDS and all(list(r) == header for r in res["rows"])  # one registry: no drift
    assert "| highway | controlled | 3 | 1 |" in (out / "results.md").read_text()
    assert sorted(p.name for p in (out / "gifs").iterdir()) == sorted(f"highway_{m}_k3.gif" for m in MODES)


def _outcomes(out: Path) -> dict:
    return {r["key"]: {f: r[f] for f in OUTCOME_FIELDS} for r in read_jsonl(out / "episodes.jsonl")}


def test_paired_comparison_is_reproducible(tmp_path):
    args = ("--scenarios", "highway", "--modes", "controlled,random", "--episodes", "2", "--max-steps", "10",
            "--seed", "3", "--no-k-sweep")
    assert _bench(tmp_path / "a", *args, "--workers", "1") == 0
    assert _bench(tmp_path / "b", *args, "--workers", "2") == 0  # other process layout, other order
    a, b = _outcomes(tmp_path / "a"), _outcomes(tmp_path / "b")
    assert len(a) == 4 and a == b
    # the paired episodes share their traffic: same seed for controlled and random
    rows = {r["key"]: r for r in read_jsonl(tmp_path / "a" / "episodes.jsonl")}
    assert rows["highway|controlled|k5|e1"]["seed"] == rows["highway|random|k5|e1"]["seed"]
    pa = json.loads((tmp_path / "a" / "results.json").read_text())["paired"]
    pb = json.loads((tmp_path / "b" / "results.json").read_text())["paired"]
    assert pa == pb and pa[0]["pairs"] == 2


def test_killed_run_resumes_without_repeating(tmp_path):
    out = tmp_path / "bench"
    cmd = [sys.executable, "-m", "benchmarks.cli", "bench", "--out", str(out), "--no-progress",
           "--scenarios", "highway", "--modes", "cv,static", "--episodes", "3", "--max-steps", "10", "--workers", "1", "--no-k-sweep"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and len(read_jsonl(out / "episodes.jsonl")) < 2:
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the run and its worker, mid-episode
        proc.wait()
    first = {r["key"]: r for r in read_jsonl(out / "episodes.jsonl")}
    assert 2 <= len(first) < 6 and not (out / "results.json").exists()
    assert main(["bench", "--out", str(out), "--no-progress", "--resume", *cmd[7:]]) == 0
    rows = read_jsonl(out / "episodes.jsonl")
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)) == 6  # nothing repeated, nothing missing
    for r in rows:
        if r["key"] in first:
            assert r == first[r["key"]]  # the finished rows were kept, not re-run
    res = json.loads((out / "results.json").read_text())
    assert res["config"]["resumed_episodes"] == len(first)
    assert all(r["episodes"] == 3 for r in res["rows"])


def test_failing_episode_is_retried_then_an_error_row(tmp_path):
    out = tmp_path / "bench"
    assert _bench(out, "--scenarios", "highway", "--modes", "cv", "--episodes", "1", "--max-steps", "5",
                  "--workers", "1", "--episode-timeout", "0.5", "--no-k-sweep") == 1  # every episode failed
    (row,) = read_jsonl(out / "episodes.jsonl")
    assert row["status"] == "error" and row["attempts"] == 2 and "timed out" in row["error"]
    res = json.loads((out / "results.json").read_text())
    assert res["rows"][0]["errors"] == 1 and res["rows"][0]["episodes"] == 0


def test_demo_writes_a_gif(tmp_path):
    from PIL import Image

    out = tmp_path / "demo.gif"
    assert main(["demo", "--scenario", "highway", "--mode", "controlled", "--k", "3", "--max-steps", "6",
                 "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 3 and im.size[0] > 300  # one frame per MPC solve (every 0.2 s)
