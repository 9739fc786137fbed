"""Synthetic roads, a closed-loop roll-out and exact footprint distances (tests and benchmarks)."""

from __future__ import annotations

import numpy as np

from .bicycle import simulate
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


def corners(pose: np.ndarray, size: np.ndarray) -> np.ndarray:
    """[4, 2] corners of a rectangle at (x, y, yaw) with (length, width)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    hl, hw = 0.5 * size[0], 0.5 * size[1]
    local = np.array([[hl, hw], [hl, -hw], [-hl, -hw], [-hl, hw]])
    return pose[:2] + local @ np.array([[c, s], [-s, c]])


def _separated(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return True
    return False


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = np.clip(np.dot(p - a, b - a) / max(np.dot(b - a, b - a), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def footprint_distance(pose_a, size_a, pose_b, size_b) -> float:
    """Euclidean distance between two oriented rectangles (0 when they overlap)."""
    a, b = corners(np.asarray(pose_a, float), np.asarray(size_a, float)), corners(np.asarray(pose_b, float),
                                                                                  np.asarray(size_b, float))
    if not _separated(a, b):
        return 0.0
    d = [_point_segment(p, q[i], q[(i + 1) % 4]) for p, q in ((x, b) for x in a) for i in range(4)]
    d += [_point_segment(p, q[i], q[(i + 1) % 4]) for p, q in ((x, a) for x in b) for i in range(4)]
    return min(d)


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


def no_obstacles() -> Obstacles:
    """An empty obstacle set (K = 1, 12 steps at 2 Hz)."""
    return Obstacles.empty()
