"""Backend-neutral driving env: config, ego safety tests, reward, observation and info.

A backend subclass provides the world (``_start``, ``_advance``, ``_ego``, ``_traffic``,
``lanes``, ``route``, ``_style_of``); this class turns it into the gymnasium contract
(see :mod:`sim.observation`). One ``step`` is 0.1 s; the action is Box float32[2] =
[acceleration m/s^2, steering angle rad], clipped to ``accel_range`` / ``steer_range``; a non-finite
or malformed action is an ``InputError`` (the state would turn NaN and the episode never end).

Reward per step (documented contract)::

    r = progress / (speed_limit * dt)          # ~1 when driving at the limit along the lane
        - collision_penalty * collision        # 10 by default, the episode terminates
        - offroad_penalty * offroad            # 10 by default, the episode terminates
        - comfort_weight * ((a / 3)^2 + (steer / 0.3)^2)   # 0.02 by default

Terminates on a collision of the ego (own rectangle-overlap test) or when the ego's centre is
more than ``offroad_margin`` m outside every lane; truncates after ``duration`` s or at the end
of the ego's lane (the end of the road or route). ``reset`` first runs ``warmup`` s with the
ego following its lane (IDM behind its leader, pure pursuit) so the 2 Hz history is full at
t = 0; a start where the ego collides during the warm-up is redrawn with another seed.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from common.errors import InputError
from common.timegrid import SIM_DT
from sim.collisions import BoxCollisions
from sim.events import Event, EventPlan, schedule
from sim.forking import Forking
from sim.geometry import Lane, LaneMap, time_to_collision
from sim.lane_follower import lane_follow_action
from sim.observation import History, lanes_observation, observation_space, others_observation
from sim.options import check_options
from sim.scripted import ScriptedEvents
from sim.start import unsafe_at_start
from sim.styles import StylePopulation, style_label

BASE_CONFIG: dict[str, Any] = {
    "duration": 40.0,  # s, truncation
    "warmup": 1.5,  # s of lane following before t = 0 so the history is full
    "max_vehicles": 16,
    "n_lanes": 4,
    "lane_points": 31,
    "lane_step": 5.0,
    "mix": None,  # population mix {label: weight}, a label, or an aggressiveness for everyone
    "density": 1.0,  # traffic density multiplier (backend-specific meaning, 1 = scenario default)
    "ego_speed": None,  # m/s at reset (None: scenario default)
    "accel_range": (-6.0, 3.0),
    "steer_range": (-0.5, 0.5),
    "collision_penalty": 10.0,
    "offroad_penalty": 10.0,
    "offroad_margin": 1.0,
    "comfort_weight": 0.02,
    "render_size": (600, 300),
    "render_span": 100.0,  # m shown along the image width
}


class DrivingEnv(Forking, ScriptedEvents, BoxCollisions, gym.Env):
    """The gymnasium face of every scenario."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    backend_config: dict[str, Any] = {}  # options only this backend has, with their defaults
    scenario_config: dict[str, Any] = {}
    event_plan: EventPlan | None = None  # the hard scenarios' scripted events (sim.events)
    # raised whenever a change to the scenario changes its episodes; episode fingerprints carry it
    # (benchmarks.engine.runs.spec_hash), so a resumed run never mixes two versions of a scenario
    revision: int = 1

    def __init__(self, seed: int | None = None, render_mode: str | None = "rgb_array", **options):
        config = check_options(self.name, self.defaults(), options)  # a bad option fails here, not mid-episode
        self.config = config
        self.render_mode = render_mode
        self.observation_space = observation_space(config["max_vehicles"], config["n_lanes"], config["lane_points"])
        lo, hi = zip(config["accel_range"], config["steer_range"])
        self.action_space = spaces.Box(np.array(lo, np.float32), np.array(hi, np.float32), dtype=np.float32)
        self._default_seed = seed
        self._episode = 0
        self.history = History()
        self.lanes: list[Lane] = []
        self.route: Lane | None = None
        self.styles: dict[int, float] = {}
        self.events: list[Event] = []  # this episode's scripted events (hard scenarios)
        self.cleared_at_start = 0  # vehicles removed at reset for a valid start
        self._last_obs = None

    name = "driving"

    @property
    def road_speed(self) -> float:
        """m/s a driver of speed factor 1 (a ``normal`` style) wants here: the median lane speed limit
        (SUMO's drivers want factor x limit); highway-env scenarios override it with their traffic speed."""
        return float(np.median([lane.speed_limit for lane in self.lanes])) if self.lanes else float("nan")

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """Every option of this scenario with its default value."""
        return {**BASE_CONFIG, **cls.backend_config, **cls.scenario_config}

    # --- backend hooks -----------------------------------------------------------------
    def _start(self, seed: int) -> None:
        """Build a new episode's world for this seed."""
        raise NotImplementedError

    def _advance(self, accel: float, steer: float) -> None:
        """Advance the world by one 0.1 s step with the ego's control."""
        raise NotImplementedError

    def _ego(self) -> np.ndarray:
        """Ego [6] = x, y, yaw, speed, length, width."""
        raise NotImplementedError

    def _traffic(self) -> tuple[np.ndarray, np.ndarray]:
        """Surrounding vehicles now: ids int64[N], states float64[N, 6] (ego layout)."""
        raise NotImplementedError

    # --- gymnasium API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._episode == 0:
            seed = self._default_seed
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(2**31 - 1))
        self._episode += 1
        for _attempt in range(5):  # a start that crashes during the warm-up is redrawn
            self.population = StylePopulation(self.config["mix"], episode_seed + 1)
            self.styles = {}
            self.history.clear()
            self._start(episode_seed)
            self.lane_map = LaneMap(self.lanes)
            if self._warm_up():
                self._clear_start()
                break
            episode_seed = (episode_seed + 7919) % (2**31 - 1)
        self.time, self.progress = 0.0, 0.0
        plan = self.event_plan
        self.events = [] if plan is None else schedule(plan, episode_seed, float(self.config["duration"]))
        self._route_done = False
        obs, ego_lane = self._observe()
        self._ego_lane = ego_lane
        info = self._info(collision_with=None, offroad=False)
        info["collision_kind"], info["at_fault"] = None, False
        return obs, info

    def _action(self, action) -> np.ndarray:
        """The action as [accel, steer] clipped to the action space; InputError if it is not 2 finite numbers."""
        try:
            a = np.asarray(action, np.float64).reshape(2)
        except (TypeError, ValueError):
            raise InputError(f"{self.name}: action must be [acceleration, steering], got {action!r}") from None
        if not np.isfinite(a).all():
            raise InputError(f"{self.name}: action must be finite, got {a.tolist()}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    def step(self, action):
        a = self._action(action)
        before = self._ego()
        self._run_events()
        self._advance(float(a[0]), float(a[1]))
        self._record()
        self.time += SIM_DT
        ego = self._ego()
        ids, states = self._traffic()
        collision_with = self._collision(ego, ids, states)
        collision = None if collision_with is None else self._classify(before, ego, collision_with, ids, states, a[0])
        offroad = self.lane_map.edge_excess(ego[:2]) > self.config["offroad_margin"]
        obs, ego_lane = self._observe()
        step_progress = progress_along(before, ego, ego_lane or self._ego_lane)
        self._ego_lane = ego_lane or self._ego_lane
        self.progress += step_progress
        cfg = self.config
        limit = max(float(obs["speed_limit"][0]), 1.0)
        reward = (step_progress / (limit * SIM_DT) - cfg["collision_penalty"] * (collision_with is not None)
                  - cfg["offroad_penalty"] * offroad
                  - cfg["comfort_weight"] * ((a[0] / 3.0) ** 2 + (a[1] / 0.3) ** 2))
        terminated = collision_with is not None or offroad
        truncated = (not terminated) and (self.time >= cfg["duration"] - 1e-9 or self._route_done)
        info = self._info(collision_with=collision_with, offroad=offroad, ids=ids, states=states)
        info["collision_kind"] = None if collision is None else collision.kind
        info["at_fault"] = bool(collision is not None and collision.at_fault)
        return obs, float(reward), bool(terminated), bool(truncated), info

    def simulate(self, action) -> None:
        """Advance the world one step without building the observation (for speed measurements)."""
        a = self._action(action)
        self._advance(float(a[0]), float(a[1]))

    def render(self, overlays=()):
        """Top-down uint8 [H, W, 3]; `overlays` = [(world points [N, 2], (r, g, b)[, width px])]."""
        from sim.render import render_topdown

        _, states = self._traffic()
        return render_topdown(self.lanes, self._ego(), states, self.config["render_size"],
                              self.config["render_span"], overlays)

    # --- pieces ------------------------------------------------------------------------
    def _warm_up(self) -> bool:
        """Drive ``warmup`` s with the lane follower (:mod:`sim.lane_follower`); False if it collided meanwhile."""
        self._record()
        speed = float(self._ego()[3])
        for _ in range(int(round(self.config["warmup"] / SIM_DT))):
            obs, _ = self._observe()
            self._advance(*(float(v) for v in lane_follow_action(obs, desired_speed=speed)))
            self._record()
            ids, states = self._traffic()
            if self._collision(self._ego(), ids, states) is not None:
                return False
        return True

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The world now, for recorders: ego [6], traffic ids int64[N] and states float64[N, 6]
        (x, y, yaw, speed, length, width)."""
        ids, states = self._traffic()
        return self._ego().astype(np.float64), np.asarray(ids, np.int64), np.asarray(states, np.float64)

    def _clear_start(self) -> None:
        """Remove the vehicles that make t = 0 unsafe for the ego (:mod:`sim.start`)."""
        ids, states = self._traffic()
        unsafe = unsafe_at_start(self._ego(), ids, states, self.styles)
        if unsafe:
            self._remove(unsafe)
            ids, states = self._traffic()
            self.history.replace_last(ids, states)
        self.cleared_at_start = len(unsafe)

    def _remove(self, vids: list[int]) -> None:
        """Take these vehicles out of the world now (backend hook)."""
        raise NotImplementedError

    def _style_of(self, vid: int) -> float:
        """The style of a vehicle, drawn (and applied by the backend) on first sight."""
        if vid not in self.styles:
            self.styles[vid] = self.population.draw()
        return self.styles[vid]

    def _record(self) -> None:
        ids, states = self._traffic()
        self.history.push(ids, states)

    def _observe(self) -> tuple[dict[str, np.ndarray], Lane | None]:
        ego = self._ego()
        cfg = self.config
        obs = {"ego": ego.astype(np.float32)}
        obs.update(others_observation(ego, self.history, cfg["max_vehicles"]))
        lane_obs, ego_lane = lanes_observation(self.lanes, ego, cfg["n_lanes"], cfg["lane_points"],
                                               cfg["lane_step"], self.route)
        obs.update(lane_obs)
        if ego_lane is not None:  # lanes are source-to-sink chains: their end is the end of the road
            s, _, _ = ego_lane.project(ego[:2])
            self._route_done = s >= ego_lane.length - ego[4]  # stop before the backend retires the ego
        self._last_obs = obs
        return obs, ego_lane

    def _info(self, collision_with: int | None, offroad: bool, ids=None, states=None) -> dict[str, Any]:
        ego = self._ego()
        if ids is None:
            ids, states = self._traffic()
        dist = np.linalg.norm(states[:, :2] - ego[:2], axis=1) if len(ids) else np.zeros(0)
        return {
            "collision": collision_with is not None,
            "collision_with": collision_with,
            "simulator_collision_with": self.reported_collision(),
            "offroad": bool(offroad),
            "min_ttc": time_to_collision(ego, states),
            "min_distance": float(dist.min()) if len(dist) else float("inf"),
            "styles": dict(self.styles),
            "style_labels": {k: style_label(v) for k, v in self.styles.items()},
            "time": round(self.time, 6),
            "progress": self.progress,
            "scenario": self.name,
            "cleared_at_start": self.cleared_at_start,
            "events": [{"time": e.started, "scheduled": e.time, "kind": e.kind, "vehicle": e.vehicle}
                       for e in self.events if e.vehicle is not None],
        }


def progress_along(before: np.ndarray, after: np.ndarray, lane: Lane | None) -> float:
    """Displacement (m) from ``before`` to ``after`` along the lane's direction (the straight distance without a lane)."""
    disp = after[:2] - before[:2]
    if lane is None:
        return float(np.linalg.norm(disp))
    _, _, heading = lane.project(after[:2])
    return float(disp[0] * np.cos(heading) + disp[1] * np.sin(heading))
