"""The closed-loop effort count: every plan() call of a real episode, its solver calls and iterations."""

from __future__ import annotations

import json

from benchmarks.speed import loop_effort


def test_every_plan_call_is_counted_with_its_iterations(tmp_path):
    """A real 2-s highway episode: one record per plan() call (the loop plans at 5 Hz), each call's iterations
    the sum of its solver calls', the first a solve from scratch; the summary's counts add up."""
    out = tmp_path / "effort.json"
    assert loop_effort.main(["--scenarios", "highway", "--modes", "controlled", "--episodes", "1", "--duration",
                             "2", "--no-progress", "--out", str(out)]) == 0
    summary = json.loads(out.read_text())
    a = summary["all"]
    assert a["calls"] == 10 and sum(a["outcomes"].values()) == 10
    assert 1 <= a["iterations"]["median"] <= a["iterations"]["p95"] <= a["iterations"]["p99"]
    assert summary["by_scenario"]["highway"]["calls"] == 10
    assert 0.0 <= a["at_least_15"]["share"] <= a["at_least_9"]["share"] <= a["at_least_6"]["share"] <= 1.0
    calls = loop_effort.drive("highway", "controlled", 5, 0, 0, 1.0, {}, None)
    assert len(calls) == 5 and calls[0]["solves"][0].startswith("mpc:")  # the first plan: from scratch
    for c in calls:
        assert c["iterations"] == sum(int(s.split(":")[1]) for s in c["solves"]) and c["ms"] > 0


def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path):
    assert loop_effort.main(["--scenarios", "nowhere", "--out", str(tmp_path / "x.json")]) == 2
    assert "nowhere" in capsys.readouterr().err
    assert loop_effort.main(["--planner-option", "horizon=0", "--out", str(tmp_path / "x.json")]) == 2
    assert "PlannerConfig.horizon" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
