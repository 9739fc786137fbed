"""The MPC as one parametric NLP, built once per (config) and solved many times.

Stage-wise ordered for FATROP's structure detection: variables z0, w0, z1, w1, ..., zN and,
per stage, the dynamics gap z_{k+1} - F(z_k, w_k) followed by the stage's path constraints.

State z = (x, y, yaw, v, a, steer, sigma_col, sigma_road): the applied controls are states
so that their rates are plain input bounds (and only the dynamics couple stages); the two
slacks are states driven by inputs (sigma_{k+1} = nu_k) so stage k's constraints use
stage-k variables only. Input w = (jerk, steer rate, nu_col, nu_road).

Parameters p = init [6] (x, y, yaw, v, a_prev, steer_prev), v_des [1], ref [N, 6] (per step
1..N: x_ref, y_ref, cos, sin, corridor lo, hi), obs [N, C, 7] (per step and constraint slot:
x, y, cos, sin of one obstacle sample, its ellipse semi-axes, active 0/1). The planner fills
the C slots of each step with the samples nearest the expected ego path (see ``planner.strategy``).

Here the problem as maths: the variables' :class:`Layout`, the stage functions, :func:`build_nlp`, the
bounds, the Gauss-Newton Hessian and the roll-out test, with the options of CasADi's solvers
(:func:`solver_options`); :mod:`planner.backends` builds those solvers, :mod:`planner.sqp` the planner's own.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from common import kinematics

from .config import PlannerConfig
from .obstacles import ego_discs

NZ, NW, NINIT = 8, 4, 6
SLOT = 7  # per constraint slot and step: x, y, cos, sin of one obstacle sample, ellipse a, b, active


@dataclass
class Layout:
    """Sizes and index helpers of the NLP's variables and parameters."""

    n: int
    c: int  # constraint slots per step (obstacle samples)
    discs: int
    softmin: bool

    @property
    def n_path(self) -> int:
        """Path constraints per step k >= 1: collision rows, then the two corridor rows."""
        return self.c * (1 if self.softmin else self.discs) + 2

    @property
    def nx(self) -> int:
        """Number of decision variables."""
        return self.n * (NZ + NW) + NZ

    def z_index(self, stage: int) -> int:
        """Offset of z_stage in the variable vector."""
        return stage * (NZ + NW)

    @property
    def np_(self) -> int:
        """Number of parameters."""
        return NINIT + 1 + self.n * 6 + self.n * self.c * SLOT

    def pack(self, init, v_des, ref, obs) -> np.ndarray:
        """Parameter vector from init [6], v_des, ref [N, 6], obs [N, C, SLOT]."""
        return np.concatenate([np.ravel(init), [v_des], np.ravel(ref), np.ravel(obs)])

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States [N+1, NZ] and inputs [N, NW] from the variable vector."""
        flat = np.asarray(x).ravel()
        zw = flat[: self.n * (NZ + NW)].reshape(self.n, NZ + NW)
        z = np.empty((self.n + 1, NZ))
        z[:-1], z[-1] = zw[:, :NZ], flat[-NZ:]
        return z, zw[:, NZ:]

    def join(self, z: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Variable vector from states [N+1, NZ] and inputs [N, NW]."""
        x = np.empty(self.nx)
        zw = x[: self.n * (NZ + NW)].reshape(self.n, NZ + NW)
        zw[:, :NZ], zw[:, NZ:], x[-NZ:] = z[:-1], w, z[-1]
        return x


def _dynamics(cfg: PlannerConfig) -> ca.Function:
    """z_{k+1} = F(z_k, w_k): controls integrate their rates, then one RK4 step of the bicycle."""
    z, w = ca.SX.sym("z", NZ), ca.SX.sym("w", NW)
    a = z[4] + cfg.dt * w[0]
    d = z[5] + cfg.dt * w[1]
    nxt = kinematics.rk4(z[:4], a, d, cfg.dt, cfg.wheelbase, lib=ca)
    return ca.Function("F", [z, w], [ca.vertcat(nxt, a, d, w[2], w[3])])


def _lateral_error(z, ref):
    """Signed lateral offset (left +) of the ego from the reference tangent line."""
    return -ref[3] * (z[0] - ref[0]) + ref[2] * (z[1] - ref[1])


