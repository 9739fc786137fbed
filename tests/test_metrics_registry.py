"""One registry: every metric's episode-row fields and results columns are declared once, and the
episode rows, results.json rows, results.csv and the report carry exactly those."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from benchmarks.cli import main
from benchmarks.engine.episode import EpisodeSpec, drive, make_agent
from benchmarks.engine.rollout import EpisodeLog
from benchmarks.engine.store import read_jsonl
from benchmarks.metrics import EPISODE_FIELDS, METRICS, REGISTRY, RESULT_COLUMNS, Metric, result_columns
from benchmarks.metrics.registry import Mean, Percentiles, Rate, Ratio, Shares, Tally
from benchmarks.study.aggregate import AGGREGATORS, CELL_FIELDS, ROW_FIELDS, cell_row, row_fields
from benchmarks.study.report import registry_means

# what an episode row holds besides the metrics: its identity and the run's bookkeeping
BOOKKEEPING = {"key", "status", "scenario", "mode", "k", "episode", "seed", "checkpoint", "agent", "seed_used",
               "discarded_seeds", "wall_s", "sim_s", "agent_s", "spec_hash", "attempts",
               "solver"}  # the planner's solver identity: a fingerprint, not a metric
NEW_COLUMNS = ("stop_rate", "min_ttc_s_p5", "min_ttc_s_median", "tet_s", "tit_s2", "max_drac_mps2", "min_gap_m",
               "impact_speed_mps", "in_loop_min_ade_m", "max_abs_jerk_mps3", "slow_time_s")


@pytest.fixture(scope="module")
def real_log() -> EpisodeLog:
    """A real closed-loop run: the predictor-free MPC agent (constant-velocity futures) on highway-env."""
    spec = EpisodeSpec(scenario="highway", mode="cv", k=1, episode=0, seed=3, max_steps=12)
    return drive(spec.scenario, spec.seed, {}, make_agent(spec), spec.max_steps, [])


def test_every_metric_returns_exactly_its_declared_fields_in_order(real_log):
    assert real_log.steps == 12 and real_log.agent_stats.get("solve_ms")
    for metric in REGISTRY:
        assert tuple(metric.fn(real_log)) == metric.fields, metric.name
    assert METRICS == tuple(m.fn for m in REGISTRY)
    assert EPISODE_FIELDS == [f for m in REGISTRY for f in m.fields]


def test_aggregates_read_declared_fields_and_every_column_is_declared_once():
    for metric in REGISTRY:
        for a in metric.aggregates:
            assert type(a) in AGGREGATORS, a
            assert set(a.reads) <= set(EPISODE_FIELDS), (metric.name, a)
    assert len(RESULT_COLUMNS) == len(set(RESULT_COLUMNS))
    assert ROW_FIELDS == [*CELL_FIELDS, *RESULT_COLUMNS, "checkpoint"] == row_fields(REGISTRY)
    assert set(NEW_COLUMNS) <= set(ROW_FIELDS)
    twice = Metric(REGISTRY[1].fn, REGISTRY[1].fields, REGISTRY[1].aggregates)
    with pytest.raises(ValueError, match="declared twice"):
        result_columns((*REGISTRY, twice))


def _episode(i: int, gaps: list[float], collision: bool) -> dict:
    """The episode row of a hand-made run: the ego at 20 m/s behind a leader at 10 m/s with these gaps."""
    ego = np.array([[0.0, 0.0, 0.0, 20.0, 5.0, 2.0]] * len(gaps))
    leader = np.array([[[g + 5.0, 0.0, 0.0, 10.0, 5.0, 2.0]] for g in gaps])
    last = {"collision": collision, "collision_with": 7 if collision else None, "at_fault": collision,
            "collision_kind": "front" if collision else None}
    log = EpisodeLog.from_arrays(ego, [7], leader, np.full(len(gaps), 30.0), last, labels={7: "aggressive"},
                                 agent_stats={"solve_ms": [10.0, 30.0], "fallbacks": 1,
                                              "plan_statuses": {"ok": 1, "solver_failed": 1}})
    row = {"status": "ok", "scenario": "s", "mode": "m", "k": 1, "episode": i, "checkpoint": None}
    for metric in REGISTRY:
        row.update(metric.fn(log))
    return row


def test_cell_row_aggregates_hand_computed_episodes():
    rows = [_episode(0, [30.0, 10.0, 30.0], False), _episode(1, [30.0, 30.0, -1.0], True),
            _episode(2, [50.0, 50.0, 50.0], False)]
    assert [r["min_ttc_s"] for r in rows] == [1.0, 0.0, 5.0] and [r["tet_s"] for r in rows] == [0.1, 0.1, 0.0]
    cell = cell_row("s", "m", 1, rows + [{"status": "error", "episode": 3}])
    assert list(cell) == ROW_FIELDS
    assert (cell["episodes"], cell["errors"], cell["collisions"], cell["at_fault_rate"]) == (3, 1, 1, 0.3333)
    assert cell["collision_kinds"] == {"front": 1} and cell["collision_partner_styles"] == {"aggressive": 1}
    assert cell["tet_s"] == pytest.approx(0.0667, abs=1e-4) and cell["tet_s_ci_low"] < cell["tet_s"]
    assert cell["min_ttc_s_median"] == 1.0 and cell["impact_speed_mps"] == 10.0  # the one collision's
    assert cell["solve_ms_median"] == 20.0 and cell["fallback_rate"] == 0.5
    assert cell["fallback_causes"] == {"solver_failed": 0.5} and cell["stop_rate"] == 0.0


def lane_offset(log: EpisodeLog) -> dict:
    """The largest |y| of the ego (m) and whether it ever left its lane's half width."""
    y = float(np.max(np.abs(log.ego[:, 1])))
    return {"max_lane_offset_m": y, "left_lane": y > 2.0}


