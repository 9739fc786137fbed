"""The MPC ego planner: ``MPCPlanner(PlannerConfig(...)).plan(ego, reference, obstacles) -> Plan``.

Each call runs these stages (the methods of the same names):

1. ``_check_inputs``: ``InputError`` on a bad ego state, reference or obstacles (see
   ``planner.obstacles``); the lane polylines are built once per road (``_lane_lines``).
2. ``_forget_other_road``: a road with another lane count drops the warm starts and the
   committed lane.
3. ``prepare_obstacles``: the predicted obstacles resampled onto the MPC grid, the M nearest
   that can come near kept (a :class:`planner.solve.Scene`).
4. ``_drop_undrivable_target`` / ``_age_warm_starts``: a committed lane that is not drivable
   now is forgotten, warm starts a whole horizon old expire.
5. ``_solve_lanes``: the one pre-built NLP solved for the committed target lane and the lanes
   beside the ego's, warm-started per lane from its last solution shifted by one step
   (``_store_warm_starts`` keeps the new ones), each lane's desired speed capped behind its
   leader (``_headway_speed``); unconverged iterates are judged by their rolled-out controls
   (``_rolled_out``), a failed warm start is solved again from scratch.
6. ``_blameless_stop`` when no lane has a clear plan: the MPC's stop that the samples reach only while the ego
   stands (status ``stop``; ``blameless_stop``), else
7. ``_select_or_fall_back``: the cheapest clear lane with hysteresis, or -- never raising --
   ``_fallback``: the previous plan shifted if still clear, the gentlest clear braking, else
   the least harmful of the brakes and the MPC's own plans (``_harm``; an MPC plan is
   status ``soft``), the cause in ``Plan.status``.
"""

from __future__ import annotations

import math
import time
from functools import partial

import numpy as np

from common.kinematics import IDM_ACCEL, IDM_DECEL, IDM_GAP, IDM_HEADWAY, idm_accel, rk4_floats, simulate

from . import fallback, sqp
from .nlp import NZ, make_solver, variable_bounds
from .obstacles import (
    clearance,
    ego_discs,
    ellipse_axes,
    ellipse_measure,
    fill_slots,
    fit_samples,
    motion_headings,
    resample,
    resample_headings,
    sanitize_obstacles,
    select_relevant,
    validate_obstacles,
)
from .reference import Polyline, check_reference, nearest_lane_headings, stage_reference
from .solve import Candidate, NLPRunner, Scene, feasible_slacks
from .types import EgoState, Obstacles, Plan, PlannerConfig, Reference, check_config

PAD_OFFSET = 500.0  # m: unused obstacle slots sit this far away (and are switched off)
STANDING_SPEED = 0.5  # m/s: the ego counts as standing (``ignore_standing_hits``)


