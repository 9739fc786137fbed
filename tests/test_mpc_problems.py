"""The MPC problem set recorded from the closed loop: stored exactly, replayed to the same plans."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.engine.mpc_agent import AgentCaches
from benchmarks.engine.runs import resolve_checkpoint
from benchmarks.speed import mpc_problems
from common.errors import InputError
from planner import MPCPlanner, make_config


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two short real episodes (controlled K = 5 on highway, random K = 5 on SUMO cut-in), saved and loaded."""
    caches = AgentCaches()
    episodes = [mpc_problems.record_episode(s, m, 5, 3, 2.0, resolve_checkpoint(s, None), caches)
                for s, m in (("highway", "controlled"), ("sumo-cut-in", "random"))]
    path = tmp_path_factory.mktemp("problems") / "set.npz"
    mpc_problems.save(episodes, path)
    return episodes, mpc_problems.load(path)


def test_the_file_holds_every_plan_call_exactly(recorded):
    episodes, loaded = recorded
    assert [e.cell for e in loaded] == ["highway|controlled|k5", "sumo-cut-in|random|k5"]
    for a, b in zip(episodes, loaded):
        assert len(a.problems) == len(b.problems) == 10  # 2 s at the loop's 5 Hz
        for pa, pb in zip(a.problems, b.problems):
            np.testing.assert_array_equal(pa.ego.as_array(), pb.ego.as_array())
            np.testing.assert_array_equal(pa.obstacles.centers, pb.obstacles.centers)
            np.testing.assert_array_equal(pa.obstacles.headings, pb.obstacles.headings)
            np.testing.assert_array_equal(pa.reference.lanes, pb.reference.lanes)
            np.testing.assert_array_equal(pa.reference.lane_mask, pb.reference.lane_mask)
            assert pa.recorded_status == pb.recorded_status
    assert any(len(p.obstacles.centers) for e in loaded for p in e.problems)


def test_replaying_gives_the_same_plans_twice_and_the_loops_statuses(recorded):
    _, loaded = recorded
    planner = MPCPlanner(make_config(samples=5, max_obstacles=8, time_budget_ms=None))
    for ep in loaded:
        first, second = mpc_problems.replay(planner, ep), mpc_problems.replay(planner, ep)
        for a, b in zip(first, second):
            np.testing.assert_array_equal(a.controls, b.controls)
            assert a.status == b.status
        assert [p.status for p in first] == [p.recorded_status for p in ep.problems]


def test_a_missing_or_foreign_file_is_one_clear_error(tmp_path):
    with pytest.raises(InputError, match="no MPC problem set"):
        mpc_problems.load(tmp_path / "absent.npz")
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        mpc_problems.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(InputError, match="missing"):
        mpc_problems.load(other)


def test_cli_rejects_an_unknown_scenario(capsys):
    assert mpc_problems.main(["--scenarios", "nowhere", "--out", "/tmp/never.npz"]) == 2
    assert "nowhere" in capsys.readouterr().err


def test_the_recorded_table_counts_each_plans_sqp_iterations(recorded):
    """``benchmarks.speed mpc``'s records carry every plan's SQP iterations (all its solves), the same on a second
    replay (they do not depend on the machine), and its CPU time; the rows their mean and p95 (the CPU time's
    median and p95); a revision's records without them give rows without them."""
    from benchmarks.speed.mpc import replay_records, summarize_records

    _, loaded = recorded
    first, second = replay_records(loaded), replay_records(loaded)
    assert [r[7] for r in first] == [r[7] for r in second]
    its = [r[7] for r in first]
    assert all(isinstance(i, int) and i >= 0 for i in its)
    assert max(its) > 1 and sum(its) > len(its)  # not one iteration a plan everywhere
    row = next(r for r in summarize_records("planner", first, {}) if r["group"] == "all")
    assert row["iterations_mean"] == round(float(np.mean(its)), 2)
    assert row["iterations_p95"] == float(np.percentile(its, 95))
    cpu = [r[8] for r in first]
    assert all(c > 0 for c in cpu) and row["cpu_median_ms"] == round(float(np.median(cpu)), 2)
    bare = next(r for r in summarize_records("rev", [r[:7] for r in first], {}) if r["group"] == "all")
    assert "iterations_mean" not in bare and "cpu_median_ms" not in bare
