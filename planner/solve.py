"""One NLP solve and its verdict: the scene handed to the NLP, a lane's candidate solution, the solver call.

:class:`Scene` is the selected obstacles on the MPC grid, :class:`Candidate` one lane's
solution with its status, :class:`NLPRunner` calls the pre-built solvers of
``planner.nlp`` (warm, retry, cold) and classifies the result; a CasADi error is a
failed solve, never an exception. :func:`feasible_slacks` makes an initial guess
feasible by setting its slacks to its own violations.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .backends import Solvers
from .config import PlannerConfig
from .nlp import NZ, Layout
from .obstacles import heading_trig


@dataclass
class Scene:
    """The selected obstacles on the MPC grid (m <= M of them, every sample)."""

    centers: np.ndarray  # [m, K, N, 2]
    headings: np.ndarray  # [m, K, N]
    axes: np.ndarray  # [m, 2] ellipse semi-axes the ego disc centres must stay out of
    far: np.ndarray  # [2] where unused constraint slots sit

    @functools.cached_property
    def trig(self) -> tuple[np.ndarray, np.ndarray]:
        """cos and sin of the headings (:func:`planner.obstacles.heading_trig`), once per scene."""
        return heading_trig(self.headings)

    @functools.cached_property
    def samples_by_step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples by step, for the roll-outs that look at one step at a time: x [N, m K] and y [N, m K]
        of each sample, and the semi-axes [m K, 2] of its obstacle."""
        m, k, n = self.centers.shape[:3]
        by_step = self.centers.transpose(2, 0, 1, 3).reshape(n, m * k, 2)
        return by_step[..., 0].copy(), by_step[..., 1].copy(), np.repeat(self.axes, k, axis=0)


@dataclass
class Candidate:
    """One lane's solution."""

    lane: int
    z: np.ndarray  # [N+1, NZ]
    x: np.ndarray  # raw variable vector (for the warm start)
    lam_g: np.ndarray
    cost: float
    slack: float
    status: str  # "ok" | "solver_failed" | "slack_violation"
    lam_x: np.ndarray | None = None  # bound multipliers (IPOPT's warm start needs them as well as lam_g)
    usable: bool = False  # z is a dynamically exact plan (a converged solve, or an iterate's controls rolled out)
    # sqp, an iterate stopped at its iteration limit: () -> its largest constraint violation, measured when
    # first asked (most iterates are judged clear by their roll-out and never need it), then remembered
    infeasibility: Callable[[], float] | None = field(default=None, repr=False)

    @property
    def resumable(self) -> bool:
        """An unfinished sqp iterate worth continuing from, now or on the next plan: infeasibility < 1."""
        return self.infeasibility is not None and self.infeasibility() < 1.0

    @property
    def multipliers(self) -> dict:
        """The warm-start multipliers as solver arguments."""
        out = {"lam_g0": self.lam_g}
        if self.lam_x is not None:
            out["lam_x0"] = self.lam_x
        return out


# sqpmethod's statuses of an iterate stopped before convergence: at its iteration limit, or by EarlyStop
UNFINISHED = ("Maximum_Iterations_Exceeded", "User_Requested_Stop")


class BufferedCall:
    """A CasADi Function called through its buffer (:meth:`casadi.Function.buffer`): NumPy arrays in and out.

    A keyword call converts every argument to a DM and every result back, about 0.1 ms per thousand
    numbers: a solve passes ~3,000 (parameters, bounds, multipliers), a third of a one-iteration
    solve. The buffer reads and writes the arrays in place and gives the same results to the bit. An
    argument left out takes the Function's default (:meth:`casadi.Function.default_in`). The buffer is
    made on the first call and not copied with the object (a copy makes its own). ``copy=False``: the
    results are the buffer's own arrays, overwritten by the next call (planner.sqp reads them at once).
    """

    def __init__(self, f: ca.Function, copy: bool = True):
        self.f, self.copy = f, copy
        self.names = [f.name_in(i) for i in range(f.n_in())]
        self.defaults = [np.full(f.nnz_in(i), f.default_in(i)) for i in range(f.n_in())]
        self._buffer = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_buffer": None}

    def __call__(self, *positional, **args) -> dict[str, np.ndarray]:
        """The results by output name (copies). Arguments by name, or the first ones in order.

        An argument that is the same float64 C-contiguous array object as on the last call is not handed
        to the buffer again (it points at that array's memory, which the object keeps alive): the SQP loops
        pass the same iterate, parameters and multipliers, updated in place, on every iteration."""
        args.update(zip(self.names, positional))
        if self._buffer is None:
            buf, trigger = self.f.buffer()
            outs = {self.f.name_out(i): np.zeros(self.f.nnz_out(i)) for i in range(self.f.n_out())}
            for i, out in enumerate(outs.values()):
                buf.set_res(i, memoryview(out))
            self._buffer = (buf, trigger, outs, [None] * len(self.names), [None] * len(self.names))
        buf, trigger, outs, given, held = self._buffer
        for i, (name, default) in enumerate(zip(self.names, self.defaults)):
            a = args.get(name)
            if a is None:
                a = default
            if a is given[i]:
                continue
            arr = np.ascontiguousarray(a, dtype=np.float64).ravel()
            if arr.size != default.size:
                raise ValueError(f"{self.f.name()}: argument {name} has {arr.size} numbers, expected {default.size}")
            buf.set_arg(i, memoryview(arr))
            held[i] = arr  # alive while the buffer points at it
            # the object itself is remembered only when the buffer reads its own memory (no converted copy)
            given[i] = a if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous else None
        trigger()
        return {k: v.copy() for k, v in outs.items()} if self.copy else outs

    def stats(self) -> dict:
        """The last call's stats (:meth:`casadi.Function.stats`; solvers have them, generated code not)."""
        return self._buffer[0].stats()


