"""The scripted ego driver: IDM behind the leader in its lane, steering toward a point on its lane.

Product code, not a test helper: it drives the ego during every ``reset``'s warm-up
(:meth:`sim.base.DrivingEnv._warm_up`), the recorder's ego (:mod:`sim.record`) and the speed
benchmark's ego. It reads only the observation (see :mod:`sim.observation`).

Car following is :func:`common.kinematics.idm_accel` (a = 1.5 m/s^2, b = 3 m/s^2, s0 = 2 m,
T = 1.5 s) toward ``desired_speed`` (default 0.9 x the speed limit) behind the nearest valid
vehicle ahead within 2 m laterally, bumper to bumper. Steering aims at the first point of the
ego lane's polyline more than ``max(10 m, 1.2 s x speed)`` ahead along the ego's axis, by
:func:`common.kinematics.pure_pursuit_steer` with the ego's length as the wheelbase (the sim's
bicycle has both axles length / 2 from the centre).
"""

from __future__ import annotations

import numpy as np

from common.kinematics import idm_accel, pure_pursuit_steer
from sim.geometry import to_ego_frame

ACCEL_BOUNDS = (-6.0, 3.0)  # m/s^2, the env's action range
STEER_BOUND = 0.5  # rad
LEADER_HALF_WIDTH = 2.0  # m, |lateral offset| of a vehicle counted as the leader


def lane_follow_action(obs: dict, desired_speed: float | None = None) -> np.ndarray:
    """Action float32 [2] = (acceleration m/s^2, steering rad) that follows the ego lane (see module)."""
    ego = obs["ego"].astype(np.float64)
    v = float(ego[3])
    v0 = float(desired_speed if desired_speed is not None else 0.9 * obs["speed_limit"][0])
    lane = obs["lanes"][int(obs["ego_lane"][0])].astype(np.float64)
    pts = to_ego_frame(ego, lane)
    ahead = np.flatnonzero(pts[:, 0] > max(10.0, 1.2 * v))
    target = pts[ahead[0]] if len(ahead) else pts[-1]
    steer = pure_pursuit_steer((0.0, 0.0, 0.0), target, float(ego[4]), STEER_BOUND)  # in the ego frame

    rel = to_ego_frame(ego, obs["others_hist"][:, -1])
    lead = ((obs["others_id"] >= 0) & (obs["others_mask"][:, -1] == 1) & (np.abs(rel[:, 1]) < LEADER_HALF_WIDTH)
            & (rel[:, 0] > 0))
    gap, closing = None, 0.0  # free road
    if lead.any():
        i = np.flatnonzero(lead)[np.argmin(rel[lead, 0])]
        gap = max(float(rel[i, 0] - (ego[4] + obs["others_size"][i, 0]) / 2), 0.1)
        closing = v - float(obs["others_speed"][i, -1])
    accel = idm_accel(v, max(v0, 0.1), gap, closing)
    return np.array([np.clip(accel, *ACCEL_BOUNDS), steer], np.float32)
