"""Behaviour both backends must share: determinism per seed, and styles that change headways."""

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
