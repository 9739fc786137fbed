"""Valid starts: at t = 0 nobody overlaps the ego, sits in its safe gap or closes on it in under 2 s,
in every scenario, at every density in [0.5, 2], with the default and the all-aggressive mix."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from benchmarks.engine.episode import EpisodeLog, retry_seed, scenario_error
from sim.start import unsafe_at_start


@pytest.mark.slow
@pytest.mark.parametrize("mix", [None, "aggressive"])
@pytest.mark.parametrize("density", [0.5, 1.0, 1.5, 2.0])
@pytest.mark.parametrize("name", sim.SCENARIOS)
def test_every_start_is_safe(name, density, mix):
    env = sim.make(name, seed=0, density=density, mix=mix)
    try:
        for seed in (0, 1, 2):
            env.reset(seed=seed)
            base = env.unwrapped
            ids, states = base._traffic()
            assert unsafe_at_start(base._ego(), ids, states, base.styles) == [], (name, density, mix, seed)
            obs = base._last_obs  # and the observation shows nobody that was removed
            assert set(obs["others_id"][obs["others_id"] >= 0].tolist()) <= set(ids.tolist())
    finally:
        env.close()


def _car(x, y, v):
    return np.array([x, y, 0.0, v, 5.0, 2.0])


def test_unsafe_vehicles_are_named():
    ego = _car(0, 0, 20.0)
    states = np.stack([_car(3.0, 0.5, 20.0),  # overlapping
                       _car(-12.0, 0.0, 30.0),  # follower 7 m behind closing at 10 m/s: TTC 0.7 s
                       _car(60.0, 0.0, 25.0),  # leader far ahead, pulling away: fine
                       _car(-8.0, 4.0, 30.0),  # in the next lane: not in the corridor
                       _car(15.0, 0.0, 20.0)])  # leader 10 m ahead at the same speed: inside any headway
    ids = np.array([1, 2, 3, 4, 5])
    assert unsafe_at_start(ego, ids, states, {}) == [1, 2, 5]
    assert unsafe_at_start(ego, ids[2:4], states[2:4], {}) == []


def _ended(steps: int, last: dict) -> EpisodeLog:
    """The log of an ego that drove ``steps`` steps at 20 m/s and ended with the info ``last``."""
    ego = np.array([_car(2.0 * i, 0.0, 20.0) for i in range(steps + 1)])
    return EpisodeLog.from_arrays(ego, [], np.zeros((steps + 1, 0, 6)), np.full(steps + 1, 30.0), last)


def test_an_early_collision_is_a_scenario_error():
    rear_ended = {"collision": True, "at_fault": False, "collision_kind": "rear"}
    assert scenario_error(_ended(9, rear_ended))  # 0.9 s: before the agent could act
    assert scenario_error(_ended(10, rear_ended))  # exactly EARLY_COLLISION_S
    assert not scenario_error(_ended(11, rear_ended))
    assert not scenario_error(_ended(6, {"collision": True, "at_fault": True}))  # the ego swerved into someone: its own
    assert not scenario_error(_ended(3, {"collision": False}))
    assert retry_seed(5, 1) != retry_seed(5, 2) != 5 and retry_seed(5, 1) == retry_seed(5, 1)