def test_a_new_metric_is_one_function_and_its_declaration():
    mine = Metric(lane_offset, ("max_lane_offset_m", "left_lane"),
                  (Mean("max_lane_offset_m", interval=False), Rate("left_lane", rate="left_lane_rate")))
    registry = (*REGISTRY, mine)
    fields = row_fields(registry)
    assert fields[-4:] == ["in_loop_min_ade_m_ci_high", "max_lane_offset_m", "left_lane_rate", "checkpoint"]
    rows = []
    for i, y in enumerate((0.5, 3.0)):
        log = EpisodeLog.from_arrays([[0.0, y, 0.0, 10.0, 5.0, 2.0]] * 2, [], np.zeros((2, 0, 6)), [30.0] * 2, {})
        rows.append({"status": "ok", "episode": i, **{k: v for m in registry for k, v in m.fn(log).items()}})
    cell = cell_row("s", "m", 1, rows, registry)
    assert list(cell) == fields and cell["max_lane_offset_m"] == 1.75 and cell["left_lane_rate"] == 0.5


def test_every_aggregate_kind_is_covered():
    kinds = {type(a) for m in REGISTRY for a in m.aggregates}
    assert kinds == {Rate, Mean, Percentiles, Ratio, Shares, Tally} == set(AGGREGATORS)


@pytest.mark.filterwarnings("ignore:--workers 0")
def test_the_bench_writes_the_registry_columns_to_every_output(tmp_path):
    out = tmp_path / "bench"
    assert main(["bench", "--scenarios", "highway", "--modes", "cv", "--episodes", "1", "--duration", "2",
                 "--no-k-sweep", "--workers", "0", "--no-progress", "--out", str(out)]) == 0
    (episode,) = read_jsonl(out / "episodes.jsonl")
    assert episode["status"] == "ok" and episode["steps"] == 20
    assert set(EPISODE_FIELDS) <= set(episode)
    assert set(episode) - set(EPISODE_FIELDS) <= BOOKKEEPING, "an episode field no metric declares"
    results = json.loads((out / "results.json").read_text())
    (row,) = results["rows"]
    with open(out / "results.csv", newline="") as f:
        header, values = list(csv.reader(f))
    assert list(row) == header == ROW_FIELDS
    assert row["episodes"] == 1 and row["mean_speed"] == pytest.approx(episode["mean_speed"], abs=1e-4)
    assert row["slow_time_s"] == pytest.approx(episode["slow_time_s"], abs=1e-4)
    assert row["max_abs_jerk_mps3"] == pytest.approx(episode["max_abs_jerk_mps3"], abs=1e-4)
    ttc = episode["min_ttc_s"]
    assert row["min_ttc_s_median"] == (None if ttc is None else pytest.approx(ttc, abs=1e-4))
    for name in NEW_COLUMNS:
        assert values[header.index(name)] == ("" if row[name] is None else str(row[name])), name
    md = (out / "results.md").read_text()
    assert all(f"`{name}`" in md for name in registry_means())
