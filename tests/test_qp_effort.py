"""HPIPM's effort on the recorded QPs: every real-time iteration's QP solved again, its iterations read."""

from __future__ import annotations

import json

from benchmarks.engine.mpc_agent import AgentCaches
from benchmarks.engine.runs import resolve_checkpoint
from benchmarks.speed import mpc_problems, qp_effort
from planner import MPCPlanner, make_config


def test_every_real_time_qp_is_counted(tmp_path):
    """A real 2-s highway episode replayed: one QP per warm-started solve (the first plan starts cold), each
    with HPIPM's iteration count; the summary's shares are shares of those."""
    ep = mpc_problems.record_episode("highway", "controlled", 5, 3, 2.0, resolve_checkpoint("highway", None),
                                     AgentCaches())
    problems, out = tmp_path / "set.npz", tmp_path / "qp.json"
    mpc_problems.save([ep], problems)
    assert qp_effort.main(["--problems", str(problems), "--every", "1", "--no-progress", "--out", str(out)]) == 0
    summary = json.loads(out.read_text())

    planner = MPCPlanner(make_config(samples=5))
    warm, solve_once = [], planner.nlp.solve_once
    planner.nlp.solve_once = lambda solver, *a, **kw: (warm.append(solver is planner.solvers.warm),
                                                       solve_once(solver, *a, **kw))[1]
    mpc_problems.replay(planner, mpc_problems.load(problems)[0])
    assert summary["all"]["qps"] == sum(warm) == summary["by_k"]["5"]["qps"] >= len(ep.problems) - 1
    its = summary["all"]["iterations"]
    assert 1 <= its["median"] <= its["p90"] <= its["p99"] <= summary["iteration_limit"]
    assert 0.0 <= summary["all"]["at_limit_share"] < 0.5


def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path):
    out = tmp_path / "x.json"
    assert qp_effort.main(["--problems", str(tmp_path / "none.npz"), "--out", str(out)]) == 2
    assert "none.npz" in capsys.readouterr().err
    assert qp_effort.main(["--every", "0", "--out", str(out)]) == 2
    assert "--every" in capsys.readouterr().err
    assert not out.exists()
