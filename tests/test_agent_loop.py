"""A user's agent runs through the same closed loop, metrics and report as the predictor + MPC agent."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.cli import main
from benchmarks.engine.episode import run_agent
from benchmarks.engine.rollout import EpisodeLog, rollout
from benchmarks.metrics.episode import METRICS, jerk_rms, outcome, safety, styles_met


def test_bench_runs_a_user_agent_through_the_report(tmp_path):
    out = tmp_path / "bench"
    code = main(["bench", "--agent", "example_agents:lane_keeper", "--modes", "cv", "--scenarios",
                 "highway,sumo-highway", "--episodes", "2", "--duration", "2", "--no-k-sweep", "--workers", "1",
                 "--no-progress", "--out", str(out)])
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    cells = {(r["scenario"], r["mode"]): r for r in results["rows"]}
    for scenario in ("highway", "sumo-highway"):
        for mode in ("example_agents:lane_keeper", "cv"):
            row = cells[(scenario, mode)]
            assert row["episodes"] == 2 and row["errors"] == 0
            assert row["progress_m"] > 10.0  # 2 s at highway speed
    agent_rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    mine = [r for r in agent_rows if r["agent"] == "example_agents:lane_keeper"]
    assert len(mine) == 4 and all(r["status"] == "ok" and r["steps"] == 20 for r in mine)
    assert all(r["plans"] == 0 and r["solve_ms_median"] is None for r in mine)  # no planner: no solve figures
    assert "example_agents:lane_keeper" in (out / "results.md").read_text()


@pytest.mark.parametrize("target, message", [
    ("example_agents", "expected package.module:factory"),
    ("no_such_module_xyz:f", "cannot import module"),
    ("example_agents:missing", "has no attribute"),
])
def test_a_bad_agent_target_is_one_line_and_exit_2(tmp_path, capsys, target, message):
    assert main(["bench", "--agent", target, "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_run_agent_from_python_and_a_non_agent_is_refused():
    from example_agents import LaneKeeper, NoAct

    from common.errors import InputError

    agent = LaneKeeper()
    row = run_agent("highway", agent, seed=3, max_steps=15, duration=5.0)
    assert row["steps"] == 15 and agent.calls == 15 and row["mode"] == "lane-keeper"
    assert row["collision"] is False and row["progress_m"] > 5.0
    with pytest.raises(InputError, match="without act"):
        run_agent("highway", NoAct(), seed=3, max_steps=5)


def _log(speeds, ttc, last):
    log = EpisodeLog({})
    log.speeds, log.ttc, log.dist = list(speeds), list(ttc), [10.0] * len(speeds)
    log.steps, log.last = len(speeds), last
    return log


def test_metrics_are_functions_of_the_log():
    log = _log([10.0, 10.0, 10.5, 10.0], [5.0, 1.0, 1.2, 3.0],
               {"collision": True, "collision_with": 7, "time": 0.4, "progress": 4.0})
    log.labels = {7: "aggressive"}
    out = outcome(log)
    assert out["collision"] and out["collision_with"] == 7 and out["collision_with_style"] == "aggressive"
    assert out["collision_time_s"] == 0.4 and out["sim_time_s"] == 0.4 and out["progress_m"] == 4.0
    s = safety(log)
    assert s["min_ttc_s"] == 1.0 and s["near_miss_steps"] == 2 and s["near_miss_events"] == 1
    # jerk from 10 Hz speeds: second differences 0.5 and -1.0 m/s per step^2 -> 50 and -100 m/s^3
    assert jerk_rms(log)["jerk_rms"] == pytest.approx(np.sqrt((50.0**2 + 100.0**2) / 2))
    assert jerk_rms(_log([1.0, 2.0], [9, 9], {}))["jerk_rms"] is None
    log.exposure, log.styles = {7: 3, 8: 1}, {7: 0.9, 8: 0.1}
    log.labels[8] = "calm"
    st = styles_met(log)
    assert st["dominant_style"] == "aggressive" and st["aggressiveness_met"] == pytest.approx(0.5)
    assert len(METRICS) >= 5


def test_rollout_stops_at_max_steps_and_calls_observers():
    from example_agents import LaneKeeper

    import sim

    seen = []
    env = sim.make("highway", seed=1, duration=5.0)
    try:
        log = rollout(env, LaneKeeper(), seed=1, max_steps=7, observers=[lambda step, *_: seen.append(step)])
    finally:
        env.close()
    assert log.steps == 7 and seen == list(range(7)) and not log.terminated
