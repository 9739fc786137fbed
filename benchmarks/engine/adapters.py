"""Glue between the three contracts: simulator observation -> predictor -> planner.

Simulator observation (``sim``, V surrounding vehicles sorted by distance to the ego):
``ego`` [6] = x, y, yaw, speed, length, width; ``others_hist`` [V, 4, 2] world positions at
2 Hz, oldest first; ``others_heading`` / ``others_speed`` [V, 4]; ``others_size`` [V, 2];
``others_id`` [V] (-1 = padding); ``others_mask`` [V, 4] (1 = valid frame); ``lanes``
[L, P, 2], ``lane_widths`` [L], ``lane_mask`` [L], ``lane_ends`` [L], ``ego_lane`` [1], ``speed_limit`` [1].

Predictor (``predictor.api.Predictor.predict``): history [A, 4, 2] world, NaN = missing,
returns futures [A, K, 12, 2] at t + 0.5 s .. t + 6.0 s.

Planner (``planner``): ``EgoState(x, y, yaw, speed)``, ``Reference(lanes, widths, ego_lane,
desired_speed, speed_limit, lane_mask)``, ``Obstacles(centers [M, K, T, 2], sizes [M, 2],
headings [M, K, T] | None, dt=0.5)`` at times dt .. T*dt after *now*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.timegrid import FRAME_DT, FUTURE_FRAMES


@dataclass
class Neighbours:
    """The valid surrounding vehicles of one observation, nearest first."""

    ids: np.ndarray  # [A] int64
    history: np.ndarray  # [A, 4, 2] world, NaN where the frame is missing
    headings: np.ndarray  # [A] current heading (rad)
    speeds: np.ndarray  # [A] current speed (m/s)
    sizes: np.ndarray  # [A, 2] length, width
    distances: np.ndarray  # [A] centre distance to the ego (m)

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """Current positions [A, 2]."""
        return self.history[:, -1]


def neighbours(obs: dict, max_agents: int | None = None) -> Neighbours:
    """The vehicles present now (valid current frame, real id), nearest first, at most ``max_agents``."""
    ids = np.asarray(obs["others_id"], dtype=np.int64)
    mask = np.asarray(obs["others_mask"]) > 0  # [V, 4]
    keep = (ids >= 0) & mask[:, -1]
    hist = np.asarray(obs["others_hist"], dtype=np.float64).copy()  # [V, 4, 2]
    hist[~mask] = np.nan
    ego_xy = np.asarray(obs["ego"][:2], dtype=np.float64)
    dist = np.linalg.norm(np.nan_to_num(hist[:, -1]) - ego_xy, axis=-1)
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(dist[idx], kind="stable")]  # the sim sorts already; do not rely on it
    if max_agents is not None:
        idx = idx[:max_agents]
    return Neighbours(
        ids=ids[idx],
        history=hist[idx],
        headings=np.asarray(obs["others_heading"], dtype=np.float64)[idx, -1],
        speeds=np.asarray(obs["others_speed"], dtype=np.float64)[idx, -1],
        sizes=np.asarray(obs["others_size"], dtype=np.float64)[idx],
        distances=dist[idx],
    )


def constant_velocity_tracks(nb: Neighbours, k: int) -> np.ndarray:
    """Constant-velocity futures from the current speed and heading: [A, k, 12, 2]."""
    t = FRAME_DT * np.arange(1, FUTURE_FRAMES + 1)  # [12]
    vel = nb.speeds[:, None] * np.stack([np.cos(nb.headings), np.sin(nb.headings)], -1)  # [A, 2]
    tracks = nb.positions[:, None, :] + t[None, :, None] * vel[:, None, :]  # [A, 12, 2]
    return np.repeat(tracks[:, None], k, axis=1)


def shift_tracks(tracks: np.ndarray, origins: np.ndarray, delay: float) -> np.ndarray:
    """Re-time futures predicted ``delay`` s ago so that they start at now.

    ``tracks`` [A, K, 12, 2] at 0.5 .. 6.0 s after the prediction, ``origins`` [A, 2] the
    positions at the prediction time. Returns [A, K, 12, 2] at delay + 0.5 .. delay + 6.0 s,
    extrapolating the last predicted velocity past 6 s.
    """
    if delay <= 1e-9:
        return tracks
    a, k = tracks.shape[:2]
    full = np.concatenate([np.broadcast_to(origins[:, None, None, :], (a, k, 1, 2)), tracks], axis=2)
    times = FRAME_DT * np.arange(FUTURE_FRAMES + 1)  # [13] including the origin
    want = delay + FRAME_DT * np.arange(1, FUTURE_FRAMES + 1)  # [12]
    seg = np.clip(np.floor(want / FRAME_DT).astype(int), 0, FUTURE_FRAMES - 1)  # segment index per wanted time
    frac = (want - times[seg]) / FRAME_DT  # > 1 past the horizon: linear extrapolation
    p0, p1 = full[:, :, seg], full[:, :, seg + 1]  # [A, K, 12, 2]
    return p0 + frac[None, None, :, None] * (p1 - p0)


def track_headings(tracks: np.ndarray, origins: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Headings [A, K, T] along futures [A, K, T, 2]; the current heading where a vehicle stands still."""
    a, k = tracks.shape[:2]
    prev = np.concatenate([np.broadcast_to(origins[:, None, None, :], (a, k, 1, 2)), tracks[:, :, :-1]], axis=2)
    d = tracks - prev
    head = np.arctan2(d[..., 1], d[..., 0])
    still = np.linalg.norm(d, axis=-1) < 0.05  # < 0.1 m/s over 0.5 s: direction is noise
    return np.where(still, current[:, None, None], head)


def ego_state(obs: dict):
    """The planner's EgoState from the observation's ``ego`` vector."""
    from planner import EgoState

    x, y, yaw, speed = (float(v) for v in np.asarray(obs["ego"])[:4])
    return EgoState(x=x, y=y, yaw=yaw, speed=speed)


LANE_END_LOOKAHEAD_S = 6.0  # a lane ending sooner than this at the ego's speed is not a lane to change into


def reference(obs: dict, speed_factor: float = 1.0):
    """The planner's Reference: the observation's lanes, desired speed = factor x speed limit.

    A lane that ends within LANE_END_LOOKAHEAD_S at the ego's speed (or 30 m) while its neighbour
    goes on (``lane_ends``: a merge's acceleration lane) is not drivable: the planner never changes
    into it (the ego's own lane always stays drivable)."""
    from planner import Reference

    limit = float(np.asarray(obs["speed_limit"]).reshape(-1)[0])
    mask = np.asarray(obs["lane_mask"]).astype(bool)
    if "lane_ends" in obs:
        reach = max(30.0, LANE_END_LOOKAHEAD_S * float(np.asarray(obs["ego"])[3]))
        mask = mask & (np.asarray(obs["lane_ends"]) > reach)
    return Reference(
        lanes=np.asarray(obs["lanes"], dtype=np.float64),
        widths=np.asarray(obs["lane_widths"], dtype=np.float64),
        ego_lane=int(np.asarray(obs["ego_lane"]).reshape(-1)[0]),
        desired_speed=speed_factor * limit,
        speed_limit=limit,
        lane_mask=mask,
    )


def obstacles(tracks: np.ndarray, nb: Neighbours):
    """The planner's Obstacles from futures [A, K, 12, 2] already timed from now."""
    from planner import Obstacles

    heads = track_headings(tracks, nb.positions, nb.headings)
    return Obstacles(centers=np.asarray(tracks, dtype=np.float64), sizes=nb.sizes.copy(),
                     headings=heads, dt=FRAME_DT)
