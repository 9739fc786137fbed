"""The planner's own SQP (``PlannerConfig.qpsol = "riccati"``): CasADi's sqpmethod steps, the project's QP.

CasADi's sqpmethod hands its QPs to HPIPM as one sparse problem; the wheel's HPIPM is built for
a generic CPU (about 76 us per interior-point iteration at N = 20 here, plus 75 us to set up
every QP, with a +-1e8 box on every variable). This module runs the same SQP iteration in
Python around :mod:`planner.ocp_qp` (``ocp_qp.c``: a Riccati-based interior-point method for
exactly this stage structure, compiled once per machine with the CPU's own vector
instructions, that sees finite bounds only).

One :class:`SQP` call does what sqpmethod does, step for step (CasADi 3.7's
``Sqpmethod::solve``): evaluate f, g and their derivatives; call the iteration callback
(:class:`planner.nlp.EarlyStop`); stop when converged (primal infeasibility below ``tol_pr``,
the Lagrangian's gradient below ``tol_du``), at the iteration limit, or on a vanishing step;
else solve the Gauss-Newton QP, raise the L1 merit's penalty to 1.01 max |multiplier|,
backtrack (x 0.8, at most 3 tries, Armijo c1 = 1e-4, the last try taken regardless), and move
the multipliers by the same fraction. The QP's data come from one generated function per
stage structure (:func:`qp_functions`): the stage blocks of the dynamics' and the path
rows' Jacobians and of the Gauss-Newton Hessian, already dense and in the QP's order.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from . import compiled
from .backends import EarlyStop, Solvers
from .config import PlannerConfig
from .nlp import (
    NINIT,
    NW,
    NZ,
    Layout,
    build_nlp,
    constraint_function,
    rolled_out_violation,
    split_parameters,
    stage_functions,
)
from .solve import BufferedCall

NV = NZ + NW
QP_FLAGS = ("-O3", "-march=native", "-fPIC", "-shared")
QP_SOURCE = Path(__file__).with_name("ocp_qp.c")
# the QP's tolerances (stationarity, inequality and complementarity residuals, as HPIPM's in planner.nlp) and
# its starting barrier parameter (1e3: the fewest iterations on the recorded problems, 10.1 on average)
QP_OPTIONS = {"iter_max": 30, "tol_stat": 1e-3, "tol_ineq": 1e-5, "tol_comp": 1e-5, "mu0": 1e3}
# sqpmethod's line search: backtracking factor, Armijo coefficient, tries; its smallest step
BETA, C1, MAX_ITER_LS, MIN_STEP = 0.8, 1e-4, 3, 1e-10


def make_solvers(cfg: PlannerConfig) -> Solvers | None:
    """The planner's three solver roles (warm, retry, cold) as :class:`SQP` loops sharing one compiled QP
    and one pair of QP-data functions (compiled with ``cfg.jit``, as planner.nlp's); None where the QP
    cannot be compiled (the planner then builds planner.nlp.make_solver's HPIPM instead)."""
    nlp, lay, lbg, ubg, eq, _ = build_nlp(cfg, sym=ca.SX)
    qp = OCPQP(lay)
    if not qp.available():
        return None
    data, fg = qp_functions(cfg, nlp, lay)
    funcs = {"mpc_qp_data": data, "mpc_fg": fg, "mpc_g": constraint_function(nlp), "mpc_clear": rolled_out_violation(cfg, lay)}
    if cfg.jit:
        funcs = compiled.compiled(funcs) or funcs
    stop = EarlyStop(lay, len(lbg))
    data_call, fg_call = BufferedCall(funcs["mpc_qp_data"], copy=False), BufferedCall(funcs["mpc_fg"], copy=False)

    def role(name: str, max_iter: int, early: bool) -> SQP:
        return SQP(name, cfg, lay, qp, data_call, fg_call, max_iter, stop if early else None)
    return Solvers(role("mpc_rti", cfg.sqp_iter, False), role("mpc_retry", cfg.sqp_retry_iter, True),
                   role("mpc", cfg.sqp_max_iter, True),
                   funcs["mpc_g"], funcs["mpc_clear"], lay, lbg, ubg, np.asarray(eq, bool), stop)


class OCPQP:
    """The compiled QP solver of one stage structure (``planner/ocp_qp.c``), called through ctypes.

    ``available()`` is False where it cannot be compiled (planner.compiled.library warns once)."""

    _libraries: dict[tuple, ctypes.CDLL | None] = {}

    def __init__(self, lay: Layout):
        # the C code wants the rows per stage in fours: the padding rows are zero with infinite bounds (no rows)
        self.n, self.ng = lay.n, _padded_rows(lay)
        key = (self.n, self.ng)
        if key not in OCPQP._libraries:
            path = compiled.library(QP_SOURCE.read_text(), "ocp_qp", _qp_flags(lay), "the riccati QP solver",
                                    "qpsol falls back to hpipm (sqpmethod)")
            OCPQP._libraries[key] = None if path is None else ctypes.CDLL(str(path))
        lib = OCPQP._libraries[key]
        self.solve_c = None if lib is None else lib.ocp_qp_solve
        if self.solve_c is not None:
            self.solve_c.argtypes = [ctypes.c_void_p] * 17
            self.solve_c.restype = ctypes.c_int
        n, ng = self.n, self.ng
        # the inputs the caller fills in place (H, h, A, B come from the QP-data function's own buffers)
        self.c = np.zeros((n, NZ))
        self.G = np.zeros((n + 1, ng, NZ))
        self.lg = np.full((n + 1, ng), -np.inf)
        self.ug = np.full((n + 1, ng), np.inf)
        self.lb = np.zeros((n + 1, NV))
        self.ub = np.zeros((n + 1, NV))
        self.x0 = np.zeros(NZ)
        self.v = np.zeros((n + 1, NV))
        self.pi = np.zeros((n, NZ))
        self.lam_g = np.zeros((n + 1, ng))
        self.lam_v = np.zeros((n + 1, NV))
        self.info = np.zeros(5)
        self.opts = np.array([QP_OPTIONS[k] for k in ("iter_max", "tol_stat", "tol_ineq", "tol_comp", "mu0")], float)
        self._pointers: dict[tuple, list[int]] = {}

    def available(self) -> bool:
        return self.solve_c is not None

    def solve(self, H, h, A, B) -> int:
        """Solve with the stage blocks H, h, A, B (C-contiguous float64, kept alive by the caller) and this
        object's c, G, lg, ug, lb, ub, x0; the results are in ``v``, ``pi``, ``lam_g``, ``lam_v``, ``info``
        (iterations, status, residuals). Returns the status: 0 converged, 1 iteration limit, 2 factorization
        failed, 3 not finite."""
        key = (H.ctypes.data, h.ctypes.data, A.ctypes.data, B.ctypes.data)
        ptrs = self._pointers.get(key)
        if ptrs is None:
            for a in (H, h, A, B):
                if not (a.flags.c_contiguous and a.dtype == np.float64):
                    raise ValueError("riccati QP: the stage blocks must be C-contiguous float64 arrays")
            ptrs = self._pointers[key] = [*key, *(a.ctypes.data for a in (
                self.c, self.G, self.lg, self.ug, self.lb, self.ub, self.x0, self.opts, self.v, self.pi,
                self.lam_g, self.lam_v, self.info))]
        return int(self.solve_c(*ptrs))


def _padded_rows(lay: Layout) -> int:
    """The path rows per stage, padded to a multiple of 4 (the C code's vector width)."""
    return -(-lay.n_path // 4) * 4


def _qp_flags(lay: Layout) -> tuple[str, ...]:
    """The compiler flags of the QP solver of ``lay``'s stage structure."""
    return (*QP_FLAGS, f"-DNX={NZ}", f"-DNU={NW}", f"-DNG={_padded_rows(lay)}", f"-DNN={lay.n}")


def qp_available(lay: Layout) -> bool:
    """Whether the QP solver of ``lay``'s structure serves, without compiling it: loaded in this process,
    cached on disk, or a C compiler is found to compile it (a compile that fails is the exception)."""
    lib = OCPQP._libraries.get((lay.n, _padded_rows(lay)), False)
    if lib is not False:
        return lib is not None
    path = compiled.library_path(QP_SOURCE.read_text(), "ocp_qp", _qp_flags(lay))
    return path.is_file() or compiled.compiler_found()


def qp_functions(cfg: PlannerConfig, nlp: dict, lay: Layout) -> tuple[ca.Function, ca.Function]:
    """``mpc_qp_data(x, p, lam_g) -> (f, h, g, glag, A, B, G, H)``: the objective, its gradient (padded to
    [N+1, NV]), the constraints, the gradient of f + lam_g'g, and the stage blocks [N, NZ, NZ], [N, NZ, NW],
    [N+1, n_path, NZ] and [N+1, NV, NV] of the Jacobians and of the Gauss-Newton Hessian (each row-major);
    and ``mpc_fg(x, p) -> (f, g)`` for the line search. Both SX, of ``nlp`` (``build_nlp(cfg, sym=ca.SX)``)."""
    x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
    lam = ca.SX.sym("lam_g", g.shape[0])
    zs = [x[lay.z_index(k):lay.z_index(k) + NZ] for k in range(lay.n + 1)]
    ws = [x[lay.z_index(k) + NZ:lay.z_index(k) + NV] for k in range(lay.n)]
    _, vdes, refs, obs = split_parameters(lay, p)
    F, Rz, Rw, Gf = stage_functions(cfg, lay)
    blocks_a, blocks_b, blocks_g, blocks_h = [], [], [], []
    for k in range(lay.n + 1):
        vk = ca.vertcat(zs[k], ws[k]) if k < lay.n else zs[k]
        res = []
        if k < lay.n:
            nxt = F(zs[k], ws[k])
            blocks_a.append(ca.jacobian(nxt, zs[k]))
            blocks_b.append(ca.jacobian(nxt, ws[k]))
            res.append(Rw(zs[k], ws[k]))
        if k > 0:
            res.append(Rz(zs[k], refs[:, k - 1], vdes))
            blocks_g.append(ca.jacobian(Gf(zs[k], refs[:, k - 1], obs[:, k - 1]), zs[k]))
        else:
            blocks_g.append(ca.SX.zeros(lay.n_path, NZ))
        jac = ca.jacobian(ca.vertcat(*res), vk)
        hess = 2.0 * ca.mtimes(jac.T, jac)
        if k == lay.n:
            hess = ca.diagcat(hess, ca.SX.zeros(NW, NW))
        blocks_h.append(hess)
    gf = ca.gradient(f, x)
    h = ca.vertcat(gf, ca.SX.zeros(NW))
    glag = gf + ca.mtimes(ca.jacobian(g, x).T, lam)

    def rows(blocks):  # row-major flattening of every block, concatenated, dense (structural zeros as 0)
        return ca.densify(ca.vertcat(*[ca.vec(b.T) for b in blocks]))
    h, glag = ca.densify(h), ca.densify(glag)
    data = ca.Function("mpc_qp_data", [x, p, lam], [f, h, g, glag, rows(blocks_a), rows(blocks_b), rows(blocks_g),
                                                     rows(blocks_h)],
                       ["x", "p", "lam_g"], ["f", "h", "g", "glag", "A", "B", "G", "H"])
    return data, ca.Function("mpc_fg", [x, p], [f, g], ["x", "p"], ["f", "g"])


@dataclass
class Rows:
    """Where each kind of constraint row sits in the NLP's g (planner.nlp.build_nlp's order)."""

    gap: np.ndarray  # [N, NZ] the dynamics gaps z_{k+1} - F(z_k, w_k)
    init: np.ndarray  # [NINIT] the initial state
    path: np.ndarray  # [N, n_path] the path rows of stages 1..N

    @staticmethod
    def of(lay: Layout) -> Rows:
        gap, path, at = [], [], 0
        init = None
        for k in range(lay.n + 1):
            if k < lay.n:
                gap.append(np.arange(at, at + NZ))
                at += NZ
            if k == 0:
                init = np.arange(at, at + NINIT)
                at += NINIT
            else:
                path.append(np.arange(at, at + lay.n_path))
                at += lay.n_path
        return Rows(np.array(gap), init, np.array(path))


class SQP:
    """One of the planner's solver roles (warm, retry, cold): sqpmethod's iteration with the compiled QP.

    Called as the CasADi solvers are (``x0, p, lbx, ubx, lbg, ubg, lam_g0, lam_x0`` -> ``x, f, g, lam_g,
    lam_x``), with ``stats()`` of the last call (``iter_count``, ``success``, ``return_status`` as
    sqpmethod's, and the QP's interior-point iterations ``qp_iter``)."""

    def __init__(self, name: str, cfg: PlannerConfig, lay: Layout, qp: OCPQP, qp_data, fg, max_iter: int,
                 early_stop=None):
        """``qp_data``, ``fg``: :func:`qp_functions`'s two functions, called as ``f(x, p, ...) -> dict``."""
        self._name, self.cfg, self.lay, self.qp, self.max_iter, self.early_stop = name, cfg, lay, qp, max_iter, early_stop
        self.qp_data, self.fg = qp_data, fg
        self.rows = Rows.of(lay)
        self.tol_pr, self.tol_du = cfg.tol, 1.0  # as planner.nlp.solver_options gives sqpmethod
        self._stats: dict = {}

    def stats(self) -> dict:
        return self._stats

    def name(self) -> str:
        """The role's name, as the CasADi solver of the same role is named (``benchmarks.speed.loop_effort``)."""
        return self._name

    def __call__(self, x0, p, lbx, ubx, lbg, ubg, lam_g0=None, lam_x0=None) -> dict:
        rows, n, ng, qp = self.rows, self.lay.n, self.lay.n_path, self.qp
        x = np.array(x0, dtype=float)
        nx = len(x)
        lam_g = np.zeros(len(lbg)) if lam_g0 is None else np.array(lam_g0, dtype=float)
        lam_x = np.zeros(nx) if lam_x0 is None else np.array(lam_x0, dtype=float)
        lb_flat, ub_flat = qp.lb.reshape(-1), qp.ub.reshape(-1)
        lb_flat[nx:], ub_flat[nx:] = -np.inf, np.inf  # the last stage has no inputs
        lbg_path, ubg_path = lbg[rows.path], ubg[rows.path]
        sigma, dx, it, qp_iter = 0.0, np.zeros_like(x), 0, 0
        step, cand = np.empty_like(x), np.empty_like(x)  # the line search's trial point, filled in place
        status, success = "Maximum_Iterations_Exceeded", False
        while True:
            d = self.qp_data(x, p, lam_g)  # the function's own buffers, valid until its next call
            f, g = float(d["f"][0]), d["g"]
            pr_inf = max(_max_viol(x, lbx, ubx), _max_viol(g, lbg, ubg))
            du_inf = float(np.abs(d["glag"] + lam_x).max())
            if self.early_stop is not None and self.early_stop.eval([x])[0]:
                status = "User_Requested_Stop"
                break
            if pr_inf < self.tol_pr and du_inf < self.tol_du:
                status, success = "Solve_Succeeded", True
                break
            if it >= self.max_iter:
                break
            if it >= 1 and float(np.abs(dx).max()) <= MIN_STEP:
                status = "Search_Direction_Becomes_Too_Small"
                break
            # the QP in the step: dynamics z_{k+1} + dz_{k+1} = F + A dz + B dw, the path rows linearised,
            # dz_0 fixed (the initial state's rows; the unused stage-0 slacks go to their bound 0)
            np.negative(g[rows.gap], out=qp.c)
            qp.G[:, :ng] = d["G"].reshape(n + 1, ng, NZ)
            g_path = g[rows.path]
            np.subtract(lbg_path, g_path, out=qp.lg[1:, :ng])
            np.subtract(ubg_path, g_path, out=qp.ug[1:, :ng])
            np.subtract(lbx, x, out=lb_flat[:nx])
            np.subtract(ubx, x, out=ub_flat[:nx])
            np.negative(g[rows.init], out=qp.x0[:NINIT])
            qp.x0[NINIT:] = lb_flat[NINIT:NZ]
            qp_status = qp.solve(d["H"], d["h"], d["A"], d["B"])
            qp_iter += int(qp.info[0])
            it += 1
            if qp_status == 3:
                status = "QP_Not_Finite"
                break
            dx = qp.v.reshape(-1)[:nx].copy()
            dlam_x = qp.lam_v.reshape(-1)[:nx].copy()
            dlam_g = np.empty_like(lam_g)
            dlam_g[rows.gap] = qp.pi
            dlam_g[rows.path] = qp.lam_g[1:, :ng]
            # stage 0's fixed entries: their multipliers from its stationarity, H v + h + J'lam = 0
            H0 = d["H"][:NV * NV].reshape(NV, NV)
            r0 = H0 @ qp.v[0] + d["h"][:NV]
            r0[:NZ] -= d["A"][:NZ * NZ].reshape(NZ, NZ).T @ qp.pi[0]
            dlam_g[rows.init] = -r0[:NINIT]
            dlam_x[:NZ] = 0.0
            dlam_x[NINIT:NZ] = -r0[NINIT:NZ]
            # the L1 merit, its penalty and the backtracking line search
            sigma = max(sigma, 1.01 * max(float(np.abs(dlam_x).max()), float(np.abs(dlam_g).max())))
            infeas = _sum_viol(x, lbx, ubx) + _sum_viol(g, lbg, ubg)
            merit = f + sigma * infeas
            slope = float(dx @ d["h"][:nx]) - sigma * infeas
            t = 1.0
            for ls in range(1, MAX_ITER_LS + 1):
                np.add(x, np.multiply(dx, t, out=step), out=cand)  # x + t dx
                out = self.fg(cand, p)
                f_c, g_c = float(out["f"][0]), out["g"]
                if not np.isfinite(f_c):  # as a failed evaluation: a shorter step, the last one regardless
                    if ls == MAX_ITER_LS:
                        break
                    t *= BETA
                    continue
                if f_c + sigma * (_sum_viol(cand, lbx, ubx) + _sum_viol(g_c, lbg, ubg)) <= merit + t * C1 * slope:
                    break
                if ls == MAX_ITER_LS:
                    break
                t *= BETA
            lam_x += t * (dlam_x - lam_x)
            lam_g += t * (dlam_g - lam_g)
            dx *= t
            x += dx
        self._stats = {"iter_count": it, "success": success, "return_status": status, "qp_iter": qp_iter}
        return {"x": x, "f": np.array([f]), "g": g.copy(), "lam_g": lam_g, "lam_x": lam_x}


def _max_viol(v, lo, hi) -> float:
    """The largest bound violation of v (0 when within its bounds)."""
    return max(float(np.maximum(lo - v, v - hi).max()), 0.0)


def _sum_viol(v, lo, hi) -> float:
    """The sum of v's bound violations (the L1 merit's infeasibility)."""
    return float(_ADD(np.maximum(v - hi, 0.0)) + _ADD(np.maximum(lo - v, 0.0)))


_ADD = np.add.reduce

