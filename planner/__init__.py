"""CasADi nonlinear MPC ego planner that keeps clear of sampled predicted futures.

    from planner import MPCPlanner, PlannerConfig, EgoState, Reference, Obstacles
    plan = MPCPlanner(PlannerConfig(solver="fatrop")).plan(ego, reference, obstacles)
    accel, steer = plan.controls[0]

What lives here, in three parts and their data:

- the optimal-control problem: ``nlp`` (the NLP, stated once), ``problem`` (each call's scene,
  bounds, first guess), ``obstacles``, ``reference``;
- the solver strategy: ``strategy`` (warm starts, the second pass, the rescue), ``solve`` (one
  solve, its retry and verdict), ``backends`` (CasADi's solvers), ``sqp`` with ``ocp_qp.c`` (the
  riccati SQP), ``compiled`` (the C code compiled once per machine, under a lock);
- the driving policy: ``mpc`` (:class:`MPCPlanner`), ``policy`` (lane choice, the blameless stop),
  ``fallback`` (the plans when nothing is clear);
- ``types`` (the data contract), ``config`` (:class:`PlannerConfig`: every field's default, unit,
  meaning and check), ``testing`` (synthetic roads for tests and benchmarks only).

The package imports only ``common``; anything above it (``benchmarks``) may import it.

Bad input: ``make_config(**fields)`` / ``MPCPlanner(config)`` raise ``InputError`` on an unknown
field or a NaN, negative or out-of-range value (``parse_planner_options(["name=json", ...])`` for
command lines); ``plan`` raises ``common.errors.InputError`` (one line naming the field) on
NaN/inf or wrong-shaped arrays; ``plan(..., sanitize=True)`` or ``sanitize_obstacles``
drop bad obstacles with a warning instead (loop use). Solver trouble never raises: the
Plan says ``fallback=True`` and why in ``status``. ``solver_identity(cfg)`` (or
``MPCPlanner.solver_identity()``) names the solvers that really serve.
"""

from .config import PlannerConfig, check_config, config_reference, make_config, parse_planner_options
from .mpc import MPCPlanner
from .obstacles import sanitize_obstacles, validate_obstacles
from .strategy import solver_identity
from .types import EgoState, Obstacles, Plan, Reference

__all__ = ["EgoState", "MPCPlanner", "Obstacles", "Plan", "PlannerConfig", "Reference", "check_config",
           "config_reference", "make_config", "parse_planner_options", "sanitize_obstacles", "solver_identity",
           "validate_obstacles"]
