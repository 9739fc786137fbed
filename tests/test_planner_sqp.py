"""The default sqp solver's real-time iterations, and the geometry shortcuts the planner takes per call."""

from __future__ import annotations

import numpy as np
import pytest

from common.kinematics import simulate
from planner import EgoState, MPCPlanner, PlannerConfig
from planner.problem import gap_ahead
from planner.reference import Polyline, lane_polylines, road_lanes, stage_reference
from planner.solve import Scene
from planner.testing import car_ahead, closed_loop, no_obstacles, reference, straight_road


def test_warm_plans_are_real_time_iterates_that_close_the_dynamics():
    cfg = PlannerConfig(max_obstacles=2, samples=3, lane_change=False)
    assert cfg.solver == "sqp" and cfg.sqp_iter < cfg.sqp_max_iter
    planner = MPCPlanner(cfg)
    lanes = straight_road()
    obstacles = car_ahead(45.0, 18.0, 4.0)
    states, plans = closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                                obstacles, steps=12)
    assert all(p.status == "ok" and not p.fallback for p in plans)
    # the last call was warm-started: one real-time iteration, maybe a short retry, never a full solve
    assert planner.nlp.stats(planner.solvers.warm)["iter_count"] <= cfg.sqp_iter
    for plan, s in zip(plans[1:], states[1:-1]):
        rolled = simulate(s, plan.controls, cfg.dt, cfg.wheelbase, substeps=1)
        assert np.abs(rolled[:, :2] - plan.states[:, :2]).max() < 0.1  # the plan is what its controls drive
    gaps = 45.0 + 18.0 * 0.2 * np.arange(len(states)) - states[:, 0]
    assert gaps.min() > 5.0  # followed the car ahead without touching it


def test_warm_plans_are_exact_roll_outs_of_their_controls():
    """A real-time iterate is judged (and planned) by what its controls do: the plan's states are the
    model's roll-out of its controls, to rounding, and most warm plans need no retry."""
    lanes = straight_road()
    planner = MPCPlanner(PlannerConfig(max_obstacles=2, samples=3, lane_change=False))
    calls = []
    orig = planner.nlp.solve_once
    planner.nlp.solve_once = lambda solver, *a: (calls.append(solver), orig(solver, *a))[1]
    _, plans = closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                           car_ahead(45.0, 18.0, 4.0), steps=8)
    assert all(p.status == "ok" for p in plans)
    for p in plans:
        np.testing.assert_allclose(p.states, simulate(p.states[0], p.controls, 0.2, 5.0, substeps=1), atol=1e-6)
    warm = [c for c in calls if c is planner.solvers.warm]
    assert len(warm) >= 7 and sum(c is planner.solvers.retry for c in calls) < len(warm) / 2


def test_lean_recheck_spends_no_extra_effort_on_a_lane_once_another_has_a_plan():
    """Overtaking a slower car on three lanes: without ``lean_recheck`` the neighbour lanes get their
    full solve from scratch (``sqp_max_iter``) the first time and retries of their unfinished iterates
    on rechecks; with it they get the retry solver's iterations from scratch and their one real-time
    iteration after (the committed lane always has a plan here, so no lane is an emergency after the
    first plan), and the ego still overtakes."""
    lanes = straight_road()
    runs = {}
    for lean in (False, True):
        planner = MPCPlanner(PlannerConfig(max_obstacles=2, samples=3, lean_recheck=lean))
        calls = []
        orig = planner.nlp.solve_once
        planner.nlp.solve_once = lambda solver, *a, calls=calls, orig=orig: (calls.append(solver), orig(solver, *a))[1]
        states, plans = closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                                    car_ahead(30.0, 15.0, 4.0), steps=30)
        assert all(p.status == "ok" for p in plans)
        assert plans[-1].target_lane != 1 and abs(states[-1, 1] - 4.0) > 3.0  # out of the slow car's lane
        assert calls[0] is planner.solvers.cold  # the first plan: the ego lane from scratch, in full
        runs[lean] = [sum(c is f for c in calls[1:]) for f in (planner.solvers.cold, planner.solvers.retry)]
    assert runs[False][0] > 0 and runs[False][1] > 0  # full solves of new lanes, retries on rechecks
    assert runs[True][0] == 0 and runs[True][1] > 0  # no full solve after the first plan: new lanes get the retry's


