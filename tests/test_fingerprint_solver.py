"""An episode's fingerprint names the QP solver in use and whether the compiled functions serve; a resume
never mixes two solvers' episodes."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from benchmarks.engine.episode import EpisodeSpec
from benchmarks.engine.runs import DEFAULT_SOLVER, spec_hash, spec_solver

BENCH = ["bench", "--scenarios", "highway", "--modes", "cv", "--episodes", "1", "--duration", "1", "--no-k-sweep",
         "--workers", "0", "--no-progress"]


def _bench(out, env_extra: dict, resume: bool = False) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0", **env_extra}
    return subprocess.run([sys.executable, "-m", "benchmarks.cli", *BENCH, "--out", str(out),
                           *(["--resume"] if resume else [])], capture_output=True, text=True, env=env, timeout=600)


def test_rows_record_the_solver_and_a_resume_with_another_is_refused(tmp_path):
    # the tests run the uncompiled functions (PREFCVAE_JIT=0, as a machine without a compiler would)
    first = _bench(tmp_path, {"PREFCVAE_JIT": "0"})
    assert first.returncode == 0, first.stderr[-2000:]
    row = json.loads((tmp_path / "episodes.jsonl").read_text().splitlines()[0])
    assert row["solver"] == {**DEFAULT_SOLVER, "compiled": False}
    again = _bench(tmp_path, {"PREFCVAE_JIT": "1"}, resume=True)  # a machine that compiles them
    assert again.returncode == 2
    err = again.stderr.strip().splitlines()[-1]
    assert "ran sqp with riccati, uncompiled" in err and "would use sqp with riccati, compiled" in err
    assert "another --out" in err and "episodes.jsonl" in err
    assert len((tmp_path / "episodes.jsonl").read_text().splitlines()) == 1  # nothing written was lost
    same = _bench(tmp_path, {"PREFCVAE_JIT": "0"}, resume=True)  # the same solver resumes: nothing to run again
    assert same.returncode == 0 and "1 already done" in same.stderr


def test_the_fingerprint_changes_with_the_solver_but_not_for_the_default(monkeypatch):
    monkeypatch.setenv("PREFCVAE_JIT", "1")
    spec = EpisodeSpec(scenario="highway", mode="cv", k=1, episode=0, seed=1)
    assert spec_solver(spec) == DEFAULT_SOLVER
    compiled_hash = spec_hash(spec)
    hpipm = EpisodeSpec(scenario="highway", mode="cv", k=1, episode=0, seed=1, planner_options={"qpsol": "hpipm"})
    assert spec_solver(hpipm)["qpsol"] == "hpipm" and spec_hash(hpipm) != compiled_hash
    user = EpisodeSpec(scenario="highway", mode="agent", k=1, episode=0, seed=1, agent="m:f")
    assert spec_solver(user) is None
