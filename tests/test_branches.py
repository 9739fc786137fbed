"""Event branches: every arm faces the identical moment, one event per branch, rows paired and resumable."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from benchmarks.engine.branches import BranchTask, criticality, run_branch_task
from benchmarks.engine.episode import EpisodeSpec
from benchmarks.engine.mpc_agent import AgentCaches, PredictionMPCAgent

CV = {"name": "cv", "mode": "cv", "k": 1}
CV_TWIN = {"name": "cv-again", "mode": "cv", "k": 1}
STATIC = {"name": "static", "mode": "static", "k": 1}


def _task(scenario: str, arms: list[dict], seed: int = 11, **kw) -> BranchTask:
    return BranchTask(scenario=scenario, episode=0, seed=seed, arms=arms, reference=CV, prefix_s=kw.pop("prefix_s", 9.0),
                      horizon_s=kw.pop("horizon_s", 3.0), **kw)


@pytest.mark.parametrize("scenario", ["braking", "sumo-braking"])
def test_identical_arms_from_one_fork_drive_identical_branches(scenario):
    """Two arms of the same mode enter each fork in the same state: their rows agree in every outcome."""
    rows = run_branch_task(_task(scenario, [CV, CV_TWIN, STATIC]).to_dict(), AgentCaches())
    prefix = rows[-1]
    assert prefix["kind"] == "prefix" and prefix["status"] == "ok" and prefix["key"] == "main|" + scenario + "|prefix|e0"
    branches = [r for r in rows if r["kind"] == "branch"]
    assert prefix["forks"] >= 1 and len(branches) == 3 * prefix["forks"]
    by_event: dict[int, dict[str, dict]] = {}
    for r in branches:
        assert r["status"] == "ok", r.get("error")
        by_event.setdefault(r["event"], {})[r["arm"]] = r
    for arms in by_event.values():
        a, b, s = arms["cv"], arms["cv-again"], arms["static"]
        for field in ("steps", "collision", "at_fault", "progress_m", "min_gap_m", "tit_s2", "mean_speed"):
            assert a[field] == b[field], field
        # the fork is one moment: the same event, vehicle and criticality for every arm
        assert a["event_vehicle"] == s["event_vehicle"] and a["fork_time_s"] == s["fork_time_s"]
        assert a["criticality"] == s["criticality"]
        assert abs(a["event_time_s"] - a["fork_time_s"] - 1.5) < 1e-6
    # a different predictor makes a different branch from the same fork (the test could otherwise pass vacuously)
    assert any(arms["cv"]["progress_m"] != arms["static"]["progress_m"] for arms in by_event.values())


def test_a_branch_holds_exactly_its_own_event():
    rows = run_branch_task(_task("braking", [CV], prefix_s=16.0, horizon_s=8.0).to_dict(), AgentCaches())
    branches = [r for r in rows if r["kind"] == "branch"]
    assert branches
    for r in branches:
        assert r["event_vehicle"] is not None and r["in_loop_predictions"] > 0
        assert r["in_loop_min_ade_m"] is not None and r["in_loop_min_ade_m"] >= 0.0


def test_the_event_vehicle_is_pinned_at_the_fork_and_later_events_are_cancelled():
    env = sim.make("braking", seed=5, duration=20.0)
    try:
        obs, info = env.reset(seed=5)
        base = env.unwrapped
        assert len(base.events) >= 2
        ev = base.events[0]
        while base.time < ev.time - 1.5 - 1e-9:
            obs, *_ = env.step(np.zeros(2))
        vid = base.pin_event(0)
        if vid is None:
            pytest.skip("no leader in place at this fork")
        twin = base._fork()
        try:
            twin.cancel_events_after(0)
            for _ in range(int(round((base.events[1].time - twin.time + 1.0) / 0.1))):
                twin.step(np.zeros(2))
            fired = [e for e in twin.events if e.vehicle is not None]
            assert [e.vehicle for e in fired] == [vid]  # the pinned vehicle, and no later event
            assert all(e.done for e in twin.events[1:])
        finally:
            base._unfork(twin)
        assert base.events[1].vehicle is None and not base.events[1].done  # the world itself is untouched
    finally:
        env.close()


def test_criticality_is_the_deceleration_that_keeps_the_ego_behind():
    env = sim.make("braking", seed=5, duration=20.0)
    try:
        env.reset(seed=5)
        base = env.unwrapped
        ev = base.events[0]
        ego, ids, states = base.snapshot()
        ahead = [(float(s[0] - ego[0]), int(i)) for i, s in zip(ids, states) if abs(s[1] - ego[1]) < 1.5 and s[0] > ego[0]]
        if not ahead:
            pytest.skip("no leader")
        vid = min(ahead)[1]
        a = criticality(base, ev, vid, lead_s=1.5)
        assert a is not None and a >= 0.0
        # a longer lead (more time before the leader brakes) never needs a harder brake
        assert criticality(base, ev, vid, lead_s=3.0) <= a + 1e-6
    finally:
        env.close()


def test_the_agent_never_raises_when_no_lane_is_observed():
    """An ego turned across every lane observes none; the agent brakes straight and records why."""
    env = sim.make("braking", seed=3, duration=5.0)
    try:
        obs, info = env.reset(seed=3)
        spec = EpisodeSpec(scenario="braking", mode="cv", k=1, episode=0, seed=3)
        agent = PredictionMPCAgent.from_spec(spec, AgentCaches())
        agent.reset(3, info)
        blind = {**obs, "lane_mask": np.zeros_like(obs["lane_mask"]), "lane_widths": np.zeros_like(obs["lane_widths"])}
        action = agent.act(blind, info)
        assert action[0] < 0 and action[1] == 0.0
        assert agent.episode_stats()["agent_errors"] == {"no_lane_observed": 1}
        assert agent.act(obs, info) is not None  # and it goes on planning once lanes are seen again
    finally:
        env.close()


def test_branch_rows_resume_like_episodes(tmp_path):
    from benchmarks.engine.runs import branch_hash
    from benchmarks.engine.store import open_store, read_jsonl
    from benchmarks.engine.workers import run_all

    task = _task("braking", [CV], prefix_s=6.0, horizon_s=2.0)
    hashes = {task.key: branch_hash(task)}
    store, done = open_store(tmp_path / "b.jsonl", hashes, resume=True)
    run_all([task], store, workers=0, progress=False)
    store.close()
    rows = read_jsonl(tmp_path / "b.jsonl")
    # a torn write: the task's own row is lost, its branch rows stay: the task counts as unfinished
    (tmp_path / "b.jsonl").write_text("".join(line + "\n" for line in (tmp_path / "b.jsonl").read_text().splitlines()[:-1]))
    store, done = open_store(tmp_path / "b.jsonl", hashes, resume=True)
    store.close()
    assert done == {} and read_jsonl(tmp_path / "b.jsonl") == []
    # a finished one is skipped on resume
    (tmp_path / "b.jsonl").write_text("".join(__import__("json").dumps(r) + "\n" for r in rows))
    store, done = open_store(tmp_path / "b.jsonl", hashes, resume=True)
    store.close()
    assert set(done) == {r["key"] for r in rows}
    # another fingerprint (a changed task) is not
    other = _task("braking", [CV], prefix_s=6.0, horizon_s=2.5)
    store, done = open_store(tmp_path / "b.jsonl", {other.key: branch_hash(other)}, resume=True)
    store.close()
    assert done == {}
