"""The planner's data contract: ego state, lane reference, predicted obstacles, the plan, the config and its check.

Arrays are the simulator observation's (see ``sim``): lanes ``[L, P, 2]`` world-frame
centrelines ordered right-to-left, ``lane_widths`` ``[L]``, ``lane_mask`` ``[L]``.
Obstacles are the predictor's futures, ``[M, K, T, 2]`` at times ``dt .. T*dt`` after now.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from common.checks import COORD_LIMIT, SPEED_LIMIT, number
from common.errors import InputError

# bumped whenever a change of the planner changes its plans: closed-loop episode fingerprints include
# it, so a resumed run never mixes episodes planned by two planners (1: before revisions were counted;
# 2: the Gauss-Newton SQP with exact QP multipliers; 3: ignore_standing_hits on by default; 4: lean_recheck
# on by default;
# 5: accept_early on by default; 6: w_road_slack_sq = 300, the corridor slack's own lighter weight;
# 7: qpsol = "riccati", the project's own QP solver in an SQP loop that follows sqpmethod's steps;
# 8: blameless_stop on by default)
REVISION = 8
SOLVERS = ("fatrop", "ipopt", "sqp")
HESSIANS = ("gauss-newton", "exact")


@dataclass
class EgoState:
    """The ego's pose and speed (x, y in m, yaw in rad CCW from +x, speed in m/s)."""

    x: float
    y: float
    yaw: float
    speed: float

    def as_array(self) -> np.ndarray:
        """[4] = x, y, yaw, speed; InputError unless they are finite numbers, the position within
        ``COORD_LIMIT`` of the origin, the yaw within 1000 rad and the speed in [-0.1, SPEED_LIMIT] m/s."""
        return np.array([number(self.x, "EgoState.x", -COORD_LIMIT, COORD_LIMIT),
                         number(self.y, "EgoState.y", -COORD_LIMIT, COORD_LIMIT),
                         number(self.yaw, "EgoState.yaw", -1e3, 1e3),
                         number(self.speed, "EgoState.speed", -0.1, SPEED_LIMIT)], dtype=float)


@dataclass
class Reference:
    """Lane centrelines around the ego and the speeds to drive at."""

    lanes: np.ndarray  # [L, P, 2] world, ordered right -> left, along the direction of travel
    widths: np.ndarray  # [L] m
    ego_lane: int  # index of the ego's current lane in `lanes`
    desired_speed: float  # m/s
    speed_limit: float  # m/s
    lane_mask: np.ndarray | None = None  # [L] 1 = drivable lane (None = all)


@dataclass
class Obstacles:
    """Predicted futures of the surrounding vehicles (K samples each)."""

    centers: np.ndarray  # [M, K, T, 2] world, at times dt, 2 dt, ..., T dt after now
    sizes: np.ndarray  # [M, 2] (length, width) m
    headings: np.ndarray | None = None  # [M, K, T] rad; None = from the motion (or the lane when still)
    dt: float = 0.5

    @classmethod
    def empty(cls, k: int = 1, t: int = 12, dt: float = 0.5) -> Obstacles:
        """No surrounding vehicles."""
        return cls(np.zeros((0, k, t, 2)), np.zeros((0, 2)), None, dt)


PLAN_STATUSES = ("ok", "soft", "stop")  # Plan.status of the MPC's own plans; any other status is a fallback's cause


@dataclass(kw_only=True)
class Plan:
    """One MPC result (or a fallback): controls to apply and the predicted ego states (built by keyword)."""

    controls: np.ndarray  # [N, 2] (acceleration m/s^2, steering rad) applied over each step
    states: np.ndarray  # [N+1, 4] (x, y, yaw, v), states[0] = the current state
    # "ok" | "soft" (an MPC plan that could not clear every sample, the least harmful) | "stop" (an MPC plan
    # that stops where the samples that reach it do so only while it stands: ``blameless_stop``) or, with
    # fallback = True, the cause: "solver_failed" | "slack_violation" | "time_budget" | "infeasible_start"
    status: str
    solve_ms: float  # wall time of the whole plan() call (all candidate lanes)
    slack: float  # max slack of the chosen solution (0 = every constraint met)
    fallback: bool  # True when the controls are not a fresh MPC solution
    target_lane: int  # index into Reference.lanes the plan tracks
    fallback_mode: str = ""  # "" | "previous" (shifted last plan) | "brake" (hard braking along the lane)
    cost: float = float("nan")  # objective of the chosen solution


