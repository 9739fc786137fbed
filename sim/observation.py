"""The simulator observation contract: Dict space, 2 Hz history buffer, lane extraction.

Observation (V = ``max_vehicles``, L = ``n_lanes``, P = ``lane_points``):

- ``ego`` float32[6]: x, y, yaw, speed, length, width (world frame, yaw CCW from +x).
- ``others_hist`` float32[V, 4, 2]: positions at t-1.5, t-1.0, t-0.5, t s (oldest first);
  ``others_heading`` / ``others_speed`` float32[V, 4]; ``others_size`` float32[V, 2] (length, width);
  ``others_id`` int64[V] (-1 = padding); ``others_mask`` int8[V, 4] (1 = valid frame). Vehicles are
  those present now, nearest to the ego first. Invalid frames and padding hold 0 (not NaN, so the
  observation stays inside its Box); users turn ``mask == 0`` into NaN for the predictor.
- ``lanes`` float32[L, P, 2]: centrelines sampled every ``lane_step`` m from 30 m behind to
  120 m ahead of the ego's projection, in the direction of travel, ordered right -> left;
  ``lane_widths`` float32[L]; ``lane_mask`` int8[L]; ``ego_lane`` int64[1]; ``speed_limit`` float32[1];
  ``lane_ends`` float32[L]: metres from the ego's projection to where that lane ends while a
  lane beside it goes on (a merge's acceleration lane; the end of the whole road does not
  count), ``NO_LANE_END`` when it does not end so. Junction scenarios pass the ego's route as ``route``: it is always included (it is the ego lane)
  and other lanes only as its parallel neighbours.

Every entry has finite bounds in SI units (:func:`observation_space`): positions within
``POSITION_BOUND`` m of the world origin (every scenario's roads lie well inside), headings within
``HEADING_BOUND`` rad (SUMO reports (-3pi/2, pi/2], highway-env does not wrap), speeds within
``SPEED_BOUND`` m/s (highway-env lets a vehicle reverse), sizes up to ``SIZE_BOUND`` m, lane widths
up to ``LANE_WIDTH_BOUND`` m, speed limits up to ``SPEED_BOUND``.

The history is kept at the 10 Hz step rate (16 snapshots) and read back every 5th one, so the
four frames are exactly 0.5 s apart at every step, not only on 2 Hz boundaries.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from gymnasium import spaces

from common.raster import MapRaster, lane_map
from common.timegrid import PAST_FRAMES, STEPS_PER_FRAME
from sim.geometry import Lane

LANE_BEHIND, LANE_AHEAD = 30.0, 120.0
NO_LANE_END = 1e4  # lane_ends of a lane that goes on as far as the road
LANE_END_MARGIN = 20.0  # m a neighbour must go on past a lane's end for that end to count
MAP_MARGIN = 30.0  # m of raster around the observed lanes (as the recorder pads its scenes)
# the observation's bounds (finite, physical; see the module docstring)
POSITION_BOUND = 1e5  # m from the world origin
HEADING_BOUND = 2 * np.pi  # rad
SPEED_BOUND = 100.0  # m/s
SIZE_BOUND = 30.0  # m, a vehicle's length or width
LANE_WIDTH_BOUND = 10.0  # m


def observation_space(max_vehicles: int, n_lanes: int, lane_points: int) -> spaces.Dict:
    """The Dict space of the contract, with finite physical bounds on every entry."""
    V, L, P, T = max_vehicles, n_lanes, lane_points, PAST_FRAMES
    pos, yaw, speed, size = POSITION_BOUND, HEADING_BOUND, SPEED_BOUND, SIZE_BOUND

    def box(low, high, shape) -> spaces.Box:
        return spaces.Box(np.broadcast_to(np.float32(low), shape), np.broadcast_to(np.float32(high), shape),
                          dtype=np.float32)

    return spaces.Dict({
        "ego": box([-pos, -pos, -yaw, -speed, 0.0, 0.0], [pos, pos, yaw, speed, size, size], (6,)),
        "others_hist": box(-pos, pos, (V, T, 2)),
        "others_heading": box(-yaw, yaw, (V, T)),
        "others_speed": box(-speed, speed, (V, T)),
        "others_size": box(0.0, size, (V, 2)),
        "others_id": spaces.Box(low=-1, high=np.iinfo(np.int64).max, shape=(V,), dtype=np.int64),
        "others_mask": spaces.Box(low=0, high=1, shape=(V, T), dtype=np.int8),
        "lanes": box(-pos, pos, (L, P, 2)),
        "lane_widths": box(0.0, LANE_WIDTH_BOUND, (L,)),
        "lane_mask": spaces.Box(low=0, high=1, shape=(L,), dtype=np.int8),
        "lane_ends": box(0.0, NO_LANE_END, (L,)),
        "ego_lane": spaces.Box(low=0, high=max(L - 1, 0), shape=(1,), dtype=np.int64),
        "speed_limit": box(0.0, speed, (1,)),
    })


class History:
    """The last 16 snapshots (10 Hz) of every vehicle: id -> [x, y, yaw, speed, length, width]."""

    def __init__(self):
        self.snaps: deque[dict[int, np.ndarray]] = deque(maxlen=(PAST_FRAMES - 1) * STEPS_PER_FRAME + 1)

    def clear(self) -> None:
        self.snaps.clear()

    def push(self, ids: np.ndarray, states: np.ndarray) -> None:
        self.snaps.append(dict(zip(ids.tolist(), states)))

    def replace_last(self, ids: np.ndarray, states: np.ndarray) -> None:
        """Overwrite the newest snapshot (the world changed without a step, e.g. vehicles removed)."""
        self.snaps[-1] = dict(zip(ids.tolist(), states))

    def previous(self, vid: int) -> np.ndarray | None:
        """The vehicle's state one snapshot (0.1 s) before the newest, None if it was not there."""
        return self.snaps[-2].get(vid) if len(self.snaps) >= 2 else None

    def frames(self) -> list[dict[int, np.ndarray] | None]:
        """The 4 snapshots at t-1.5 .. t s, oldest first (None where the buffer is too short)."""
        n = len(self.snaps)
        out = []
        for k in range(PAST_FRAMES - 1, -1, -1):
            back = k * STEPS_PER_FRAME
            out.append(self.snaps[n - 1 - back] if back < n else None)
        return out