def test_a_polyline_point_in_floats_is_the_array_lookup_exactly():
    """``Polyline.at_point`` (the roll-outs' per-step lookup) gives bit for bit what ``at`` gives,
    past both ends included."""
    rng = np.random.default_rng(1)
    line = Polyline(np.column_stack([np.cumsum(rng.uniform(1, 6, 30)), rng.uniform(-3, 3, 30)]))
    for s in np.concatenate([rng.uniform(-20, line.length + 20, 500), line.s, [0.0, line.length]]):
        pts, yaw = line.at(s)
        assert line.at_point(float(s)) == (pts[0, 0], pts[0, 1], yaw[0])


def test_lane_polylines_drop_non_finite_points_and_keep_no_degenerate_lane():
    """A lane's NaN points (padding) are left out, the lane itself is not changed, and a lane with fewer than
    two finite points, or whose ends coincide, has no polyline."""
    xs = np.arange(6) * 5.0
    straight = np.column_stack([xs, np.zeros(6)])
    padded = straight.copy()
    padded[4:] = np.nan
    lanes = np.stack([straight, padded, np.full((6, 2), np.nan), np.tile([1.0, 2.0], (6, 1))])
    before = lanes.copy()
    lines = lane_polylines(lanes)
    assert lines[2] is None and lines[3] is None
    assert np.array_equal(lines[0].points, straight) and np.array_equal(lines[1].points, straight[:4])
    assert np.array_equal(lanes, before, equal_nan=True)
    lines[0].points[0] = 99.0  # the polyline's own copy
    assert lanes[0, 0, 0] == 0.0


def _project_brute(line: Polyline, q: np.ndarray) -> np.ndarray:
    """Arc length of the nearest point on every segment, by exhaustive search (no pruning)."""
    out = []
    for p in q:
        best, s_best = np.inf, 0.0
        for i in range(len(line.seg_len)):
            t = np.clip(np.dot(p - line.points[i], line.tangent[i]), 0.0, line.seg_len[i])
            d = np.linalg.norm(line.points[i] + t * line.tangent[i] - p)
            if d < best - 1e-12:
                best, s_best = d, line.s[i] + t
        out.append(s_best)
    return np.array(out)


@pytest.mark.parametrize("shape", ["zigzag", "hairpin", "long_segments"])
def test_projection_matches_exhaustive_search(shape):
    rng = np.random.default_rng(0)
    pts = {"zigzag": np.column_stack([np.arange(0, 60, 3.0), rng.uniform(-2, 2, 20)]),
           "hairpin": np.array([[0, 0], [50, 0], [55, 2], [50, 4], [0, 4.0]]),
           "long_segments": np.array([[0, 0], [100, 0], [101, 1], [101, 100.0]])}[shape]
    line = Polyline(pts)
    q = rng.uniform(pts.min(0) + 1, pts.max(0) - 1, (300, 2))  # inside, where nothing is extrapolated
    s, _ = line.project(q)
    np.testing.assert_allclose(s, _project_brute(line, q), atol=1e-9)


