"""Fallback plans when the MPC cannot be trusted: the previous plan shifted, or braking along the lane (as gently
as the situation allows; ``MPCPlanner._fallback`` picks the level)."""

from __future__ import annotations

import math

import numpy as np

from common.kinematics import hold_controls, pure_pursuit_steer

from .reference import Polyline


def shifted_controls(prev_controls: np.ndarray) -> np.ndarray:
    """The last plan's controls [N, 2] advanced one step (the last one held)."""
    return np.vstack([prev_controls[1:], prev_controls[-1:]])


def pure_pursuit(state: np.ndarray, line: Polyline | None, wheelbase: float, steer_bound: float,
                 s: float | None = None) -> float:
    """Steering angle that points the ego at a look-ahead point on the lane (0 without a lane).

    The point lies max(6 m, v * 1 s) ahead of the ego's arc length on the line; the steering is
    :func:`common.kinematics.pure_pursuit_steer`'s. ``s``: the state's arc length on the line
    when the caller tracks it (saves a projection).
    """
    if line is None:
        return 0.0
    x, y, yaw, v = (float(c) for c in state[:4])
    if s is None:
        s = float(line.project(np.array([x, y]))[0][0])
    tx, ty, _ = line.at_point(s + max(6.0, v))
    return pure_pursuit_steer((x, y, yaw), (tx, ty), wheelbase, steer_bound)


def advance_arc(line: Polyline, s: float, before, after) -> float:
    """Arc length after moving from point ``before`` to ``after`` (first order, along the tangent at s)."""
    yaw = line.at_point(s)[2]
    return s + (after[0] - before[0]) * math.cos(yaw) + (after[1] - before[1]) * math.sin(yaw)


BRAKE_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)  # of the hardest braking: from holding the speed to a full stop


def brake_levels(max_decel: float) -> list[float]:
    """The decelerations (m/s^2) the braking fallback tries, gentlest first."""
    return [f * max_decel for f in BRAKE_FRACTIONS]


class BrakePlans:
    """The braking plans of :func:`brake_levels` from one state along one lane, gentlest first, each rolled out
    once, when first asked (the blameless stop and the fallback of one plan look at the same ones)."""

    def __init__(self, state: np.ndarray, line: Polyline | None, n: int, dt: float, wheelbase: float,
                 max_decel: float, steer_bound: float):
        self._args = (state, line, n, dt, wheelbase, steer_bound)
        self.levels = brake_levels(max_decel)
        self._plans: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.levels)

    def __getitem__(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Controls [N, 2] and states [N+1, 4] of the i-th level (:func:`brake_plan`)."""
        if i not in self._plans:
            state, line, n, dt, wheelbase, steer_bound = self._args
            self._plans[i] = brake_plan(state, line, n, dt, wheelbase, self.levels[i], steer_bound)
        return self._plans[i]

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def brake_plan(state: np.ndarray, line: Polyline | None, n: int, dt: float, wheelbase: float,
               decel: float, steer_bound: float) -> tuple[np.ndarray, np.ndarray]:
    """Controls [N, 2] and states [N+1, 4] of braking at `decel` to a stop while following `line`."""
    states = [tuple(float(v) for v in state[:4])]  # plain floats: up to five of these run per fallback
    controls = []
    s_line = None if line is None else float(line.project(np.array(states[0][:2]))[0][0])
    for _ in range(n):
        s = states[-1]
        accel = -min(decel, s[3] / dt) if s[3] > 0 else 0.0  # stop at 0, never reverse
        controls.append((accel, pure_pursuit(s, line, wheelbase, steer_bound, s=s_line)))
        states.append(hold_controls(s, *controls[-1], dt, wheelbase))
        if line is not None:
            s_line = advance_arc(line, s_line, s, states[-1])
    return np.array(controls), np.array(states)