def others_observation(ego: np.ndarray, history: History, max_vehicles: int) -> dict[str, np.ndarray]:
    """The others_* entries: the nearest vehicles present now, with their 2 Hz tracks."""
    V, T = max_vehicles, PAST_FRAMES
    obs = {
        "others_hist": np.zeros((V, T, 2), np.float32), "others_heading": np.zeros((V, T), np.float32),
        "others_speed": np.zeros((V, T), np.float32), "others_size": np.zeros((V, 2), np.float32),
        "others_id": np.full(V, -1, np.int64), "others_mask": np.zeros((V, T), np.int8),
    }
    frames = history.frames()
    now = frames[-1] or {}
    if not now:
        return obs
    ids = np.fromiter(now.keys(), np.int64, len(now))
    xy = np.stack([now[i][:2] for i in ids.tolist()])
    order = np.argsort(np.linalg.norm(xy - ego[:2], axis=1), kind="stable")[:V]
    for row, vid in enumerate(ids[order].tolist()):
        obs["others_id"][row] = vid
        obs["others_size"][row] = now[vid][4:6]
        for t, frame in enumerate(frames):
            state = frame.get(vid) if frame is not None else None
            if state is not None:
                obs["others_hist"][row, t] = state[:2]
                obs["others_heading"][row, t] = state[2]
                obs["others_speed"][row, t] = state[3]
                obs["others_mask"][row, t] = 1
    return obs


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def nearby_lanes(lanes: list[Lane], ego: np.ndarray, n_lanes: int, route: Lane | None = None,
                 reach: float = 12.0) -> tuple[list[tuple[Lane, float, float]], int]:
    """Up to n_lanes (lane, arclength, lateral) near the ego, right -> left, and the ego lane's index."""
    xy, yaw = ego[:2], float(ego[2])
    cands = []
    for lane in lanes:
        s, lat, heading = lane.project(xy)
        if abs(lat) < reach and _angle_diff(heading, yaw) < np.pi / 3:
            cands.append((lane, s, lat))
    chosen: list[tuple[Lane, float, float]] = []
    if route is not None:
        s, lat, _ = route.project(xy)
        chosen.append((route, s, lat))
    for cand in sorted(cands, key=lambda c: abs(c[2])):
        # alternatives that share the chosen lanes here (branches at a junction) are not neighbours
        if all(abs(cand[2] - c[2]) > 0.5 * min(cand[0].width, c[0].width) for c in chosen):
            chosen.append(cand)
    chosen = chosen[:n_lanes]
    ego_lane = chosen[0][0] if chosen else None
    chosen.sort(key=lambda c: c[2], reverse=True)  # lateral offset of the lane seen from the ego: + = lane on the right
    index = next((i for i, c in enumerate(chosen) if c[0] is ego_lane), 0)
    return chosen, index


def lanes_observation(lanes: list[Lane], ego: np.ndarray, n_lanes: int, lane_points: int,
                      lane_step: float, route: Lane | None = None) -> tuple[dict[str, np.ndarray], Lane | None]:
    """The lane entries of the observation, and the ego's lane."""
    obs = {
        "lanes": np.zeros((n_lanes, lane_points, 2), np.float32),
        "lane_widths": np.zeros(n_lanes, np.float32), "lane_mask": np.zeros(n_lanes, np.int8),
        "lane_ends": np.full(n_lanes, NO_LANE_END, np.float32),
        "ego_lane": np.zeros(1, np.int64), "speed_limit": np.zeros(1, np.float32),
    }
    chosen, index = nearby_lanes(lanes, ego, n_lanes, route)
    offsets = -LANE_BEHIND + lane_step * np.arange(lane_points)
    for i, (lane, s, _) in enumerate(chosen):
        obs["lanes"][i] = lane.sample(s + offsets)
        obs["lane_widths"][i] = lane.width
        obs["lane_mask"][i] = 1
    remaining = [lane.length - s for lane, s, _ in chosen]
    for i, left in enumerate(remaining):
        if any(other > left + LANE_END_MARGIN for other in remaining):
            obs["lane_ends"][i] = left
    if not chosen:
        return obs, None
    obs["ego_lane"][0] = index
    obs["speed_limit"][0] = chosen[index][0].speed_limit
    return obs, chosen[index][0]


def observation_map(obs: dict) -> MapRaster | None:
    """The observed lanes drawn as the recorder draws a scene's map (None when no lane is observed).

    It covers the observed lanes (30 m behind to 120 m ahead of the ego) plus ``MAP_MARGIN``:
    what the predictor's map patches of the vehicles around the ego need.
    """
    keep = np.flatnonzero(np.asarray(obs["lane_mask"]) > 0)
    if not len(keep):
        return None
    lanes = np.asarray(obs["lanes"], np.float64)[keep]
    pts = lanes.reshape(-1, 2)
    lo, hi = np.floor(pts.min(0) - MAP_MARGIN), np.ceil(pts.max(0) + MAP_MARGIN)
    return lane_map(list(lanes), np.asarray(obs["lane_widths"], np.float64)[keep], lo, hi)