def test_corridor_per_step_follows_a_lane_that_turns_away():
    """The neighbour lanes are recomputed where the lane offsets change (parallel lanes: once)."""
    xs = np.arange(0.0, 160.0, 5.0)
    right = np.column_stack([xs, np.where(xs < 50.0, 0.0, -0.5 * (xs - 50.0))])  # an exit ramp
    ego = np.column_stack([xs, np.full_like(xs, 4.0)])
    lines = [Polyline(right), Polyline(ego)]
    ref = stage_reference(lines, np.array([4.0, 4.0]), np.array([True, True]), 1, 0.0, np.linspace(5, 100, 20))
    x = ref[:, 0]
    assert np.all(ref[x < 45, 4] == pytest.approx(-6.0))  # corridor reaches the right lane's outer edge
    assert np.all(ref[x > 60, 4] == pytest.approx(-2.0))  # once the ramp has left: the ego lane only
    assert np.all(ref[:, 5] == pytest.approx(2.0))


def _road_walk(offsets: np.ndarray, widths: np.ndarray, target: int) -> np.ndarray:
    """road_lanes step by step: sort the drivable lanes by offset, walk out from the target until a gap."""
    used = np.zeros(offsets.shape, bool)
    for k in range(offsets.shape[1]):
        order = [i for i in np.argsort(offsets[:, k], kind="stable") if np.isfinite(offsets[i, k])]
        if target not in order:
            continue
        pos = order.index(target)
        for step in (-1, 1):
            j = pos
            while 0 <= j + step < len(order):
                a, b = order[j], order[j + step]
                if abs(offsets[b, k] - offsets[a, k]) > 0.5 * (widths[a] + widths[b]) + 0.75:
                    break
                used[b, k] = True
                j += step
    return used


def test_the_road_around_the_target_is_the_step_by_step_walk():
    """``road_lanes`` (every step at once) joins the same lanes as walking out from the target at each step:
    random lane offsets, gaps, lanes that are not drivable (NaN) at some steps or at all, one to six lanes."""
    rng = np.random.default_rng(3)
    for _ in range(400):
        n_lanes = int(rng.integers(1, 7))
        offsets = np.cumsum(rng.choice([3.5, 4.0, 6.0, 9.0], (n_lanes, 1)), axis=0) + rng.normal(0, 1.5, (n_lanes, 20))
        offsets[rng.random(offsets.shape) < 0.1] = np.nan
        if rng.random() < 0.3:
            offsets[int(rng.integers(n_lanes))] = np.nan
        widths = rng.choice([3.0, 3.5, 4.0], n_lanes)
        target = int(rng.integers(n_lanes))
        np.testing.assert_array_equal(road_lanes(offsets, widths, target), _road_walk(offsets, widths, target))


def test_the_cold_roll_outs_gap_ahead_is_the_nearest_blocking_sample():
    """The plain-float gap to the leader: the nearest sample ahead within its half-width + 0.5 m of the
    heading line, bumper to bumper, at least 0.5 m; None when nothing blocks (checked against arrays)."""
    rng = np.random.default_rng(4)
    ego_length = PlannerConfig().ego_length
    for _ in range(200):
        m = int(rng.integers(1, 5))
        centers = rng.uniform(-40, 40, (m, 3, 20, 2))
        axes = rng.uniform(1.5, 4.0, (m, 2))
        scene = Scene(centers, np.zeros((m, 3, 20)), axes, np.array([1e4, 1e4]))
        state, k = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi), 10.0), int(rng.integers(20))
        rel = centers[:, :, k] - np.array(state[:2])
        ahead = rel[..., 0] * np.cos(state[2]) + rel[..., 1] * np.sin(state[2])
        side = -rel[..., 0] * np.sin(state[2]) + rel[..., 1] * np.cos(state[2])
        blocking = (ahead > 0) & (np.abs(side) < axes[:, None, 1] + 0.5)
        want = None if not blocking.any() else max(float((ahead - axes[:, None, 0] - 2.5)[blocking].min()), 0.5)
        assert gap_ahead(state, scene, k, ego_length) == want


