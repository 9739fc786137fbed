"""Free driving with the real solvers: speed keeping on a straight road, lane keeping on a curve."""

from __future__ import annotations

import numpy as np
import pytest

from planner import MPCPlanner, PlannerConfig
from planner.testing import arc_road, closed_loop, no_obstacles, reference, straight_road


@pytest.fixture(scope="module")
def planner() -> MPCPlanner:
    return MPCPlanner(PlannerConfig(time_budget_ms=None, samples=1, max_obstacles=2))


def test_straight_road_reaches_and_holds_desired_speed(planner):
    planner.reset()
    lanes = straight_road()
    states, plans = closed_loop(planner, np.array([0.0, 4.0, 0.0, 15.0]),
                                lambda s: reference(lanes, 1, desired=22.0), lambda t: no_obstacles(), steps=45)
    assert all(p.status == "ok" and not p.fallback for p in plans)
    assert abs(states[-1, 3] - 22.0) < 0.5  # reached ...
    assert np.abs(states[-10:, 3] - 22.0).max() < 0.5  # ... and held
    assert np.abs(states[:, 1] - 4.0).max() < 0.3  # stayed in its lane
    assert all(p.target_lane == 1 for p in plans)
    assert np.all(states[1:, 3] <= 30.0 + 1e-6)


def test_speed_limit_caps_desired_speed(planner):
    planner.reset()
    lanes = straight_road()
    states, _ = closed_loop(planner, np.array([0.0, 0.0, 0.0, 18.0]),
                            lambda s: reference(lanes, 0, desired=30.0, limit=20.0), lambda t: no_obstacles(),
                            steps=25)
    assert states[:, 3].max() <= 20.0 + 0.05
    assert states[-1, 3] > 19.0


def test_curved_lane_is_tracked(planner):
    planner.reset()
    radius = 80.0
    lanes = arc_road(radius)
    states, plans = closed_loop(planner, np.array([0.0, 0.0, 0.0, 15.0]),
                                lambda s: reference(lanes, 0, desired=15.0), lambda t: no_obstacles(), steps=40)
    assert all(not p.fallback for p in plans)
    lateral = np.linalg.norm(states[:, :2] - np.array([0.0, radius]), axis=1) - radius
    assert np.abs(lateral).max() < 0.5  # on the right (outer) lane's arc throughout
    assert states[-1, 2] > 1.0  # it turned (~ 110 m of arc at 15 m/s -> > 60 deg)

