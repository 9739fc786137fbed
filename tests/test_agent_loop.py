"""A user's agent runs through the same closed loop, metrics and report as the predictor + MPC agent."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.cli import main
from benchmarks.engine.episode import run_agent
from benchmarks.engine.rollout import EpisodeLog, rollout
from benchmarks.metrics.episode import (
    comfort,
    in_loop_coverage,
    outcome,
    planning,
    speed,
    styles_met,
    surrogate_safety,
)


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


def _car(x, y, v, yaw=0.0):
    return [x, y, yaw, v, 5.0, 2.0]  # x, y, yaw, speed, length, width


def _log(ego, tracks: dict, last=None, limits=30.0, **kw) -> EpisodeLog:
    """A log of hand-made tracks: ``tracks`` {id: rows [T, 6] (None: absent at that row)}."""
    ego = np.asarray(ego, float)
    ids = sorted(tracks)
    others = np.full((len(ego), len(ids), 6), np.nan)
    for j, vid in enumerate(ids):
        for t, row in enumerate(tracks[vid]):
            if row is not None:
                others[t, j] = row
    return EpisodeLog.from_arrays(ego, ids, others, np.broadcast_to(limits, len(ego)), last or {}, **kw)


def test_outcome_speed_and_jerk_are_functions_of_the_ego_track():
    t = 0.1 * np.arange(11)
    v = 10.0 + t**2  # d2v/dt2 = 2 m/s^3 everywhere
    v[6] += 0.1  # a bump: second differences +0.1, -0.2, +0.1 m/s -> +10, -20, +10 m/s^3
    v[0] = 0.0  # the start row is not a step: no jerk, no mean speed from it
    ego = [_car(2.0 * i, 0.0, s) for i, s in enumerate(v)]
    limits = np.array([30.0] * 5 + [18.0] * 6)  # slow (below half the limit) on steps 1-4 only
    last = {"collision": True, "collision_with": 7, "collision_kind": "front", "at_fault": True, "time": 1.0,
            "progress": 24.0}
    log = _log(ego, {7: [_car(40.0, 0.0, 5.0)] * 11}, last, limits, first_info={"progress": 4.0},
               labels={7: "aggressive"})
    out = outcome(log)
    assert out["steps"] == 10 and out["sim_time_s"] == 1.0 and out["collision"] and out["at_fault"]
    assert out["collision_with"] == 7 and out["collision_with_style"] == "aggressive"
    assert out["collision_time_s"] == 1.0 and out["collision_kind"] == "front" and out["progress_m"] == 20.0
    sp = speed(log)
    assert sp["mean_speed"] == pytest.approx(np.mean(v[1:])) and sp["slow_time_s"] == pytest.approx(0.4)
    c = comfort(log)
    jerks = [2.0] * 3 + [12.0, -18.0, 12.0] + [2.0] * 2  # 8 second differences of the 10 step speeds
    assert c["jerk_rms"] == pytest.approx(np.sqrt(np.mean(np.square(jerks))))
    assert c["max_abs_jerk_mps3"] == pytest.approx(18.0)
    assert comfort(_log(ego[:3], {}))["jerk_rms"] is None  # fewer than 3 steps: no jerk
    smooth = _log([_car(2.0 * i, 0.0, 10.0 + (0.1 * i) ** 2) for i in range(11)], {})
    assert comfort(smooth)["jerk_rms"] == pytest.approx(2.0) and comfort(smooth)["max_abs_jerk_mps3"] == pytest.approx(2.0)


def test_near_misses_and_surrogate_safety_from_a_constructed_approach():
    # the ego at 20 m/s, a leader at 10 m/s with these bumper-to-bumper gaps: TTC = gap / 10 m/s
    gaps = [30.0, 10.0, 12.0, 30.0, 30.0, 13.0, 30.0]  # TTC 3, 1.0, 1.2, 3, 3, 1.3, 3 s
    ego = [_car(0.0, 0.0, 20.0)] * len(gaps)
    leader = [_car(g + 5.0, 0.0, 10.0) for g in gaps]
    follower = [_car(-50.0, 0.0, 10.0)] * 4 + [None] * 3  # behind and slower, then gone: never on course
    beside = [None] * 3 + [_car(0.0, 4.0, 20.0)] + [None] * 3  # one step alongside: 2 m box gap, 4 m apart
    s = surrogate_safety(_log(ego, {7: leader, 8: beside, 9: follower}))
    assert s["min_ttc_s"] == pytest.approx(1.0) and s["max_drac_mps2"] == pytest.approx(10.0**2 / (2 * 10.0))
    assert s["near_miss"] and s["near_miss_steps"] == 3 and s["near_miss_events"] == 2
    assert s["tet_s"] == pytest.approx(0.3) and s["tit_s2"] == pytest.approx(0.1 * (0.5 + 0.3 + 0.2))
    assert s["min_gap_m"] == pytest.approx(2.0) and s["min_distance_m"] == pytest.approx(4.0)
    assert s["impact_speed_mps"] is None
    # the approach ends in the leader's bumper (boxes 1 m into each other): TTC 0, a third event, impact 10 m/s
    crash = surrogate_safety(_log(ego + [_car(0.0, 0.0, 20.0)], {7: leader + [_car(4.0, 0.0, 10.0)]},
                                  {"collision": True, "collision_with": 7}))
    assert crash["min_ttc_s"] == 0.0 and crash["near_miss_events"] == 3 and crash["near_miss_steps"] == 4
    assert crash["impact_speed_mps"] == pytest.approx(10.0) and crash["min_gap_m"] == 0.0
    quiet = surrogate_safety(_log(ego, {9: follower}))
    assert quiet["min_ttc_s"] is None and not quiet["near_miss"] and quiet["tet_s"] == 0.0


def test_styles_met_come_from_the_distances():
    ego = [_car(0.0, 0.0, 0.0)] * 6
    tracks = {7: [_car(40.0, 0.0, 0.0)] + [_car(20.0, 0.0, 0.0)] * 3 + [_car(40.0, 0.0, 0.0)] * 2,  # 3 steps < 30 m
              8: [_car(10.0, 0.0, 0.0)] + [_car(50.0, 0.0, 0.0)] * 3 + [_car(0.0, 29.9, 0.0)] * 2,  # row 0 is no step
              9: [_car(35.0, 0.0, 0.0)] * 6,  # never within 30 m
              10: [None, _car(3.0, 4.0, 0.0), _car(3.0, 4.0, 0.0), None, None, None]}  # no label, no style
    log = _log(ego, tracks, labels={7: "aggressive", 8: "calm", 9: "normal"}, styles={7: 0.9, 8: 0.1, 9: 0.5})
    st = styles_met(log)
    assert st["styles_met"] == {"aggressive": 1, "calm": 1, "unknown": 1}
    assert st["style_exposure_steps"] == {"aggressive": 3, "calm": 2, "unknown": 2}
    assert st["aggressiveness_met"] == pytest.approx(0.5) and st["dominant_style"] == "aggressive"
    assert styles_met(_log(ego, {9: tracks[9]}))["dominant_style"] == "none"


class _Predictions:
    """What an agent that predicts leaves behind: (step, ids, futures [A, K, 12, 2]) per prediction."""

    def __init__(self, prediction_log):
        self.prediction_log = prediction_log


def test_in_loop_coverage_is_the_min_ade_of_the_futures_used_near_the_event():
    t = 0.1 * np.arange(41)
    ego = [_car(10.0 * x, 0.0, 10.0) for x in t]
    target = np.stack([50.0 + 10.0 * t, np.full_like(t, 4.0)], -1)  # vehicle 7's realised path
    tracks = {3: [_car(0.0, -4.0, 0.0)] * 41, 7: [_car(x, y, 10.0) for x, y in target]}

    def futures(step, best):  # vehicle 7's K = 2 futures: the path shifted by `best` m and by 2 m sideways
        rows = step + 5 * np.arange(1, 13)
        truth = np.stack([50.0 + 10.0 * 0.1 * rows, np.full(12, 4.0)], -1)
        truth[rows > 40] = 1e3  # frames after the record: not compared
        k = np.stack([truth + [0.0, best], truth + [0.0, 2.0]])
        return np.stack([np.full((2, 12, 2), 1e3), k])  # [A = 2 (ids 3, 7), K, 12, 2]

    ids = np.array([3, 7])
    agent = _Predictions([(0, ids, futures(0, 0.0)),  # t = 0 s: before the event's lead of 1.5 s
                          (10, ids, futures(10, 0.5)), (20, ids, futures(20, 1.0)),  # t = 1, 2 s: counted
                          (40, ids, futures(40, 0.0))])  # t = 4 s: after the event (2 s + 1 s)
    last = {"events": [{"vehicle": 7, "time": 2.0}]}
    cov = in_loop_coverage(_log(ego, tracks, last, agent=agent, event_duration=1.0))
    assert cov["in_loop_predictions"] == 2 and cov["in_loop_min_ade_m"] == pytest.approx(0.75)
    assert in_loop_coverage(_log(ego, tracks, {}, agent=agent))["in_loop_min_ade_m"] is None  # no event


def test_planning_figures_come_from_the_agent_stats():
    stats = {"solve_ms": [float(x) for x in range(1, 11)], "predict_ms": [2.0, 4.0], "fallbacks": 2,
             "plan_statuses": {"ok": 8, "solver_failed": 2}}
    p = planning(_log([_car(0.0, 0.0, 1.0)] * 3, {}, agent_stats=stats))
    assert p["plans"] == 10 and p["solve_ms_median"] == 5.5 and p["solve_ms_p95"] == pytest.approx(9.55)
    assert p["predictions"] == 2 and p["predict_ms_median"] == 3.0 and p["fallbacks"] == 2
    assert p["plan_statuses"] == {"ok": 8, "solver_failed": 2}
    assert planning(_log([_car(0.0, 0.0, 1.0)] * 3, {}))["solve_ms_median"] is None


def test_episode_log_from_arrays_refuses_wrong_shapes():
    from common.errors import InputError

    with pytest.raises(InputError, match="others must be"):
        EpisodeLog.from_arrays(np.zeros((3, 6)), [1], np.zeros((2, 1, 6)), np.zeros(3), {})
    with pytest.raises(InputError, match="speed_limits"):
        EpisodeLog.from_arrays(np.zeros((3, 6)), [], np.zeros((3, 0, 6)), np.zeros(2), {})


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