def test_a_new_road_between_calls_is_not_planned_on_stale_lanes():
    planner = MPCPlanner(PlannerConfig(samples=1, max_obstacles=1))
    lanes = straight_road()
    state = np.array([0.0, 4.0, 0.0, 20.0])
    planner.plan(EgoState(*state), reference(lanes, 1, 20.0), no_obstacles())
    shifted = lanes + np.array([0.0, 2.0])  # same lane count, every centreline 2 m to the left
    plan = planner.plan(EgoState(*state), reference(shifted, 1, 20.0), no_obstacles())
    assert plan.states[-1, 1] > 5.0  # heads for y = 6, the shifted lane, not y = 4


def test_a_solver_called_through_its_buffer_returns_what_a_keyword_call_returns():
    """``BufferedCall`` (NumPy in place of DM conversions) gives the keyword call's results to the bit, with the
    Function's defaults for the arguments left out, and a copied planner gets a buffer of its own."""
    import copy

    import casadi as ca

    from planner.solve import BufferedCall

    planner = MPCPlanner(PlannerConfig(max_obstacles=2, samples=3, lane_change=False, qpsol="hpipm"))
    lanes = straight_road()
    captured = []
    solve_once = planner.nlp.solve_once

    def spy(solver, lane, x0, lam, p, lbx, ubx, *stops):
        captured.append((solver, dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=planner.lbg, ubg=planner.ubg, **(lam or {}))))
        return solve_once(solver, lane, x0, lam, p, lbx, ubx)  # no early stop: the captured calls replay exactly

    planner.nlp.solve_once = spy
    closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                car_ahead(45.0, 18.0, 4.0), steps=3)
    assert {id(f) for f, _ in captured} >= {id(planner.solvers.cold), id(planner.solvers.warm)}
    calls = {}
    results = [(f(**args), calls.setdefault(id(f), BufferedCall(f))(**args)) for f, args in captured]
    for want, got in results:  # each call's results are its own (copies), not the buffer's latest
        for name in ("x", "lam_g", "lam_x", "f"):
            np.testing.assert_array_equal(got[name], np.asarray(want[name]).ravel())
    f, args = captured[-1]  # a warm call, its multipliers left out
    short = {k: v for k, v in args.items() if k not in ("lam_x0", "lam_g0")}  # a cold call: zero multipliers
    np.testing.assert_array_equal(BufferedCall(f)(**short)["x"], np.asarray(f(**short)["x"]).ravel())
    g = ca.Function("g", [ca.SX.sym("a", 2)], [ca.SX.sym("a", 2) * 0 + 1])
    with pytest.raises(ValueError, match="argument i0 has 3 numbers, expected 2"):
        BufferedCall(g)(np.zeros(3))
    twin = copy.deepcopy(planner)
    plan = twin.plan(EgoState(0.0, 4.0, 0.0, 22.0), reference(lanes, 1, 25.0), car_ahead(45.0, 18.0, 4.0)(0.0))
    assert plan.status == "ok"


def test_the_plain_float_roll_out_is_the_models_rk4():
    """``rk4_floats`` / ``hold_controls`` (written out for speed) step the same bicycle as the NumPy
    ``rk4`` that the NLP's dynamics use, sub-steps and the no-reversing clip included."""
    from common.kinematics import hold_controls, rk4, rk4_floats

    rng = np.random.default_rng(5)
    for _ in range(300):
        state = np.array([*rng.uniform(-50, 50, 2), rng.uniform(-np.pi, np.pi), rng.uniform(0, 30)])
        accel, steer = rng.uniform(-6, 3), rng.uniform(-0.4, 0.4)
        want = rk4(state, accel, steer, 0.2, 5.0)
        np.testing.assert_allclose(rk4_floats(*state, accel, steer, 0.2, 5.0), want, rtol=0, atol=1e-9)
        s = state
        for _ in range(4):
            s = rk4(s, accel, steer, 0.05, 5.0)
            s[3] = max(s[3], 0.0)
        np.testing.assert_allclose(hold_controls(tuple(state), accel, steer, 0.2, 5.0), s, rtol=0, atol=1e-9)
