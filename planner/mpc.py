"""The MPC ego planner: ``MPCPlanner(PlannerConfig(...)).plan(ego, reference, obstacles) -> Plan``.

The planner in three parts: the optimal-control problem (:mod:`planner.nlp` states it once,
:mod:`planner.problem` fills in each call's numbers), the solver strategy (:mod:`planner.strategy`:
warm starts, the second pass, the rescue; :mod:`planner.solve`: the retry and the early stop) and
the driving policy, here with :mod:`planner.policy` and :mod:`planner.fallback`. Each call:

1. ``_check_inputs``: ``InputError`` on a bad ego state, reference or obstacles (see
   ``planner.obstacles``); the lane polylines are built once per road (``_lane_lines``).
2. ``_forget_other_road``: a road with another lane count drops the warm starts and the
   committed lane.
3. ``prepare_obstacles``: the predicted obstacles resampled onto the MPC grid, the M nearest
   that can come near kept (a :class:`planner.solve.Scene`), a standing ego's hits dropped.
4. A committed lane that is not drivable now is forgotten, warm starts a whole horizon old expire.
5. ``_solve_lanes``: the committed target lane and the lanes beside the ego's
   (:func:`planner.policy.candidate_lanes`), each at its desired speed capped behind its leader
   (:func:`planner.problem.headway_speed`), solved by :meth:`planner.strategy.LaneSolver.solve`.
6. :func:`planner.policy.blameless_stop` when no lane has a clear plan: the MPC's stop that the
   samples reach only while the ego stands (status ``stop``; ``blameless_stop``), else
7. ``_select_or_fall_back``: the cheapest clear lane with hysteresis (:func:`planner.policy.choose`), or
   -- never raising -- :func:`planner.fallback.fallback_plan`: the previous plan shifted if still clear,
   the gentlest clear braking, else the least harmful of the brakes and the MPC's own plans (an MPC
   plan is status ``soft``), the cause in ``Plan.status``.
"""

from __future__ import annotations

import time

import numpy as np

from . import fallback, policy
from .config import PlannerConfig, check_config
from .obstacles import sanitize_obstacles, validate_obstacles
from .problem import headway_speed, prepare_obstacles, without_standing_hits
from .reference import Polyline, check_reference
from .solve import Candidate, Scene
from .strategy import LaneSolver
from .types import EgoState, Obstacles, Plan, Reference


