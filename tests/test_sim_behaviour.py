"""Behaviour both backends must share: determinism per seed, and styles that change headways and speeds."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.testing import median_headway


@pytest.mark.parametrize("name, action, seeds", [("highway", (0.3, 0.01), (7, 8)),
                                                 ("sumo-merge", (0.2, 0.0), (3, 9))])
def test_same_seed_same_episode_other_seed_differs(name, action, seeds):
    def run(seed):
        env = sim.make(name, seed=seed)
        obs, _ = env.reset()
        for _ in range(20):
            obs, *_ = env.step(np.array(action, np.float32))
        env.close()
        return obs

    a, b, c = run(seeds[0]), run(seeds[0]), run(seeds[1])
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["others_hist"], c["others_hist"])


@pytest.mark.parametrize("name, steps, settle", [("highway", 80, 4), ("sumo-highway", 60, 0)])
def test_aggressive_drivers_keep_shorter_headways(name, steps, settle):
    def headway(mix):
        env = sim.make(name, seed=5, mix=mix)
        env.reset()
        values = []
        for t in range(steps):
            *_, info = env.step(np.zeros(2, np.float32))
            if t % 10 == 9:
                values.append(median_headway(env.unwrapped._traffic()[1], max_gap=200.0))
        assert set(info["style_labels"].values()) == {mix}
        env.close()
        return np.nanmedian(values[settle:])  # highway-env: skip the first 0.4 s while traffic settles

    aggressive, conservative = headway("aggressive"), headway("conservative")
    assert aggressive < 0.75 * conservative, (aggressive, conservative)


@pytest.mark.parametrize("name", ["highway", "sumo-highway"])
def test_aggressive_drivers_drive_faster(name):
    """A style's speed factor (0.85 to 1.15 of the normal driver's desired speed: highway-env's traffic
    speed, SUMO's speed limit) shows in sparse traffic: the median all-aggressive driver goes faster than a
    normal driver wants to, the median all-conservative one slower. (SUMO lost the factor when the other
    style parameters gave the vehicle its own type, so no driver went faster than the limit.)"""
    def median_speed(mix):
        env = sim.make(name, seed=5, mix=mix, density=0.5)
        obs, _ = env.reset()
        base = env.unwrapped.traffic_speed if name == "highway" else float(obs["speed_limit"][0])
        medians = []
        for t in range(120):
            env.step(np.zeros(2, np.float32))
            if t >= 80 and t % 10 == 0:  # highway-env's drivers start at 70-80 % of the lane's limit
                medians.append(float(np.median(env.unwrapped._traffic()[1][:, 3])))
        env.close()
        return float(np.median(medians)) / base

    aggressive, conservative = median_speed("aggressive"), median_speed("conservative")
    assert aggressive > 1.05 and conservative < 0.95, (aggressive, conservative)
