"""Your own agent in the benchmark: lane keeping and a time gap to the car ahead, from the observation alone.

Run it against built-in prediction modes, on the same seeds, from this folder:

    cd examples
    prefcvae bench --agent my_agent:make --modes controlled,cv --scenarios cut-in --episodes 4 --out ../runs/my-agent

``--agent MODULE:FACTORY`` imports MODULE from the current folder (or PYTHONPATH) and calls
FACTORY(spec) once per episode (``spec``: scenario, seed, options...). The agent needs
``reset(seed, info)`` and ``act(obs, info) -> [acceleration m/s^2, steering rad]`` (see
``benchmarks.engine.agents``). It gets the same metrics, tables and plots as the built-in modes.
"""

from __future__ import annotations

import numpy as np


class LaneKeeper:
    """Holds its speed at reset, follows its lane (pure pursuit), brakes to keep 1.5 s behind a leader."""

    name = "lane-keeper"

    def __init__(self, spec=None, gain: float = 0.5, time_gap: float = 1.5) -> None:
        self.spec, self.gain, self.time_gap = spec, gain, time_gap
        self.speed: float | None = None
        self.calls = 0

    def reset(self, seed: int, info: dict) -> None:
        self.speed, self.calls = None, 0

    def act(self, obs: dict, info: dict) -> np.ndarray:
        x, y, yaw, v, length = (float(a) for a in obs["ego"][:5])
        if self.speed is None:
            self.speed = v
        self.calls += 1
        # positions relative to the ego, in its frame (x ahead, y to the left)
        c, s = np.cos(yaw), np.sin(yaw)

        def ego_frame(xy):
            d = np.asarray(xy, np.float64) - (x, y)
            return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)

        lane = ego_frame(obs["lanes"][int(obs["ego_lane"][0])])
        ahead = lane[lane[:, 0] > max(8.0, v)]
        tx, ty = ahead[0] if len(ahead) else lane[-1]
        steer = np.arctan(2.0 * length * ty / max(tx * tx + ty * ty, 1.0))  # pure pursuit

        others = ego_frame(obs["others_hist"][:, -1])
        leader = (obs["others_id"] >= 0) & (np.abs(others[:, 1]) < 2.0) & (others[:, 0] > 0)
        accel = self.gain * (self.speed - v)
        if leader.any():
            gap = others[leader, 0].min() - length
            accel = min(accel, 2.0 * (gap - self.time_gap * v) / max(v, 1.0))
        return np.array([np.clip(accel, -6.0, 3.0), np.clip(steer, -0.5, 0.5)], dtype=np.float32)


def make(spec) -> LaneKeeper:
    """The factory ``--agent my_agent:make`` calls with each episode's spec."""
    return LaneKeeper(spec)
