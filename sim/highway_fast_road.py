"""A drop-in highway-env Road with vectorised neighbour search and collision pre-check.

highway-env's ``Road.neighbour_vehicles`` and ``Road.step`` loop over all vehicle pairs in
Python; with 20+ drivers that is most of a step. :class:`FastRoad` gives the same answers:

- ``neighbour_vehicles`` on a ``StraightLane`` (without connected-lane search) projects every
  road object at once, with the same on-lane test (|lat| <= width/2 + 1, -5 <= s < length + 5)
  and the same front (s_v >= s) / rear (s_v < s) split; other lanes use the original code.
  Positions are cached for the duration of ``act()`` (nothing moves while drivers decide).
- ``step`` calls ``handle_collisions`` only for pairs that pass highway-env's own spherical
  pre-check (distance <= (diag_a + diag_b) / 2 + speed_a * dt); the others return early there.
"""

from __future__ import annotations

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road
from highway_env.vehicle.objects import Landmark


class FastRoad(Road):
    """highway-env Road with the same behaviour, computed with numpy."""

    _cache = None  # (objects, positions [N, 2], searchable [N] bool) while act() runs

    def act(self) -> None:
        objects = self.vehicles + self.objects
        positions = np.array([o.position for o in objects], np.float64).reshape(-1, 2)
        searchable = np.array([not isinstance(o, Landmark) for o in objects], bool)
        self._cache = (objects, positions, searchable)
        try:
            super().act()
        finally:
            self._cache = None

    def neighbour_vehicles(self, vehicle, lane_index=None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if self._cache is None or self.neighbour_vehicles_connected_lanes or type(lane) is not StraightLane:
            return super().neighbour_vehicles(vehicle, lane_index)
        objects, positions, searchable = self._cache
        s = float(np.dot(vehicle.position - lane.start, lane.direction))
        delta = positions - lane.start
        s_v = delta @ lane.direction
        lat = delta @ lane.direction_lateral
        ok = searchable & (np.abs(lat) <= lane.width / 2 + 1) & (s_v >= -lane.VEHICLE_LENGTH) & (
            s_v < lane.length + lane.VEHICLE_LENGTH)
        ok &= np.array([o is not vehicle for o in objects], bool)
        front, rear = ok & (s <= s_v), ok & (s_v < s)
        v_front = v_rear = None
        if front.any():  # the original keeps the last of equal minima (s_v <= s_front)
            idx = np.flatnonzero(front)
            v_front = objects[idx[np.flatnonzero(s_v[idx] == s_v[idx].min())[-1]]]
        if rear.any():  # ... and the first of equal maxima (s_v > s_rear)
            idx = np.flatnonzero(rear)
            v_rear = objects[idx[np.flatnonzero(s_v[idx] == s_v[idx].max())[0]]]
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
        near = dist <= (diag[:, None] + diag[None]) / 2 + speed[:, None] * dt + 1e-9
        for i, vehicle in enumerate(vs):
            for j in np.flatnonzero(near[i, i + 1:]) + i + 1:
                vehicle.handle_collisions(vs[j], dt)
            for other in self.objects:
                vehicle.handle_collisions(other, dt)
