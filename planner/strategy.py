"""The solver strategy: how one lane's problem is solved within a plan's few milliseconds.

:class:`LaneSolver` owns the solvers (:mod:`planner.backends`, or :mod:`planner.sqp`'s riccati
SQP) and the warm starts, one per lane. :meth:`LaneSolver.solve` fills the constraint slots with
the samples nearest the guess, solves from the lane's last solution shifted by the calls since
(else from :func:`planner.problem.rollout_guess`), fills the slots again around the solution and
solves once more when a sample outside them is hit, and, while no lane has a plan
(``urgent``), rescues a failed warm start from scratch (``cold_rescue``). The retry of an
unfinished iterate and the early stop are :class:`planner.solve.NLPRunner`'s; an unconverged
iterate is judged by its controls rolled out (:meth:`LaneSolver.rolled_out`). Which lanes are
solved, and what is done with the results, is the policy's (:mod:`planner.mpc`). Imported by
:mod:`planner.mpc` and :mod:`planner.policy`.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from common.kinematics import simulate

from . import compiled, sqp
from .backends import make_solver
from .config import PlannerConfig, check_config
from .nlp import Layout, slot_count, variable_bounds
from .obstacles import clearance, ego_discs, fill_slots
from .problem import rollout_guess, speed_bounds
from .reference import Polyline, stage_reference
from .solve import Candidate, NLPRunner, Scene, feasible_slacks
from .types import Reference


def solver_identity(cfg: PlannerConfig) -> dict:
    """What a planner built from ``cfg`` here would run, without building it: ``solver`` (sqp, ipopt,
    fatrop), ``qpsol`` (sqp's QP solver: riccati, or hpipm where riccati cannot be compiled, or the
    configured CasADi conic; None for the others) and ``compiled`` (whether the NLP's functions are the
    compiled C ones: ``jit`` on, ``PREFCVAE_JIT`` not 0 and a C compiler found). A compile that fails
    where a compiler is found is the exception it does not foresee; :meth:`planner.MPCPlanner.solver_identity`
    says what a built planner runs."""
    check_config(cfg)
    qpsol = None
    if cfg.solver == "sqp":
        qpsol = cfg.qpsol
        if qpsol == "riccati":
            lay = Layout(cfg.horizon, slot_count(cfg), cfg.ego_discs, cfg.softmin_beta > 0)
            qpsol = "riccati" if sqp.qp_available(lay) else "hpipm"
    return {"solver": cfg.solver, "qpsol": qpsol,
            "compiled": bool(cfg.jit and compiled.jit_enabled() and compiled.compiler_found())}


class LaneSolver:
    """The NLP built once, solved per lane with warm starts (``warm``: lane -> (x, multipliers, call))."""

    def __init__(self, cfg: PlannerConfig):
        self.cfg = cfg
        riccati = cfg.solver == "sqp" and cfg.qpsol == "riccati"
        self.solvers = (sqp.make_solvers(cfg) if riccati else None) or make_solver(cfg)
        self.layout = self.solvers.layout
        self.nlp = NLPRunner(cfg, self.solvers)
        self.disc_offsets, self.disc_radius = ego_discs(cfg.ego_length, cfg.ego_width, cfg.ego_discs)
        self.reset()

    def reset(self) -> None:
        """Forget every warm start and the call count (a new episode)."""
        self.warm: dict[int, tuple[np.ndarray, dict, int]] = {}  # lane -> (x, multipliers, call it was solved)
        self.calls = 0

    def identity(self) -> dict:
        """What serves (:func:`solver_identity`'s keys), read from the built solvers."""
        cfg, s = self.cfg, self.solvers
        qpsol = None
        if cfg.solver == "sqp":
            qpsol = "riccati" if isinstance(s.warm, sqp.SQP) else ("hpipm" if cfg.qpsol == "riccati" else cfg.qpsol)
        return {"solver": cfg.solver, "qpsol": qpsol, "compiled": s.constraints.class_name() == "External"}

    def tick(self) -> None:
        """Count this call; warm starts a whole horizon old have nothing left to shift."""
        self.calls += 1
        self.warm = {lane: w for lane, w in self.warm.items() if self.age(lane) < self.cfg.horizon}

    def age(self, lane: int) -> int:
        """Calls since `lane` was last solved (its warm start is shifted by that many steps)."""
        return self.calls - self.warm[lane][2]

    def remember(self, cand: Candidate) -> None:
        """``cand`` is its lane's warm start for the next call."""
        self.warm[cand.lane] = (cand.x, cand.multipliers, self.calls)

    def keep(self, cands: list[Candidate]) -> None:
        """A solution with slack, or an unfinished iterate, is a good start for the next call; a failure is not."""
        for c in cands:
            if c.status in ("ok", "slack_violation") or c.resumable:
                self.remember(c)
            else:
                self.warm.pop(c.lane, None)

    def progress(self, lane: int, v0: float, v_des: float) -> np.ndarray:
        """[N] expected distance travelled at steps 1..N: the warm start's speeds, else a ramp to v_des."""
        cfg = self.cfg
        if lane in self.warm:
            z, _ = self.layout.split(self.warm[lane][0])
            age = self.age(lane)
            v = np.concatenate([z[1 + age:, 3], np.repeat(z[-1:, 3], age)])
        else:
            k = np.arange(1, cfg.horizon + 1)
            v = np.clip(v_des, v0 - 3.0 * cfg.dt * k, v0 + 1.5 * cfg.dt * k)
        return cfg.dt * np.cumsum(np.maximum(v, 0.0))

    def initial_guess(self, lane: int, init: np.ndarray, line: Polyline, v_des: float, scene: Scene
                      ) -> tuple[np.ndarray, dict | None]:
        """The lane's last solution shifted by one step (and its multipliers), else the roll-out guess."""
        lay = self.layout
        if lane in self.warm:
            x, lam, _ = self.warm[lane]
            age = self.age(lane)  # > 1 when this lane was not solved on the last calls
            z, w = lay.split(x)
            z = np.vstack([z[age:], np.repeat(z[-1:], age, axis=0)])
            w = np.vstack([w[age:], np.repeat(w[-1:], age, axis=0)])
            z[0, :6] = init
            return lay.join(z, w), lam
        return rollout_guess(self.cfg, lay, init, line, v_des, scene), None

    def solve(self, lane: int, init: np.ndarray, ego: np.ndarray, s_ego: float, v_des: float, ref: Reference,
              lines: list[Polyline | None], drivable: np.ndarray, scene: Scene, urgent: bool) -> Candidate:
        """Solve the NLP tracking `lane` (the ego at arc length ``s_ego`` on it) at desired speed ``v_des``;
        never raises (a CasADi error is a failed solve). ``urgent`` (no lane has a plan yet): a warm-started
        solve that finds no clear plan is solved once more from the roll-out guess (``cold_rescue``), and the
        solver's full effort (its retry; a full solve from scratch) is always spent, else only without
        ``lean_recheck``."""
        cfg, lay, offsets = self.cfg, self.layout, self.disc_offsets
        rescue = urgent and cfg.cold_rescue
        ref_k = stage_reference(lines, np.asarray(ref.widths, float), drivable, lane, s_ego,
                                self.progress(lane, ego[3], v_des))
        x0, lam = self.initial_guess(lane, init, lines[lane], v_des, scene)
        lbx, ubx = variable_bounds(cfg, lay, *speed_bounds(cfg, ego[3], init[4], float(ref.speed_limit)))
        cand = None
        for _ in range(2):  # the second pass re-fills the slots around the first solution
            slots = fill_slots(lay.split(x0)[0][1:], scene.centers, scene.trig, scene.axes, offsets, lay.c,
                               scene.far)
            judge = partial(self.rolled_out, init=init, slots=slots, ref_k=ref_k)
            p = lay.pack(init, v_des, ref_k, slots)
            x0 = feasible_slacks(x0, lay, slots, ref_k, offsets, 0.5 * cfg.ego_width)
            cand = self.nlp.solve(lane, x0, lam, p, lbx, ubx, judge=judge,
                                  full_effort=urgent or not cfg.lean_recheck)
            if cand.status != "ok" and lam is not None and rescue:
                self.warm.pop(lane, None)  # start over from the roll-out guess, as after a reset
                guess, _ = self.initial_guess(lane, init, lines[lane], v_des, scene)
                guess = feasible_slacks(guess, lay, slots, ref_k, offsets, 0.5 * cfg.ego_width)
                rescued = self.nlp.solve(lane, guess, None, p, lbx, ubx, judge=judge, max_iter=cfg.sqp_rescue_iter)
                cand = rescued if rescued.status == "ok" or not cand.usable else cand
            if cand.status != "ok":
                return cand
            worst = -float(np.min(clearance(cand.z[1:], scene.centers, scene.trig, scene.axes, offsets),
                                  initial=np.inf))
            cand.slack = max(cand.slack, worst)
            if worst <= cfg.slack_tol:
                return cand
            x0, lam = cand.x, cand.multipliers
        cand.status = "slack_violation"  # a sample outside the slots is still hit
        return cand

    def rolled_out(self, cand: Candidate, init: np.ndarray, slots: np.ndarray, ref_k: np.ndarray) -> Candidate:
        """An unconverged iterate judged by what its controls do: the states rolled out from ``init`` under
        them (the NLP's own model) and the slacks those states need: ``ok`` when they need at most slack_tol,
        else still ``solver_failed`` (no warm start for the next call) but ``usable``: a dynamically exact plan
        that the fallback weighs against the brakes. Other candidates pass unchanged."""
        if cand.status != "solver_failed" or not np.isfinite(cand.x).all():
            return cand
        cfg, lay = self.cfg, self.layout
        z, w = lay.split(cand.x)  # z is a copy, w a view of cand.x
        z[:, :4] = simulate(init[:4], z[1:, 4:6], cfg.dt, cfg.wheelbase, substeps=1)
        z[:, 6:8] = 0.0
        w = w.copy()
        w[:, 2:4] = 0.0
        x = feasible_slacks(lay.join(z, w), lay, slots, ref_k, self.disc_offsets, 0.5 * cfg.ego_width)
        z, _ = lay.split(x)
        slack = float(np.max(z[1:, 6:8])) - 1e-3
        return Candidate(lane=cand.lane, z=z, x=x, lam_g=cand.lam_g, cost=cand.cost, slack=max(slack, 0.0),
                         status="ok" if slack <= cfg.slack_tol else "solver_failed", lam_x=cand.lam_x,
                         infeasibility=cand.infeasibility, usable=True)
