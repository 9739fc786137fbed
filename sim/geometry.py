"""Backend-neutral geometry: lane polylines, the lane map, the ego frame and time-to-collision.

Vehicle boxes (corners, the overlap test) live in :mod:`common.geometry`, the bicycle model in
:mod:`common.kinematics`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


@dataclass
class Lane:
    """A lane centreline as a polyline in the direction of travel, with its width."""

    points: np.ndarray  # [P, 2] world metres
    width: float
    speed_limit: float
    name: str = ""
    s: np.ndarray = field(init=False)  # [P] arclength at each point

    def __post_init__(self):
        self.points = np.asarray(self.points, dtype=np.float64)
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-6])  # drop repeated points: they break interpolation
        self.points = self.points[keep]
        self.s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.points, axis=0), axis=1))])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def project(self, xy: np.ndarray) -> tuple[float, float, float]:
        """(arclength, signed lateral offset (+ = left), lane heading) of the nearest point."""
        a, b = self.points[:-1], self.points[1:]
        d = b - a
        seg_len2 = np.maximum((d * d).sum(1), 1e-12)
        t = np.clip(((xy - a) * d).sum(1) / seg_len2, 0.0, 1.0)
        foot = a + t[:, None] * d
        dist2 = ((xy - foot) ** 2).sum(1)
        i = int(np.argmin(dist2))
        cross = d[i, 0] * (xy[1] - a[i, 1]) - d[i, 1] * (xy[0] - a[i, 0])
        lateral = float(np.sqrt(dist2[i])) * (1.0 if cross >= 0 else -1.0)
        return float(self.s[i] + t[i] * np.sqrt(seg_len2[i])), lateral, float(np.arctan2(d[i, 1], d[i, 0]))

    def sample(self, s_values: np.ndarray) -> np.ndarray:
        """Points at the given arclengths; beyond the ends the end segments are extended straight."""
        p = self.points
        out = np.stack([np.interp(s_values, self.s, p[:, 0]), np.interp(s_values, self.s, p[:, 1])], 1)
        for mask, (i0, i1), s_end in ((s_values < 0, (0, 1), 0.0), (s_values > self.length, (-2, -1), self.length)):
            if mask.any():
                u = p[i1] - p[i0]
                u = u / max(np.linalg.norm(u), 1e-9)
                anchor = p[0] if s_end == 0.0 else p[-1]
                out[mask] = anchor + (s_values[mask] - s_end)[:, None] * u
        return out


class LaneMap:
    """All lane segments of a map, for the off-road test: distance to the nearest centreline."""

    def __init__(self, lanes: list[Lane]):
        self.a = np.concatenate([ln.points[:-1] for ln in lanes])  # [S, 2]
        self.d = np.concatenate([np.diff(ln.points, axis=0) for ln in lanes])  # [S, 2]
        self.half_width = np.concatenate([np.full(len(ln.points) - 1, ln.width / 2) for ln in lanes])
        self.len2 = np.maximum((self.d * self.d).sum(1), 1e-12)

    def edge_excess(self, xy: np.ndarray) -> float:
        """How far (m) the point lies outside the nearest lane's edge (<= 0 when on a lane)."""
        t = np.clip(((xy - self.a) * self.d).sum(1) / self.len2, 0.0, 1.0)
        dist = np.linalg.norm(xy - (self.a + t[:, None] * self.d), axis=1)
        return float(np.min(dist - self.half_width))


def source_to_sink_paths(succ: dict) -> list[list]:
    """Every maximal path through a lane graph ``{node: [successor, ...]}``, from each node without
    a predecessor, never revisiting a node (so loops end a path)."""
    has_pred = {j for nxt in succ.values() for j in nxt}
    paths: list[list] = []

    def walk(path):
        nxt = [j for j in succ[path[-1]] if j not in path]
        if not nxt:
            paths.append(path)
        for j in nxt:
            walk(path + [j])

    for k in succ:
        if k not in has_pred:
            walk([k])
    return paths


def to_ego_frame(ego: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points [N, 2] in the frame of ``ego`` (x, y, yaw, ...): x forward, y left."""
    c, s = np.cos(ego[2]), np.sin(ego[2])
    d = np.asarray(xy, np.float64).reshape(-1, 2) - ego[:2]
    return np.stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c], 1)


class Relative(NamedTuple):
    """Other vehicles [N] as seen from the ego (see :func:`relative_to_ego`)."""

    lon: np.ndarray  # centre offset along the ego's axis (m, + ahead)
    lat: np.ndarray  # centre offset across it (m, + left)
    v_lon: np.ndarray  # their speed along the ego's axis
    in_corridor: np.ndarray  # bool: they overlap the ego's lateral corridor (half the widths + margin)
    gap: np.ndarray  # bumper-to-bumper distance along the axis (<= 0: overlapping longitudinally)
    closing: np.ndarray  # > 0 when that gap shrinks


def relative_to_ego(ego: np.ndarray, others: np.ndarray, lateral_margin: float) -> Relative:
    """ego: [6] = x, y, yaw, speed, length, width; others: [N, 6] same layout."""
    lon, lat = to_ego_frame(ego, others[:, :2]).T
    v_lon = others[:, 3] * np.cos(others[:, 2] - ego[2])  # others' speed along the ego's axis
    in_corridor = np.abs(lat) < (ego[5] + others[:, 5]) / 2 + lateral_margin
    gap = np.abs(lon) - (ego[4] + others[:, 4]) / 2
    closing = np.where(lon >= 0, ego[3] - v_lon, v_lon - ego[3])
    return Relative(lon, lat, v_lon, in_corridor, gap, closing)


def time_to_collision(ego: np.ndarray, others: np.ndarray, lateral_margin: float = 0.3) -> float:
    """Car-following TTC (s) to the nearest vehicle sharing the ego's lateral corridor, ahead or behind.

    ego: [6] = x, y, yaw, speed, length, width; others: [N, 6] same layout. Constant velocities;
    inf when nobody closes in, 0 when already overlapping longitudinally inside the corridor.
    """
    if len(others) == 0:
        return float("inf")
    _, _, _, in_corridor, gap, closing = relative_to_ego(ego, others, lateral_margin)
    ttc = np.full(len(others), np.inf)
    touching = in_corridor & (gap <= 0)
    ttc[touching] = 0.0
    approach = in_corridor & (gap > 0) & (closing > 1e-6)
    ttc[approach] = gap[approach] / closing[approach]
    return float(ttc.min())
