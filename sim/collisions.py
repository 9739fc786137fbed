"""What kind of collision it was, and whether the ego caused it (in the style of the nuPlan metrics).

A collision is an overlap of the ego's box with another's (:func:`common.geometry.rect_overlap`).
:func:`classify` looks at the contact normal (the axis along which the boxes overlap least),
in the ego's frame, and at how each moved over the last step:

* ``front`` — the ego's front hits the other: the ego's fault;
* ``rear`` — the ego is hit from behind: not its fault while it keeps its lane and brakes no
  harder than ``COMFORT_DECEL``; its fault when it brake-checks or cuts in (moves laterally
  into the other's path at more than ``LATERAL_SPEED``);
* ``lateral-move`` — a side contact while the ego moves sideways into the other faster than
  the other moves toward the ego: the ego's fault;
* ``side`` — a side contact where the other moved into the ego: not its fault;
* an ego standing still (below ``STOPPED``) is never at fault (the kind is still recorded).
* ``object`` — a road object (not a vehicle): the ego's fault.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.geometry import rect_overlap
from common.timegrid import SIM_DT

COMFORT_DECEL = 3.0  # m/s^2: braking harder than this and being rear-ended is the ego's fault
STOPPED = 0.5  # m/s: an ego slower than this cannot cause a collision
LATERAL_SPEED = 0.3  # m/s: sideways speed that counts as moving into another's space
KINDS = ("front", "rear", "side", "lateral-move", "object")


@dataclass(frozen=True)
class Collision:
    """The partner, the kind (one of KINDS) and whether the ego was at fault."""

    partner: int
    kind: str
    at_fault: bool


def contact_normal(ego: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Unit vector from the ego toward the other along which two overlapping boxes (x, y, yaw, length,
    width) overlap least (the separating-axis test's minimum-penetration axis): the contact's normal."""
    d = other[:2] - ego[:2]
    axes = [np.array([np.cos(b[2]), np.sin(b[2])]) for b in (ego, other)]
    axes += [np.array([-a[1], a[0]]) for a in axes]
    best, normal = np.inf, axes[0]
    for ax in axes:
        half = sum(abs(b[3] / 2 * (ax @ [np.cos(b[2]), np.sin(b[2])])) + abs(b[4] / 2 * (ax @ [-np.sin(b[2]), np.cos(b[2])]))
                   for b in (ego, other))
        depth = half - abs(d @ ax)
        if depth < best:
            best, normal = depth, ax if d @ ax >= 0 else -ax
    return normal


def classify(ego_before: np.ndarray, ego: np.ndarray, other_before: np.ndarray | None, other: np.ndarray,
             accel: float, dt: float, partner: int, lane_heading: float | None = None) -> Collision:
    """The collision between the ego and one other vehicle at the end of a step of ``dt`` s.

    ``ego_before`` / ``ego`` / ``other_before`` / ``other``: [6] = x, y, yaw, speed, length, width
    (``other_before`` None: first seen this step, taken as ``other``); ``accel``: the ego's
    applied acceleration over the step; ``lane_heading``: the direction of the ego's lane there, across
    which the sideways speeds are measured (None: the other's heading).
    """
    if partner < 0:
        return Collision(partner, "object", True)
    other_before = other if other_before is None else other_before
    normal = contact_normal(ego[[0, 1, 2, 4, 5]], other[[0, 1, 2, 4, 5]])
    u = float(normal @ [np.cos(ego[2]), np.sin(ego[2])])  # > 0: the other is met ahead
    w = float(normal @ [-np.sin(ego[2]), np.cos(ego[2])])  # across the ego
    # sideways speeds toward each other, across the lane
    road = other[2] if lane_heading is None else lane_heading
    n = np.array([-np.sin(road), np.cos(road)])
    towards = np.sign(float((other[:2] - ego[:2]) @ n)) or 1.0
    ego_lat = towards * float((ego[:2] - ego_before[:2]) @ n) / dt
    other_lat = -towards * float((other[:2] - other_before[:2]) @ n) / dt
    moving_in = ego_lat > LATERAL_SPEED and ego_lat > other_lat
    if u >= abs(w):
        kind = "front"
    elif -u >= abs(w):
        kind = "rear"
    else:
        kind = "lateral-move" if moving_in else "side"
    if ego[3] < STOPPED:
        return Collision(partner, kind, False)
    if kind == "rear":
        return Collision(partner, kind, bool(accel < -COMFORT_DECEL or moving_in))
    return Collision(partner, kind, kind in ("front", "lateral-move"))


class BoxCollisions:
    """The env's collision test (a real overlap of the boxes) and its classification; mixed into
    :class:`sim.base.DrivingEnv`."""

    def _classify(self, ego_before: np.ndarray, ego: np.ndarray, partner: int, ids: np.ndarray,
                  states: np.ndarray, accel: float) -> Collision:
        """Kind and fault of the ego's collision with ``partner`` this step (:mod:`sim.collisions`)."""
        if partner < 0:
            return classify(ego_before, ego, None, ego, accel, SIM_DT, partner)
        other = states[np.flatnonzero(ids == partner)[0]]
        other_before = self.history.previous(partner)
        lane = self._ego_lane
        heading = lane.project(ego_before[:2])[2] if lane is not None else None
        return classify(ego_before, ego, other_before, other, accel, SIM_DT, partner, heading)

    def reported_collision(self) -> int | None:
        """What the simulator itself says the ego hit (None: nothing). Only reported in ``info``:
        a collision is decided by the overlap of the two boxes (:meth:`_collision`)."""
        return None

    @staticmethod
    def _collision(ego: np.ndarray, ids: np.ndarray, states: np.ndarray) -> int | None:
        """Id of the nearest vehicle the ego rectangle overlaps (-1: a road object), or None."""
        if len(ids) == 0:
            return None
        dist = np.linalg.norm(states[:, :2] - ego[:2], axis=1)
        reach = (np.hypot(ego[4], ego[5]) + np.hypot(states[:, 4], states[:, 5])) / 2
        near = np.flatnonzero(dist <= reach)
        if len(near) == 0:
            return None
        hit = near[rect_overlap(ego[[0, 1, 2, 4, 5]], states[near][:, [0, 1, 2, 4, 5]])]
        return int(ids[hit[np.argmin(dist[hit])]]) if len(hit) else None
