"""The NLP compiled once and cached on disk (PlannerConfig.jit): the same plans, no second compile, one compile
for parallel workers, and the solvers that really serve named."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common.errors import InputError
from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig, compiled, solver_identity
from planner.testing import reference, straight_road

SMALL = dict(horizon=4, max_obstacles=1, samples=1, constraint_slots=1, ego_discs=1, lane_change=False)


def _plans(planner: MPCPlanner) -> list:
    t = 0.5 * np.arange(1, 13)
    car = Obstacles(np.stack([np.column_stack([20.0 + 10.0 * t, np.zeros(12)])])[None], np.array([[5.0, 2.0]]))
    ref = reference(straight_road(1), 0, 15.0)
    return [planner.plan(EgoState(2.0 * i, 0.0, 0.0, 15.0), ref, car) for i in range(4)]


def test_compiled_planner_plans_as_the_uncompiled_one_and_compiles_once(tmp_path, monkeypatch):
    monkeypatch.setenv("PREFCVAE_CACHE", str(tmp_path))
    monkeypatch.setenv("PREFCVAE_JIT", "0")
    reference_plans = _plans(MPCPlanner(PlannerConfig(**SMALL)))
    assert not list((tmp_path / "casadi").glob("mpc_*.so"))  # PREFCVAE_JIT=0: no NLP functions compiled
    monkeypatch.setenv("PREFCVAE_JIT", "1")
    planner = MPCPlanner(PlannerConfig(**SMALL))
    libs = list((tmp_path / "casadi").glob("mpc_*.so"))
    assert len(libs) == 1
    assert planner.solvers.constraints.class_name() == "External"
    for a, b in zip(reference_plans, _plans(planner)):
        assert (a.status, a.fallback) == (b.status, b.fallback)
        np.testing.assert_allclose(a.controls, b.controls, atol=1e-8)
    # the next planner of this structure loads the library: compiling again would fail the test
    monkeypatch.setattr(compiled, "_compile", lambda *a: pytest.fail("compiled a second time"))
    again = MPCPlanner(PlannerConfig(**SMALL))
    assert [p.status for p in _plans(again)] == [p.status for p in reference_plans]
    # another structure is another library
    monkeypatch.undo()
    monkeypatch.setenv("PREFCVAE_CACHE", str(tmp_path))
    monkeypatch.setenv("PREFCVAE_JIT", "1")
    MPCPlanner(PlannerConfig(**{**SMALL, "horizon": 5}))
    assert len(list((tmp_path / "casadi").glob("mpc_*.so"))) == 2


def test_without_a_compiler_the_planner_warns_and_runs_uncompiled(tmp_path, monkeypatch):
    monkeypatch.setenv("PREFCVAE_CACHE", str(tmp_path))
    monkeypatch.setenv("PREFCVAE_JIT", "1")
    monkeypatch.setenv("CC", "no-such-compiler")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        planner = MPCPlanner(PlannerConfig(**SMALL))
    assert planner.solvers.constraints.class_name() != "External"
    assert _plans(planner)[0].status == "ok"


CHILD = """
import json, sys
from dataclasses import asdict
from planner import MPCPlanner, PlannerConfig, compiled, solver_identity
cfg = PlannerConfig(**json.loads(sys.argv[1]))
print("ready", flush=True)
with compiled.watch() as log:
    planner = MPCPlanner(cfg)