class NLPRunner:
    """Calls the planner's pre-built solvers and classifies what they return."""

    def __init__(self, cfg: PlannerConfig, solvers: Solvers):
        self.cfg, self.solvers = cfg, solvers
        self._calls = {}  # id(solver Function) -> its BufferedCall

    def stats(self, f: ca.Function) -> dict:
        """The stats of the last call of one of the solvers (``solvers.warm``, ...)."""
        return self._call(f).stats()

    def _call(self, f):
        if not isinstance(f, ca.Function):  # planner.sqp.SQP: called as is
            return f
        call = self._calls.get(id(f))
        if call is None or call.f is not f:
            call = self._calls[id(f)] = BufferedCall(f)
        return call

    def solve(self, lane: int, x0: np.ndarray, lam: dict | None, p: np.ndarray,
              lbx: np.ndarray, ubx: np.ndarray, judge=None, full_effort: bool = True,
              max_iter: int | None = None) -> Candidate:
        """Solve the NLP from x0; a CasADi error is a failed solve, never an exception.

        sqp, from a warm start (``lam`` given): ``cfg.sqp_iter`` real-time iterations; an
        iterate that ``judge`` does not accept gets ``cfg.sqp_retry_iter`` more when it is close
        enough to continue from. From scratch: up to ``cfg.sqp_max_iter`` iterations. ``full_effort=False`` (a
        lane that is no emergency, ``lean_recheck``): no retry, and from scratch ``cfg.sqp_retry_iter`` iterations.
        ``judge(candidate) -> candidate`` rules on every result before it is kept or retried
        (the planner judges an unconverged iterate by its controls rolled out,
        :meth:`planner.strategy.LaneSolver.rolled_out`). With ``accept_early`` the retry and the solve from
        scratch stop at the first iterate whose controls, rolled out, clear every row (:meth:`clear`,
        :class:`planner.nlp.EarlyStop`); ``max_iter``: the solve from scratch stops after that many iterations.
        """
        s = self.solvers
        judge = judge or (lambda c: c)
        if lam is None or self.cfg.solver != "sqp":
            cold = s.cold if full_effort else s.retry  # the same function unless sqp
            if max_iter is not None and max_iter >= self.cfg.sqp_max_iter:
                max_iter = None  # the solver's own limit (its return status stays the limit's)
            return judge(self.solve_once(cold, lane, x0, lam, p, lbx, ubx, max_iter))
        raw = self.solve_once(s.warm, lane, x0, lam, p, lbx, ubx)
        cand = judge(raw)
        if full_effort and cand.status != "ok" and raw.resumable:  # continued from the iterate itself
            cand = judge(self.solve_once(s.retry, lane, raw.x, raw.multipliers, p, lbx, ubx))
        return cand

    def solve_once(self, solver, lane: int, x0: np.ndarray, lam: dict | None, p: np.ndarray,
                   lbx: np.ndarray, ubx: np.ndarray, max_iter: int | None = None) -> Candidate:
        """One call of `solver`, its result classified (``max_iter``, the early stop: see :meth:`solve`)."""
        cfg, lay, lbg = self.cfg, self.solvers.layout, self.solvers.lbg
        args = dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=self.solvers.ubg)
        if lam is not None and cfg.solver in ("ipopt", "sqp"):
            args.update(lam)
        stop = self.solvers.early_stop
        try:
            call = self._call(solver)
            if stop is not None:
                stop.set(functools.partial(self.clear, p=p) if cfg.accept_early else None, max_iter)
            sol = call(**args)
            stats = call.stats()
        except RuntimeError:
            return Candidate(lane=lane, z=np.zeros((lay.n + 1, NZ)), x=x0, lam_g=np.zeros(len(lbg)),
                             cost=np.inf, slack=np.inf, status="solver_failed")
        finally:
            if stop is not None:
                stop.set()
        x = sol["x"]
        finite = bool(np.isfinite(x).all())
        ok = bool(stats.get("success", False)) and finite
        infeasibility = None
        if cfg.solver == "sqp" and not ok and finite and stats.get("return_status") in UNFINISHED:
            infeasibility = functools.cache(functools.partial(self.infeasibility, x, p))
        z, _ = lay.split(x)
        slack = float(np.max(z[1:, 6:8])) if finite else np.inf
        status = "ok" if ok and slack <= cfg.slack_tol else ("slack_violation" if ok else "solver_failed")
        return Candidate(lane=lane, z=z, x=x, lam_g=sol["lam_g"], cost=float(sol["f"][0]),
                         slack=slack, status=status, lam_x=sol["lam_x"], infeasibility=infeasibility, usable=ok)

    def clear(self, x: np.ndarray, p: np.ndarray) -> bool:
        """Whether the iterate x's controls, rolled out, clear every row of p (:func:`planner.nlp.rolled_out_violation`
        at most ``slack_tol``): :meth:`planner.strategy.LaneSolver.rolled_out` would make it an ``ok`` plan."""
        if not np.isfinite(x).all():
            return False
        f = self.solvers.clear
        return float(self._call(f)(x, p)[f.name_out(0)][0]) <= self.cfg.slack_tol

    def infeasibility(self, x: np.ndarray, p: np.ndarray) -> float:
        """Largest violation of the NLP's rows at x (dynamics gaps, initial state, path rows with their slacks)."""
        s = self.solvers
        g = self._call(s.constraints)(x, p)[s.constraints.name_out(0)]
        gap = np.abs(g[s.eq]).max(initial=0.0)
        ineq = ~s.eq
        outside = np.maximum(np.maximum(s.lbg[ineq] - g[ineq], g[ineq] - s.ubg[ineq]), 0.0).max(initial=0.0)
        return float(max(gap, outside))


