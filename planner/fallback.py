"""Fallback plans when the MPC cannot be trusted: the previous plan shifted, or hard braking along the lane."""

from __future__ import annotations

import numpy as np

from . import bicycle
from .reference import Polyline


def shifted_controls(prev_controls: np.ndarray) -> np.ndarray:
    """The last plan's controls [N, 2] advanced one step (the last one held)."""
    return np.vstack([prev_controls[1:], prev_controls[-1:]])


def pure_pursuit(state: np.ndarray, line: Polyline | None, wheelbase: float, steer_bound: float) -> float:
    """Steering angle that points the ego at a look-ahead point on the lane (0 without a lane)."""
    if line is None:
        return 0.0
    s, _ = line.project(state[:2])
    look = max(6.0, 1.0 * state[3])
    target, _ = line.at(s + look)
    dx, dy = target[0] - state[:2]
    alpha = np.arctan2(dy, dx) - state[2]
    curvature = 2.0 * np.sin(alpha) / max(np.hypot(dx, dy), 1e-3)
    # highway-env's bicycle: yaw rate = v sin(beta) / (wb/2), beta = atan(tan(steer)/2)
    beta = np.arcsin(np.clip(curvature * 0.5 * wheelbase, -1.0, 1.0))
    return float(np.clip(np.arctan(2.0 * np.tan(beta)), -steer_bound, steer_bound))


def brake_plan(state: np.ndarray, line: Polyline | None, n: int, dt: float, wheelbase: float,
               decel: float, steer_bound: float) -> tuple[np.ndarray, np.ndarray]:
    """Controls [N, 2] and states [N+1, 4] of braking at `decel` to a stop while following `line`."""
    states = [np.asarray(state, dtype=float)]
    controls = []
    for _ in range(n):
        s = states[-1]
        accel = -min(decel, s[3] / dt) if s[3] > 0 else 0.0  # stop at 0, never reverse
        u = np.array([accel, pure_pursuit(s, line, wheelbase, steer_bound)])
        controls.append(u)
        states.append(bicycle.simulate(s, u[None], dt, wheelbase)[-1])
    return np.array(controls), np.array(states)
