"""``blameless_stop``: when the samples reach the ego wherever it goes, the MPC plans the stop at which they reach
it only while it stands (a standing ego is never at fault), and no such stop where they reach it while it moves."""

from __future__ import annotations

import numpy as np
import pytest

from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig
from planner.testing import reference, straight_road

SIZE = np.array([5.0, 2.0])
T = 0.5 * np.arange(1, 13)


def cars(*specs: tuple[float, float, float]) -> Obstacles:
    """Obstacles at (x, y, speed along +x) from now, one sample each."""
    c = np.stack([np.column_stack([x + v * T, np.full(12, y)])[None] for x, y, v in specs])
    return Obstacles(c, np.tile(SIZE, (len(specs), 1)), None, 0.5)


def one_lane_planner(**options) -> MPCPlanner:
    return MPCPlanner(PlannerConfig(samples=1, max_obstacles=2, lane_change=False, **options))


def scene_of(planner: MPCPlanner, ego: np.ndarray, obstacles: Obstacles):
    path = ego[:2] + np.outer(np.arange(1, planner.cfg.horizon + 1) * planner.cfg.dt * ego[3], [1.0, 0.0])
    return planner._without_standing_hits(ego, planner.prepare_obstacles(obstacles, ego, planner._lines, path))


@pytest.mark.parametrize("on", [False, True])
def test_a_car_coming_head_on_in_the_only_lane_is_met_standing(on):
    """At 5 m/s in a one-lane road, a car 35 m ahead comes head on at 8 m/s: every plan that keeps going meets it
    while moving, a firm stop is met only once the ego stands. Without the option nothing is clear and the
    planner falls back or takes the least harmful plan; with it the MPC plans the stop (status "stop", not a
    fallback), which the car's sample reaches only while the ego stands."""
    planner = one_lane_planner(blameless_stop=on)
    ego = np.array([0.0, 0.0, 0.0, 5.0])
    oncoming = cars((35.0, 0.0, -8.0))
    ref = reference(straight_road(1), 0, 15.0, 30.0)
    plan = planner.plan(EgoState(*ego), ref, oncoming)
    scene = scene_of(planner, ego, oncoming)
    if not on:
        assert plan.status != "stop" and (plan.fallback or plan.status == "soft")
        return
    assert plan.status == "stop" and not plan.fallback and plan.target_lane == 0
    assert plan.states[-1, 3] < 0.5 and np.all(np.diff(plan.states[:, 0]) >= -1e-6)  # stopped, never backing up
    touched = planner._hits_while_standing(plan.states, scene)
    assert touched is not None and touched.any()  # reached, but only while it stands
    assert np.all(plan.controls[:, 0] >= planner.cfg.accel_bounds[0] - 1e-6)
    # the next plan goes on from it (its warm start), still stopping
    nxt = planner.plan(EgoState(*plan.states[1]), ref, cars((35.0 - 8.0 * 0.2, 0.0, -8.0)))
    assert nxt.status == "stop" and nxt.states[-1, 3] < 0.5


def test_no_stop_where_a_sample_reaches_the_ego_while_it_still_moves():
    """At 5 m/s, a car 9 m behind closes at 25 m/s: it reaches the ego before any braking has stopped it, so
    there is no blameless stop and the planner falls back as without the option."""
    planner = one_lane_planner(blameless_stop=True)
    ego = np.array([0.0, 0.0, 0.0, 5.0])
    rear = cars((-9.0, 0.0, 25.0), (40.0, 0.0, -8.0))
    plan = planner.plan(EgoState(*ego), reference(straight_road(1), 0, 15.0, 30.0), rear)
    assert plan.status != "stop"
    assert planner._blameless_stop(ego, reference(straight_road(1), 0, 15.0, 30.0), planner._lines,
                                   np.ones(1, bool), scene_of(planner, ego, rear)) is None