@dataclass
class PlannerConfig:
    """Every knob of the MPC; defaults suit highway-env / SUMO cars (5 m x 2 m)."""

    horizon: int = 20  # N steps
    dt: float = 0.2  # s per step
    solver: str = "sqp"  # "sqp" (an SQP over QPs, real-time iterations) | "ipopt" | "fatrop"
    # QP solver for "sqp": "riccati" (the default since revision 7) is planner/ocp_qp.c, a stage-wise
    # interior-point method compiled once per machine, in planner.sqp's loop (sqpmethod's steps); any other
    # name is a CasADi conic inside CasADi's sqpmethod: hpipm (told the stage structure; revision 6), qrqp, ...
    qpsol: str = "riccati"
    # "sqp": the QPs' Hessian. "gauss-newton" = 2 J^T J of the cost's residuals (convex QPs);
    # "exact" = CasADi's Lagrangian Hessian (indefinite where a collision row is active)
    hessian: str = "gauss-newton"
    max_obstacles: int = 8  # M slots (padding deactivates unused ones)
    samples: int = 5  # K samples per obstacle (fewer are repeated, more are an InputError)
    ego_length: float = 5.0
    ego_width: float = 2.0
    wheelbase: float = 5.0  # highway-env bicycle: rear axle to centre = wheelbase / 2
    ego_discs: int = 3  # covering discs along the ego body
    margin: float = 0.5  # m kept between the ego's and every obstacle's footprint
    # constraint slots per step, filled with the (obstacle, sample) pairs nearest the expected ego
    # path; the solution is then checked against every sample and re-solved with the violators
    constraint_slots: int = 6  # profiled: 16 slots x 3 discs made IPOPT's KKT solves dominate
    # one row per slot: a soft-min over the ego discs (a lower bound of the exact minimum, so >= 0
    # still clears every disc; conservative by <= log(discs)/beta); 0 = one row per disc
    softmin_beta: float = 10.0
    accel_bounds: tuple[float, float] = (-6.0, 3.0)  # m/s^2
    steer_bound: float = 0.4  # rad
    jerk_bound: float = 8.0  # m/s^3
    steer_rate_bound: float = 0.5  # rad/s
    brake_decel: float = 6.0  # m/s^2 of the braking fallback
    # the cost's desired speed behind a leader: the speed at which the gap to the nearest sample ahead
    # would be headway_gap + headway_s x speed (the constraints alone let the ego tailgate); 0 = off
    headway_s: float = 1.0
    headway_gap: float = 2.0  # m
    # cost weights (per step)
    w_lateral: float = 0.3
    w_heading: float = 4.0
    w_speed: float = 0.5
    w_accel: float = 0.1
    w_steer: float = 5.0
    w_jerk: float = 0.05
    w_steer_rate: float = 20.0
    w_lat_jerk: float = 0.02
    w_slack: float = 1e3  # linear (exact) penalty
    w_slack_sq: float = 1e4
    # the corridor slack's quadratic weight (None: w_slack_sq). A corridor violation can be metres (a neighbour
    # lane's guess), a collision one at most about 1: at 1e4 such QPs are ill-conditioned and HPIPM stops
    # unconverged (revision 6; README, the corridor slack weight)
    w_road_slack_sq: float | None = 300.0
    slack_tol: float = 0.02  # a solution with larger slack is a violation -> fallback
    # wall-clock budget of one plan() call; over it -> fallback "time_budget". Off by default: on a
    # shared machine wall time is not reproducible, so closed-loop results would depend on the load
    time_budget_ms: float | None = None
    lane_change: bool = True  # also plan for the adjacent lanes
    lane_hysteresis: float = 0.15  # a new lane must be this fraction cheaper than the current target
    lane_switch_cost: float = 2.0  # added to the cost of every lane but the committed target
    # the adjacent lanes are solved on every n-th call only (and whenever the committed lane is not
    # feasible): most calls then solve one NLP instead of three; 1 = every lane on every call
    lane_recheck_every: int = 3
    # while the ego stands (< 0.5 m/s), drop the steps at which a sample would hit it where it stands
    # (its fault, not the ego's; off, as before revision 3: those plans are infeasible and fall back to
    # braking in place; a moving ego keeps every constraint either way)
    ignore_standing_hits: bool = True
    # when no lane has a clear plan: stop in the ego's lane where every sample that reaches the ego does so only
    # once it stands (a standing ego is never at fault), planned by the MPC against every other sample
    # (MPCPlanner._blameless_stop; a plan of status "stop", not a fallback; off, as before revision 8: the
    # least harmful of the brakes and the MPC's plans, or a fallback). Standing, ignore_standing_hits lets the
    # ego drive off again (without it, the stop would be blameless on every call)
    blameless_stop: bool = True
    max_iter: int = 60
    tol: float = 1e-3
    # sqp: SQP iterations per warm-started solve (real-time iterations), for a warm iterate whose
    # controls do not yet give a clear plan, and per solve from scratch; an unconverged iterate is
    # judged by its controls rolled out through the model (the plan is then exact), and checked
    # against every sample as any solution, and one close to feasible is continued on the next plan;
    # max_iter does not apply to sqp
    sqp_iter: int = 1
    sqp_retry_iter: int = 2
    sqp_max_iter: int = 8
    # a warm-started solve that finds no clear plan is solved once more from scratch (the roll-out guess)
    cold_rescue: bool = True
    # a lane solved once another lane already has a plan (a recheck) gets its warm-started iteration only,
    # no retry, and without a warm start sqp_retry_iter iterations from the roll-out guess, not sqp_max_iter:
    # an unfinished iterate is continued on the next recheck (off, as before revision 4: every lane gets the
    # full effort)
    lean_recheck: bool = True
    # sqp: a retry or a solve from scratch stops at the first iterate whose controls, rolled out, clear every
    # sample (:class:`planner.nlp.EarlyStop`), as a real-time iterate is judged, instead of iterating on to
    # convergence or the limit; it is refined on the next call (off, as before revision 5)
    accept_early: bool = True
    # sqp: iterations of the rescue from scratch after a warm start that finds no clear plan (cold_rescue), at most
    # sqp_max_iter. With accept_early a rescue that succeeds mostly stops after one or two; 4 shortens the ones that
    # fail, but in closed loop it fell back more (2.5 % of plans against 2.0 % in 330 paired episodes), at no
    # shorter tail, so the default is the full sqp_max_iter
    sqp_rescue_iter: int = 8
    # the NLP's functions compiled to machine code once per machine and problem structure, cached on disk
    # (planner.compiled): ~20 % less solve time, identical plans; the first planner of a structure waits
    # about a minute for the compiler. PREFCVAE_JIT=0 in the environment turns it off (the tests do)
    jit: bool = True
    solver_options: dict = field(default_factory=dict)  # merged into the solver's own options


