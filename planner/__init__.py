"""CasADi nonlinear MPC ego planner that keeps clear of sampled predicted futures.

    from planner import MPCPlanner, PlannerConfig, EgoState, Reference, Obstacles
    plan = MPCPlanner(PlannerConfig(solver="fatrop")).plan(ego, reference, obstacles)
    accel, steer = plan.controls[0]

Bad input: ``make_config(**fields)`` / ``MPCPlanner(config)`` raise ``InputError`` on an unknown
field or a NaN, negative or out-of-range value; ``plan`` raises ``common.errors.InputError`` (one line naming the field) on
NaN/inf or wrong-shaped arrays; ``plan(..., sanitize=True)`` or ``sanitize_obstacles``
drop bad obstacles with a warning instead (loop use). Solver trouble never raises: the
Plan says ``fallback=True`` and why in ``status``.
"""

from .mpc import MPCPlanner
from .obstacles import sanitize_obstacles, validate_obstacles
from .types import EgoState, Obstacles, Plan, PlannerConfig, Reference, check_config, make_config

__all__ = ["EgoState", "MPCPlanner", "Obstacles", "Plan", "PlannerConfig", "Reference", "check_config",
           "make_config", "sanitize_obstacles", "validate_obstacles"]
