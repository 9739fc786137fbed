"""qpsol = "riccati": the compiled stage-wise QP (planner/ocp_qp.c) and the SQP loop around it (planner.sqp)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from common.errors import InputError
from planner import MPCPlanner, PlannerConfig
from planner.nlp import NINIT, NW, NZ
from planner.sqp import NV, OCPQP, Rows
from planner.testing import car_ahead, closed_loop, reference, straight_road

CAR = dict(max_obstacles=2, samples=3)


def _drive(cfg: PlannerConfig, steps: int = 12):
    """A car ahead in the ego's lane, slower: the samples constrain the plans (and a lane change)."""
    lanes = straight_road()
    planner = MPCPlanner(cfg)
    _, plans = closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                           car_ahead(30.0, 15.0, 4.0), steps=steps)
    return planner, plans


def _captured_solve(cfg: PlannerConfig):
    """A planner and the arguments of its last warm-started solve in the car-ahead drive."""
    planner = MPCPlanner(cfg)
    args = {}
    orig = planner.nlp.solve_once

    def spy(solver, lane, x0, lam, p, lbx, ubx, *rest, **kw):
        if solver is planner.solvers.warm:
            args.update(x0=x0.copy(), lam=lam, p=p.copy(), lbx=lbx.copy(), ubx=ubx.copy())
        return orig(solver, lane, x0, lam, p, lbx, ubx, *rest, **kw)
    planner.nlp.solve_once = spy
    lanes = straight_road()
    closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                car_ahead(30.0, 15.0, 4.0), steps=6)
    return planner, args


def test_the_qp_solution_meets_its_optimality_conditions():
    """One QP of a real plan, solved by the compiled solver: the dynamics hold exactly, every bound holds,
    the multipliers have the right signs and are zero off their bounds, and the Lagrangian's gradient
    (H v + h + J'lam, CasADi's signs) vanishes."""
    planner, a = _captured_solve(PlannerConfig(qpsol="riccati", **CAR))
    s, lay = planner.solvers, planner.solvers.layout
    sqp = s.warm
    rows = Rows.of(lay)
    d = {k: v.copy() for k, v in sqp.qp_data(a["x0"], a["p"], np.zeros(len(s.lbg))).items()}
    n, ng, qp = lay.n, lay.n_path, sqp.qp
    H, h = d["H"].reshape(n + 1, NV, NV), d["h"].reshape(n + 1, NV)
    A, B = d["A"].reshape(n, NZ, NZ), d["B"].reshape(n, NZ, NW)
    g = d["g"]
    qp.G[:] = 0.0
    qp.G[:, :ng] = d["G"].reshape(n + 1, ng, NZ)
    qp.lg[:] = -np.inf
    qp.lg[1:, :ng] = -g[rows.path]
    qp.ug[:] = np.inf
    xs = np.concatenate([a["x0"], np.zeros(NW)])
    qp.lb[:] = (np.concatenate([a["lbx"], np.full(NW, -np.inf)]) - xs).reshape(n + 1, NV)
    qp.ub[:] = (np.concatenate([a["ubx"], np.full(NW, np.inf)]) - xs).reshape(n + 1, NV)
    qp.x0[:] = np.concatenate([-g[rows.init], qp.lb[0, NINIT:NZ]])
    qp.c[:] = -g[rows.gap]
    G, lg, lb, ub, x0, c = qp.G, qp.lg, qp.lb, qp.ub, qp.x0, qp.c
    assert qp.solve(d["H"], d["h"], d["A"], d["B"]) == 0
    v, pi, lam_g, lam_v = qp.v, qp.pi, qp.lam_g, qp.lam_v
    np.testing.assert_allclose(v[0, :NZ], x0)
    for k in range(n):
        np.testing.assert_allclose(v[k + 1, :NZ], A[k] @ v[k, :NZ] + B[k] @ v[k, NZ:] + c[k], atol=1e-9)
    tol = 1e-4
    gx = np.einsum("kij,kj->ki", G, v[:, :NZ])
    assert (gx[1:] >= lg[1:] - tol).all()
    live = np.ones((n + 1, NV), bool)
    live[0, :NZ] = False  # fixed
    live[n, NZ:] = False  # no inputs at the last stage
    assert (v[live] >= lb[live] - tol).all() and (v[live] <= ub[live] + tol).all()
    assert (lam_g <= 1e-9).all()  # lower bounds only: lam <= 0, and 0 where the row is slack
    assert (np.abs(lam_g[1:])[gx[1:] - lg[1:] > 1e-2] < 1e-2).all()
    far = live & (v - lb > 1e-2) & (ub - v > 1e-2)
    assert (np.abs(lam_v[far]) < 1e-2).all()
    # stationarity of every free entry (stage 0's states are fixed, their multipliers are not the QP's)
    grad = np.einsum("kij,kj->ki", H, v) + h
    grad[:, :NZ] += np.einsum("kji,kj->ki", G, lam_g)
    grad += lam_v
    grad[1:, :NZ] += pi
    grad[:n] -= np.concatenate([np.einsum("kji,kj->ki", A, pi), np.einsum("kji,kj->ki", B, pi)], axis=1)
    assert np.abs(grad[live]).max() < 1e-3 * max(1.0, np.abs(h).max())


