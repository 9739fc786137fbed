"""The planner's configuration: every field's default, unit, meaning and check, written once.

:class:`PlannerConfig` is flat (``cfg.horizon``, ``PlannerConfig(samples=5)``) and sectioned as the
planner is split:

- ``problem``: the optimal-control problem (:mod:`planner.nlp`, :mod:`planner.problem`): horizon,
  vehicle, bounds, obstacle constraints, cost weights;
- ``solver``: how it is solved (:mod:`planner.strategy`, :mod:`planner.solve`, :mod:`planner.sqp`):
  the solver, its iterations, warm starts, retries, rescue, early stops, compiled functions;
- ``policy``: how the ego drives (:mod:`planner.mpc`, :mod:`planner.policy`): lane choice, headway,
  stop, fallback, the time budget.

Each field is declared by :func:`_knob` with its group, unit, meaning and check; :func:`check_config`,
:func:`make_config`, :func:`parse_planner_options` and :func:`config_reference` read those declarations,
so a default or a check lives in one place.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

import numpy as np

from common.cli import parse_assignments
from common.errors import InputError

SOLVERS = ("fatrop", "ipopt", "sqp")
HESSIANS = ("gauss-newton", "exact")
GROUPS = ("problem", "solver", "policy")


# ---------------------------------------------------------------- checks (one per kind of field)

def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"PlannerConfig.{name}: expected a number, got {value!r}")
    if not np.isfinite(value):
        raise InputError(f"PlannerConfig.{name}: must be finite, got {value}")
    return float(value)


@dataclass(frozen=True)
class Check:
    """What values a field takes: ``kind`` is count (an integer >= ``low``), positive, non_negative,
    choice (one of ``choices``), flag (a bool), text (a str), accel_bounds (min < 0 < max) or mapping (a
    dict); ``optional``: None is allowed as well."""

    kind: str
    low: int = 0
    choices: tuple[str, ...] = ()
    optional: bool = False

    def __call__(self, name: str, v) -> None:
        """InputError (one line naming the field) unless ``v`` is allowed."""
        if v is None and self.optional:
            return
        bad = f"PlannerConfig.{name}: must be {self.allowed}, got {v}"
        if self.kind == "count":
            if _number(name, v) != int(v) or int(v) < self.low:
                raise InputError(bad)
        elif self.kind in ("positive", "non_negative"):
            x = _number(name, v)
            if not (x > 0 if self.kind == "positive" else x >= 0):
                raise InputError(bad)
        elif self.kind == "choice":
            if v not in self.choices:
                raise InputError(f"PlannerConfig.{name}: expected one of {', '.join(self.choices)}, got {v!r}")
        elif self.kind == "flag":
            if not isinstance(v, (bool, np.bool_)):
                raise InputError(f"PlannerConfig.{name}: expected true or false, got {v!r}")
        elif self.kind == "text":
            if not isinstance(v, str) or not v:
                raise InputError(f"PlannerConfig.{name}: expected a name, got {v!r}")
        elif self.kind == "accel_bounds":
            if (not isinstance(v, (tuple, list)) or len(v) != 2
                    or not _number(name, v[0]) < 0 < _number(name, v[1])):
                raise InputError(f"PlannerConfig.{name}: expected (min < 0, max > 0), got {v!r}")
        elif self.kind == "mapping":
            if not isinstance(v, dict):
                raise InputError(f"PlannerConfig.{name}: expected a dict, got {v!r}")
        else:
            raise ValueError(f"unknown check kind {self.kind!r}")

    @property
    def allowed(self) -> str:
        """The allowed values in words (the reference table's and the error messages')."""
        text = {"count": f"an integer >= {self.low}", "positive": "> 0", "non_negative": ">= 0",
                "choice": "one of " + ", ".join(self.choices), "flag": "true or false", "text": "a name",
                "accel_bounds": "(min < 0, max > 0)", "mapping": "a dict"}[self.kind]
        return f"{text} or None" if self.optional else text


COUNT, COUNT0 = Check("count", 1), Check("count", 0)
POSITIVE, NON_NEGATIVE = Check("positive"), Check("non_negative")
FLAG, TEXT = Check("flag"), Check("text")


def _knob(default, group: str, unit: str, meaning: str, check: Check, factory=None):
    """A PlannerConfig field: its default (or ``factory``), group, unit ("" when it has none), meaning and
    reason (one text), and check."""
    meta = {"group": group, "unit": unit, "meaning": meaning, "check": check}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


P, S, D = "problem", "solver", "policy"


@dataclass
class PlannerConfig:
    """Every knob of the MPC; defaults suit highway-env / SUMO cars (5 m x 2 m). Sectioned as the planner is
    split (see the module docstring); each field's meaning, unit and check are its declaration's."""

    # ---------------------------------------------------------------- problem: the optimal-control problem
    horizon: int = _knob(20, P, "steps", "N, the steps planned ahead (4 s at dt = 0.2 s)", COUNT)
    dt: float = _knob(0.2, P, "s", "length of one step; the loop applies one step per plan", POSITIVE)
    max_obstacles: int = _knob(8, P, "vehicles", "M, the nearest obstacles constrained; unused slots are "
                               "switched off", COUNT)
    samples: int = _knob(5, P, "samples", "K, the predicted samples per obstacle; fewer given are repeated, "
                         "more are an InputError (every sample must be constrained)", COUNT)
    ego_length: float = _knob(5.0, P, "m", "the ego's body length (highway-env / SUMO cars)", POSITIVE)
    ego_width: float = _knob(2.0, P, "m", "the ego's body width", POSITIVE)
    wheelbase: float = _knob(5.0, P, "m", "the kinematic bicycle's wheelbase; the rear axle sits wheelbase / 2 "
                             "behind the centre (highway-env's model)", POSITIVE)
    ego_discs: int = _knob(3, P, "discs", "discs along the ego's body that cover it in the collision rows",
                           COUNT)
    margin: float = _knob(0.5, P, "m", "distance kept between the ego's and every obstacle's footprint, for "
                          "the prediction's and the model's errors", NON_NEGATIVE)
    constraint_slots: int = _knob(6, P, "slots", "collision rows per step, filled with the (obstacle, sample) "
                                  "pairs nearest the expected ego path; the solution is then checked against "
                                  "every sample and solved again with the violators in the slots. More slots "
                                  "make the QPs' factorisations the larger cost", COUNT)
    softmin_beta: float = _knob(10.0, P, "1", "one row per slot as a soft minimum over the ego's discs (a lower "
                                "bound of the exact minimum, so >= 0 still clears every disc, conservative "
                                "by at most log(discs) / beta); 0 = one row per disc", NON_NEGATIVE)
    accel_bounds: tuple[float, float] = _knob((-6.0, 3.0), P, "m/s^2", "the acceleration's (min, max): "
                                              "hard braking, a car's moderate acceleration",
                                              Check("accel_bounds"))
    steer_bound: float = _knob(0.4, P, "rad", "the steering angle's bound (either side)", POSITIVE)
    jerk_bound: float = _knob(8.0, P, "m/s^3", "the acceleration's rate bound, for comfort and for controls "
                              "a car can follow", POSITIVE)
    steer_rate_bound: float = _knob(0.5, P, "rad/s", "the steering angle's rate bound", POSITIVE)
    w_lateral: float = _knob(0.3, P, "1/m^2", "cost weight per step of the lateral offset from the target "
                             "lane's centreline", NON_NEGATIVE)
    w_heading: float = _knob(4.0, P, "1", "cost weight per step of the heading error (on 2 (1 - cos error))",
                             NON_NEGATIVE)
    w_speed: float = _knob(0.5, P, "s^2/m^2", "cost weight per step of the speed error from the desired "
                           "speed; also the price of a lane's slower headway speed when lanes are compared",
                           NON_NEGATIVE)
    w_accel: float = _knob(0.1, P, "s^4/m^2", "cost weight per step of the acceleration", NON_NEGATIVE)
    w_steer: float = _knob(5.0, P, "1/rad^2", "cost weight per step of the steering angle", NON_NEGATIVE)
    w_jerk: float = _knob(0.05, P, "s^6/m^2", "cost weight per step of the jerk", NON_NEGATIVE)
    w_steer_rate: float = _knob(20.0, P, "s^2/rad^2", "cost weight per step of the steering rate",
                                NON_NEGATIVE)
    w_lat_jerk: float = _knob(0.02, P, "s^6/m^2", "cost weight per step of the lateral jerk (d/dt of v^2 "
                              "sin(beta) / l_r)", NON_NEGATIVE)
    w_slack: float = _knob(1e3, P, "1", "linear weight per step of the collision and corridor slacks: an "
                           "exact penalty, so a plan that can meet the rows meets them", NON_NEGATIVE)
    w_slack_sq: float = _knob(1e4, P, "1", "quadratic weight per step of the collision slack", NON_NEGATIVE)
    w_road_slack_sq: float | None = _knob(300.0, P, "1/m^2", "quadratic weight per step of the corridor slack "
                                          "(None: w_slack_sq). A corridor violation can be metres (a guess "
                                          "in a neighbouring lane), a collision one at most about 1: at "
                                          "w_slack_sq such QPs are ill-conditioned and stop unconverged",
                                          Check("non_negative", optional=True))
    slack_tol: float = _knob(0.02, P, "1", "the largest slack (ellipse measure or m) a solution may keep and "
                             "count as clear of every row; a larger one is a violation", POSITIVE)

    # ---------------------------------------------------------------- solver: how the problem is solved
    solver: str = _knob("sqp", S, "", "the NLP solver: sqp (SQP over QPs, real-time iterations), ipopt or "
                        "fatrop", Check("choice", choices=SOLVERS))
    qpsol: str = _knob("riccati", S, "", "sqp's QP solver: riccati (planner/ocp_qp.c, a stage-wise "
                       "interior-point method compiled for this CPU, in planner.sqp's loop, which follows "
                       "CasADi's sqpmethod step for step; hpipm where it cannot be compiled); any other "
                       "name is a CasADi conic inside sqpmethod (hpipm is told the stage structure; qrqp, "
                       "osqp, ...)", TEXT)
    hessian: str = _knob("gauss-newton", S, "", "sqp's QP Hessian: gauss-newton (2 J^T J of the cost's "
                         "residuals, convex QPs) or exact (CasADi's Lagrangian Hessian, indefinite where a "
                         "collision row is active; not with riccati)", Check("choice", choices=HESSIANS))
    max_iter: int = _knob(60, S, "iterations", "ipopt's and fatrop's iteration limit (not sqp's)", COUNT)
    tol: float = _knob(1e-3, S, "1", "the solvers' convergence tolerance (sqp: of the primal infeasibility; "
                       "ipopt, fatrop: their tol)", POSITIVE)
    sqp_iter: int = _knob(1, S, "iterations", "sqp: iterations per warm-started solve (real-time "
                          "iterations); an unconverged iterate is judged by its controls rolled out "
                          "through the model, so the plan is dynamically exact", COUNT)
    sqp_retry_iter: int = _knob(2, S, "iterations", "sqp: more iterations for a warm iterate whose controls do "
                                "not yet give a clear plan (and, with lean_recheck, a recheck's solve from "
                                "scratch)", COUNT0)
    sqp_max_iter: int = _knob(8, S, "iterations", "sqp: iterations of a solve from scratch", COUNT)
    sqp_rescue_iter: int = _knob(8, S, "iterations", "sqp: iterations of the rescue from scratch (cold_rescue), "
                                 "at most sqp_max_iter; with accept_early a rescue that succeeds mostly stops "
                                 "after one or two, and fewer made the closed loop fall back more", COUNT)
    cold_rescue: bool = _knob(True, S, "", "a warm-started solve that finds no clear plan, while no lane has "
                              "one, is solved once more from the roll-out guess: a warm start can sit in a "
                              "local minimum on the wrong side of an obstacle", FLAG)
    lean_recheck: bool = _knob(True, S, "", "a lane solved once another lane already has a plan (a recheck) "
                               "gets its warm-started iteration only, no retry, and from scratch "
                               "sqp_retry_iter iterations, not sqp_max_iter; an unfinished iterate is "
                               "continued on the next recheck. Saves the time of lanes that are no "
                               "emergency", FLAG)
    accept_early: bool = _knob(True, S, "", "sqp: a retry or a solve from scratch stops at the first iterate "
                               "whose controls, rolled out, clear every row (planner.nlp.EarlyStop), as a "
                               "real-time iterate is judged, instead of iterating to convergence; it is "
                               "refined on the next call", FLAG)
    jit: bool = _knob(True, S, "", "the NLP's functions compiled to C once per machine and problem structure, "
                      "cached on disk (planner.compiled): about 20 % less solve time, the same plans; the "
                      "first planner of a structure waits for the compiler. PREFCVAE_JIT=0 in the "
                      "environment turns it off", FLAG)
    solver_options: dict = _knob(None, S, "", "merged into the solver's own options (two levels: a plugin's "
                                 "sub-dict is merged, not replaced)", Check("mapping"), factory=dict)

    # ---------------------------------------------------------------- policy: how the ego drives
    lane_change: bool = _knob(True, D, "", "also plan for the lanes beside the ego's and change lanes when "
                              "one is clearly cheaper", FLAG)
    lane_hysteresis: float = _knob(0.15, D, "1", "a lane must be this fraction cheaper than the committed "
                                   "target to switch to it, so that the ego does not weave", NON_NEGATIVE)
    lane_switch_cost: float = _knob(2.0, D, "1", "added to the cost of every lane but the committed target",
                                    NON_NEGATIVE)
    lane_recheck_every: int = _knob(3, D, "calls", "the lanes beside the committed one are solved every n-th "
                                    "call only (and whenever the committed lane has no clear plan): most "
                                    "calls solve one NLP instead of three; 1 = every lane on every call", COUNT)
    headway_s: float = _knob(1.0, D, "s", "the cost's desired speed behind a leader is the one at which the "
                             "gap to the nearest sample ahead would be headway_gap + headway_s x speed (the "
                             "collision rows alone let the ego tailgate, with no room for a leader that "
                             "brakes harder than predicted); 0 = off", NON_NEGATIVE)
    headway_gap: float = _knob(2.0, D, "m", "the standstill part of that gap", NON_NEGATIVE)
    brake_decel: float = _knob(6.0, D, "m/s^2", "the hardest deceleration of the braking fallback (it tries "
                               "gentler ones first)", POSITIVE)
    ignore_standing_hits: bool = _knob(True, D, "", "while the ego stands (< 0.5 m/s), the steps at which a "
                                       "sample would hit it where it stands are not constrained: a car that "
                                       "drives into a standing ego is at fault, and no plan that stays could "
                                       "avoid it (off: those plans are infeasible and fall back to braking in "
                                       "place); a moving ego keeps every row", FLAG)
    blameless_stop: bool = _knob(True, D, "", "when no lane has a clear plan: an MPC plan that stops in the "
                                 "ego's lane where every sample that reaches the ego does so only once it "
                                 "stands, planned against every other sample (status stop, not a fallback); "
                                 "off: the least harmful of the brakes and the MPC's plans, or a fallback",
                                 FLAG)
    time_budget_ms: float | None = _knob(None, D, "ms", "wall-clock budget of one plan() call; over it, the "
                                         "braking fallback (cause time_budget). None = no budget: wall time "
                                         "depends on the machine's load, so with a budget closed-loop "
                                         "results are not reproducible", Check("positive", optional=True))


def check_config(cfg: PlannerConfig) -> None:
    """InputError on impossible settings (one line naming the field): types, NaN/inf, signs, ranges."""
    for f in fields(PlannerConfig):
        f.metadata["check"](f.name, getattr(cfg, f.name))
    if cfg.qpsol == "riccati" and cfg.hessian != "gauss-newton":
        raise InputError(f"PlannerConfig.hessian: qpsol 'riccati' takes the Gauss-Newton Hessian only, got "
                         f"{cfg.hessian!r} (qpsol='hpipm' runs it in sqpmethod)")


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


def parse_planner_options(items: list[str]) -> dict:
    """``["name=value", ...]`` (value as JSON, else the text itself: ``solver=ipopt``) -> {name: value},
    every name a PlannerConfig field and every value allowed (InputError, one line naming the field or the
    item). A name given twice keeps its last value. The values stay as parsed (JSON types), ready for
    :func:`make_config`."""
    out = parse_assignments(
        items, lambda item: f"planner option {item!r}: expected NAME=VALUE (a PlannerConfig field, a JSON value)",
        strip=True)
    make_config(**out)
    return out


def config_reference() -> list[dict]:
    """One row per field, by group: group, name, type, default, unit, meaning and allowed (values), for the
    configuration reference table."""
    rows = []
    for f in fields(PlannerConfig):
        default = f.default_factory() if f.default is MISSING else f.default
        rows.append({"group": f.metadata["group"], "name": f.name, "type": str(f.type), "default": default,
                     "unit": f.metadata["unit"], "meaning": f.metadata["meaning"],
                     "allowed": f.metadata["check"].allowed})
    return sorted(rows, key=lambda r: GROUPS.index(r["group"]))