class MPCPlanner:
    """Nonlinear MPC over a kinematic bicycle, built once, re-solved every call."""

    def __init__(self, config: PlannerConfig | None = None):
        self.cfg = config or PlannerConfig()
        check_config(self.cfg)
        riccati = self.cfg.solver == "sqp" and self.cfg.qpsol == "riccati"
        self.solvers = (sqp.make_solvers(self.cfg) if riccati else None) or make_solver(self.cfg)
        self.layout, self.lbg, self.ubg = self.solvers.layout, self.solvers.lbg, self.solvers.ubg
        self.nlp = NLPRunner(self.cfg, self.solvers)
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

    # ---------------------------------------------------------------- API

    def plan(self, ego: EgoState, reference: Reference, obstacles: Obstacles, sanitize: bool = False) -> Plan:
        """Plan from `ego`; InputError on bad input (`sanitize=True`: drop bad obstacles with a warning)."""
        t0 = time.perf_counter()
        state, lines, obstacles = self._check_inputs(ego, reference, obstacles, sanitize)
        self._forget_other_road(len(lines))
        drivable = _drivable(reference, len(lines))
        scene = self.prepare_obstacles(obstacles, state, lines, self._expected_path(state))  # InputError: K too big
        scene = self._without_standing_hits(state, scene)
        self._drop_undrivable_target(drivable)
        self._age_warm_starts()
        cands = self._solve_lanes(t0, state, reference, lines, drivable, scene)
        self._store_warm_starts(cands)
        brakes = self._brake_plans(state, lines, int(reference.ego_lane))  # rolled out only when looked at
        if self.cfg.blameless_stop and not any(c.status == "ok" for c in cands) and not self._over_budget(t0):
            stop = self._blameless_stop(state, reference, lines, drivable, scene, brakes)
            if stop is not None:
                self._target = stop.lane
                return self._finish(Plan(controls=stop.z[1:, 4:6].copy(), states=stop.z[:, :4].copy(), status="stop",
                                         solve_ms=_ms(t0), slack=stop.slack, fallback=False, target_lane=stop.lane,
                                         cost=stop.cost))
        return self._select_or_fall_back(t0, cands, state, int(reference.ego_lane), lines, scene, brakes)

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
            self._warm.clear()
            self._target, self._n_lanes = None, n_lanes

    def _drop_undrivable_target(self, drivable: np.ndarray) -> None:
        """Forget the committed lane when it is gone or not drivable now."""
        if self._target is not None and (self._target >= len(drivable) or not drivable[self._target]):
            self._target = None

    def _age_warm_starts(self) -> None:
        """Count this call; warm starts a whole horizon old have nothing left to shift."""
        self._calls += 1
        self._warm = {lane: w for lane, w in self._warm.items() if self._age(lane) < self.cfg.horizon}

    def _solve_lanes(self, t0: float, state: np.ndarray, reference: Reference, lines: list[Polyline | None],
                     drivable: np.ndarray, scene: Scene) -> list[Candidate]:
        """One candidate per lane, committed target first; the other lanes only every
        ``lane_recheck_every`` calls or whenever the committed one is not feasible."""
        cfg = self.cfg
        init = self._initial_state(state)
        # the first plan of an episode starts cold: the ego lane alone unless it fails (a cold solve is the
        # slowest), the lanes beside it from the next recheck on
        first = self._last is None
        recheck = not first and (self._target is None or self._calls % max(cfg.lane_recheck_every, 1) == 0)
        v_free = float(min(reference.desired_speed, reference.speed_limit))
        cands: list[Candidate] = []
        for lane in self._candidate_lanes(reference, lines, drivable):
            if cands and self._over_budget(t0):
                break  # no time for more lanes
            if not recheck and cands and cands[0].status == "ok" and (first or cands[0].lane == self._target):
                break  # the committed lane is still fine
            # the extra effort (a retry, a rescue from scratch) goes to a lane only while no lane has a plan:
            # a recheck is no emergency
            urgent = not any(c.status == "ok" for c in cands)
            s_ego = float(lines[lane].project(state[:2])[0][0])
            v_des = min(v_free, self._headway_speed(lines[lane], 0.5 * float(reference.widths[lane]), s_ego, scene))
            cand = self._solve_lane(lane, init, state, s_ego, v_des, reference, lines, drivable, scene, urgent)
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

    def _blameless_stop(self, state: np.ndarray, reference: Reference, lines: list[Polyline | None],
                        drivable: np.ndarray, scene: Scene, brakes: fallback.BrakePlans) -> Candidate | None:
        """(``blameless_stop``) No lane has a clear plan: a stop in the ego's lane that no sample reaches while
        the ego still moves, or None.

        The braking plans along the ego's lane (``brakes``, gentlest first) are searched
        for one that every sample reaching it reaches only where it already stands (below
        ``STANDING_SPEED``): a car that drives into a standing ego is not the ego's to avoid (the at-fault
        rule; ``ignore_standing_hits`` applies it while the ego stands now). With those steps of those samples
        dropped (moved to ``scene.far``), the NLP is solved from scratch for the lane at desired speed 0 (the
        cold roll-out brakes to a stop within the rate limits), every other sample and the followers kept.
        Its plan is taken when, against every sample, it too is reached only where it stands, and it keeps to
        the road as any plan must (its corridor slack at most ``slack_tol``)."""
        cfg, lane = self.cfg, int(reference.ego_lane)
        dropped = None
        for _, states in brakes:
            dropped = self._hits_while_standing(states, scene)
            if dropped is not None:
                break
        if dropped is None:
            return None
        centers = scene.centers.copy()
        centers[dropped] = scene.far
        stopping = Scene(centers, scene.headings, scene.axes, scene.far)
        warm = self._warm.pop(lane, None)  # the stop starts from the braking roll-out, not the lane's warm start
        init = self._initial_state(state)
        s_ego = float(lines[lane].project(state[:2])[0][0])
        cand = self._solve_lane(lane, init, state, s_ego, 0.0, reference, lines, drivable, stopping, urgent=True)
        on_road = float(np.max(cand.z[1:, 7])) - 1e-3 <= cfg.slack_tol  # the roll-outs' slacks carry 1e-3 extra
        if cand.usable and on_road and self._hits_while_standing(cand.z[:, :4], scene) is not None:
            self._warm[lane] = (cand.x, cand.multipliers, self._calls)
            return cand
        if warm is not None:
            self._warm[lane] = warm
        return None

    def _hits_while_standing(self, states: np.ndarray, scene: Scene) -> np.ndarray | None:
        """[m, K, N] where the samples overlap the ego's states [N+1, 4] at steps 1..N, when each of those is
        a step at which the ego stands (below STANDING_SPEED); None when a sample reaches it while it moves."""
        if scene.centers.shape[0] == 0:
            return np.zeros((0,) + scene.centers.shape[1:3], dtype=bool)
        hit = ellipse_measure(states[1:], scene.centers, scene.trig, scene.axes, self.disc_offsets) < 0.0
        return None if (hit & (states[1:, 3] > STANDING_SPEED)).any() else hit

    def _store_warm_starts(self, cands: list[Candidate]) -> None:
        """A solution with slack, or an unfinished iterate, is a good start for the next call; a failure is not."""
        for c in cands:
            if c.status in ("ok", "slack_violation") or c.resumable:
                self._warm[c.lane] = (c.x, c.multipliers, self._calls)
            else:
                self._warm.pop(c.lane, None)

    def _select_or_fall_back(self, t0: float, cands: list[Candidate], state: np.ndarray, ego_lane: int,
                             lines: list[Polyline | None], scene: Scene, brakes: fallback.BrakePlans) -> Plan:
        """The chosen candidate as the plan (and the committed lane), else :meth:`_fallback` saying why."""
        cfg = self.cfg
        best = self._choose(cands)
        slack = best.slack if best is not None else min((c.slack for c in cands), default=np.inf)
        if self._over_budget(t0):
            return self._fallback("time_budget", state, scene, lines, ego_lane, t0, slack, [], brakes)
        if best is None:
            if _cut_through(state, scene, self.disc_offsets, cfg.dt):
                cause = "infeasible_start"
            elif any(c.status == "slack_violation" for c in cands):
                cause = "slack_violation"
            else:
                cause = "solver_failed"
            return self._fallback(cause, state, scene, lines, ego_lane, t0, slack, [c for c in cands if c.usable],
                                  brakes)
        self._target = best.lane
        controls = best.z[1:, 4:6].copy()  # the control applied over step k is (a, steer) of z_{k+1}
        return self._finish(Plan(controls=controls, states=best.z[:, :4].copy(), status="ok", solve_ms=_ms(t0),
                                 slack=max(best.slack, 0.0), fallback=False, target_lane=best.lane, cost=best.cost))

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
            heads = motion_headings(centers, lambda xy: nearest_lane_headings(xy, lines))
        return Scene(centers, heads, ellipse_axes(sizes[idx], self.disc_radius, cfg.margin).reshape(-1, 2),
                     ego[:2] + PAD_OFFSET)

    def _without_standing_hits(self, state: np.ndarray, scene: Scene) -> Scene:
        """(``ignore_standing_hits``) While the ego stands, the steps at which a sample covers it where it
        stands are not constrained (moved to ``scene.far``): a car that drives into a standing ego is not
        the ego's to avoid (the at-fault rule), and no plan that stays could."""
        if not self.cfg.ignore_standing_hits or state[3] > STANDING_SPEED or scene.centers.shape[0] == 0:
            return scene
        pose = np.tile(np.array([state[0], state[1], state[2], 0.0]), (scene.centers.shape[2], 1))
        hit = ellipse_measure(pose, scene.centers, scene.trig, scene.axes, self.disc_offsets) < 0.0  # [m, K, N]
        if not hit.any():
            return scene
        centers = scene.centers.copy()
        centers[hit] = scene.far
        return Scene(centers, scene.headings, scene.axes, scene.far)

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
            nxt = rk4_floats(*state, a, d, cfg.dt, cfg.wheelbase)
            s_line, state = fallback.advance_arc(line, s_line, state, nxt), nxt
            w[k, :2] = jerk, rate
            z[k + 1, :6] = (*state, a, d)
        return lay.join(z, w), None

    def _idm(self, state: np.ndarray, v_des: float, scene: Scene, k: int) -> float:
        """Intelligent-driver acceleration behind the nearest obstacle sample ahead at step k (taken as standing).

        The free-road term is :func:`common.kinematics.idm_accel`'s. The leader term is IDM's
        with closing speed = v, but its desired gap is *not* clipped at 0 as ``idm_accel``
        clips it: the cold roll-out is not clipped at v = 0 either, and at speeds in about
        (-4.5, -1.9) m/s the desired gap is negative, where ``idm_accel(v, v_desired, gap,
        closing=v)`` would give other guesses and so other plans.
        """
        v, v_desired = float(state[3]), max(v_des, 0.5)
        free = idm_accel(v, v_desired)
        gap = self._gap_ahead(state, scene, k)
        if gap is None:
            return free
        wanted = IDM_GAP + IDM_HEADWAY * v + v * v / (2.0 * math.sqrt(IDM_ACCEL * IDM_DECEL))
        return free - IDM_ACCEL * (wanted / gap) ** 2

    def _headway_speed(self, line: Polyline, half_width: float, s_ego: float, scene: Scene) -> float:
        """The speed the cost asks for behind the nearest sample ahead in the lane: the one at which the
        gap would be ``headway_gap`` + ``headway_s`` x speed (inf without a leader or with headway_s = 0).

        The collision constraints only keep the ego off the samples; without this the desired speed
        pulls it up to any leader, at a gap no prediction error can be absorbed in (a leader that
        brakes harder than its samples say). A leader is a sample one step on whose centre lies in the
        lane (within ``half_width`` of its centreline) ahead of the ego; the gap runs along the lane,
        bumper to bumper (the obstacle's half-length taken as l / sqrt 2, the ellipse's)."""
        cfg = self.cfg
        if cfg.headway_s <= 0.0 or scene.centers.shape[0] == 0:
            return np.inf
        k = scene.centers.shape[1]
        s, lat = line.project(scene.centers[:, :, 0].reshape(-1, 2))
        half = np.repeat(scene.axes[:, 0] - self.disc_radius - cfg.margin, k)  # [m * K]
        gap = s - s_ego - half - 0.5 * cfg.ego_length
        ahead = (np.abs(lat) < half_width) & (s > s_ego)
        if not ahead.any():
            return np.inf
        return max(float(gap[ahead].min()) - cfg.headway_gap, 0.0) / cfg.headway_s

    def _gap_ahead(self, state, scene: Scene, k: int) -> float | None:
        """Bumper gap (>= 0.5 m) to the nearest sample at step k ahead in the ego's path; None when none blocks.

        A sample blocks when it lies ahead of the ego and within its obstacle's semi-axis b + 0.5 m of the
        ego's heading line (the cold roll-out asks once per step)."""
        if scene.centers.shape[0] == 0:
            return None
        xs, ys, axes = scene.samples_by_step
        cy, sy = math.cos(state[2]), math.sin(state[2])
        rx, ry = xs[k] - float(state[0]), ys[k] - float(state[1])
        ahead = rx * cy + ry * sy
        blocks = (ahead > 0) & (np.abs(-rx * sy + ry * cy) < axes[:, 1] + 0.5)
        if not blocks.any():
            return None
        return max(float((ahead[blocks] - axes[blocks, 0] - 0.5 * self.cfg.ego_length).min()), 0.5)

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

    def _solve_lane(self, lane: int, init: np.ndarray, ego: np.ndarray, s_ego: float, v_des: float, ref: Reference,
                    lines: list[Polyline | None], drivable: np.ndarray, scene: Scene, urgent: bool) -> Candidate:
        """Solve the NLP tracking `lane` (the ego at arc length ``s_ego`` on it) at desired speed ``v_des``;
        never raises (a CasADi error is a failed solve). ``urgent`` (no lane has a plan yet): a warm-started
        solve that finds no clear plan is solved once more from the roll-out guess (``cold_rescue``), and the
        solver's full effort (its retry; a full solve from scratch) is always spent, else only without
        ``lean_recheck``."""
        cfg, lay = self.cfg, self.layout
        rescue = urgent and cfg.cold_rescue
        ref_k = stage_reference(lines, np.asarray(ref.widths, float), drivable, lane, s_ego,
                                self._progress(lane, ego[3], v_des))
        x0, lam = self._initial_guess(lane, init, lines[lane], v_des, scene)
        lbx, ubx = variable_bounds(cfg, lay, *self._speed_bounds(ego[3], init[4], float(ref.speed_limit)))
        cand = None
        for _ in range(2):  # the second pass re-fills the slots around the first solution
            slots = fill_slots(lay.split(x0)[0][1:], scene.centers, scene.trig, scene.axes,
                               self.disc_offsets, lay.c, scene.far)
            judge = partial(self._rolled_out, init=init, slots=slots, ref_k=ref_k)
            p = lay.pack(init, v_des, ref_k, slots)
            x0 = feasible_slacks(x0, lay, slots, ref_k, self.disc_offsets, 0.5 * cfg.ego_width)
            cand = self.nlp.solve(lane, x0, lam, p, lbx, ubx, judge=judge,
                                  full_effort=urgent or not cfg.lean_recheck)
            if cand.status != "ok" and lam is not None and rescue:
                self._warm.pop(lane, None)  # start over from the roll-out guess, as after a reset
                guess, _ = self._initial_guess(lane, init, lines[lane], v_des, scene)
                guess = feasible_slacks(guess, lay, slots, ref_k, self.disc_offsets, 0.5 * cfg.ego_width)
                rescued = self.nlp.solve(lane, guess, None, p, lbx, ubx, judge=judge, max_iter=cfg.sqp_rescue_iter)
                cand = rescued if rescued.status == "ok" or not cand.usable else cand
            if cand.status != "ok":
                return cand
            worst = -float(np.min(clearance(cand.z[1:], scene.centers, scene.trig, scene.axes,
                                            self.disc_offsets), initial=np.inf))
            cand.slack = max(cand.slack, worst)
            if worst <= cfg.slack_tol:
                return cand
            x0, lam = cand.x, cand.multipliers
        cand.status = "slack_violation"  # a sample outside the slots is still hit
        return cand

    def _rolled_out(self, cand: Candidate, init: np.ndarray, slots: np.ndarray, ref_k: np.ndarray) -> Candidate:
        """An unconverged iterate judged by what its controls do: the states rolled out from ``init`` under
        them (the NLP's own model) and the slacks those states need: ``ok`` when they need at most slack_tol,
        else still ``solver_failed`` (no warm start for the next call) but ``usable``: a dynamically exact plan
        that :meth:`_fallback` weighs against the fallbacks. Other candidates pass unchanged."""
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
                  ego_lane: int, t0: float, slack: float, soft: list[Candidate], brakes: fallback.BrakePlans) -> Plan:
        """No candidate clears every sample (``status`` says why; ``brakes``: the braking plans along the ego's
        lane, :meth:`_brake_plans`). In this order:

        1. the previous plan shifted, when it is still clear of every sample (``previous``);
        2. the gentlest of the braking plans along the lane (:func:`planner.fallback.brake_levels`:
           from holding the speed to ``brake_decel``) that is clear of every sample, the followers'
           included (``brake``): it brakes no harder than the situation needs, and not into the traffic
           behind when a gentler stop is clear;
        3. nothing is clear: the least harmful (:meth:`_harm`: the latest first overlap, then the
           shallowest) of the braking plans and the MPC's own dynamically exact ``soft`` candidates. An
           MPC plan wins ties and is returned as a plan, not a fallback: status ``soft``.
        """
        cfg = self.cfg
        target = self._target if self._target is not None else ego_lane
        clear = (-cfg.horizon, 0.0)
        if self._last is not None:
            controls = fallback.shifted_controls(self._last.controls)
            states = simulate(ego, controls, cfg.dt, cfg.wheelbase)
            if self._harm(states, scene) == clear:
                return self._finish(Plan(controls=controls, states=states, status=status, solve_ms=_ms(t0),
                                         slack=slack, fallback=True, target_lane=self._last.target_lane,
                                         fallback_mode="previous"))
        harms = []
        for _, states in brakes:  # gentlest first: the first clear one is the pick
            harms.append(self._harm(states, scene))
            if harms[-1] == clear:
                break
        pick = harms.index(clear) if clear in harms else min(range(len(harms)), key=harms.__getitem__)
        if harms[pick] != clear and soft:
            harm, _, c = min((self._harm(c.z[:, :4], scene), i, c) for i, c in enumerate(soft))
            if harm <= harms[pick]:
                self._target = c.lane
                return self._finish(Plan(controls=c.z[1:, 4:6].copy(), states=c.z[:, :4].copy(), status="soft",
                                         solve_ms=_ms(t0), slack=c.slack, fallback=False, target_lane=c.lane,
                                         cost=c.cost))
        controls, states = brakes[pick]
        return self._finish(Plan(controls=controls, states=states, status=status, solve_ms=_ms(t0), slack=slack,
                                 fallback=True, target_lane=target, fallback_mode="brake"))

    def _harm(self, states: np.ndarray, scene: Scene) -> tuple[int, float]:
        """How a plan's states [N+1, 4] meet the selected samples, smaller is better: (-(steps before the
        first overlap), that overlap's depth in the ellipse measure); (-N, 0) when clear of every sample.
        A later first contact leaves the next plans more time; contact is never a pass-through, so the
        depth counts only where it begins."""
        h = clearance(states[1:], scene.centers, scene.trig, scene.axes, self.disc_offsets)
        hit = np.flatnonzero(h < 0.0)
        return (-len(h), 0.0) if hit.size == 0 else (-int(hit[0]), float(-h[hit[0]]))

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


def _cut_through(state: np.ndarray, scene: Scene, offsets: np.ndarray, dt: float) -> bool:
    """True when a sample already covers where the ego is one step on (at its speed and heading): no
    control moves the ego far enough in one step, so no plan can clear it (an infeasible start)."""
    if scene.centers.shape[0] == 0:
        return False
    step = state[:2] + dt * state[3] * np.array([np.cos(state[2]), np.sin(state[2])])
    pose = np.array([[step[0], step[1], state[2], state[3]]])
    first = (scene.trig[0][:, :, :1], scene.trig[1][:, :, :1])  # the samples one step on
    return bool(clearance(pose, scene.centers[:, :, :1], first, scene.axes, offsets)[0] < 0.0)


def _clip(v: float, lo: float, hi: float) -> float:
    """min(max(v, lo), hi) for a float (np.clip costs ~5 us per scalar)."""
    return min(max(float(v), lo), hi)


def _ms(t0: float) -> float:
    """Milliseconds since t0."""
    return 1e3 * (time.perf_counter() - t0)
