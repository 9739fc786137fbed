"""The planner's data contract: ego state, lane reference, predicted obstacles, the plan (the config: ``planner.config``).

Arrays are the simulator observation's (see ``sim``): lanes ``[L, P, 2]`` world-frame
centrelines ordered right-to-left, ``lane_widths`` ``[L]``, ``lane_mask`` ``[L]``.
Obstacles are the predictor's futures, ``[M, K, T, 2]`` at times ``dt .. T*dt`` after now.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.checks import COORD_LIMIT, SPEED_LIMIT, number

# bumped whenever a change of the planner changes its plans: closed-loop episode fingerprints include it, so a
# resumed run never mixes episodes planned by two planners
REVISION = 8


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
