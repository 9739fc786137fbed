"""`prefcvae bench --agent`: the module found in the current folder, a raising agent's traceback saved and named;
the presets and the closing one-line conclusion."""

from __future__ import annotations

import argparse
import sys

import pytest

import sim
from benchmarks import bench_cli
from benchmarks.cli import main
from benchmarks.engine import runs
from benchmarks.engine.agents import load_factory, traceback_file
from common.errors import InputError
from common.modes import NAMES


def test_a_module_in_the_current_folder_is_found(tmp_path, monkeypatch):
    (tmp_path / "agent_in_cwd.py").write_text("def make(spec):\n    return spec\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    factory = load_factory("agent_in_cwd:make")
    assert factory("spec") == "spec" and str(tmp_path) in sys.path


def test_a_module_found_nowhere_says_what_to_do(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    with pytest.raises(InputError, match="run from the folder that holds it, or set PYTHONPATH"):
        load_factory("no_agent_here_xyz:make")
    (tmp_path / "broken_agent.py").write_text("import no_such_dependency_xyz\n")
    with pytest.raises(InputError, match="No module named 'no_such_dependency_xyz'"):
        load_factory("broken_agent:make")  # found, but what it imports is not: that is what is said


def test_a_raising_agent_gets_its_traceback_saved_and_named(tmp_path, capsys):
    out = tmp_path / "bench"
    code = main(["bench", "--agent", "example_agents:Raising", "--scenarios", "highway", "--episodes", "1",
                 "--max-steps", "5", "--workers", "1", "--no-progress", "--out", str(out)])
    assert code == 1  # every episode failed
    err = capsys.readouterr().err
    saved = traceback_file(out, "highway|example_agents:Raising|k5|e0")
    assert saved.is_file() and "RuntimeError: the agent's own bug" in saved.read_text()
    assert f"tracebacks are in {saved.parent}/" in err and str(saved) in err
    assert err.strip().splitlines()[-1].startswith("conclusion: ")


def _resolve(*argv: str) -> dict:
    parser = argparse.ArgumentParser()
    bench_cli.add_arguments(parser)
    return runs.resolve(parser.parse_args(list(argv)))


def test_the_default_preset_is_the_hard_comparison_and_full_keeps_the_grid():
    cfg = _resolve()
    assert cfg["preset"] == "hard" and cfg["scenarios"] == ["cut-in", "braking"]
    assert cfg["modes"] == ["controlled", "random"] and cfg["episodes"] == 18 and cfg["k_sweep"] == []
    assert set(cfg["scenarios"]) <= set(sim.HARD_SCENARIOS) and len(runs.specs(cfg, runs.Path("x"))) == 72
    full = _resolve("--preset", "full")
    assert full["scenarios"] == list(sim.DEFAULT_SCENARIOS) and full["modes"] == list(NAMES)
    assert full["episodes"] == 4 and full["sweep_scenarios"] == ["highway"] and len(runs.cells(full)) == 6 * 7 + 3 * 3  # the sampled modes at 3 more K
    quick = _resolve("--quick")
    assert quick["preset"] == "quick" and quick["episodes"] == 1 and quick["sim_options"]["duration"] == 3.0
    mine = _resolve("--preset", "full", "--scenarios", "cut-in", "--modes", "cv", "--episodes", "2")
    assert (mine["scenarios"], mine["modes"], mine["episodes"]) == (["cut-in"], ["cv"], 2)  # flags win


def _comparison(scenario: str, only_a: int, only_b: int, pairs: int, p: float) -> dict:
    d = (only_a - only_b) / pairs
    return {"scenario": scenario, "a": "controlled", "b": "random", "k": 5, "pairs": pairs, "difference": d,
            "ci_low": d - 0.1, "ci_high": d + 0.1, "mcnemar_p": p}


def test_the_conclusion_is_one_line_on_the_pooled_comparison():
    tie = {"config": {"primary_k": 5}, "comparisons": [
        _comparison("cut-in", 1, 1, 18, 1.0), _comparison("braking", 0, 1, 18, 1.0),
        _comparison("all", 1, 2, 36, 1.0)]}
    line = bench_cli.conclusion(tie)
    assert "\n" not in line and line.startswith("conclusion: no difference")
    assert "on cut-in, braking" in line and "-0.028" in line and "36 pairs" in line
    assert bench_cli.STUDY_RESULTS in line
    clear = {"config": {"primary_k": 5}, "comparisons": [_comparison("cut-in", 0, 9, 40, 0.004)]}
    assert "gave fewer at-fault collisions than random on cut-in" in bench_cli.conclusion(clear)
    none = {"config": {"primary_k": 5}, "comparisons": []}
    assert "no controlled - random pairs" in bench_cli.conclusion(none)
