"""Fallback plans when the MPC cannot be trusted: the previous plan shifted, or braking along the lane (as gently
as the situation allows), or the least harmful plan when nothing is clear (:func:`fallback_plan` picks).

The braking plans (:class:`BrakePlans`) and pure pursuit are also the blameless stop's and the roll-out
guess's. Imported by :mod:`planner.mpc`, :mod:`planner.policy` and :mod:`planner.problem`.
"""

from __future__ import annotations

import math

import numpy as np

from common.kinematics import hold_controls, pure_pursuit_steer, simulate

from .config import PlannerConfig
from .obstacles import clearance
from .reference import Polyline
from .solve import Candidate, Scene
from .types import Plan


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


def harm(states: np.ndarray, scene: Scene, offsets: np.ndarray) -> tuple[int, float]:
    """How a plan's states [N+1, 4] meet the selected samples, smaller is better: (-(steps before the
    first overlap), that overlap's depth in the ellipse measure); (-N, 0) when clear of every sample.
    A later first contact leaves the next plans more time; contact is never a pass-through, so the
    depth counts only where it begins."""
    h = clearance(states[1:], scene.centers, scene.trig, scene.axes, offsets)
    hit = np.flatnonzero(h < 0.0)
    return (-len(h), 0.0) if hit.size == 0 else (-int(hit[0]), float(-h[hit[0]]))


def fallback_plan(cfg: PlannerConfig, status: str, ego: np.ndarray, scene: Scene, offsets: np.ndarray,
                  last: Plan | None, target: int, slack: float, soft: list[Candidate], brakes: BrakePlans) -> Plan:
    """No candidate clears every sample (``status`` says why; ``brakes``: the braking plans along the ego's
    lane; ``target``: the lane a braking plan tracks; ``solve_ms`` is left 0 for the caller). In this order:

    1. the ``last`` plan shifted, when it is still clear of every sample (``previous``);
    2. the gentlest of the braking plans along the lane (:func:`brake_levels`: from holding the speed
       to ``brake_decel``) that is clear of every sample, the followers' included (``brake``): it brakes
       no harder than the situation needs, and not into the traffic behind when a gentler stop is clear;
    3. nothing is clear: the least harmful (:func:`harm`: the latest first overlap, then the shallowest)
       of the braking plans and the MPC's own dynamically exact ``soft`` candidates. An MPC plan wins
       ties and is returned as a plan, not a fallback: status ``soft``.
    """
    clear = (-cfg.horizon, 0.0)
    if last is not None:
        controls = shifted_controls(last.controls)
        states = simulate(ego, controls, cfg.dt, cfg.wheelbase)
        if harm(states, scene, offsets) == clear:
            return Plan(controls=controls, states=states, status=status, solve_ms=0.0, slack=slack, fallback=True,
                        target_lane=last.target_lane, fallback_mode="previous")
    harms = []
    for _, states in brakes:  # gentlest first: the first clear one is the pick
        harms.append(harm(states, scene, offsets))
        if harms[-1] == clear:
            break
    pick = harms.index(clear) if clear in harms else min(range(len(harms)), key=harms.__getitem__)
    if harms[pick] != clear and soft:
        h, _, c = min((harm(c.z[:, :4], scene, offsets), i, c) for i, c in enumerate(soft))
        if h <= harms[pick]:
            return Plan(controls=c.z[1:, 4:6].copy(), states=c.z[:, :4].copy(), status="soft", solve_ms=0.0,
                        slack=c.slack, fallback=False, target_lane=c.lane, cost=c.cost)
    controls, states = brakes[pick]
    return Plan(controls=controls, states=states, status=status, solve_ms=0.0, slack=slack, fallback=True,
                target_lane=target, fallback_mode="brake")
