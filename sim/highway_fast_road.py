"""A drop-in highway-env Road and RoadNetwork that give the same answers with less Python per step.

highway-env loops over vehicle pairs and over lanes in Python; with 20+ drivers that is most of a
step, and the oracle's look-ahead runs 60 of them per prediction. :func:`install` gives a road
:class:`FastRoad` (:class:`FastRegulatedRoad` for the intersection's RegulatedRoad) and its
network :class:`FastRoadNetwork`; they keep every decision the library makes and every number it
computes:

- ``neighbour_vehicles`` on a ``StraightLane`` (without connected-lane search) projects every
  road object on the lane once per ``act()`` (nothing moves while drivers decide), with the same
  on-lane test (|lat| <= width/2 + 1, -5 <= s < length + 5), and sorts them along it; a query is
  then a bisection, with the same front (s_v >= s) / rear (s_v < s) split and the same choice
  among equal positions. Other lanes use the original code.
- ``step`` calls ``handle_collisions`` only for the pairs that could touch: those that pass
  highway-env's own spherical pre-check (distance <= (diag_a + diag_b) / 2 + speed_a * dt) and that
  no box axis separates by more than :data:`MARGIN` m, swept by the pair's relative displacement
  over the step (:func:`separated`). For every other pair highway-env finds both "intersecting" and
  "will intersect" false and does nothing, so skipping it changes nothing.
- ``get_closest_lane_index`` on a network of straight lanes computes highway-env's weighted
  distance (lateral offset + distance beyond the lane's ends + heading difference) for every lane
  in plain floats and keeps the nearest, unless the second nearest is within :data:`MARGIN`: such
  a near tie goes to the original code, so rounding can never pick another lane.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.regulation import RegulatedRoad
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.objects import Landmark

MARGIN = 1e-6  # m: far beyond the rounding of either computation (~1e-12 m at kilometres)


def separated(pos: np.ndarray, heading: np.ndarray, half: np.ndarray, move: np.ndarray,
              i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """For the box pairs (i[k], j[k]): whether one of the four box axes separates box i, swept by its
    displacement relative to box j over the step, from box j by more than MARGIN.

    ``pos`` [N, 2] centres, ``heading`` [N], ``half`` [N, 2] half length and half width, ``move`` [N, 2]
    each box's displacement over the step (velocity * dt). A pair separated so is one highway-env's
    separating-axis test finds neither intersecting nor about to."""
    u = np.stack([np.cos(heading), np.sin(heading)], axis=1)  # [N, 2] along each box
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)  # across
    axes = np.stack([u[i], n[i], u[j], n[j]], axis=1)  # [P, 4, 2]

    def extent(k: np.ndarray) -> np.ndarray:  # [P, 4]: the box's half extent along each axis
        return (half[k, 0, None] * np.abs(np.einsum("pad,pd->pa", axes, u[k]))
                + half[k, 1, None] * np.abs(np.einsum("pad,pd->pa", axes, n[k])))

    centre_gap = np.einsum("pad,pd->pa", axes, pos[j] - pos[i])  # [P, 4]: j's centre seen from i's
    sweep = np.einsum("pad,pd->pa", axes, move[i] - move[j])  # i's interval grows by this, on its side
    gap = np.abs(centre_gap) - extent(i) - extent(j)
    # the sweep closes the gap when it points from i towards j (same sign as the centre gap)
    closing = np.where(np.sign(sweep) == np.sign(centre_gap), np.abs(sweep), 0.0)
    return ((gap - closing) > MARGIN).any(axis=1)


class FastRoad(Road):
    """highway-env Road with the same behaviour, computed with numpy."""

    _cache = None  # while act() runs: (objects, positions [N, 2], searchable [N] bool, {lane: its objects})

    def act(self) -> None:
        objects = self.vehicles + self.objects
        positions = np.array([o.position for o in objects], np.float64).reshape(-1, 2)
        searchable = np.array([not isinstance(o, Landmark) for o in objects], bool)
        self._cache = (objects, positions, searchable, {})
        try:
            super().act()
        finally:
            self._cache = None

    def _on_lane(self, lane_index, lane: StraightLane) -> tuple[list[float], list[int]]:
        """The objects on ``lane`` sorted by longitudinal position (a stable sort: equal ones in the road's
        order): their positions s_v and their indices (cached in act())."""
        objects, positions, searchable, per_lane = self._cache
        if lane_index not in per_lane:
            delta = positions - lane.start
            s_v = delta @ lane.direction
            lat = delta @ lane.direction_lateral
            on = np.flatnonzero(searchable & (np.abs(lat) <= lane.width / 2 + 1) & (s_v >= -lane.VEHICLE_LENGTH) & (
                s_v < lane.length + lane.VEHICLE_LENGTH))
            order = on[np.argsort(s_v[on], kind="stable")]
            per_lane[lane_index] = (s_v[order].tolist(), order.tolist())
        return per_lane[lane_index]

    def neighbour_vehicles(self, vehicle, lane_index=None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if self._cache is None or self.neighbour_vehicles_connected_lanes or type(lane) is not StraightLane:
            return super().neighbour_vehicles(vehicle, lane_index)
        objects = self._cache[0]
        keys, order = self._on_lane(lane_index, lane)
        s = float(np.dot(vehicle.position - lane.start, lane.direction))
        ahead = bisect.bisect_left(keys, s)  # keys[ahead:] >= s: in front (s <= s_v), the rest behind
        v_front = v_rear = nearest = None
        for k in range(ahead, len(keys)):  # the nearest in front; of equal ones the original keeps the last
            if objects[order[k]] is not vehicle:
                if v_front is not None and keys[k] != nearest:
                    break
                v_front, nearest = objects[order[k]], keys[k]
        for k in range(ahead - 1, -1, -1):  # the nearest behind; of equal ones the original keeps the first
            if objects[order[k]] is not vehicle:
                if v_rear is not None and keys[k] != nearest:
                    break
                v_rear, nearest = objects[order[k]], keys[k]
        return v_front, v_rear

    def step(self, dt: float) -> None:
        for vehicle in self.vehicles:
            vehicle.step(dt)
        vs = self.vehicles
        if not vs:
            return
        pos = np.array([v.position for v in vs], np.float64)
        diag = np.array([v.diagonal for v in vs])
        speed = np.array([v.speed for v in vs])
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        near = np.triu(dist <= (diag[:, None] + diag[None]) / 2 + speed[:, None] * dt + 1e-9, k=1)
        i, j = np.nonzero(near)
        if len(i):
            heading = np.array([v.heading for v in vs], np.float64)
            half = np.array([[v.LENGTH / 2, v.WIDTH / 2] for v in vs], np.float64)
            move = (speed * dt)[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
            touch = ~separated(pos, heading, half, move, i, j)
            for a, b in zip(i[touch].tolist(), j[touch].tolist()):  # in the original's order (i, then j)
                vs[a].handle_collisions(vs[b], dt)
        for vehicle in vs:
            for other in self.objects:
                vehicle.handle_collisions(other, dt)


class FastRoadNetwork(RoadNetwork):
    """highway-env RoadNetwork whose closest-lane search runs in plain floats on straight lanes."""

    _straight = None  # [(lane index, start x, y, direction x, y, lateral x, y, length, heading)], or ()

    def _straight_lanes(self) -> tuple:
        if self._straight is None:
            lanes = [((f, t, k), lane) for f, tos in self.graph.items() for t, ls in tos.items()
                     for k, lane in enumerate(ls)]
            self._straight = tuple(
                (idx, float(lane.start[0]), float(lane.start[1]), float(lane.direction[0]), float(lane.direction[1]),
                 float(lane.direction_lateral[0]), float(lane.direction_lateral[1]), float(lane.length),
                 float(lane.heading)) for idx, lane in lanes) if all(type(la) is StraightLane for _, la in lanes) else ()
        return self._straight

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        lanes = self._straight_lanes()
        if heading is None or len(lanes) < 2:
            return super().get_closest_lane_index(position, heading)
        x, y, h = float(position[0]), float(position[1]), float(heading)
        best = second = math.inf
        best_index = None
        for idx, sx, sy, ux, uy, lx, ly, length, lane_heading in lanes:
            dx, dy = x - sx, y - sy
            s, r = dx * ux + dy * uy, dx * lx + dy * ly
            d = abs(r) + max(s - length, 0.0) + max(-s, 0.0) + abs((h - lane_heading + math.pi) % (2 * math.pi) - math.pi)
            if d < best:
                best, second, best_index = d, best, idx
            elif d < second:
                second = d
        if second - best <= MARGIN:  # a near tie: the original's own arithmetic decides
            return super().get_closest_lane_index(position, heading)
        return best_index


class FastRegulatedRoad(RegulatedRoad, FastRoad):
    """highway-env's RegulatedRoad (the intersection's priority rules) on top of :class:`FastRoad`."""


FAST_ROADS = {Road: FastRoad, RegulatedRoad: FastRegulatedRoad}


def install(road: Road) -> None:
    """Give ``road`` and its network their fast classes in place, where this module has one for theirs
    (a road of another class keeps its own, and its behaviour)."""
    road.__class__ = FAST_ROADS.get(type(road), type(road))
    if type(road.network) is RoadNetwork:
        road.network.__class__ = FastRoadNetwork