def test_one_iteration_is_sqpmethods_with_hpipm():
    """The same warm-started real-time iteration (same iterate, multipliers, parameters, bounds) through
    CasADi's sqpmethod with HPIPM and through planner.sqp: the same step, to the QPs' tolerances."""
    planner, a = _captured_solve(PlannerConfig(qpsol="riccati", **CAR))
    hpipm = MPCPlanner(PlannerConfig(**CAR))
    outs = []
    for p in (hpipm, planner):
        c = p.nlp.solve_once(p.solvers.warm, 1, a["x0"], a["lam"], a["p"], a["lbx"], a["ubx"])
        outs.append(c)
    step = np.abs(outs[0].x - a["x0"]).max()
    assert step > 1e-3  # it moved
    assert np.abs(outs[0].x - outs[1].x).max() < 1e-3 * max(1.0, step)
    assert outs[0].status == outs[1].status


def test_it_drives_as_the_hpipm_planner():
    """12 closed-loop plans behind a slower car: the same statuses and lanes, controls within 1e-2."""
    _, ric = _drive(PlannerConfig(qpsol="riccati", **CAR))
    _, ref = _drive(PlannerConfig(**CAR))
    assert [p.status for p in ric] == [p.status for p in ref]
    assert [p.target_lane for p in ric] == [p.target_lane for p in ref]
    assert max(np.abs(a.controls - b.controls).max() for a, b in zip(ric, ref)) < 1e-2


def test_plans_are_the_same_twice_and_rows_pad_to_fours():
    """Replaying the same drive gives the same plans to the bit; 5 slots give 7 path rows per stage, which
    the compiled QP takes padded to 8 (rows that do not exist)."""
    cfg = PlannerConfig(qpsol="riccati", constraint_slots=5, **CAR)
    planner, first = _drive(cfg, steps=8)
    assert planner.solvers.layout.n_path == 7 and planner.solvers.warm.qp.ng == 8
    planner.reset()
    lanes = straight_road()
    _, second = closed_loop(planner, np.array([0.0, 4.0, 0.0, 22.0]), lambda s: reference(lanes, 1, 25.0),
                            car_ahead(30.0, 15.0, 4.0), steps=8)
    assert all(np.array_equal(a.controls, b.controls) and a.status == b.status for a, b in zip(first, second))
    assert first[-1].status == "ok"


def test_the_row_map_is_the_nlps():
    """planner.sqp.Rows puts the gaps and the initial state on the NLP's equality rows, the path rows on the rest."""
    planner = MPCPlanner(PlannerConfig(qpsol="riccati", **CAR))
    s = planner.solvers
    rows = Rows.of(s.layout)
    eq = np.zeros(len(s.lbg), bool)
    eq[rows.gap.ravel()] = True
    eq[rows.init] = True
    np.testing.assert_array_equal(eq, s.eq)
    assert sorted(np.concatenate([rows.gap.ravel(), rows.init, rows.path.ravel()])) == list(range(len(s.lbg)))


def test_without_a_compiler_it_warns_and_plans_with_hpipm(tmp_path, monkeypatch):
    monkeypatch.setenv("PREFCVAE_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setattr(OCPQP, "_libraries", {})
    with pytest.warns(RuntimeWarning, match="no C compiler .* riccati QP solver: qpsol falls back to hpipm"):
        planner = MPCPlanner(PlannerConfig(qpsol="riccati", **CAR))
    assert isinstance(planner.solvers.warm, ca.Function)
    _, plans = _drive(PlannerConfig(**CAR), steps=2)
    assert plans[-1].status == "ok"


def test_it_takes_the_gauss_newton_hessian_only():
    with pytest.raises(InputError, match="PlannerConfig.hessian"):
        MPCPlanner(PlannerConfig(qpsol="riccati", hessian="exact"))
