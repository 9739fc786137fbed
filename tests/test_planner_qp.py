"""The SQP's subproblems: a convex Gauss-Newton Hessian, and QP solutions whose multipliers are exact."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from common.errors import InputError
from planner import EgoState, MPCPlanner, Obstacles, PlannerConfig, Reference
from planner.nlp import NINIT, NZ, build_nlp, gauss_newton_hessian, solver_options
from planner.testing import reference, straight_road

SMALL = dict(samples=2, max_obstacles=2, horizon=8)


def _zero_residual_point(cfg: PlannerConfig, lay) -> tuple[np.ndarray, np.ndarray]:
    """x, p where every cost residual is zero: the ego on the reference line at the desired speed,
    no controls, no slacks (and no obstacle slot active)."""
    v = 10.0
    z = np.zeros((lay.n + 1, NZ))
    z[:, 0] = v * cfg.dt * np.arange(lay.n + 1)
    z[:, 3] = v
    w = np.zeros((lay.n, 4))
    ref = np.zeros((lay.n, 6))
    ref[:, 0] = z[1:, 0] + 3.0  # anywhere along the line: only the lateral offset is penalised
    ref[:, 2], ref[:, 4], ref[:, 5] = 1.0, -2.0, 2.0
    obs = np.zeros((lay.n, lay.c, 7))
    obs[..., 0], obs[..., 4], obs[..., 5] = 1e3, 1.0, 1.0
    return lay.join(z, w), lay.pack(z[0, :NINIT], v, ref, obs)


def test_gauss_newton_hessian_is_the_exact_cost_hessian_at_zero_residuals_and_psd_elsewhere():
    cfg = PlannerConfig(**SMALL)
    nlp, lay, lbg, _, _, residuals = build_nlp(cfg)
    gn = gauss_newton_hessian(nlp, residuals)
    exact = ca.Function("h", [nlp["x"], nlp["p"]], [ca.hessian(nlp["f"], nlp["x"])[0]]).expand()
    lam_g = np.zeros(len(lbg))
    x, p = _zero_residual_point(cfg, lay)
    np.testing.assert_allclose(np.array(gn(x, p, 1.0, lam_g)), np.array(exact(x, p)), atol=1e-9)
    assert float(ca.Function("f", [nlp["x"], nlp["p"]], [nlp["f"]])(x, p)) == pytest.approx(0.0, abs=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(5):  # anywhere: positive semi-definite (the exact one is not, in general)
        xr = x + rng.normal(0.0, 1.0, x.shape)
        h = np.array(gn(xr, p, 1.0, lam_g))
        np.testing.assert_allclose(h, h.T, atol=1e-9)
        assert np.linalg.eigvalsh(h).min() > -1e-8 * max(1.0, np.abs(h).max())


def test_the_qps_multipliers_are_exact_so_the_sqp_converges():
    """HPIPM at tolerances it can meet: the multipliers satisfy stationarity, and the SQP stops on its own
    convergence test (a convex problem on a straight road: one iteration). With HPIPM's default
    tolerances it ran to its iteration limit, and in its "speed_abs" mode it returned multipliers off by
    tens: either way the SQP never met its dual tolerance and every solve ran to the iteration limit."""
    # H = 20, as in the loop; solved to convergence (accept_early would stop at the first clear iterate)
    planner = MPCPlanner(PlannerConfig(lane_change=False, samples=2, max_obstacles=2, accept_early=False))
    lanes = straight_road(1)
    plan = planner.plan(EgoState(0.0, 0.0, 0.0, 15.0), reference(lanes, 0), Obstacles.empty(k=2))
    stats = planner.nlp.stats(planner.solvers.cold)
    assert plan.status == "ok"
    assert stats["return_status"] == "Solve_Succeeded" and stats["iter_count"] <= 2
    narrow = Reference(lanes, np.array([1.0]), 0, 25.0, 30.0)  # a 1 m lane for a 2 m car: slack it must keep
    planner.reset()
    plan = planner.plan(EgoState(0.0, 0.0, 0.0, 15.0), narrow, Obstacles.empty(k=2))
    stats = planner.nlp.stats(planner.solvers.cold)
    assert stats["return_status"] == "Solve_Succeeded" and stats["iter_count"] <= 3
    assert plan.status == "slack_violation"  # converged, with the slack the corridor forces


def test_exact_hessian_is_still_available_and_unknown_ones_are_rejected():
    cfg = PlannerConfig(hessian="exact", qpsol="hpipm", **SMALL)
    nlp, lay, lbg, ubg, eq, _ = build_nlp(cfg)
    assert "hess_lag" not in solver_options(cfg, eq, lay)[1]
    plan = MPCPlanner(cfg).plan(EgoState(0.0, 4.0, 0.0, 15.0), reference(straight_road(), 1), Obstacles.empty(k=2))
    assert plan.status == "ok"
    with pytest.raises(InputError, match="PlannerConfig.hessian"):
        MPCPlanner(PlannerConfig(hessian="bfgs"))


def test_hpipm_solves_the_loops_qps_with_exact_multipliers():
    """A QP of a real plan (a car ahead, its samples constraining the ego): HPIPM reports success and its
    multipliers satisfy stationarity. (Its default tolerances are out of reach with the slack weights, so
    it stopped at its iteration limit; its "speed_abs" mode stopped early with wrong multipliers.)"""
    from planner.nlp import _qp_options
    from planner.testing import car_ahead, closed_loop

    planner = MPCPlanner(PlannerConfig(max_obstacles=2, samples=3, lane_change=False, qpsol="hpipm"))
    args = {}
    orig = planner.nlp.solve_once
    planner.nlp.solve_once = lambda solver, lane, x0, lam, p, lbx, ubx, *stops: (
        args.update(x=x0, p=p, lbx=lbx, ubx=ubx), orig(solver, lane, x0, lam, p, lbx, ubx, *stops))[1]
    lanes = straight_road()
    closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                car_ahead(30.0, 15.0, 4.0), steps=6)
    s = planner.solvers
    hess, jac = s.cold.get_function("nlp_hess_l"), s.cold.get_function("nlp_jac_fg")
    x, p = args["x"], args["p"]
    h = hess(x, p, 1.0, np.zeros(len(s.lbg)))
    _, grad, g, a = jac(x, p)
    qp = ca.conic("qp", "hpipm", {"h": h.sparsity(), "a": a.sparsity()}, _qp_options(planner.cfg, s.layout))
    g = np.asarray(g).ravel()
    sol = qp(h=h, g=grad, a=a, lba=s.lbg - g, uba=s.ubg - g, lbx=args["lbx"] - x, ubx=args["ubx"] - x)
    assert qp.stats()["success"]
    stationarity = h @ sol["x"] + grad + a.T @ sol["lam_a"] + sol["lam_x"]
    assert np.abs(np.asarray(stationarity)).max() < 1e-4 * max(1.0, np.abs(np.asarray(grad)).max())


def test_the_corridor_slack_has_its_own_quadratic_weight():
    """An ego 9 m beside the only lane: its guess needs nearly 8 m of corridor slack. At the slacks' shared
    quadratic weight (1e4: ``w_road_slack_sq = None``) the QPs are ill-conditioned and the solve
    from scratch fails; with the corridor's own weight lighter (300, the default) it
    converges to the slack the corridor forces. A bad weight is one clear error."""
    lanes = straight_road(1)
    ego = EgoState(0.0, 9.0, 0.0, 15.0)
    status = {}
    for w in (None, 300.0, "default"):
        options = {} if w == "default" else {"w_road_slack_sq": w}
        planner = MPCPlanner(PlannerConfig(max_obstacles=2, samples=2, lane_change=False, **options))
        status[w] = planner.plan(ego, reference(lanes, 0), Obstacles.empty(k=2)).status
    assert status == {None: "solver_failed", 300.0: "slack_violation", "default": "slack_violation"}
    with pytest.raises(InputError, match="PlannerConfig.w_road_slack_sq"):
        MPCPlanner(PlannerConfig(w_road_slack_sq=-1.0))
