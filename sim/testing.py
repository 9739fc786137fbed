"""Test helpers, not product code: scripted manoeuvres and traffic measurements for checking the envs.

Used by the sim tests (and handy in sanity runs): :func:`target_of` picks a vehicle near the
ego, :func:`chase` drives the ego into it, :func:`median_headway` measures the traffic's
following distances. The ego's product driver is :mod:`sim.lane_follower`.
"""

from __future__ import annotations

import numpy as np

from sim.geometry import to_ego_frame


def target_of(obs: dict, ahead: bool, same_lane: bool) -> int:
    """Id of the nearest vehicle ahead in the ego lane (or beside it in the next lane)."""
    ego = obs["ego"].astype(np.float64)
    rel = to_ego_frame(ego, obs["others_hist"][:, -1])
    valid = (obs["others_id"] >= 0) & (obs["others_mask"][:, -1] == 1)
    if same_lane:
        ok = valid & (np.abs(rel[:, 1]) < 1.5) & (rel[:, 0] > 6.0)
        key = rel[:, 0]
    else:
        ok = valid & (np.abs(rel[:, 1]) > 2.5) & (np.abs(rel[:, 1]) < 5.0)
        key = np.abs(rel[:, 0])
    assert ok.any(), "no suitable target vehicle near the ego"
    return int(obs["others_id"][np.flatnonzero(ok)[np.argmin(key[ok])]])


def chase(env, obs: dict, target: int, side: bool = False, steps: int = 300):
    """Drive the ego into `target` (head-on from behind, or from the side); returns the last info."""
    info = {}
    for _ in range(steps):
        ego = obs["ego"].astype(np.float64)
        rows = np.flatnonzero(obs["others_id"] == target)
        if len(rows) == 0:
            break
        r = rows[0]
        rel = to_ego_frame(ego, obs["others_hist"][r, -1])[0]
        if side:  # hold level with the target, then edge sideways into it
            accel = np.clip(1.5 * rel[0] + 2.0 * (obs["others_speed"][r, -1] - ego[3]), -6.0, 3.0)
            lateral = rel[1] if abs(rel[0]) < 1.5 else 0.0  # level first, then sideways
            steer = np.clip(0.02 * lateral - 0.8 * (ego[2] - obs["others_heading"][r, -1]), -0.05, 0.05)
        else:
            accel = 3.0
            steer = np.clip(0.05 * rel[1] - 0.5 * (ego[2] - obs["others_heading"][r, -1]), -0.1, 0.1)
        obs, _, terminated, truncated, info = env.step(np.array([accel, steer], np.float32))
        if terminated or truncated:
            break
    return obs, info


def median_headway(states: np.ndarray, max_gap: float = 80.0) -> float:
    """Median time headway (s) of followers on straight x-aligned lanes: gap / speed."""
    out = []
    for i, st in enumerate(states):
        same = (np.abs(states[:, 1] - st[1]) < 1.0) & (states[:, 0] > st[0])
        same[i] = False
        if not same.any() or st[3] < 5.0:
            continue
        j = np.flatnonzero(same)[np.argmin(states[same, 0])]
        gap = states[j, 0] - st[0] - (states[j, 4] + st[4]) / 2
        if gap < max_gap:
            out.append(gap / st[3])
    return float(np.median(out)) if out else float("nan")