class MPCPlanner:
    """Nonlinear MPC over a kinematic bicycle, built once, re-solved every call: the driving policy over a
    :class:`planner.strategy.LaneSolver` (``lanes``)."""

    def __init__(self, config: PlannerConfig | None = None):
        self.cfg = config or PlannerConfig()
        check_config(self.cfg)
        self.lanes = LaneSolver(self.cfg)
        self.solvers, self.nlp, self.layout = self.lanes.solvers, self.lanes.nlp, self.lanes.layout
        self.lbg, self.ubg = self.solvers.lbg, self.solvers.ubg
        self.disc_offsets, self.disc_radius = self.lanes.disc_offsets, self.lanes.disc_radius
        self.reset()

    def reset(self) -> None:
        """Forget the warm starts, the committed lane and the last plan (new episode)."""
        self.lanes.reset()
        self._n_lanes = -1
        self._target: int | None = None
        self._last: Plan | None = None
        self._lanes_key: tuple | None = None  # the lanes the cached polylines were built from
        self._lines: list[Polyline | None] = []

    def solver_identity(self) -> dict:
        """What really serves this planner: ``{"solver", "qpsol", "compiled"}`` (:func:`planner.solver_identity`)."""
        return self.lanes.identity()

    # ---------------------------------------------------------------- API

    def plan(self, ego: EgoState, reference: Reference, obstacles: Obstacles, sanitize: bool = False) -> Plan:
        """Plan from `ego`; InputError on bad input (`sanitize=True`: drop bad obstacles with a warning)."""
        t0 = time.perf_counter()
        state, lines, obstacles = self._check_inputs(ego, reference, obstacles, sanitize)
        self._forget_other_road(len(lines))
        drivable = _drivable(reference, len(lines))
        scene = self.prepare_obstacles(obstacles, state, lines, self._expected_path(state))  # InputError: K too big
        scene = without_standing_hits(self.cfg, state, scene, self.disc_offsets)
        if self._target is not None and (self._target >= len(drivable) or not drivable[self._target]):
            self._target = None  # the committed lane is gone or not drivable now
        self.lanes.tick()
        cands = self._solve_lanes(t0, state, reference, lines, drivable, scene)
        self.lanes.keep(cands)
        brakes = self._brake_plans(state, lines, int(reference.ego_lane))  # rolled out only when looked at
        if self.cfg.blameless_stop and not any(c.status == "ok" for c in cands) and not self._over_budget(t0):
            stop = policy.blameless_stop(self.lanes, self._initial_state(state), state, reference, lines, drivable,
                                         scene, brakes)
            if stop is not None:
                self._target = stop.lane
                return self._finish(Plan(controls=stop.z[1:, 4:6].copy(), states=stop.z[:, :4].copy(), status="stop",
                                         solve_ms=_ms(t0), slack=stop.slack, fallback=False, target_lane=stop.lane,
                                         cost=stop.cost))
        return self._select_or_fall_back(t0, cands, state, int(reference.ego_lane), scene, brakes)

    def prepare_obstacles(self, obstacles: Obstacles, ego: np.ndarray, lines: list[Polyline | None],
                          path: np.ndarray) -> Scene:
        """The obstacles on the MPC grid (:func:`planner.problem.prepare_obstacles`)."""
        return prepare_obstacles(self.cfg, obstacles, ego, lines, path, self.disc_radius)

    def _check_inputs(self, ego: EgoState, reference: Reference, obstacles: Obstacles, sanitize: bool
                      ) -> tuple[np.ndarray, list[Polyline | None], Obstacles]:
        """The ego state [4], the lane polylines and the (sanitized) obstacles; InputError on bad ones."""
        state = ego.as_array()
        lines = self._lane_lines(reference)
        if sanitize:  # the bad ones dropped: what is left is valid
            obstacles = sanitize_obstacles(obstacles)
        else:
            validate_obstacles(obstacles)
        return state, lines, obstacles

    def _lane_lines(self, reference: Reference) -> list[Polyline | None]:
        """The checked reference's polylines, rebuilt only when the lanes change (the simulator sends the
        same lanes for many steps)."""
        lanes = np.asarray(reference.lanes)
        key = (lanes.shape, lanes.tobytes())
        if key != self._lanes_key:
            self._lines, self._lanes_key = check_reference(reference), key
        else:
            check_reference(reference, self._lines)
        return self._lines

    def _forget_other_road(self, n_lanes: int) -> None:
        """A road with another lane count: lane indices no longer mean the same lanes (warm starts, target)."""
        if n_lanes != self._n_lanes:
            self.lanes.warm.clear()
            self._target, self._n_lanes = None, n_lanes

    def _solve_lanes(self, t0: float, state: np.ndarray, reference: Reference, lines: list[Polyline | None],
                     drivable: np.ndarray, scene: Scene) -> list[Candidate]:
        """One candidate per lane, committed target first; the other lanes only every
        ``lane_recheck_every`` calls or whenever the committed one is not feasible."""
        cfg = self.cfg
        init = self._initial_state(state)
        # the first plan of an episode starts cold: the ego lane alone unless it fails (a cold solve is the
        # slowest), the lanes beside it from the next recheck on
        first = self._last is None
        recheck = not first and (self._target is None or self.lanes.calls % max(cfg.lane_recheck_every, 1) == 0)
        v_free = float(min(reference.desired_speed, reference.speed_limit))
        cands: list[Candidate] = []
        for lane in policy.candidate_lanes(self._target, reference, lines, drivable, cfg.lane_change):
            if cands and self._over_budget(t0):
                break  # no time for more lanes
            if not recheck and cands and cands[0].status == "ok" and (first or cands[0].lane == self._target):
                break  # the committed lane is still fine
            # the extra effort (a retry, a rescue from scratch) goes to a lane only while no lane has a plan:
            # a recheck is no emergency
            urgent = not any(c.status == "ok" for c in cands)
            s_ego = float(lines[lane].project(state[:2])[0][0])
            v_des = min(v_free, headway_speed(cfg, lines[lane], 0.5 * float(reference.widths[lane]), s_ego, scene,
                                              self.disc_radius))
            cand = self.lanes.solve(lane, init, state, s_ego, v_des, reference, lines, drivable, scene, urgent)
            # the lane is judged at the speed it could be driven at: what the leader's headway takes away is
            # paid as if the plan fell short of it (else a lane behind a slow car would look the cheapest)
            cand.cost += cfg.w_speed * cfg.horizon * (v_free - v_des) ** 2
            cands.append(cand)
        return cands

    def _initial_state(self, state: np.ndarray) -> np.ndarray:
        """[6] the NLP's initial state: the ego's [4] and the last plan's first controls (the rate limits' start)."""
        cfg = self.cfg
        last_u = self._last.controls[0] if self._last is not None else np.zeros(2)
        return np.concatenate([state, [np.clip(last_u[0], *cfg.accel_bounds),
                                       np.clip(last_u[1], -cfg.steer_bound, cfg.steer_bound)]])

    def _over_budget(self, t0: float) -> bool:
        """The call started at t0 has spent its ``time_budget_ms`` (never without one)."""
        return self.cfg.time_budget_ms is not None and _ms(t0) > self.cfg.time_budget_ms

    def _brake_plans(self, state: np.ndarray, lines: list[Polyline | None], lane: int) -> fallback.BrakePlans:
        """The braking plans from ``state`` along ``lane``, gentlest first (the fallback's and the stop's)."""
        cfg = self.cfg
        return fallback.BrakePlans(state, lines[lane], cfg.horizon, cfg.dt, cfg.wheelbase, cfg.brake_decel,
                                   cfg.steer_bound)

    def _select_or_fall_back(self, t0: float, cands: list[Candidate], state: np.ndarray, ego_lane: int,
                             scene: Scene, brakes: fallback.BrakePlans) -> Plan:
        """The chosen candidate as the plan (and the committed lane), else the fallback saying why."""
        best = policy.choose(cands, self._target, self.cfg)
        slack = best.slack if best is not None else min((c.slack for c in cands), default=np.inf)
        if self._over_budget(t0):
            return self._fallback("time_budget", state, scene, ego_lane, t0, slack, [], brakes)
        if best is None:
            cause = policy.failure_cause(state, scene, self.disc_offsets, self.cfg.dt, cands)
            return self._fallback(cause, state, scene, ego_lane, t0, slack, [c for c in cands if c.usable], brakes)
        self._target = best.lane
        controls = best.z[1:, 4:6].copy()  # the control applied over step k is (a, steer) of z_{k+1}
        return self._finish(Plan(controls=controls, states=best.z[:, :4].copy(), status="ok", solve_ms=_ms(t0),
                                 slack=max(best.slack, 0.0), fallback=False, target_lane=best.lane, cost=best.cost))

    def _fallback(self, status: str, ego: np.ndarray, scene: Scene, ego_lane: int, t0: float, slack: float,
                  soft: list[Candidate], brakes: fallback.BrakePlans) -> Plan:
        """No candidate clears every sample: :func:`planner.fallback.fallback_plan` (a ``soft`` MPC plan commits
        to its lane; a braking plan tracks the committed lane, else the ego's)."""
        target = self._target if self._target is not None else ego_lane
        plan = fallback.fallback_plan(self.cfg, status, ego, scene, self.disc_offsets, self._last, target, slack,
                                      soft, brakes)
        if plan.status == "soft":
            self._target = plan.target_lane
        plan.solve_ms = _ms(t0)
        return self._finish(plan)

    def _finish(self, plan: Plan) -> Plan:
        """Remember the plan (for the shifted fallback and the control-rate limits)."""
        self._last = plan
        return plan

    def _expected_path(self, state: np.ndarray) -> np.ndarray:
        """[N, 2] the ego positions of the last plan (shifted), else straight ahead at the current speed."""
        n, dt = self.cfg.horizon, self.cfg.dt
        if self._last is not None:
            s = self._last.states[2:, :2]
            return np.vstack([s, s[-1:]])
        t = dt * np.arange(1, n + 1)
        return state[:2] + np.outer(t * state[3], [np.cos(state[2]), np.sin(state[2])])


def _drivable(reference: Reference, n_lanes: int) -> np.ndarray:
    """[L] bool: the lanes the reference marks drivable, the ego's own always."""
    drivable = (np.ones(n_lanes, bool) if reference.lane_mask is None
                else np.asarray(reference.lane_mask).astype(bool))
    drivable[int(reference.ego_lane)] = True
    return drivable


def _ms(t0: float) -> float:
    """Milliseconds since t0."""
    return 1e3 * (time.perf_counter() - t0)
