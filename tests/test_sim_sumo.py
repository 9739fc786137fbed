"""SUMO scenarios through libsumo workers: contract, collisions (incl. side by side), determinism, styles."""

from __future__ import annotations

import os
import signal
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from common.geometry import rect_overlap
from sim.geometry import to_ego_frame
from sim.testing import chase, target_of

SUMO = ["sumo-highway", "sumo-merge", "sumo-intersection"]


@pytest.mark.parametrize("name", SUMO)
def test_reset_step_constant_action_and_check_env(name):
    env = gym.make(sim.GYM_IDS[name], seed=0)
    obs, info = env.reset()
    assert env.observation_space.contains(obs)
    assert (obs["others_id"] >= 0).sum() >= 3  # traffic was pre-run
    assert obs["lane_mask"][obs["ego_lane"][0]] == 1 and obs["speed_limit"][0] > 0
    assert set(obs["others_id"][obs["others_id"] >= 0].tolist()) <= set(info["styles"])
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0], np.float32))
        assert env.observation_space.contains(obs) and np.isfinite(reward)
    assert not terminated and info["progress"] > 0
    check_env(env.unwrapped)
    env.close()


def test_two_sumo_envs_live_in_one_process():
    a, b = sim.make("sumo-highway", seed=1), sim.make("sumo-merge", seed=1)
    oa, _ = a.reset()
    ob, _ = b.reset()
    for _ in range(5):
        oa, *_ = a.step(np.zeros(2, np.float32))
        ob, *_ = b.step(np.zeros(2, np.float32))
    assert a.unwrapped.worker.proc.pid != b.unwrapped.worker.proc.pid
    a.close()
    b.close()
    assert a.unwrapped.worker is None and b.unwrapped.worker is None


def test_driving_into_the_leader_is_a_collision():
    env = sim.make("sumo-highway", seed=5)  # (seed 4's leader changes lanes as the ego closes in)
    obs, _ = env.reset()
    obs, info = chase(env, obs, target_of(obs, ahead=True, same_lane=True))
    assert info["collision"] and info["collision_with"] in info["styles"]
    assert info["collision_kind"] == "front" and info["at_fault"]
    env.close()


def test_side_by_side_overlap_is_a_collision():
    env = sim.make("sumo-highway", seed=6)
    obs, _ = env.reset()
    target = target_of(obs, ahead=False, same_lane=False)
    obs, info = chase(env, obs, target, side=True)
    assert info["collision"], "edging sideways into a neighbour must collide"
    assert info["collision_kind"] == "lateral-move" and info["at_fault"]
    row = np.flatnonzero(obs["others_id"] == info["collision_with"])[0]
    rel = to_ego_frame(obs["ego"].astype(np.float64), obs["others_hist"][row, -1])[0]
    assert abs(rel[0]) < 5.0 and abs(rel[1]) > 1.0  # beside the other car, not behind it
    other = np.r_[obs["others_hist"][row, -1], obs["others_heading"][row, -1], obs["others_size"][row]]
    assert rect_overlap(obs["ego"][[0, 1, 2, 4, 5]].astype(np.float64), other[None].astype(np.float64))[0]
    env.close()


def test_dead_worker_is_a_clear_error_and_reset_recovers():
    env = sim.make("sumo-highway", seed=2)
    env.reset()
    env.unwrapped.worker.proc.kill()
    with pytest.raises(RuntimeError, match="SUMO worker"):
        for _ in range(3):
            env.step(np.zeros(2, np.float32))
    obs, _ = env.reset()
    assert env.observation_space.contains(obs)
    env.close()


def test_hung_worker_times_out_instead_of_hanging():
    env = sim.make("sumo-highway", seed=2)
    env.reset()
    worker = env.unwrapped.worker
    worker.timeout = 3.0
    os.kill(worker.proc.pid, signal.SIGSTOP)  # a SUMO that stops answering
    start = time.monotonic()
    with pytest.raises(RuntimeError, match="did not answer"):
        env.step(np.zeros(2, np.float32))
    assert time.monotonic() - start < 15 and worker.proc.poll() is not None  # killed, not left behind
    env.close()


@pytest.mark.parametrize("name", ["sumo-highway", "sumo-merge", "sumo-intersection"])
def test_the_traffic_sees_the_ego_from_the_first_step(name):
    # the ego is a SUMO vehicle at once (not pending SUMO's own insertion checks) and, with the
    # sublane model, SUMO's drivers see it where it is, not snapped to a lane centre
    for seed in (0, 1):
        env = sim.make(name, seed=seed, duration=5.0)
        env.reset()
        base = env.unwrapped
        for i in range(20):
            env.step(np.array([0.0, 0.01 if i < 10 else -0.01], np.float32))  # drift sideways
            assert base.ego_in_sumo is not None, (name, seed, i)
            assert np.hypot(*(np.array(base.ego_in_sumo[:2]) - base._ego()[:2])) < 0.05
        env.close()


def test_without_the_sublane_model_sumo_snaps_the_ego_to_its_lane():
    env = sim.make("sumo-highway", seed=3, duration=5.0, lateral_resolution=0.0)
    env.reset()
    base = env.unwrapped
    for i in range(25):
        env.step(np.array([0.0, 0.01 if i < 12 else -0.01], np.float32))
    assert abs(base.ego_in_sumo[1] - base._ego()[1]) > 1.0  # the lane snap the sublane model removes
    env.close()
