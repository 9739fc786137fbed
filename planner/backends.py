"""The NLP's solvers as CasADi builds them: ``nlpsol`` with ipopt, fatrop or sqpmethod (a CasADi conic per QP).

:func:`make_solver` builds the three solver roles of :class:`Solvers` (warm, retry, cold; one
Function for all three unless the solver is sqp) from :func:`planner.nlp.build_nlp`, their
functions compiled from the disk cache with ``PlannerConfig.jit`` (:mod:`planner.compiled`).
:class:`EarlyStop` is sqp's iteration callback. :func:`planner.sqp.make_solvers` builds the same
:class:`Solvers` around the planner's own QP solver (``qpsol = "riccati"``). Imported by
:mod:`planner.sqp`, :mod:`planner.solve` and :mod:`planner.strategy`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from .compiled import compiled
from .config import PlannerConfig
from .nlp import (
    Layout,
    build_nlp,
    constraint_function,
    gauss_newton_hessian,
    rolled_out_violation,
    solver_options,
)


class EarlyStop(ca.Callback):
    """sqp: the iteration callback of the retry and the solve from scratch, which stops a solve early.

    :class:`planner.solve.NLPRunner` sets it around each call: ``accept(x) -> bool`` stops at the
    first iterate (after at least one iteration) it takes, and ``limit`` after that many iterations
    (below the Function's own limit). ``accept``: an iterate whose controls, rolled out through the
    model, clear every row is a plan, as a real-time iterate is, and it is refined on the next call
    from its warm start (``accept_early``); ``limit``: the rescue's ``sqp_rescue_iter``. Both None:
    it never stops a solve. A copy of a planner shares it (as its copied CasADi Functions share
    their internals).
    """

    def __init__(self, lay: Layout, ng: int):
        ca.Callback.__init__(self)
        self.sizes = {"x": lay.nx, "lam_x": lay.nx, "g": ng, "lam_g": ng, "lam_p": lay.np_, "f": 1}
        self.accept, self.limit = None, None
        self.iterates = 0  # seen in the current solve (the planner resets it before each call)
        self.construct("early_stop", {})

    def __deepcopy__(self, memo) -> EarlyStop:
        return self

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)])

    def set(self, accept=None, limit: int | None = None) -> None:
        """The tests of the next solve (None, None: none)."""
        self.accept, self.limit, self.iterates = accept, limit, 0

    def eval(self, arg) -> list:
        done = self.iterates  # iterations done: the first iterate is the initial guess
        self.iterates += 1
        if done == 0:
            return [0]
        if self.limit is not None and done >= self.limit:
            return [1]
        return [1 if self.accept is not None and self.accept(np.asarray(arg[0]).ravel()) else 0]


@dataclass
class Solvers:
    """The NLP's solver functions, built once per planner."""

    warm: ca.Function  # solves from a warm start (sqp: cfg.sqp_iter real-time iterations)
    retry: ca.Function  # sqp: continues a real-time iterate that is not yet feasible (cfg.sqp_retry_iter)
    cold: ca.Function  # solves from scratch (sqp: up to cfg.sqp_max_iter iterations)
    constraints: ca.Function  # g(x, p): an iterate's constraint values, to measure its infeasibility
    clear: ca.Function  # clear(x, p): the largest violation of an iterate's rolled-out controls (rolled_out_violation)
    layout: Layout
    lbg: np.ndarray
    ubg: np.ndarray
    eq: np.ndarray  # bool per row of g: an equality (dynamics gap, initial state)
    early_stop: EarlyStop | None = None  # sqp: the iteration callback of retry and cold


def make_solver(cfg: PlannerConfig) -> Solvers:
    """Build the nlpsol Functions once (one for all three roles unless the solver is sqp); with ``cfg.jit``
    their functions come compiled from the disk cache (:mod:`planner.compiled`). ``qpsol = "riccati"`` is
    built by :func:`planner.sqp.make_solvers`; here (its fallback where its QP cannot be compiled) it is HPIPM."""
    if cfg.qpsol == "riccati":
        cfg = replace(cfg, qpsol="hpipm")
    nlp, lay, lbg, ubg, eq, residuals = build_nlp(cfg)
    plugin, opts = solver_options(cfg, eq, lay)
    if cfg.solver == "sqp" and cfg.hessian == "gauss-newton":
        opts["hess_lag"] = gauss_newton_hessian(nlp, residuals)
    g, clear = constraint_function(nlp), rolled_out_violation(cfg, lay)
    if cfg.jit:
        funcs = compiled({**ca.nlpsol("mpc", plugin, nlp, opts).cache(), "mpc_g": g, "mpc_clear": clear})
        if funcs is not None:
            g, clear = funcs.pop("mpc_g"), funcs.pop("mpc_clear")
            opts["cache"] = funcs
    if cfg.solver != "sqp":
        solver = ca.nlpsol("mpc", plugin, nlp, opts)
        return Solvers(solver, solver, solver, g, clear, lay, lbg, ubg, np.asarray(eq, bool))
    stop = EarlyStop(lay, len(lbg))
    early = {"iteration_callback": stop}

    def limited(name: str, max_iter: int, extra: dict) -> ca.Function:
        return ca.nlpsol(name, plugin, nlp, {**opts, **solver_options(cfg, eq, lay, max_iter=max_iter)[1], **extra})
    return Solvers(limited("mpc_rti", cfg.sqp_iter, {}), limited("mpc_retry", cfg.sqp_retry_iter, early),
                   limited("mpc", cfg.sqp_max_iter, early), g, clear, lay, lbg, ubg, np.asarray(eq, bool), stop)