def _state_residuals(cfg: PlannerConfig) -> ca.Function:
    """Residuals r(z; ref, v_des) of one stage's state whose squares are its quadratic costs: the lateral
    error, the heading ((cos yaw - cos_ref, sin yaw - sin_ref), |.|^2 = 2 (1 - cos yaw error)), the speed,
    the controls and the slacks."""
    z, ref, vdes = ca.SX.sym("z", NZ), ca.SX.sym("ref", 6), ca.SX.sym("vdes")
    e = _lateral_error(z, ref)
    wh, ws = np.sqrt(cfg.w_heading), np.sqrt(cfg.w_slack_sq)
    wr = ws if cfg.w_road_slack_sq is None else np.sqrt(cfg.w_road_slack_sq)
    r = ca.vertcat(np.sqrt(cfg.w_lateral) * e, wh * (ca.cos(z[2]) - ref[2]), wh * (ca.sin(z[2]) - ref[3]),
                   np.sqrt(cfg.w_speed) * (z[3] - vdes), np.sqrt(cfg.w_accel) * z[4], np.sqrt(cfg.w_steer) * z[5],
                   ws * z[6], wr * z[7])
    return ca.Function("Rz", [z, ref, vdes], [r])


def _input_residuals(cfg: PlannerConfig) -> ca.Function:
    """Residuals r(z, w) of one stage's rates: jerk, steer rate and lateral jerk (d/dt of v^2 sin(beta) / l_r
    along the stage)."""
    z, w = ca.SX.sym("z", NZ), ca.SX.sym("w", NW)
    v, d = ca.SX.sym("v"), ca.SX.sym("d")
    alat = kinematics.lateral_accel(v, d, cfg.wheelbase, lib=ca)
    grad = ca.Function("g", [v, d], [ca.gradient(alat, v), ca.gradient(alat, d)])
    dv, dd = grad(z[3], z[5])
    jlat = dv * z[4] + dd * w[1]
    r = ca.vertcat(np.sqrt(cfg.w_jerk) * w[0], np.sqrt(cfg.w_steer_rate) * w[1], np.sqrt(cfg.w_lat_jerk) * jlat)
    return ca.Function("Rw", [z, w], [r])


def _softmin(h: list, beta: float):
    """Smooth lower bound of min(h): -log(sum exp(-beta h)) / beta <= min(h) (so >= 0 implies all >= 0).

    Shifted by the exact minimum for numerical range; the shift cancels in value and gradient.
    """
    if len(h) == 1:
        return h[0]
    lo = h[0]
    for hi in h[1:]:
        lo = ca.fmin(lo, hi)
    return lo - ca.log(sum(ca.exp(-beta * (hi - lo)) for hi in h)) / beta


def _disc_measures(cfg: PlannerConfig, lay: Layout, z, obs) -> list[list]:
    """Per slot, per ego disc: the disc centre's ellipse measure u^2 + v^2 - 1 of the slot's sample (>= 0:
    outside), with the slot's active flag: [(h per disc, act)]."""
    offsets, _ = ego_discs(cfg.ego_length, cfg.ego_width, cfg.ego_discs)
    cy, sy = ca.cos(z[2]), ca.sin(z[2])
    out = []
    for i in range(lay.c):
        ox, oy, oc, os_, ea, eb, act = (obs[SLOT * i + j] for j in range(SLOT))
        h = []
        for off in offsets:
            dx = z[0] + off * cy - ox
            dy = z[1] + off * sy - oy
            u = (oc * dx + os_ * dy) / ea
            v = (-os_ * dx + oc * dy) / eb
            h.append(u**2 + v**2 - 1.0)
        out.append((h, act))
    return out


def _corridor_rows(cfg: PlannerConfig, z, ref) -> list:
    """The two corridor rows (>= 0: the ego's body inside [lo, hi] of the reference's lateral offsets)."""
    e = _lateral_error(z, ref)
    half = 0.5 * cfg.ego_width
    return [e - ref[4] - half, ref[5] - half - e]