print(json.dumps({"log": [asdict(r) for r in log], "built": planner.solver_identity()}), flush=True)
"""


def _blocked_flocks() -> int:
    """Processes waiting for a flock (Linux's /proc/locks marks them with '->')."""
    return sum(1 for line in Path("/proc/locks").read_text().splitlines() if "->" in line and "FLOCK" in line)


@pytest.mark.skipif(not Path("/proc/locks").is_file() or shutil.which("cc") is None,
                    reason="needs Linux's /proc/locks and a C compiler")
def test_two_workers_on_an_empty_cache_compile_once(tmp_path):
    """Two processes start on an empty cache while the cache's compile lock is held: both wait on it (a
    worker that did not lock would compile on its own), and once it is free each library is compiled by
    exactly one of them; the other takes that library. Each then runs the compiled functions and the
    riccati QP, as solver_identity foresaw."""
    env = {**os.environ, "PREFCVAE_CACHE": str(tmp_path), "PREFCVAE_JIT": "1"}
    cache = tmp_path / "casadi"
    cache.mkdir()
    lock = open(cache / compiled.LOCK_NAME, "a")
    fcntl.flock(lock, fcntl.LOCK_EX)
    before = _blocked_flocks()
    children = [subprocess.Popen([sys.executable, "-c", CHILD, json.dumps(SMALL)], env=env, stdout=subprocess.PIPE,
                                 text=True, cwd=Path(__file__).resolve().parents[1]) for _ in range(2)]
    try:
        for child in children:
            assert child.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 120
        while _blocked_flocks() < before + 2:  # both wait for the lock
            assert time.monotonic() < deadline, "the workers never waited for the compile lock"
            assert all(c.poll() is None for c in children), "a worker finished without waiting for the lock"
            time.sleep(0.1)
    finally:
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()
    outs = []
    for child in children:
        out, _ = child.communicate(timeout=600)
        assert child.returncode == 0
        outs.append(json.loads(out.strip().splitlines()[-1]))
    records = [r for o in outs for r in o["log"]]
    libraries = sorted(str(p) for p in cache.glob("*.so"))
    assert len(libraries) == 2  # the NLP's functions and the riccati QP
    assert sorted(r["library"] for r in records if r["compiled"]) == libraries  # each compiled exactly once
    # both waited at the first library (the QP's); at the second the later one waits or finds it cached
    waited = [r["library"] for r in records if not r["compiled"]]
    assert 1 <= len(waited) <= 2 and len(set(waited)) == len(waited)
    assert all(r["seconds"] > 0 for r in records)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PREFCVAE_CACHE", str(tmp_path))
        mp.setenv("PREFCVAE_JIT", "1")
        foreseen = solver_identity(PlannerConfig(**SMALL))
    assert [o["built"] for o in outs] == [foreseen] * 2 == [{"solver": "sqp", "qpsol": "riccati", "compiled": True}] * 2


def test_solver_identity_says_what_serves(tmp_path, monkeypatch):
    """Without a compiler the riccati QP cannot serve (HPIPM does) nor the compiled functions: foreseen from
    the config, and read from the built planner alike. PREFCVAE_JIT=0 or jit off: uncompiled."""
    monkeypatch.setenv("PREFCVAE_CACHE", str(tmp_path))
    monkeypatch.setenv("PREFCVAE_JIT", "1")
    monkeypatch.setenv("CC", "no-such-compiler")
    cfg = PlannerConfig(**{**SMALL, "horizon": 3})  # a QP structure no test of this process has loaded
    assert solver_identity(cfg) == {"solver": "sqp", "qpsol": "hpipm", "compiled": False}
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert MPCPlanner(cfg).solver_identity() == solver_identity(cfg)
    monkeypatch.delenv("CC")
    assert solver_identity(PlannerConfig(**SMALL, jit=False))["compiled"] is False
    assert solver_identity(PlannerConfig(**SMALL, solver="ipopt"))["qpsol"] is None
    monkeypatch.setenv("PREFCVAE_JIT", "0")
    assert solver_identity(PlannerConfig(**SMALL, qpsol="hpipm")) == {"solver": "sqp", "qpsol": "hpipm",
                                                                       "compiled": False}
    assert MPCPlanner(PlannerConfig(**SMALL, qpsol="hpipm")).solver_identity() == solver_identity(
        PlannerConfig(**SMALL, qpsol="hpipm"))
    with pytest.raises(InputError, match="PlannerConfig.solver"):
        solver_identity(PlannerConfig(solver="magic"))
