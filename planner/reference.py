"""Lane geometry: check a Reference, project onto centreline polylines, sample a per-step reference
and road corridor.

The MPC tracks, at step k, the tangent line of the target lane at arc length s_k, where
s_k follows the ego's expected progress (the warm-start speeds). Measuring the lateral
error against the local tangent keeps curved lanes (merge ramps, junction turns)
accurate to O(curvature * ds^2) without a path-relative model.
"""

from __future__ import annotations

import bisect
import functools
import math

import numpy as np

from common.checks import COORD_LIMIT, SPEED_LIMIT, float_array, integer, number
from common.errors import InputError

from .types import Reference


class Polyline:
    """A centreline with arc length, for projection and interpolation."""

    def __init__(self, points: np.ndarray):
        pts = np.asarray(points, dtype=float)  # [P, 2]
        seg, seg_len = _segments(pts)
        keep = seg_len > 1e-6
        if not keep.all():  # repeated points dropped
            self.points = pts[np.concatenate([[True], keep])]
            seg, seg_len = _segments(self.points)
        else:
            self.points = pts.copy()  # not the caller's array
        self.seg_len = np.maximum(seg_len, 1e-9)
        self.tangent = seg / self.seg_len[:, None]
        self.s = np.concatenate([[0.0], np.cumsum(self.seg_len)])  # [P]
        self.heading = np.arctan2(self.tangent[:, 1], self.tangent[:, 0])  # [P-1] of each segment
        # the segments' start points and tangents by coordinate [1, P-1], for :meth:`project`
        self._start_x, self._start_y = self.points[None, :-1, 0].copy(), self.points[None, :-1, 1].copy()
        self._tan_x, self._tan_y = self.tangent[None, :, 0].copy(), self.tangent[None, :, 1].copy()

    @functools.cached_property
    def _floats(self) -> tuple[list, list, list, list]:
        """The segments' start arc lengths, the points, tangents and headings in plain floats, for
        :meth:`at_point` (built on its first call: most lines of a plan are only projected onto)."""
        return self.s[:-1].tolist(), self.points.tolist(), self.tangent.tolist(), self.heading.tolist()

    @property
    def length(self) -> float:
        """Total arc length (m)."""
        return float(self.s[-1])

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (left +) of points [Q, 2], extrapolated at the ends."""
        q = np.asarray(xy, dtype=float).reshape(-1, 2)  # [Q, 2]
        tan_x, tan_y = self._tan_x, self._tan_y
        rx, ry = q[:, :1] - self._start_x, q[:, 1:] - self._start_y  # [Q, S] from each segment's start
        t = rx * tan_x + ry * tan_y  # along each segment
        tc = np.minimum(np.maximum(t, 0.0), self.seg_len)
        ex, ey = rx - tc * tan_x, ry - tc * tan_y  # from the segment's nearest point
        best = np.argmin(ex * ex + ey * ey, axis=1)  # [Q] the nearest segment (lowest index on ties)
        tan = self.tangent
        # the end segments extrapolate, so that s and the offset stay smooth past the ends
        tb = t[np.arange(len(q)), best]
        last = len(self.seg_len) - 1
        if last > 0:
            tb = np.minimum(np.maximum(tb, np.where(best == 0, -np.inf, 0.0)),
                            np.where(best == last, np.inf, self.seg_len[best]))
        tn = tan[best]
        r = q - self.points[best]
        lat = tn[:, 0] * r[:, 1] - tn[:, 1] * r[:, 0]
        return self.s[best] + tb, lat

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points [Q, 2] and headings [Q] at arc lengths s (linear extrapolation past the ends)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.seg_len) - 1)
        pts = self.points[i] + (s - self.s[i])[:, None] * self.tangent[i]
        return pts, self.heading[i]

    def at_point(self, s: float) -> tuple[float, float, float]:
        """:meth:`at` for one arc length in plain floats, (x, y, heading): the same values, without NumPy's
        per-call cost (the roll-outs ask once per step)."""
        s_list, pts, tan, yaw = self._floats
        i = min(max(bisect.bisect_right(s_list, s) - 1, 0), len(tan) - 1)
        (px, py), (tx, ty), ds = pts[i], tan[i], s - s_list[i]
        return px + ds * tx, py + ds * ty, yaw[i]


def _segments(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segments [P-1, 2] between consecutive points and their lengths (np.linalg.norm's own sum, without
    its checks)."""
    seg = np.diff(points, axis=0)
    return seg, np.sqrt(np.add.reduce(seg * seg, axis=1))


def lane_polylines(lanes: np.ndarray) -> list[Polyline | None]:
    """One Polyline per lane; None where the lane has fewer than 2 finite points."""
    lanes = np.asarray(lanes, dtype=float)
    finite = np.isfinite(lanes).all(axis=2)  # [L, P]
    out: list[Polyline | None] = []
    for lane, keep in zip(lanes, finite):
        pts = lane if keep.all() else lane[keep]
        ok = len(pts) >= 2 and math.hypot(*(pts[-1] - pts[0])) > 1e-3
        out.append(Polyline(pts) if ok else None)
    return out


