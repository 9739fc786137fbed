"""Vehicle boxes: corners, the overlap test that decides a collision, and the gap between two boxes.

A box is (x, y, yaw, length, width) about the vehicle's centre, yaw counter-clockwise from +x.
"""

from __future__ import annotations

import numpy as np

_UNIT_CORNERS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])  # front-left, clockwise


def box_corners(x: float, y: float, yaw: float, length: float, width: float) -> np.ndarray:
    """Corners [4, 2] of the box: front-left, front-right, rear-right, rear-left."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = _UNIT_CORNERS * [length / 2, width / 2]
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def rect_overlap(ego: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Separating-axis test of the ego box against N others: bool [N], True where they overlap.

    ego: [5] = x, y, yaw, length, width; others: [N, 5] in the same layout.
    """
    if len(others) == 0:
        return np.zeros(0, dtype=bool)
    d = others[:, :2] - ego[:2]  # [N, 2]
    ue = np.array([np.cos(ego[2]), np.sin(ego[2])])
    ne = np.array([-ue[1], ue[0]])
    uo = np.stack([np.cos(others[:, 2]), np.sin(others[:, 2])], 1)  # [N, 2]
    no = np.stack([-uo[:, 1], uo[:, 0]], 1)
    separated = np.zeros(len(others), dtype=bool)
    for axis in (np.broadcast_to(ue, uo.shape), np.broadcast_to(ne, uo.shape), uo, no):
        he = np.abs(ego[3] / 2 * (axis @ ue)) + np.abs(ego[4] / 2 * (axis @ ne))  # [N]
        ho = np.abs(others[:, 3] / 2 * (axis * uo).sum(1)) + np.abs(others[:, 4] / 2 * (axis * no).sum(1))
        separated |= np.abs((d * axis).sum(1)) > he + ho
    return ~separated


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = np.clip(np.dot(p - a, b - a) / max(np.dot(b - a, b - a), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def box_distance(box_a, box_b) -> float:
    """Euclidean distance (m) between two boxes (x, y, yaw, length, width); 0 when they overlap."""
    a, b = np.asarray(box_a, float), np.asarray(box_b, float)
    if rect_overlap(a, b[None])[0]:
        return 0.0
    ca, cb = box_corners(*a), box_corners(*b)
    d = [_point_segment(p, q[i], q[(i + 1) % 4]) for p, q in ((x, cb) for x in ca) for i in range(4)]
    d += [_point_segment(p, q[i], q[(i + 1) % 4]) for p, q in ((x, ca) for x in cb) for i in range(4)]
    return min(d)
