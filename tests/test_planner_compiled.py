"""The NLP compiled once and cached on disk (PlannerConfig.jit): the same plans, no second compile."""

from __future__ import annotations

import numpy as np
import pytest

from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig, compiled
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
