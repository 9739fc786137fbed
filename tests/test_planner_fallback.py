"""Fallbacks and bad input: never an exception from the solver, a clear InputError from the API."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from common.errors import InputError
from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig, Reference, sanitize_obstacles
from planner.testing import reference, straight_road

SIZE = np.array([5.0, 2.0])


@pytest.fixture(scope="module")
def planner() -> MPCPlanner:
    return MPCPlanner(PlannerConfig(time_budget_ms=None, samples=2, max_obstacles=2, lane_change=False))


def car_at(x: float, y: float, k: int = 2, speed: float = 0.0) -> Obstacles:
    t = 0.5 * np.arange(1, 13)
    c = np.stack([np.column_stack([x + speed * t, np.full(12, y)])] * k)[None]
    return Obstacles(c, SIZE[None].copy(), None, 0.5)


def test_start_inside_an_obstacle_gives_a_braking_fallback(planner):
    planner.reset()
    lanes = straight_road()
    plan = planner.plan(EgoState(0.0, 4.0, 0.0, 10.0), reference(lanes, 1), car_at(1.0, 4.0))
    assert plan.fallback and plan.fallback_mode == "brake"
    assert plan.status == "infeasible_start"  # the car covers where the ego will be in 0.2 s
    assert plan.slack > planner.cfg.slack_tol
    assert plan.controls.shape == (planner.cfg.horizon, 2) and plan.states.shape == (planner.cfg.horizon + 1, 4)
    assert plan.controls[0, 0] < -5.0  # brakes hard
    assert plan.states[-1, 3] == pytest.approx(0.0, abs=1e-6)  # to a stop, along the lane
    assert np.abs(plan.states[:, 1] - 4.0).max() < 0.2


def test_impossible_corridor_falls_back_then_reuses_the_previous_plan(planner):
    planner.reset()
    lanes = straight_road(1)
    good = planner.plan(EgoState(0.0, 0.0, 0.0, 15.0), reference(lanes, 0), Obstacles.empty(k=2))
    assert good.status == "ok" and not good.fallback
    narrow = Reference(lanes, np.array([1.0]), 0, 25.0, 30.0)  # a 1 m lane for a 2 m wide car
    plan = planner.plan(EgoState(3.0, 0.0, 0.0, 15.0), narrow, Obstacles.empty(k=2))
    assert plan.fallback and plan.status == "slack_violation"
    assert plan.fallback_mode == "previous"  # the last plan, shifted, is still clear of everything
    np.testing.assert_allclose(plan.controls[:-1], good.controls[1:])


def test_previous_plan_that_now_hits_a_prediction_is_not_reused(planner):
    planner.reset()
    lanes = straight_road(1)
    planner.plan(EgoState(0.0, 0.0, 0.0, 15.0), reference(lanes, 0), Obstacles.empty(k=2))
    narrow = Reference(lanes, np.array([1.0]), 0, 25.0, 30.0)
    plan = planner.plan(EgoState(3.0, 0.0, 0.0, 15.0), narrow, car_at(25.0, 0.0))
    assert plan.fallback and plan.fallback_mode == "brake"


def test_nan_obstacle_is_an_input_error_in_the_api(planner):
    obs = car_at(30.0, 4.0)
    obs.centers[0, 1, 3, 0] = np.nan
    with pytest.raises(InputError, match="obstacle 0"):
        planner.plan(EgoState(0.0, 4.0, 0.0, 10.0), reference(straight_road(), 1), obs)


@pytest.mark.parametrize("field,value", [
    ("centers", np.zeros((1, 2, 12))),  # missing the xy axis
    ("sizes", np.zeros((2, 2))),  # M mismatch
    ("headings", np.zeros((1, 2, 11))),  # T mismatch
])
def test_wrong_shapes_are_input_errors(planner, field, value):
    obs = car_at(30.0, 4.0)
    setattr(obs, field, value)
    with pytest.raises(InputError, match=f"Obstacles.{field}"):
        planner.plan(EgoState(0.0, 4.0, 0.0, 10.0), reference(straight_road(), 1), obs)
    with pytest.raises(InputError, match=f"Obstacles.{field}"):
        sanitize_obstacles(obs)  # shapes cannot be repaired, not even in the loop


def test_too_many_samples_is_an_input_error(planner):
    with pytest.raises(InputError, match="sample slots"):
        planner.plan(EgoState(0.0, 4.0, 0.0, 10.0), reference(straight_road(), 1), car_at(30.0, 4.0, k=3))


def test_bad_reference_and_ego_are_input_errors(planner):
    with pytest.raises(InputError, match="Reference.ego_lane"):
        planner.plan(EgoState(0.0, 4.0, 0.0, 10.0), reference(straight_road(), 7), Obstacles.empty(k=2))
    with pytest.raises(InputError, match="EgoState"):
        planner.plan(EgoState(np.nan, 4.0, 0.0, 10.0), reference(straight_road(), 1), Obstacles.empty(k=2))
    with pytest.raises(InputError, match="PlannerConfig.solver"):
        MPCPlanner(PlannerConfig(solver="snopt"))


def test_loop_mode_drops_the_bad_obstacle_with_a_warning(planner):
    planner.reset()
    good = car_at(40.0, 4.0, speed=10.0).centers[0]
    bad = good.copy()
    bad[0, 0, 1] = np.inf
    obs = Obstacles(np.stack([bad, good]), np.stack([SIZE, SIZE]), None, 0.5)
    with pytest.warns(RuntimeWarning, match="ignoring 1 of 2"):
        cleaned = sanitize_obstacles(obs)
    assert cleaned.centers.shape[0] == 1 and np.isfinite(cleaned.centers).all()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plan = planner.plan(EgoState(0.0, 4.0, 0.0, 15.0), reference(straight_road(), 1), obs, sanitize=True)
    assert any("ignoring 1 of 2" in str(w.message) for w in caught)
    assert plan.status == "ok" and not plan.fallback
    assert plan.states[-1, 0] < 40.0 + 10.0 * 4.5 - 5.0  # still behind the good car


def test_exceeding_the_time_budget_falls_back():
    planner = MPCPlanner(PlannerConfig(time_budget_ms=1e-3, samples=1, max_obstacles=1, lane_change=False))
    plan = planner.plan(EgoState(0.0, 0.0, 0.0, 15.0), reference(straight_road(1), 0), Obstacles.empty())
    assert plan.fallback and plan.status == "time_budget"
    assert plan.fallback_mode == "brake" and np.isfinite(plan.states).all()
