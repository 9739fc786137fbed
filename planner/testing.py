"""Test helpers (tests and benchmarks only, never used by the planner itself): synthetic roads, a
Reference on them, a closed-loop roll-out, a car ahead, no obstacles, and exact footprint distances."""

from __future__ import annotations

import numpy as np

from common.geometry import box_distance
from common.kinematics import simulate

from .types import EgoState, Obstacles, Reference


def straight_road(n_lanes: int = 3, width: float = 4.0, length: float = 600.0) -> np.ndarray:
    """Lanes [L, P, 2] along +x at y = 0, 4, 8 (right to left), a point every 5 m."""
    xs = np.arange(-50.0, length, 5.0)
    return np.stack([np.column_stack([xs, np.full_like(xs, i * width)]) for i in range(n_lanes)])


def arc_road(radius: float = 80.0, width: float = 4.0, n_lanes: int = 2) -> np.ndarray:
    """Lanes [L, P, 2] on concentric left-turning arcs centred at (0, radius), starting along +x at the origin."""
    lanes = []
    for i in range(n_lanes):
        r = radius - i * width  # the left lane is the inner one
        s = np.arange(-30.0, 1.4 * np.pi * radius, 5.0)
        th = s / radius
        lanes.append(np.column_stack([r * np.sin(th), radius - r * np.cos(th)]))
    return np.stack(lanes)


def footprint_distance(pose_a, size_a, pose_b, size_b) -> float:
    """Euclidean distance between two oriented rectangles at (x, y, yaw) with (length, width); 0 when they overlap."""
    return box_distance((*np.asarray(pose_a, float)[:3], *np.asarray(size_a, float)),
                        (*np.asarray(pose_b, float)[:3], *np.asarray(size_b, float)))


def reference(lanes: np.ndarray, ego_lane: int, desired: float = 25.0, limit: float = 30.0) -> Reference:
    """A Reference with every lane drivable and 4 m wide."""
    return Reference(lanes, np.full(len(lanes), 4.0), ego_lane, desired, limit, np.ones(len(lanes), np.int8))


def closed_loop(planner, state: np.ndarray, ref_fn, obstacles_fn, steps: int, dt: float = 0.2):
    """Run plan -> first control -> bicycle for `steps`; returns states [steps+1, 4] and the plans."""
    states, plans = [np.asarray(state, float)], []
    for i in range(steps):
        s = states[-1]
        plan = planner.plan(EgoState(*s), ref_fn(s), obstacles_fn(i * dt))
        plans.append(plan)
        states.append(simulate(s, plan.controls[:1], dt, planner.cfg.wheelbase)[-1])
    return np.array(states), plans


def car_ahead(x0: float, v: float, lane_y: float, k: int = 3):
    """``obstacles(t0) -> Obstacles``: one car driving at v along y = lane_y from x0, its K samples spread
    +-10 % in speed (12 steps at 2 Hz)."""
    def obstacles(t0: float) -> Obstacles:
        t = t0 + 0.5 * np.arange(1, 13)
        c = np.zeros((1, k, 12, 2))
        for j, f in enumerate(np.linspace(-1.0, 1.0, k)):
            c[0, j, :, 0] = x0 + v * (1.0 + 0.1 * f) * t
            c[0, j, :, 1] = lane_y
        return Obstacles(c, np.array([[5.0, 2.0]]), None, 0.5)
    return obstacles


def no_obstacles() -> Obstacles:
    """An empty obstacle set (K = 1, 12 steps at 2 Hz)."""
    return Obstacles.empty()
