"""Every registered gym id passes gymnasium's env checker without a warning, and is made with it on."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import sim
from sim.observation import observation_space

# The action is [acceleration m/s^2, steering rad] in physical units, as the planner, the recorder and
# the metrics use it; gymnasium recommends a normalised action box and says so for every such env.
# gymnasium.wrappers.RescaleAction(env, -1, 1) gives an agent that box (examples/rl_ppo.py).
ACTION_ADVICE = "we recommend using a symmetric and normalized space"


@pytest.mark.parametrize("name", sim.SCENARIOS)
def test_check_env_passes_without_warnings(name):
    env = gym.make(sim.GYM_IDS[name], seed=0, duration=3.0)
    try:
        assert not env.spec.disable_env_checker  # gymnasium's passive checker wraps every env
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
    finally:
        env.close()
    found = [str(w.message) for w in caught if ACTION_ADVICE not in str(w.message)]
    assert not found, f"{name}: {found}"


def test_every_bound_is_finite_and_the_padding_lies_inside():
    space = observation_space(max_vehicles=16, n_lanes=4, lane_points=31)
    for key, box in space.items():
        assert isinstance(box, spaces.Box), key
        assert np.isfinite(box.low).all() and np.isfinite(box.high).all(), key
        assert (box.low < box.high).all(), key
    # an empty observation (no vehicle, no lane: what padding holds) is inside the space
    empty = {key: np.zeros(box.shape, box.dtype) for key, box in space.items()}
    empty["others_id"][:] = -1
    assert space.contains(empty)
    empty["others_speed"][0, 0] = 150.0  # faster than any road vehicle: outside
    assert not space.contains(empty)


def test_observations_of_a_run_stay_inside_their_bounds():
    env = sim.make("intersection", seed=2, duration=4.0)  # a junction: headings turn, vehicles stop
    try:
        obs, _ = env.reset()
        for _ in range(40):
            assert env.observation_space.contains(obs)
            obs, _, terminated, truncated, _ = env.step(np.array([0.5, 0.0], np.float32))
            if terminated or truncated:
                break
    finally:
        env.close()
