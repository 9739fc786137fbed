"""A user's own agent, as a user would write it, for ``prefcvae bench --agent example_agents:LaneKeeper``.

Constant speed (the speed at reset) and lane keeping (pure pursuit on the ego lane of the
observation); it ignores the traffic. It knows the simulator only through the observation.
"""

from __future__ import annotations

import numpy as np

from common.kinematics import pure_pursuit_steer


class LaneKeeper:
    """reset(seed, info) / act(obs, info) -> [accel, steer]."""

    name = "lane-keeper"

    def __init__(self, spec=None, gain: float = 0.5) -> None:
        self.spec, self.gain = spec, gain
        self.speed: float | None = None
        self.calls = 0

    def reset(self, seed: int, info: dict) -> None:
        self.speed, self.calls = None, 0

    def act(self, obs: dict, info: dict) -> np.ndarray:
        ego = np.asarray(obs["ego"], dtype=np.float64)
        if self.speed is None:
            self.speed = float(ego[3])
        lane = np.asarray(obs["lanes"][int(obs["ego_lane"][0])], dtype=np.float64)
        ahead = lane[np.argmin(np.abs(np.linalg.norm(lane - ego[:2], axis=1) - max(8.0, ego[3])))]
        self.calls += 1
        return np.array([self.gain * (self.speed - ego[3]), pure_pursuit_steer(ego[:3], ahead, 5.0, 0.5)],
                        dtype=np.float32)


def lane_keeper(spec) -> LaneKeeper:
    """The factory ``--agent`` calls with the episode spec."""
    return LaneKeeper(spec)


class NoAct:
    """Not an agent: it has no act()."""

    def reset(self, seed, info):
        pass