def feasible_slacks(x0: np.ndarray, lay: Layout, slots: np.ndarray, ref_k: np.ndarray, offsets: np.ndarray,
                    half_width: float) -> np.ndarray:
    """Set the guess's slacks to its own violations, so that the solver starts feasible."""
    z, w = lay.split(x0)
    col, road = violations(z[1:], slots, ref_k, offsets, half_width)
    z[1:, 6] = np.maximum(z[1:, 6], np.maximum(col, 0.0) + 1e-3)
    z[1:, 7] = np.maximum(z[1:, 7], np.maximum(road, 0.0) + 1e-3)
    w[:, 2], w[:, 3] = z[1:, 6], z[1:, 7]
    return lay.join(z, w)


def violations(states: np.ndarray, slots: np.ndarray, ref_k: np.ndarray, offsets: np.ndarray, half_width: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """[N] by how much the states [N, >= 3] of steps 1..N violate the NLP's rows without their slacks (<= 0:
    met): the collision rows of the active slots [N, C, SLOT] (the worst disc's ellipse measure, negated)
    and the corridor of ``ref_k`` [N, 6]."""
    cy, sy = np.cos(states[:, 2]), np.sin(states[:, 2])
    px = states[:, 0, None] + offsets[None] * cy[:, None]  # [N, n]
    py = states[:, 1, None] + offsets[None] * sy[:, None]
    dx = px[:, None] - slots[..., 0, None]  # [N, C, n]
    dy = py[:, None] - slots[..., 1, None]
    u = (slots[..., 2, None] * dx + slots[..., 3, None] * dy) / slots[..., 4, None]
    v = (-slots[..., 3, None] * dx + slots[..., 2, None] * dy) / slots[..., 5, None]
    h = np.where(slots[..., 6, None] > 0, u**2 + v**2 - 1.0, 1.0).reshape(len(states), -1).min(axis=1)  # [N]
    e = -ref_k[:, 3] * (states[:, 0] - ref_k[:, 0]) + ref_k[:, 2] * (states[:, 1] - ref_k[:, 1])
    return -h, np.maximum(ref_k[:, 4] + half_width - e, e - ref_k[:, 5] + half_width)