_COUNTS = {"horizon": 1, "max_obstacles": 1, "samples": 1, "ego_discs": 1, "constraint_slots": 1,
           "lane_recheck_every": 1, "max_iter": 1, "sqp_iter": 1, "sqp_retry_iter": 0, "sqp_max_iter": 1,
           "sqp_rescue_iter": 1}
_POSITIVE = ("dt", "ego_length", "ego_width", "wheelbase", "steer_bound", "jerk_bound", "steer_rate_bound",
             "brake_decel", "slack_tol", "tol")
_NON_NEGATIVE = ("margin", "headway_s", "headway_gap", "softmin_beta", "w_lateral", "w_heading", "w_speed", "w_accel", "w_steer", "w_jerk",
                 "w_steer_rate", "w_lat_jerk", "w_slack", "w_slack_sq", "lane_hysteresis", "lane_switch_cost")


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"PlannerConfig.{name}: expected a number, got {value!r}")
    if not np.isfinite(value):
        raise InputError(f"PlannerConfig.{name}: must be finite, got {value}")
    return float(value)


def check_config(cfg: PlannerConfig) -> None:
    """InputError on impossible settings (one line naming the field): types, NaN/inf, signs, ranges."""
    if cfg.solver not in SOLVERS:
        raise InputError(f"PlannerConfig.solver: expected one of {', '.join(SOLVERS)}, got {cfg.solver!r}")
    if cfg.hessian not in HESSIANS:
        raise InputError(f"PlannerConfig.hessian: expected one of {', '.join(HESSIANS)}, got {cfg.hessian!r}")
    for name, low in _COUNTS.items():
        v = getattr(cfg, name)
        if _number(name, v) != int(v) or int(v) < low:
            raise InputError(f"PlannerConfig.{name}: must be an integer >= {low}, got {v}")
    for name in _POSITIVE:
        if not _number(name, getattr(cfg, name)) > 0:
            raise InputError(f"PlannerConfig.{name}: must be > 0, got {getattr(cfg, name)}")
    for name in _NON_NEGATIVE:
        if not _number(name, getattr(cfg, name)) >= 0:
            raise InputError(f"PlannerConfig.{name}: must be >= 0, got {getattr(cfg, name)}")
    bounds = cfg.accel_bounds
    if (not isinstance(bounds, (tuple, list)) or len(bounds) != 2
            or not _number("accel_bounds", bounds[0]) < 0 < _number("accel_bounds", bounds[1])):
        raise InputError(f"PlannerConfig.accel_bounds: expected (min < 0, max > 0), got {bounds!r}")
    if cfg.w_road_slack_sq is not None and not _number("w_road_slack_sq", cfg.w_road_slack_sq) >= 0:
        raise InputError(f"PlannerConfig.w_road_slack_sq: must be >= 0 or None, got {cfg.w_road_slack_sq}")
    if cfg.qpsol == "riccati" and cfg.hessian != "gauss-newton":
        raise InputError(f"PlannerConfig.hessian: qpsol 'riccati' takes the Gauss-Newton Hessian only, got "
                         f"{cfg.hessian!r} (qpsol='hpipm' runs it in sqpmethod)")
    if cfg.time_budget_ms is not None and not _number("time_budget_ms", cfg.time_budget_ms) > 0:
        raise InputError(f"PlannerConfig.time_budget_ms: must be > 0 or None, got {cfg.time_budget_ms}")
    if not isinstance(cfg.solver_options, dict):
        raise InputError(f"PlannerConfig.solver_options: expected a dict, got {cfg.solver_options!r}")


def make_config(**options) -> PlannerConfig:
    """A checked PlannerConfig from field values (InputError naming an unknown or bad field)."""
    known = [f.name for f in fields(PlannerConfig)]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise InputError(f"PlannerConfig: unknown field(s) {', '.join(unknown)} (known: {', '.join(known)})")
    if isinstance(options.get("accel_bounds"), list):
        options["accel_bounds"] = tuple(options["accel_bounds"])
    cfg = PlannerConfig(**options)
    check_config(cfg)
    return cfg