def _path_constraints(cfg: PlannerConfig, lay: Layout) -> ca.Function:
    """Stage k >= 1: every disc outside the ellipse of every slot's sample (+ slack), the corridor (+ slack)."""
    z, ref, obs = ca.SX.sym("z", NZ), ca.SX.sym("ref", 6), ca.SX.sym("obs", lay.c * SLOT)
    g = []
    for h, act in _disc_measures(cfg, lay, z, obs):
        hm = [_softmin(h, cfg.softmin_beta)] if cfg.softmin_beta > 0 else h
        # unused slots read as clear: act = 0 -> 1 + sigma >= 0
        g += [act * hi + (1.0 - act) + z[6] for hi in hm]
    g += [row + z[7] for row in _corridor_rows(cfg, z, ref)]
    return ca.Function("G", [z, ref, obs], [ca.vertcat(*g)])


def rolled_out_violation(cfg: PlannerConfig, lay: Layout) -> ca.Function:
    """clear(x, p): by how much the iterate x's controls, rolled out from the initial state in p through the
    model (speed clipped at 0, as :func:`common.kinematics.simulate`), violate the path rows of p without
    slacks, at most: every disc against every active slot's sample (the exact minimum, not the soft one),
    and the corridor (<= 0: clear). What :meth:`planner.strategy.LaneSolver.rolled_out` finds, as one compiled
    call (``accept_early``'s test)."""
    x, p = ca.SX.sym("x", lay.nx), ca.SX.sym("p", lay.np_)
    _, _, ref, obs = split_parameters(lay, p)
    state, rows = p[:4], []
    for k in range(lay.n):
        a, steer = x[lay.z_index(k + 1) + 4], x[lay.z_index(k + 1) + 5]  # the controls applied over step k
        nxt = kinematics.rk4(state, a, steer, cfg.dt, cfg.wheelbase, lib=ca)
        state = ca.vertcat(nxt[:3], ca.fmax(nxt[3], 0.0))
        rows += [act * hi + (1.0 - act) for h, act in _disc_measures(cfg, lay, state, obs[:, k]) for hi in h]
        rows += _corridor_rows(cfg, state, ref[:, k])
    return ca.Function("mpc_clear", [x, p], [-ca.mmin(ca.vertcat(*rows))]).expand()


def slot_count(cfg: PlannerConfig) -> int:
    """Constraint slots per step: every sample of every obstacle, capped at cfg.constraint_slots."""
    return max(1, min(cfg.max_obstacles * cfg.samples, cfg.constraint_slots))


def stage_functions(cfg: PlannerConfig, lay: Layout) -> tuple[ca.Function, ...]:
    """The stage's SX functions: dynamics F(z, w), state residuals Rz(z, ref, v_des), input residuals Rw(z, w)
    and path rows G(z, ref, obs)."""
    return _dynamics(cfg), _state_residuals(cfg), _input_residuals(cfg), _path_constraints(cfg, lay)


def split_parameters(lay: Layout, P) -> tuple:
    """init [6], v_des, ref [6, N] and obs [C * SLOT, N] of the parameter vector P (symbolic or numeric)."""
    o = NINIT + 1
    ref = ca.reshape(P[o:o + lay.n * 6], 6, lay.n)
    obs = ca.reshape(P[o + lay.n * 6:o + lay.n * 6 + lay.n * lay.c * SLOT], lay.c * SLOT, lay.n)
    return P[:NINIT], P[NINIT], ref, obs


