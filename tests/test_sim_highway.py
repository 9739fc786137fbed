"""highway-env scenarios: contract, collisions, determinism, styles (real highway-env)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim.testing import chase, target_of

HW = ["highway", "merge", "intersection"]


@pytest.mark.parametrize("name", HW)
def test_reset_step_constant_action_and_check_env(name):
    env = gym.make(sim.GYM_IDS[name], seed=0)
    obs, info = env.reset()
    assert env.observation_space.contains(obs)
    assert obs["lane_mask"][obs["ego_lane"][0]] == 1 and obs["speed_limit"][0] > 0
    assert (obs["others_mask"][obs["others_id"] >= 0, -1] == 1).all()
    assert set(obs["others_id"][obs["others_id"] >= 0].tolist()) <= set(info["styles"])
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0], np.float32))
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        if terminated or truncated:
            break
    assert info["time"] > 0 and info["progress"] > 0
    check_env(env.unwrapped)
    env.close()


def test_history_frames_are_half_a_second_apart():
    env = sim.make("highway", seed=1)
    obs, _ = env.reset()
    row = 0
    speed = obs["others_speed"][row]
    step = np.linalg.norm(np.diff(obs["others_hist"][row], axis=0), axis=1)  # [3] m per 0.5 s
    assert obs["others_mask"][row].all()
    np.testing.assert_allclose(step, 0.5 * (speed[1:] + speed[:-1]) / 2, rtol=0.1, atol=0.3)
    env.close()


def test_lanes_ordered_right_to_left_and_ego_lane():
    env = sim.make("highway", seed=2)
    obs, _ = env.reset()
    y = obs["lanes"][:, 6, 1]  # point 6 = the ego's projection (30 m behind / 5 m steps)
    assert obs["lane_mask"].sum() == 4
    assert np.all(np.diff(y) > 3.0)  # heading +x: left is +y, so right -> left means y grows
    ego_lane = obs["ego_lane"][0]
    assert abs(y[ego_lane] - obs["ego"][1]) < 1.0
    env.close()


@pytest.mark.parametrize("name", ["highway", "merge"])
def test_driving_into_the_leader_is_a_collision(name):
    env = sim.make(name, seed=4)
    obs, _ = env.reset()
    target = target_of(obs, ahead=True, same_lane=True)
    obs, info = chase(env, obs, target)
    assert info["collision"] and info["collision_with"] in info["styles"]  # the target, or one cutting in
    assert info["min_ttc"] < 0.5
    assert info["collision_kind"] in ("front", "lateral-move") and info["at_fault"]  # it drove into them
    env.close()


def test_bad_options_are_one_line_errors():
    with pytest.raises(sim.InputError, match="unknown option"):
        sim.make("highway", lanes=3)
    with pytest.raises(sim.InputError, match="mix"):
        sim.make("highway", mix={"reckless": 1.0})
    with pytest.raises(sim.InputError, match="unknown scenario"):
        sim.make("autobahn")