def road_lanes(offsets: np.ndarray, widths: np.ndarray, target: int) -> np.ndarray:
    """[L, N] bool: the lanes reachable sideways from `target` at each step without a gap (the road the ego
    may use), `target` itself excluded.

    ``offsets`` [L, N]: each lane's lateral offset from the target at each step, NaN where a lane is not
    drivable. At each step the lanes are sorted by offset; two neighbours in that order are joined when
    their centrelines lie at most half their widths + 0.75 m apart, and the road is the run of joined
    lanes around the target (all steps at once: lanes in one run have the same count of gaps before them).
    """
    n_lanes, n = offsets.shape
    order = np.argsort(offsets, axis=0)  # [L, N], NaN (not drivable) last
    off = np.take_along_axis(offsets, order, axis=0)
    valid = np.isfinite(off)
    w = np.asarray(widths, dtype=float)[order]
    with np.errstate(invalid="ignore"):
        gap = np.abs(np.diff(off, axis=0)) > 0.5 * (w[1:] + w[:-1]) + 0.75  # [L-1, N] between neighbours
    runs = np.vstack([np.zeros((1, n), int), np.cumsum(gap | ~valid[1:], axis=0)])  # [L, N] gaps before each
    pos = np.argmax(order == target, axis=0)  # the target's place in each step's order
    here = valid[pos, np.arange(n)]  # the target drivable at that step
    joined = valid & here & (runs == runs[pos, np.arange(n)])
    used = np.zeros((n_lanes, n), dtype=bool)
    np.put_along_axis(used, order, joined, axis=0)
    used[target] = False
    return used


def stage_reference(
    lines: list[Polyline | None],
    widths: np.ndarray,
    drivable: np.ndarray,
    target: int,
    s_ego: float,
    progress: np.ndarray,
) -> np.ndarray:
    """Per-step reference [N, 6] = (x_ref, y_ref, cos yaw_ref, sin yaw_ref, corridor_lo, corridor_hi).

    `progress` [N] is the expected distance travelled by steps 1..N; the corridor is the
    lateral extent (right edge < 0 < left edge, relative to the target tangent) of the
    drivable lanes adjacent to the target lane.
    """
    line = lines[target]
    pts, yaw = line.at(s_ego + progress)  # [N, 2], [N]
    lo = np.full(len(pts), -0.5 * widths[target])
    hi = np.full(len(pts), 0.5 * widths[target])
    offsets = np.full((len(lines), len(pts)), np.nan)  # [L, N]
    for j, other in enumerate(lines):
        if other is None or not drivable[j]:
            continue
        if j == target:  # its own points: offset 0 (a projection would give rounding noise)
            offsets[j] = 0.0
            continue
        _, lat = other.project(pts)
        offsets[j] = -lat  # the target point's offset from lane j, negated = lane j's offset from the target
    if np.isnan(offsets).sum() < offsets.size - len(pts):  # another drivable lane (else the road is the target's)
        used = road_lanes(offsets, widths, target)  # [L, N] lane j is part of the road at step k
        half = 0.5 * np.asarray(widths, dtype=float)[:, None]
        lo = np.minimum(lo, np.where(used, offsets - half, np.inf).min(axis=0))
        hi = np.maximum(hi, np.where(used, offsets + half, -np.inf).max(axis=0))
    return np.column_stack([pts, np.cos(yaw), np.sin(yaw), lo, hi])


def check_reference(ref: Reference, lines: list[Polyline | None] | None = None) -> list[Polyline | None]:
    """InputError on a malformed Reference; returns one Polyline per lane (``lines``: already built)."""
    lanes = float_array(ref.lanes, "Reference.lanes")
    if lanes.ndim != 3 or lanes.shape[-1] != 2 or lanes.shape[0] < 1:
        raise InputError(f"Reference.lanes: expected shape [L, P, 2], got {list(lanes.shape)}")
    if np.shape(ref.widths) != (lanes.shape[0],):
        raise InputError(f"Reference.widths: expected shape [{lanes.shape[0]}], got {list(np.shape(ref.widths))}")
    widths = float_array(ref.widths, "Reference.widths")
    if not (np.isfinite(widths).all() and (widths >= 0).all()):
        raise InputError(f"Reference.widths: lane widths must be finite and >= 0, got {widths.tolist()}")
    if ref.lane_mask is not None and float_array(ref.lane_mask, "Reference.lane_mask").shape != (lanes.shape[0],):
        raise InputError(f"Reference.lane_mask: expected shape [{lanes.shape[0]}], got {list(np.shape(ref.lane_mask))}")
    integer(ref.ego_lane, "Reference.ego_lane", 0, lanes.shape[0] - 1)
    number(ref.desired_speed, "Reference.desired_speed", 0.0, SPEED_LIMIT)
    number(ref.speed_limit, "Reference.speed_limit", 0.0, SPEED_LIMIT)
    with np.errstate(invalid="ignore"):
        far = np.isfinite(lanes) & (np.abs(lanes) > COORD_LIMIT)
    if far.any():
        raise InputError(f"Reference.lanes: points beyond {COORD_LIMIT:g} m of the origin")
    if not widths[int(ref.ego_lane)] > 0:
        raise InputError(f"Reference.widths[{ref.ego_lane}]: the ego lane needs a width > 0")
    lines = lane_polylines(lanes) if lines is None else lines
    if lines[int(ref.ego_lane)] is None:
        raise InputError(f"Reference.lanes[{ref.ego_lane}]: the ego lane needs at least 2 finite, distinct points")
    return lines


def nearest_lane_headings(xy: np.ndarray, lines: list[Polyline | None]) -> np.ndarray:
    """Heading [M] of the nearest lane at each point: the direction of a car standing still."""
    out = np.zeros(len(xy))
    best = np.full(len(xy), np.inf)
    for line in lines:
        if line is None:
            continue
        s, lat = line.project(xy)
        _, yaw = line.at(s)
        closer = np.abs(lat) < best
        out[closer], best[closer] = yaw[closer], np.abs(lat)[closer]
    return out
