"""The SQP's early stops (``accept_early``, ``sqp_rescue_iter``): a solve from scratch or a retry ends at its
first iterate whose rolled-out controls clear every row, and a rescue after a failed warm start at its limit."""

from __future__ import annotations

import numpy as np

from common.kinematics import simulate
from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig
from planner.nlp import NINIT, SLOT
from planner.solve import violations
from planner.testing import car_ahead, closed_loop, reference, straight_road

SMALL = {"max_obstacles": 2, "samples": 3}


def _spy(planner) -> list:
    """Record every solver call of the planner: (solver, lam given, max_iter, its stats)."""
    calls = []
    orig = planner.nlp.solve_once

    def spy(solver, lane, x0, lam, p, lbx, ubx, max_iter=None):
        cand = orig(solver, lane, x0, lam, p, lbx, ubx, max_iter)
        calls.append((solver, lam is not None, max_iter, planner.nlp.stats(solver), cand, p))
        return cand

    planner.nlp.solve_once = spy
    return calls


def test_the_compiled_roll_out_test_is_the_planners_numpy_roll_out():
    """``solvers.clear(x, p)`` is the largest violation of x's controls rolled out by ``simulate`` (speed clipped
    at 0) against p's active slots (exact disc minimum) and corridor, what ``_rolled_out`` finds."""
    planner = MPCPlanner(PlannerConfig(**SMALL, lane_change=False))
    calls = _spy(planner)
    lanes = straight_road()
    closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                car_ahead(30.0, 15.0, 4.0), steps=3)
    lay, cfg = planner.layout, planner.cfg
    clear = planner.nlp._call(planner.solvers.clear)
    rng = np.random.default_rng(0)
    checked = 0
    for *_, cand, p in calls:
        init = p[:NINIT]
        ref = p[NINIT + 1:NINIT + 1 + lay.n * 6].reshape(lay.n, 6)
        slots = p[NINIT + 1 + lay.n * 6:].reshape(lay.n, lay.c, SLOT)
        for scale in (0.0, 0.05, 0.3):  # the solution and iterates around it (some clear, some not)
            x = cand.x + scale * rng.normal(size=cand.x.shape)
            z, _ = lay.split(x)
            states = simulate(init[:4], z[1:, 4:6], cfg.dt, cfg.wheelbase, substeps=1)
            col, road = violations(states[1:], slots, ref, planner.disc_offsets, 0.5 * cfg.ego_width)
            got = float(clear(x, p)[planner.solvers.clear.name_out(0)][0])
            assert abs(got - max(col.max(), road.max())) < 1e-9
            checked += 1
    assert checked >= 9


def test_a_solve_from_scratch_stops_at_its_first_clear_iterate():
    """The first plan of an episode (a solve from scratch) behind a car: with ``accept_early`` it stops after
    fewer iterations than the solve to convergence, at an iterate whose rolled-out controls are clear, and
    the plan is that iterate's roll-out (status ok, within the slack tolerance, clear of the car)."""
    lanes = straight_road()
    runs = {}
    for early in (False, True):
        planner = MPCPlanner(PlannerConfig(**SMALL, lane_change=False, accept_early=early))
        calls = _spy(planner)
        plan = planner.plan(EgoState(0.0, 4.0, 0.0, 22.0), reference(lanes, 1, 25.0), car_ahead(30.0, 15.0, 4.0)(0.0))
        (solver, warm, _, stats, cand, p), = calls
        assert solver is planner.solvers.cold and not warm
        assert plan.status == "ok" and not plan.fallback
        runs[early] = stats
        if early:
            assert stats["return_status"] == "User_Requested_Stop"
            assert planner.nlp.clear(cand.x, p)  # the iterate it stopped at is clear when rolled out
            np.testing.assert_allclose(plan.states, simulate(plan.states[0], plan.controls, 0.2, 5.0, substeps=1),
                                       atol=1e-9)
            assert planner.lanes.warm  # kept as the next call's warm start
    assert runs[False]["return_status"] == "Solve_Succeeded"
    assert 1 <= runs[True]["iter_count"] < runs[False]["iter_count"]


def test_a_rescue_from_scratch_stops_at_sqp_rescue_iter():
    """A car appears standing 9 m ahead of an ego at 22 m/s: the warm start, its retry and the rescue from
    scratch all fail to clear it. The rescue stops after ``sqp_rescue_iter`` iterations (here 2; with the
    limit at ``sqp_max_iter`` the same rescue runs longer), and the planner still answers."""
    lanes = straight_road()
    ref = reference(lanes, 1, 25.0)

    def blocked(t0: float) -> Obstacles:
        c = np.zeros((1, 3, 12, 2))
        c[..., 0], c[..., 1] = 9.0 + 5.0 + 22.0 * 0.2 * 3, 4.0  # where the ego will be, standing
        return Obstacles(c, np.array([[5.0, 2.0]]), None, 0.5)

    iters = {}
    for limit in (2, 8):
        planner = MPCPlanner(PlannerConfig(**SMALL, lane_change=False, sqp_rescue_iter=limit))
        calls = _spy(planner)
        states, _ = closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: ref, car_ahead(200.0, 22.0, 4.0),
                                steps=3)
        del calls[:]
        plan = planner.plan(EgoState(*states[-1]), ref, blocked(0.0))
        rescues = [c for c in calls if c[0] is planner.solvers.cold and not c[1]]
        assert [c[2] for c in calls if c[0] is planner.solvers.warm] == [None]  # the warm start came first
        assert len(rescues) == 1 and rescues[0][4].status != "ok"
        assert rescues[0][2] == (limit if limit < planner.cfg.sqp_max_iter else None)
        iters[limit] = rescues[0][3]["iter_count"]
        assert plan.fallback or plan.status == "soft"
    assert iters[2] == 2 < iters[8]
