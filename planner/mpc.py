"""The MPC ego planner: ``MPCPlanner(PlannerConfig(...)).plan(ego, reference, obstacles) -> Plan``.

Each call (1) checks the inputs (``InputError`` on bad ones, see ``planner.obstacles``),
(2) resamples the predicted obstacles onto the MPC grid and fills the M slots with the
nearest ones that can come near, (3) solves the one pre-built NLP for the committed
target lane and the lanes beside the ego's (warm-started per lane from its last solution
shifted by one step), (4) keeps the cheapest feasible one with hysteresis, and (5) falls
back -- never raising -- to the previous plan shifted (if still clear of the latest
predictions) or to hard braking along the lane when no solution is feasible, the slack
exceeds ``slack_tol`` or the time budget is spent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from common.errors import InputError

from . import bicycle, fallback
from .nlp import NZ, make_solver, variable_bounds
from .obstacles import (
    clearance,
    ego_discs,
    ellipse_axes,
    fill_slots,
    fit_samples,
    motion_headings,
    resample,
    resample_headings,
    sanitize_obstacles,
    select_relevant,
    validate_obstacles,
)
from .reference import Polyline, lane_polylines, stage_reference
from .types import SOLVERS, EgoState, Obstacles, Plan, PlannerConfig, Reference

PAD_OFFSET = 500.0  # m: unused obstacle slots sit this far away (and are switched off)


@dataclass
class Scene:
    """The selected obstacles on the MPC grid (m <= M of them, every sample)."""

    centers: np.ndarray  # [m, K, N, 2]
    headings: np.ndarray  # [m, K, N]
    axes: np.ndarray  # [m, 2] ellipse semi-axes the ego disc centres must stay out of
    far: np.ndarray  # [2] where unused constraint slots sit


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
    resumable: bool = False  # an unfinished sqp iterate worth continuing from

    @property
    def multipliers(self) -> dict:
        """The warm-start multipliers as solver arguments."""
        out = {"lam_g0": self.lam_g}
        if self.lam_x is not None:
            out["lam_x0"] = self.lam_x
        return out


def check_config(cfg: PlannerConfig) -> None:
    """InputError on impossible settings (one line naming the field)."""
    if cfg.solver not in SOLVERS:
        raise InputError(f"PlannerConfig.solver: expected one of {', '.join(SOLVERS)}, got {cfg.solver!r}")
    for name in ("horizon", "max_obstacles", "samples", "ego_discs"):
        if int(getattr(cfg, name)) < 1:
            raise InputError(f"PlannerConfig.{name}: must be >= 1, got {getattr(cfg, name)}")
    if not cfg.dt > 0:
        raise InputError(f"PlannerConfig.dt: must be > 0, got {cfg.dt}")


def check_reference(ref: Reference, lines: list[Polyline | None] | None = None) -> list[Polyline | None]:
    """InputError on a malformed Reference; returns one Polyline per lane (``lines``: already built)."""
    lanes = np.asarray(ref.lanes)
    if lanes.ndim != 3 or lanes.shape[-1] != 2 or lanes.shape[0] < 1:
        raise InputError(f"Reference.lanes: expected shape [L, P, 2], got {list(lanes.shape)}")
    if np.shape(ref.widths) != (lanes.shape[0],):
        raise InputError(f"Reference.widths: expected shape [{lanes.shape[0]}], got {list(np.shape(ref.widths))}")
    if ref.lane_mask is not None and np.shape(ref.lane_mask) != (lanes.shape[0],):
        raise InputError(f"Reference.lane_mask: expected shape [{lanes.shape[0]}], got {list(np.shape(ref.lane_mask))}")
    if not 0 <= int(ref.ego_lane) < lanes.shape[0]:
        raise InputError(f"Reference.ego_lane: {ref.ego_lane} is not a lane index (L = {lanes.shape[0]})")
    if not (np.isfinite(ref.desired_speed) and np.isfinite(ref.speed_limit) and ref.speed_limit >= 0):
        raise InputError(f"Reference: desired_speed {ref.desired_speed} / speed_limit {ref.speed_limit} must be finite")
    lines = lane_polylines(lanes) if lines is None else lines
    if lines[int(ref.ego_lane)] is None:
        raise InputError(f"Reference.lanes[{ref.ego_lane}]: the ego lane needs at least 2 finite, distinct points")
    return lines


class MPCPlanner:
    """Nonlinear MPC over a kinematic bicycle, built once, re-solved every call."""

    def __init__(self, config: PlannerConfig | None = None):
        self.cfg = config or PlannerConfig()
        check_config(self.cfg)
        self.solvers = make_solver(self.cfg)
        self.layout, self.lbg, self.ubg = self.solvers.layout, self.solvers.lbg, self.solvers.ubg
        self.disc_offsets, self.disc_radius = ego_discs(self.cfg.ego_length, self.cfg.ego_width, self.cfg.ego_discs)
        self.reset()

    def reset(self) -> None:
        """Forget the warm starts, the committed lane and the last plan (new episode)."""
        self._warm: dict[int, tuple[np.ndarray, dict, int]] = {}  # lane -> (x, multipliers, call it was solved)
        self._calls = 0
        self._n_lanes = -1
        self._target: int | None = None
        self._last: Plan | None = None
        self._lanes_key: tuple | None = None  # the lanes the cached polylines were built from
        self._lines: list[Polyline | None] = []

    # ---------------------------------------------------------------- inputs

    def prepare_obstacles(self, obstacles: Obstacles, ego: np.ndarray, lines: list[Polyline | None],
                          path: np.ndarray) -> Scene:
        """Resample onto the MPC grid, pick the M relevant nearest, pack the slots (padding switched off)."""
        cfg, n = self.cfg, self.cfg.horizon
        m_slots, k_slots = cfg.max_obstacles, cfg.samples
        if len(obstacles.centers) == 0:
            return Scene(np.zeros((0, k_slots, n, 2)), np.zeros((0, k_slots, n)), np.zeros((0, 2)),
                         ego[:2] + PAD_OFFSET)
        centers = fit_samples(np.asarray(obstacles.centers, dtype=float), k_slots)  # [M0, K, T, 2]
        centers = resample(centers, obstacles.dt, cfg.dt, n)  # [M0, K, N, 2]
        sizes = np.asarray(obstacles.sizes, dtype=float)
        t = cfg.dt * np.arange(1, n + 1)
        reach = ego[3] * t + 0.5 * cfg.accel_bounds[1] * t**2 + cfg.ego_length
        idx = select_relevant(centers, sizes, ego[:2], path, reach, m_slots)
        centers = centers[idx]
        if obstacles.headings is not None:
            heads = resample_headings(fit_samples(np.asarray(obstacles.headings, dtype=float)[idx], k_slots),
                                      obstacles.dt, cfg.dt, n)
        else:  # from the motion; a car standing still points along its nearest lane
            heads = motion_headings(centers, lambda xy: self._lane_headings(xy, lines))
        return Scene(centers, heads, ellipse_axes(sizes[idx], self.disc_radius, cfg.margin).reshape(-1, 2),
                     ego[:2] + PAD_OFFSET)

    @staticmethod
    def _lane_headings(xy: np.ndarray, lines: list[Polyline | None]) -> np.ndarray:
        """Heading [M] of the nearest lane at each point: the direction of a car standing still."""
        out = np.zeros(len(xy))
        best = np.full(len(xy), np.inf)
        for line in lines:
            if line is None:
                continue
            s, lat = line.project(xy)
            _, yaw = line.at(s)
            closer = np.abs(lat) < best
            out[closer], best[closer] = yaw[closer], np.abs(lat)[closer]
        return out

    # ---------------------------------------------------------------- solving

    def _speed_bounds(self, v0: float, a0: float, limit: float) -> tuple[np.ndarray, np.ndarray]:
        """[N] speed bounds at steps 1..N, relaxed only where the rate limits make [0, limit] unreachable."""
        cfg, n = self.cfg, self.cfg.horizon
        k = np.arange(1, n + 1)
        a_dn = np.maximum(cfg.accel_bounds[0], a0 - cfg.jerk_bound * cfg.dt * k)
        a_up = np.minimum(cfg.accel_bounds[1], a0 + cfg.jerk_bound * cfg.dt * k)
        v_min = v0 + cfg.dt * np.cumsum(a_dn)  # slowest reachable speeds
        v_max = v0 + cfg.dt * np.cumsum(a_up)  # fastest
        hi = np.maximum(limit, np.minimum.accumulate(v_min) + 1e-3)
        lo = np.minimum(0.0, v_max - 1e-3)
        return lo, hi

    def _initial_guess(self, lane: int, init: np.ndarray, line: Polyline, v_des: float, scene: Scene
                       ) -> tuple[np.ndarray, dict | None]:
        """The lane's last solution shifted by one step, else a dynamically consistent roll-out.

        The roll-out steers onto `line` (pure pursuit) and follows the nearest sample ahead
        (IDM) within the rate limits, so the guess closes every dynamics gap.
        """
        cfg, lay = self.cfg, self.layout
        if lane in self._warm:
            x, lam, _ = self._warm[lane]
            age = self._age(lane)  # > 1 when this lane was not solved on the last calls
            z, w = lay.split(x)
            z = np.vstack([z[age:], np.repeat(z[-1:], age, axis=0)])
            w = np.vstack([w[age:], np.repeat(w[-1:], age, axis=0)])
            z[0, :6] = init
            return lay.join(z, w), lam
        z = np.zeros((lay.n + 1, NZ))
        w = np.zeros((lay.n, 4))
        z[0, :6] = init
        state, (a, d) = tuple(float(v) for v in init[:4]), (float(init[4]), float(init[5]))
        s_line = float(line.project(init[None, :2])[0][0])  # then advanced along the local tangent
        for k in range(lay.n):  # plain floats: this loop runs on every cold start
            a_want = _clip(self._idm(z[k, :4], v_des, scene, k), *cfg.accel_bounds)
            d_want = fallback.pure_pursuit(z[k, :4], line, cfg.wheelbase, cfg.steer_bound, s=s_line)
            jerk = _clip((a_want - a) / cfg.dt, -cfg.jerk_bound, cfg.jerk_bound)
            rate = _clip((d_want - d) / cfg.dt, -cfg.steer_rate_bound, cfg.steer_rate_bound)
            a, d = a + cfg.dt * jerk, d + cfg.dt * rate
            nxt = bicycle.rk4_floats(*state, a, d, cfg.dt, cfg.wheelbase)
            s_line, state = fallback.advance_arc(line, s_line, state, nxt), nxt
            w[k, :2] = jerk, rate
            z[k + 1, :6] = (*state, a, d)
        return lay.join(z, w), None

    def _idm(self, state: np.ndarray, v_des: float, scene: Scene, k: int) -> float:
        """Intelligent-driver acceleration behind the nearest obstacle sample ahead at step k."""
        v, a_max, b = float(state[3]), 1.5, 3.0
        free = a_max * (1.0 - (v / max(v_des, 0.5)) ** 4)
        if scene.centers.shape[0] == 0:
            return free
        c = scene.centers[:, :, k]  # [m, K, 2]
        rel = c - state[:2]
        cy, sy = math.cos(state[2]), math.sin(state[2])
        ahead, side = rel[..., 0] * cy + rel[..., 1] * sy, -rel[..., 0] * sy + rel[..., 1] * cy
        blocking = (ahead > 0) & (np.abs(side) < scene.axes[:, None, 1] + 0.5)
        if not blocking.any():
            return free
        gap = ahead - scene.axes[:, None, 0] - 0.5 * self.cfg.ego_length
        g = max(float(gap[blocking].min()), 0.5)
        want = 2.0 + 1.5 * v + v * v / (2.0 * math.sqrt(a_max * b))
        return free - a_max * (want / g) ** 2

    @staticmethod
    def _feasible_slacks(x0: np.ndarray, lay, slots: np.ndarray, ref_k: np.ndarray, offsets: np.ndarray,
                         half_width: float) -> np.ndarray:
        """Set the guess's slacks to its own violations, so that the solver starts feasible."""
        z, w = lay.split(x0)
        st = z[1:]
        cy, sy = np.cos(st[:, 2]), np.sin(st[:, 2])
        px = st[:, 0, None] + offsets[None] * cy[:, None]  # [N, n]
        py = st[:, 1, None] + offsets[None] * sy[:, None]
        dx = px[:, None] - slots[..., 0, None]  # [N, C, n]
        dy = py[:, None] - slots[..., 1, None]
        u = (slots[..., 2, None] * dx + slots[..., 3, None] * dy) / slots[..., 4, None]
        v = (-slots[..., 3, None] * dx + slots[..., 2, None] * dy) / slots[..., 5, None]
        h = np.where(slots[..., 6, None] > 0, u**2 + v**2 - 1.0, 1.0).min(axis=(1, 2))  # [N]
        e = -ref_k[:, 3] * (st[:, 0] - ref_k[:, 0]) + ref_k[:, 2] * (st[:, 1] - ref_k[:, 1])
        road = np.maximum(ref_k[:, 4] + half_width - e, e - ref_k[:, 5] + half_width)
        z[1:, 6] = np.maximum(z[1:, 6], np.maximum(-h, 0.0) + 1e-3)
        z[1:, 7] = np.maximum(z[1:, 7], np.maximum(road, 0.0) + 1e-3)
        w[:, 2], w[:, 3] = z[1:, 6], z[1:, 7]
        return lay.join(z, w)

    def _age(self, lane: int) -> int:
        """Calls since `lane` was last solved (its warm start is shifted by that many steps)."""
        return self._calls - self._warm[lane][2]

    def _progress(self, lane: int, v0: float, v_des: float) -> np.ndarray:
        """[N] expected distance travelled at steps 1..N: the warm start's speeds, else a ramp to v_des."""
        cfg = self.cfg
        if lane in self._warm:
            z, _ = self.layout.split(self._warm[lane][0])
            age = self._age(lane)
            v = np.concatenate([z[1 + age:, 3], np.repeat(z[-1:, 3], age)])
        else:
            k = np.arange(1, cfg.horizon + 1)
            v = np.clip(v_des, v0 - 3.0 * cfg.dt * k, v0 + 1.5 * cfg.dt * k)
        return cfg.dt * np.cumsum(np.maximum(v, 0.0))

    def _solve_lane(self, lane: int, init: np.ndarray, ego: np.ndarray, ref: Reference,
                    lines: list[Polyline | None], drivable: np.ndarray, scene: Scene) -> Candidate:
        """Solve the NLP tracking `lane`; never raises (a CasADi error is a failed solve)."""
        cfg, lay = self.cfg, self.layout
        v_des = float(min(ref.desired_speed, ref.speed_limit))
        s_ego, _ = lines[lane].project(ego[:2])
        ref_k = stage_reference(lines, np.asarray(ref.widths, float), drivable, lane, float(s_ego[0]),
                                self._progress(lane, ego[3], v_des))
        x0, lam = self._initial_guess(lane, init, lines[lane], v_des, scene)
        lbx, ubx = variable_bounds(cfg, lay, *self._speed_bounds(ego[3], init[4], float(ref.speed_limit)))
        cand = None
        for _ in range(2):  # the second pass re-fills the slots around the first solution
            slots = fill_slots(lay.split(x0)[0][1:], scene.centers, scene.headings, scene.axes,
                               self.disc_offsets, lay.c, scene.far)
            p = lay.pack(init, v_des, ref_k, slots)
            x0 = self._feasible_slacks(x0, lay, slots, ref_k, self.disc_offsets, 0.5 * cfg.ego_width)
            cand = self._call_solver(lane, x0, lam, p, lbx, ubx)
            if cand.status != "ok":
                return cand
            worst = -float(np.min(clearance(cand.z[1:], scene.centers, scene.headings, scene.axes,
                                            self.disc_offsets), initial=np.inf))
            cand.slack = max(cand.slack, worst)
            if worst <= cfg.slack_tol:
                return cand
            x0, lam = cand.x, cand.multipliers
        cand.status = "slack_violation"  # a sample outside the slots is still hit
        return cand

    def _call_solver(self, lane: int, x0: np.ndarray, lam: dict | None, p: np.ndarray,
                     lbx: np.ndarray, ubx: np.ndarray) -> Candidate:
        """Solve the NLP from x0; a CasADi error is a failed solve, never an exception.

        sqp, from a warm start (``lam`` given): ``cfg.sqp_iter`` real-time iterations; an
        iterate whose dynamics and constraint rows hold to ``cfg.sqp_gap_tol`` is taken as the
        solution (then checked against every sample like any other), one that does not gets
        ``cfg.sqp_retry_iter`` more. From scratch: up to ``cfg.sqp_max_iter`` iterations.
        """
        s = self.solvers
        if lam is None or self.cfg.solver != "sqp":
            return self._solve_once(s.cold, lane, x0, lam, p, lbx, ubx)
        cand = self._solve_once(s.warm, lane, x0, lam, p, lbx, ubx)
        if cand.status == "solver_failed" and cand.resumable:
            cand = self._solve_once(s.retry, lane, cand.x, cand.multipliers, p, lbx, ubx)
        return cand

    def _solve_once(self, solver, lane: int, x0: np.ndarray, lam: dict | None, p: np.ndarray,
                    lbx: np.ndarray, ubx: np.ndarray) -> Candidate:
        """One call of `solver`, its result classified."""
        cfg, lay = self.cfg, self.layout
        args = dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        if lam is not None and cfg.solver in ("ipopt", "sqp"):
            args.update(lam)
        try:
            sol = solver(**args)
            stats = solver.stats()
        except RuntimeError:
            return Candidate(lane, np.zeros((lay.n + 1, NZ)), x0, np.zeros(len(self.lbg)), np.inf, np.inf,
                             "solver_failed")
        x = np.asarray(sol["x"]).ravel()
        finite = bool(np.isfinite(x).all())
        ok = bool(stats.get("success", False)) and finite
        resumable = False
        if cfg.solver == "sqp" and not ok and finite and stats.get("return_status") == "Maximum_Iterations_Exceeded":
            infeasibility = self._infeasibility(x, p)
            ok = infeasibility <= cfg.sqp_gap_tol
            resumable = infeasibility < 1.0  # close enough to continue from (now or on the next plan)
        z, _ = lay.split(x)
        slack = float(np.max(z[1:, 6:8])) if finite else np.inf
        status = "ok" if ok and slack <= cfg.slack_tol else ("slack_violation" if ok else "solver_failed")
        return Candidate(lane, z, x, np.asarray(sol["lam_g"]).ravel(), float(sol["f"]), slack, status,
                         np.asarray(sol["lam_x"]).ravel(), resumable)

    def _infeasibility(self, x: np.ndarray, p: np.ndarray) -> float:
        """Largest violation of the NLP's rows at x (dynamics gaps, initial state, path rows with their slacks)."""
        g = np.asarray(self.solvers.constraints(x, p)).ravel()
        eq = self.solvers.eq
        gap = np.abs(g[eq]).max(initial=0.0)
        ineq = ~eq
        outside = np.maximum(np.maximum(self.lbg[ineq] - g[ineq], g[ineq] - self.ubg[ineq]), 0.0).max(initial=0.0)
        return float(max(gap, outside))

    def _candidate_lanes(self, ref: Reference, lines: list[Polyline | None], drivable: np.ndarray) -> list[int]:
        """The committed target first, then the ego lane and its drivable neighbours."""
        ego_lane = int(ref.ego_lane)
        order = [self._target] if self._target is not None else []
        order.append(ego_lane)
        if self.cfg.lane_change:
            order += [ego_lane - 1, ego_lane + 1]
        seen: list[int] = []
        for lane in order:
            if 0 <= lane < len(lines) and lines[lane] is not None and drivable[lane] and lane not in seen:
                seen.append(lane)
        return seen or [ego_lane]

    def _choose(self, cands: list[Candidate]) -> Candidate | None:
        """Cheapest feasible lane, switching away from the committed target only when clearly better."""
        feasible = [c for c in cands if c.status == "ok"]
        if not feasible:
            return None
        def score(c: Candidate) -> float:
            return c.cost + (0.0 if c.lane == self._target else self.cfg.lane_switch_cost)
        best = min(feasible, key=score)
        current = next((c for c in feasible if c.lane == self._target), None)
        if current is not None and best is not current and score(best) > (1 - self.cfg.lane_hysteresis) * score(current):
            return current
        return best

    # ---------------------------------------------------------------- fallback

    def _fallback(self, status: str, ego: np.ndarray, scene: Scene, lines: list[Polyline | None],
                  ego_lane: int, t0: float, slack: float) -> Plan:
        """The previous plan shifted if still clear of the latest predictions, else brake along the lane."""
        cfg = self.cfg
        target = self._target if self._target is not None else ego_lane
        if self._last is not None:
            controls = fallback.shifted_controls(self._last.controls)
            states = bicycle.simulate(ego, controls, cfg.dt, cfg.wheelbase)
            if self._is_clear(states, scene):
                return self._finish(Plan(controls, states, status, _ms(t0), slack, True, self._last.target_lane,
                                         "previous"))
        line = lines[ego_lane]
        controls, states = fallback.brake_plan(ego, line, cfg.horizon, cfg.dt, cfg.wheelbase, cfg.brake_decel,
                                               cfg.steer_bound)
        return self._finish(Plan(controls, states, status, _ms(t0), slack, True, target, "brake"))

    def _is_clear(self, states: np.ndarray, scene: Scene) -> bool:
        """True when the states [N+1, 4] keep every disc outside every selected sample's ellipse."""
        return bool((clearance(states[1:], scene.centers, scene.headings, scene.axes, self.disc_offsets) >= 0).all())

    def _finish(self, plan: Plan) -> Plan:
        """Remember the plan (for the shifted fallback and the control-rate limits)."""
        self._last = plan
        return plan

    # ---------------------------------------------------------------- API

    def plan(self, ego: EgoState, reference: Reference, obstacles: Obstacles, sanitize: bool = False) -> Plan:
        """Plan from `ego`; InputError on bad input (`sanitize=True`: drop bad obstacles with a warning)."""
        t0 = time.perf_counter()
        cfg = self.cfg
        state = ego.as_array()
        if not np.isfinite(state).all():
            raise InputError(f"EgoState: non-finite value in (x, y, yaw, speed) = {state.tolist()}")
        lanes = np.asarray(reference.lanes)
        key = (lanes.shape, lanes.tobytes())
        if key != self._lanes_key:  # the simulator sends the same lanes for many steps: build them once
            self._lines, self._lanes_key = check_reference(reference), key
        else:
            check_reference(reference, self._lines)
        lines = self._lines
        obstacles = sanitize_obstacles(obstacles) if sanitize else obstacles
        validate_obstacles(obstacles)
        if len(lines) != self._n_lanes:  # a different road: lane indices no longer mean the same lanes
            self._warm.clear()
            self._target, self._n_lanes = None, len(lines)
        drivable = (np.ones(len(lines), bool) if reference.lane_mask is None
                    else np.asarray(reference.lane_mask).astype(bool))
        drivable[int(reference.ego_lane)] = True
        last_u = self._last.controls[0] if self._last is not None else np.zeros(2)
        init = np.concatenate([state, [np.clip(last_u[0], *cfg.accel_bounds),
                                       np.clip(last_u[1], -cfg.steer_bound, cfg.steer_bound)]])
        path = self._expected_path(state)
        scene = self.prepare_obstacles(obstacles, state, lines, path)
        if self._target is not None and (self._target >= len(lines) or not drivable[self._target]):
            self._target = None
        self._calls += 1
        self._warm = {lane: w for lane, w in self._warm.items() if self._age(lane) < cfg.horizon}
        # the other lanes only every lane_recheck_every calls, or whenever the committed one is not feasible
        recheck = self._target is None or self._calls % max(cfg.lane_recheck_every, 1) == 0
        cands: list[Candidate] = []
        for lane in self._candidate_lanes(reference, lines, drivable):
            if cfg.time_budget_ms is not None and cands and _ms(t0) > cfg.time_budget_ms:
                break  # no time for more lanes
            if not recheck and cands and cands[0].lane == self._target and cands[0].status == "ok":
                break  # the committed lane is still fine
            cands.append(self._solve_lane(lane, init, state, reference, lines, drivable, scene))
        for c in cands:  # a solution with slack, or an unfinished iterate, is a good start for the next call
            if c.status in ("ok", "slack_violation") or c.resumable:
                self._warm[c.lane] = (c.x, c.multipliers, self._calls)
            else:
                self._warm.pop(c.lane, None)
        best = self._choose(cands)
        slack = best.slack if best is not None else min((c.slack for c in cands), default=np.inf)
        if cfg.time_budget_ms is not None and _ms(t0) > cfg.time_budget_ms:
            return self._fallback("time_budget", state, scene, lines, int(reference.ego_lane), t0, slack)
        if best is None:
            worst = "slack_violation" if any(c.status == "slack_violation" for c in cands) else "solver_failed"
            return self._fallback(worst, state, scene, lines, int(reference.ego_lane), t0, slack)
        self._target = best.lane
        controls = best.z[1:, 4:6].copy()  # the control applied over step k is (a, steer) of z_{k+1}
        plan = Plan(controls, best.z[:, :4].copy(), "ok", _ms(t0), max(best.slack, 0.0), False, best.lane,
                    cost=best.cost)
        return self._finish(plan)

    def _expected_path(self, state: np.ndarray) -> np.ndarray:
        """[N, 2] the ego positions of the last plan (shifted), else straight ahead at the current speed."""
        n, dt = self.cfg.horizon, self.cfg.dt
        if self._last is not None:
            s = self._last.states[2:, :2]
            return np.vstack([s, s[-1:]])
        t = dt * np.arange(1, n + 1)
        return state[:2] + np.outer(t * state[3], [np.cos(state[2]), np.sin(state[2])])


def _clip(v: float, lo: float, hi: float) -> float:
    """min(max(v, lo), hi) for a float (np.clip costs ~5 us per scalar)."""
    return min(max(float(v), lo), hi)


def _ms(t0: float) -> float:
    """Milliseconds since t0."""
    return 1e3 * (time.perf_counter() - t0)