def build_nlp(cfg: PlannerConfig, sym=ca.MX) -> tuple[dict, Layout, np.ndarray, np.ndarray, list[bool], ca.MX]:
    """The NLP dict {x, p, f, g} (``sym``: MX for CasADi's solvers, SX for planner.sqp's generated function),
    its layout, lbg, ubg, the equality flags (stage-wise ordered) and the residuals r(x, p): f = |r|^2 + the
    slacks' linear penalties."""
    lay = Layout(cfg.horizon, slot_count(cfg), cfg.ego_discs, cfg.softmin_beta > 0)
    F, Rz, Rw, G = stage_functions(cfg, lay)
    X = sym.sym("X", lay.nx)
    P = sym.sym("P", lay.np_)
    init, vdes, ref, obs = split_parameters(lay, P)
    zs = [X[lay.z_index(k):lay.z_index(k) + NZ] for k in range(lay.n + 1)]
    ws = [X[lay.z_index(k) + NZ:lay.z_index(k) + NZ + NW] for k in range(lay.n)]
    linear, res, g, eq, lbg = 0, [], [], [], []
    n_path = lay.n_path
    # FATROP's detection wants, per stage k: the gap z_{k+1} - F(z_k, w_k) first, then k's path rows
    for k in range(lay.n + 1):
        if k < lay.n:
            res.append(Rw(zs[k], ws[k]))
            g.append(zs[k + 1] - F(zs[k], ws[k]))
            eq += [True] * NZ
            lbg += [0.0] * NZ
        if k == 0:
            g.append(zs[0][:NINIT] - init)  # the initial state is a parameter, enforced as a constraint
            eq += [True] * NINIT
            lbg += [0.0] * NINIT
            linear += 1e-2 * cfg.w_slack * (zs[0][6] + zs[0][7])  # pins the unused stage-0 slacks to 0
        else:
            g.append(G(zs[k], ref[:, k - 1], obs[:, k - 1]))
            eq += [False] * n_path
            lbg += [0.0] * n_path
            res.append(Rz(zs[k], ref[:, k - 1], vdes))
            linear += cfg.w_slack * (zs[k][6] + zs[k][7])
    lbg = np.array(lbg)
    ubg = np.where(eq, 0.0, np.inf)
    r = ca.vertcat(*res)
    nlp = {"x": X, "p": P, "f": ca.sumsqr(r) + linear, "g": ca.vertcat(*g)}
    return nlp, lay, lbg, ubg, eq, r


def gauss_newton_hessian(nlp: dict, residuals: ca.MX) -> ca.Function:
    """hess_lag(x, p, lam_f, lam_g) = lam_f 2 J^T J, J = dr/dx: the Lagrangian's Hessian without the
    curvature of the residuals and of the constraints. Always positive semi-definite, so every SQP
    subproblem is a convex QP (the exact Hessian is indefinite wherever a collision row is active,
    and an interior-point QP solver then stops at its iteration limit); the constraints' curvature
    still enters through their linearisation at every iterate."""
    x, p = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", nlp["g"].shape[0])
    jac = ca.jacobian(residuals, x)
    hess = lam_f * 2.0 * ca.mtimes(jac.T, jac)
    return ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]).expand()


def variable_bounds(cfg: PlannerConfig, lay: Layout, v_lo: np.ndarray, v_hi: np.ndarray):
    """lbx, ubx: input rate bounds, control and speed bounds at steps 1..N (v_lo/v_hi [N])."""
    lbx, ubx, speeds = _bound_templates(tuple(cfg.accel_bounds), cfg.steer_bound, cfg.jerk_bound, cfg.steer_rate_bound,
                                        lay.n)
    lbx, ubx = lbx.copy(), ubx.copy()
    lbx[speeds], ubx[speeds] = v_lo, v_hi
    return lbx, ubx


