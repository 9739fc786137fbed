"""Collision avoidance with the real solvers: a stopped car ahead, moving cars with K spread samples."""

from __future__ import annotations

import numpy as np
import pytest

from planner import MPCPlanner, Obstacles, PlannerConfig
from planner.obstacles import resample
from planner.testing import closed_loop, footprint_distance, reference, straight_road

SIZE = np.array([5.0, 2.0])


@pytest.fixture(scope="module")
def planner() -> MPCPlanner:
    return MPCPlanner(PlannerConfig(time_budget_ms=None, samples=5, max_obstacles=4))


def stopped_car(x: float, y: float, k: int = 5) -> Obstacles:
    """One car standing at (x, y): K identical samples, 12 steps at 2 Hz."""
    return Obstacles(np.broadcast_to([x, y], (1, k, 12, 2)).copy(), SIZE[None].copy(), None, 0.5)


@pytest.mark.parametrize("n_lanes", [3, pytest.param(1, marks=pytest.mark.slow)])
def test_stopped_car_ahead_changes_lane_or_stops_never_overlaps(planner, n_lanes):
    planner.reset()
    lanes = straight_road(n_lanes)
    ego_lane = 1 if n_lanes == 3 else 0
    y = 4.0 * ego_lane
    states, plans = closed_loop(planner, np.array([0.0, y, 0.0, 14.0]), lambda s: reference(lanes, ego_lane),
                                lambda t: stopped_car(45.0, y), steps=22 if n_lanes == 3 else 40)
    gaps = [footprint_distance(s[:3], SIZE, [45.0, y, 0.0], SIZE) for s in states]
    assert min(gaps) > 0.0  # never overlaps it
    beside = abs(states[-1, 1] - y) > 3.0  # changed lane (and is passing or has passed)
    stopped = states[-1, 3] < 1.0 and states[-1, 0] < 45.0
    assert beside or stopped
    if n_lanes == 1:
        assert stopped  # no other lane: it must stop behind (it creeps up to the car, hence the 8 s)
    assert np.all(states[:, 1] > -2.0 + 0.9) and np.all(states[:, 1] < 4.0 * n_lanes - 2.0 - 0.9)  # on the road


def moving_cars(k: int, t0: float) -> Obstacles:
    """Two cars with K samples spread in speed (and one drifting sideways), 12 steps at 2 Hz from t0."""
    t = t0 + 0.5 * np.arange(1, 13)
    spread = np.linspace(-1.0, 1.0, k)
    lead = np.stack([np.column_stack([35.0 + (17.0 + 2.5 * f) * t, np.full(12, 4.0)]) for f in spread])
    side = np.stack([np.column_stack([10.0 + (20.0 + 2.0 * f) * t, 8.0 - 0.4 * f * t]) for f in spread])
    return Obstacles(np.stack([lead, side]), np.stack([SIZE, SIZE]), None, 0.5)


def test_planned_states_clear_every_sample_by_the_margin(planner):
    planner.reset()
    cfg = planner.cfg
    lanes = straight_road()
    state = np.array([0.0, 4.0, 0.0, 24.0])
    states, plans = closed_loop(planner, state, lambda s: reference(lanes, 1), lambda t: moving_cars(5, t), steps=6)
    checked = 0
    for i, plan in enumerate(plans):
        if plan.fallback:
            continue
        obs = moving_cars(5, i * cfg.dt)
        grid = resample(obs.centers, obs.dt, cfg.dt, cfg.horizon)  # [M, K, N, 2]
        heading = np.arctan2(np.gradient(grid[..., 1], axis=2), np.gradient(grid[..., 0], axis=2))
        for k in range(1, cfg.horizon + 1):
            for m in range(grid.shape[0]):
                for s in range(grid.shape[1]):
                    pose = [*grid[m, s, k - 1], heading[m, s, k - 1]]
                    d = footprint_distance(plan.states[k, :3], SIZE, pose, SIZE)
                    assert d >= cfg.margin - 0.05, (i, k, m, s, d)
                    checked += 1
    assert checked >= 0.6 * 6 * cfg.horizon * 10  # most steps were fresh solutions, all checked
    assert all(p.slack <= cfg.slack_tol for p in plans if not p.fallback)
