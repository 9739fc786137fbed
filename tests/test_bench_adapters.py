"""The observation -> predictor -> planner glue (pure array functions)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.engine import adapters


def _obs():
    v = 4
    hist = np.zeros((v, 4, 2), np.float32)
    for i, x0 in enumerate([30.0, 10.0, -20.0, 0.0]):
        hist[i, :, 0] = x0 + 10.0 * np.arange(-3, 1) * 0.5  # 10 m/s along +x
        hist[i, :, 1] = 4.0 * i
    mask = np.ones((v, 4), np.int8)
    mask[1, 0] = 0  # oldest frame of vehicle 1 missing
    ids = np.array([7, 3, 9, -1])
    return {"ego": np.array([0, 0, 0, 20, 5, 2], np.float32), "others_hist": hist,
            "others_heading": np.zeros((v, 4), np.float32), "others_speed": np.full((v, 4), 10, np.float32),
            "others_size": np.tile(np.array([5.0, 2.0], np.float32), (v, 1)), "others_id": ids,
            "others_mask": mask}


def test_neighbours_nearest_first_valid_only():
    nb = adapters.neighbours(_obs())
    assert nb.ids.tolist() == [3, 9, 7]  # distances 10, ~21, ~30; padding dropped
    assert np.isnan(nb.history[0, 0]).all() and not np.isnan(nb.history[0, 1:]).any()
    assert adapters.neighbours(_obs(), max_agents=2).ids.tolist() == [3, 9]


def test_constant_velocity_and_shift():
    nb = adapters.neighbours(_obs())
    cv = adapters.constant_velocity_tracks(nb, 3)  # [3, 3, 12, 2]
    assert cv.shape == (3, 3, 12, 2)
    assert cv[0, 0, -1, 0] == pytest.approx(10.0 + 60.0)  # 6 s at 10 m/s
    # predicted 0.3 s ago from the old position: re-timed futures = cv from the shifted origin
    origin = nb.positions - np.array([3.0, 0.0])
    old = origin[:, None, None, :] + (cv - nb.positions[:, None, None, :])
    shifted = adapters.shift_tracks(old, origin, 0.3)
    np.testing.assert_allclose(shifted, cv, atol=1e-9)  # linear motion: exact, also past 6 s
    assert adapters.shift_tracks(cv, nb.positions, 0.0) is cv


def test_track_headings_and_still_vehicles():
    nb = adapters.neighbours(_obs())
    cv = adapters.constant_velocity_tracks(nb, 1)
    heads = adapters.track_headings(cv, nb.positions, np.full(3, 0.7))
    np.testing.assert_allclose(heads, 0.0, atol=1e-9)  # moving along +x
    still = np.repeat(nb.positions[:, None, None, :], 12, axis=2)
    np.testing.assert_allclose(adapters.track_headings(still, nb.positions, np.full(3, 0.7)), 0.7)


def test_a_lane_that_ends_soon_is_not_a_lane_to_change_into():
    import sim
    from sim.lane_follower import lane_follow_action
    from sim.observation import NO_LANE_END

    env = sim.make("merge", seed=1)
    obs, _ = env.reset(seed=1)
    ends = []
    for _ in range(120):  # along the main road, past the merge's acceleration lane
        obs, *_ = env.step(lane_follow_action(obs))
        ends.append(obs["lane_ends"][obs["lane_mask"] == 1].min())
    env.close()
    finite = [e for e in ends if e < NO_LANE_END]
    assert finite and all(b < a for a, b in zip(finite, finite[1:]))  # the ramp's end comes closer

    ref = adapters.reference({"ego": np.array([0, 0, 0, 20.0, 5, 2]), "speed_limit": np.array([30.0]),
                              "lanes": np.zeros((3, 4, 2)), "lane_widths": np.full(3, 4.0), "ego_lane": np.array([1]),
                              "lane_mask": np.array([1, 1, 1]), "lane_ends": np.array([100.0, 50.0, NO_LANE_END])})
    assert ref.lane_mask.tolist() == [False, False, True]  # 20 m/s x 6 s = 120 m: lanes 0 and 1 end sooner
    from planner.mpc import _drivable

    assert _drivable(ref, 3).tolist() == [False, True, True]  # the ego's own lane always stays drivable