@functools.lru_cache(maxsize=16)
def _bound_templates(accel_bounds: tuple[float, float], steer: float, jerk: float, steer_rate: float, n: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`variable_bounds` without the speed bounds, and where those go (steps 1..N) in the variable vector."""
    lay = Layout(n, 1, 1, True)  # the variables' layout does not depend on the slots
    zlo = np.tile([-np.inf, -np.inf, -np.inf, -np.inf, accel_bounds[0], -steer, 0.0, 0.0], (n + 1, 1))
    zhi = np.tile([np.inf, np.inf, np.inf, np.inf, accel_bounds[1], steer, np.inf, np.inf], (n + 1, 1))
    zlo[0, :6], zhi[0, :6] = -np.inf, np.inf  # stage 0 is fixed by the initial-state constraint
    # the slack inputs are unbounded: sigma_{k+1} = nu_k >= 0 is bounded on the state, and a second, equal
    # bound on nu_k made the active bounds degenerate (the QP's split of their multipliers is arbitrary)
    wlo = np.tile([-jerk, -steer_rate, -np.inf, -np.inf], (n, 1))
    whi = np.tile([jerk, steer_rate, np.inf, np.inf], (n, 1))
    speeds = np.array([lay.z_index(k) + 3 for k in range(1, n + 1)])
    lbx, ubx = lay.join(zlo, wlo), lay.join(zhi, whi)
    lbx.flags.writeable = ubx.flags.writeable = False
    return lbx, ubx, speeds


def solver_options(cfg: PlannerConfig, eq: list[bool], lay: Layout, max_iter: int | None = None) -> tuple[str, dict]:
    """The nlpsol plugin name and options for cfg.solver (``max_iter`` overrides the config's limit:
    cfg.sqp_max_iter for sqp, cfg.max_iter for the others)."""
    if max_iter is None:
        max_iter = cfg.sqp_max_iter if cfg.solver == "sqp" else cfg.max_iter
    common = {"expand": True, "print_time": False, "error_on_fail": False}
    if cfg.solver == "ipopt":
        opts = {**common, "ipopt": {
            "print_level": 0, "sb": "yes", "tol": cfg.tol, "max_iter": max_iter,
            "linear_solver": "mumps", "mu_strategy": "adaptive", "acceptable_tol": 1e-1,
            "acceptable_iter": 2, "acceptable_dual_inf_tol": 1e2, "acceptable_constr_viol_tol": 1e-3,
            "warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
            "warm_start_mult_bound_push": 1e-6, "mu_init": 1e-2}}
        if cfg.time_budget_ms is not None:
            opts["ipopt"]["max_wall_time"] = max(1e-3 * cfg.time_budget_ms, 1e-6)
        return "ipopt", _merge(opts, cfg.solver_options)
    if cfg.solver == "fatrop":
        opts = {**common, "structure_detection": "auto", "equality": eq, "debug": False,
                "fatrop": {"print_level": 0, "tol": cfg.tol,
                           "max_iter": max_iter, "mu_init": 1e-1}}
        return "fatrop", _merge(opts, cfg.solver_options)
    if cfg.solver == "sqp":
        opts = {**common, "qpsol": cfg.qpsol, "max_iter": max_iter,
                # tol_du is absolute, and the slack weights (1e3, 1e4) scale the dual residual: 1 is
                # tight enough for the plan and saves iterations; feasibility keeps cfg.tol
                "tol_pr": cfg.tol, "tol_du": 1.0, "print_header": False, "print_iteration": False,
                "print_status": False, "qpsol_options": _qp_options(cfg, lay)}
        return "sqpmethod", _merge(opts, cfg.solver_options)
    raise ValueError(f"unknown solver {cfg.solver!r}")


def _merge(base: dict, extra: dict) -> dict:
    """Two-level merge of solver options (plugin sub-dicts merged, not replaced)."""
    out = dict(base)
    for key, val in extra.items():
        out[key] = {**out[key], **val} if isinstance(val, dict) and isinstance(out.get(key), dict) else val
    return out


# HPIPM's own residual tolerances (res_*_max 1e-6 to 1e-8) are out of reach with the slack weights (1e3,
# 1e4): it then stops at iter_max, and its "speed_abs" mode (no residual check) stops early with
# multipliers whose stationarity is off by tens. Either way sqpmethod sees wrong multipliers and never
# meets its own dual tolerance. These tolerances are met in ~6 iterations with exact multipliers.
HPIPM = {"mode": "speed", "iter_max": 30, "res_g_max": 1e-3, "res_b_max": 1e-5, "res_d_max": 1e-5, "res_m_max": 1e-5}


def _qp_options(cfg: PlannerConfig, lay: Layout) -> dict:
    """Options of the QP solver inside sqpmethod; HPIPM is told the stage structure (Riccati, O(N))."""
    if cfg.qpsol == "hpipm":
        # per stage k: x = z_k, u = w_k; rows = the gap to z_{k+1}, then stage k's own constraints
        # (the initial-state rows at k = 0, the path rows after)
        return {"error_on_fail": False, "N": lay.n, "nx": [NZ] * (lay.n + 1), "nu": [NW] * lay.n + [0],
                "ng": [NINIT] + [lay.n_path] * lay.n, "hpipm": HPIPM}
    if cfg.qpsol == "qrqp":
        return {"error_on_fail": False, "print_iter": False, "print_header": False}
    if cfg.qpsol == "osqp":
        return {"error_on_fail": False, "osqp": {"verbose": False}}
    return {"error_on_fail": False}


def constraint_function(nlp: dict) -> ca.Function:
    """g(x, p): an iterate's constraint values (``Solvers.constraints``)."""
    return ca.Function("mpc_g", [nlp["x"], nlp["p"]], [nlp["g"]]).expand()
