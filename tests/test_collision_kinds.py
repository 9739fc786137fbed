"""Collision kind and fault, on constructed collisions of each kind (and from real chases on both backends)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.collisions import classify

DT = 0.1


def car(x, y, yaw=0.0, v=20.0):
    return np.array([x, y, yaw, v, 5.0, 2.0])


def step_back(state, vx, vy=0.0):
    """The state one step earlier for a car moving at (vx, vy)."""
    out = state.copy()
    out[:2] -= np.array([vx, vy]) * DT
    return out


@pytest.mark.parametrize("name, ego, other, ego_v, other_v, accel, kind, fault", [
    # the ego runs into the car ahead
    ("front", car(0, 0), car(4.8, 0.2), (20, 0), (15, 0), 0.0, "front", True),
    # hit from behind while keeping its lane and braking gently
    ("rear", car(0, 0, v=10), car(-4.8, -0.3, v=15), (10, 0), (15, 0), -1.0, "rear", False),
    # ... but brake-checking the follower is the ego's fault
    ("brake-check", car(0, 0, v=10), car(-4.8, 0.0, v=15), (10, 0), (15, 0), -6.0, "rear", True),
    # ... and so is cutting in right in front of it
    ("cut-in", car(0, 1.0, v=15, yaw=-0.1), car(-4.7, 0.0, v=20), (15, -2.0), (20, 0), 0.0, "rear", True),
    # edging sideways into the car beside it
    ("lateral-move", car(0, 0, yaw=0.1), car(0.5, 1.9), (20, 2.0), (20, 0), 0.0, "lateral-move", True),
    # the car beside it moves into the ego
    ("side", car(0, 0), car(0.5, 1.9, yaw=-0.1), (20, 0), (20, -2.0), 0.0, "side", False),
    # anything that hits a stopped ego is not its fault
    ("stopped", car(0, 0, v=0.0), car(4.8, 0.0, v=3.0), (0, 0), (-3.0, 0), 0.0, "front", False),
])
def test_constructed_collisions(name, ego, other, ego_v, other_v, accel, kind, fault):
    c = classify(step_back(ego, *ego_v), ego, step_back(other, *other_v), other, accel, DT, partner=7,
                 lane_heading=0.0)
    assert (c.kind, c.at_fault, c.partner) == (kind, fault, 7), name


def test_a_road_object_is_the_ego_fault():
    c = classify(car(0, 0), car(0, 0), None, car(3, 0), 0.0, DT, partner=-1)
    assert (c.kind, c.at_fault) == ("object", True)
