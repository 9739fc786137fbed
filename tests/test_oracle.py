"""The ``oracle`` mode: ``DrivingEnv.foresee`` is the simulator's own future, exactly, and leaves the
world untouched; the closed loop and the wrapper serve it; a predictor refuses it."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from benchmarks.engine.episode import EpisodeSpec, run_episode
from common.errors import InputError
from common.modes import Mode
from common.timegrid import FUTURE_FRAMES, STEPS_PER_FRAME
from predictor.api import Predictor
from sim.lane_follower import lane_follow_action

PROBE = 25  # step at which the future is foreseen
STEPS = PROBE + FUTURE_FRAMES * STEPS_PER_FRAME


def _controls(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-2.0, 1.0, STEPS), rng.uniform(-0.02, 0.02, STEPS)], axis=1)


def _drive(name: str, controls: np.ndarray, foresee_at: set[int]) -> tuple[dict, tuple | None]:
    """Traffic at every 0.5 s frame after PROBE, and what foresee said at PROBE (None if not asked)."""
    env = sim.make(name, seed=4)
    env.reset(seed=4)
    frames, said = {}, None
    try:
        for i in range(STEPS):
            if i in foresee_at:
                out = env.foresee(controls[i:i + 15] if i != PROBE else controls[i:])
                said = out if i == PROBE else said
            env.step(controls[i])
            if i >= PROBE and (i + 1 - PROBE) % STEPS_PER_FRAME == 0:
                ids, states = env._traffic()
                frames[(i + 1 - PROBE) // STEPS_PER_FRAME - 1] = dict(zip(ids.tolist(), states[:, :3].copy()))
        frames["ego"] = env._ego().copy()
    finally:
        env.close()
    return frames, said


@pytest.mark.parametrize("name", ["cut-in", "merge-dense", "sumo-cut-in", "sumo-braking"])
def test_foresee_is_the_future_exactly_and_changes_nothing(name):
    controls = _controls(1)
    plain, _ = _drive(name, controls, set())
    probed, (ids, poses) = _drive(name, controls, {3, 11, PROBE, 40})
    assert np.array_equal(plain["ego"], probed["ego"])  # the world went on as if nobody had looked
    for f in range(FUTURE_FRAMES):
        assert plain[f].keys() == probed[f].keys()
        assert all(np.array_equal(plain[f][v], probed[f][v]) for v in plain[f])
    assert poses.shape == (len(ids), FUTURE_FRAMES, 3)
    row = {v: i for i, v in enumerate(ids.tolist())}
    checked = 0
    for f in range(FUTURE_FRAMES):  # every vehicle, every frame: the copy's future is the real one
        for vid, pose in plain[f].items():
            assert vid in row, f"{name}: vehicle {vid} of frame {f} missing from the foreseen future"
            np.testing.assert_array_equal(poses[row[vid], f], pose)
            checked += 1
    assert checked > 5 * FUTURE_FRAMES


def test_the_oracle_mode():
    m = Mode.parse("oracle")
    assert m.needs_simulator and not m.needs_model and not m.sampled and m.planner_k(9) == 1
    assert [x for x in Mode if x.needs_simulator] == [Mode.ORACLE]
    with pytest.raises(InputError, match="simulator's own future"):
        Predictor.baseline().predict(np.zeros((1, 4, 2), np.float32), "oracle", 1)


@pytest.mark.parametrize("name", ["cut-in", "sumo-cut-in"])
def test_the_closed_loop_plans_against_the_foreseen_future(name):
    row = run_episode(EpisodeSpec(scenario=name, mode="oracle", k=5, episode=0, seed=3, max_steps=30,
                                  sim_options={"duration": 20.0}).to_dict())
    assert row["status"] == "ok" and row["steps"] == 30
    assert row["predictions"] == 6 and row["predict_ms_median"] > 5.0  # a 6 s roll-out, not a formula


def test_the_wrapper_gives_the_future_of_a_lane_following_ego():
    env = sim.PredictionWrapper(sim.make("braking", seed=2), Predictor.baseline(), mode="oracle", k=1, every=1000)
    obs, info = env.reset(seed=2)
    futures, ids = info["futures"], info["futures_ids"]
    assert futures.shape == (len(ids), 1, FUTURE_FRAMES, 2) and len(ids) > 3
    for step in range(FUTURE_FRAMES * STEPS_PER_FRAME):  # the ego follows its lane, as in the copy
        obs, *_ = env.step(lane_follow_action(obs))
        if (step + 1) % STEPS_PER_FRAME == 0:
            now = dict(zip(*env.unwrapped._traffic()))
            f = (step + 1) // STEPS_PER_FRAME - 1
            for a, vid in enumerate(ids.tolist()):
                if vid in now:
                    np.testing.assert_allclose(futures[a, 0, f], now[vid][:2], atol=1e-4)  # float32 in info
    with pytest.raises(InputError, match="k=1"):
        sim.PredictionWrapper(sim.make("braking"), Predictor.baseline(), mode="oracle", k=5)
    env.close()


def test_oracle_failures_reruns_an_episode_and_counts_its_last_plans():
    from benchmarks.engine.episode import EpisodeSpec
    from benchmarks.engine.mpc_agent import AgentCaches
    from benchmarks.research.oracle_failures import diagnose

    row = {"key": "cut-in|oracle|k5|e0", "seed": 3, "collision_kind": None}
    spec = EpisodeSpec(scenario="cut-in", mode="oracle", k=5, episode=0, seed=999, max_steps=20,
                       sim_options={"duration": 20.0})
    found = diagnose(row, spec, AgentCaches())
    assert found["time_s"] == 2.0 and not found["reproduced"]
    assert found["last_plans"] == {"ok": 7}  # plans at 0.6, 0.8, ..., 1.8 s: the last 1.5 s of a 2 s episode
