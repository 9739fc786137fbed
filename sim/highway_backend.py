"""highway-env (1.12) backend: a highway-env env supplies the road and the IDM traffic.

The ego is highway-env's own kinematic ``Vehicle`` (ContinuousAction's vehicle class), driven
directly with physical ``{"acceleration", "steering"}`` each 0.1 s step (simulation and policy
frequency 10 Hz), so the IDM drivers react to it. We never call highway-env's ``step``: its
observation and reward are not ours, and its 1.12 ``_rewards`` for merge/roundabout tests
``action in [0, 2]``, which raises for a continuous action array. The env is therefore wrapped in
a subclass whose ``_rewards``/``_reward`` are neutral (``reset`` calls ``_info`` -> ``_rewards``).

Every surrounding vehicle is an ``IDMVehicle`` whose per-instance parameters come from its drawn
style (:func:`apply_style`).
"""

from __future__ import annotations

import os

import numpy as np
from highway_env.road.lane import StraightLane

from common.geometry import rect_overlap
from common.timegrid import SIM_DT
from sim import highway_fast_road
from sim.base import DrivingEnv
from sim.geometry import Lane, source_to_sink_paths
from sim.styles import driver_params

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # highway-env imports pygame; never open a window


class _NeutralReward:
    """Mixin: highway-env's reward is unused (and broken for continuous merge actions in 1.12)."""

    def _rewards(self, action) -> dict[str, float]:
        return {}

    def _reward(self, action) -> float:
        return 0.0


def apply_style(vehicle, aggressiveness: float, base_speed: float) -> None:
    """Set an IDMVehicle's car-following (IDM) and lane-change (MOBIL) parameters from a style."""
    p = driver_params(aggressiveness)
    vehicle.target_speed = p.speed_factor * base_speed
    vehicle.TIME_WANTED = p.time_headway
    vehicle.DISTANCE_WANTED = p.min_gap + vehicle.LENGTH  # highway-env measures centre to centre
    vehicle.COMFORT_ACC_MAX = p.max_accel
    vehicle.COMFORT_ACC_MIN = -p.comfort_decel
    vehicle.POLITENESS = p.politeness
    vehicle.LANE_CHANGE_MIN_ACC_GAIN = p.lane_change_gain
    vehicle.LANE_CHANGE_MAX_BRAKING_IMPOSED = 1.0 + p.assertiveness


def network_corridors(network, step: float = 2.0, default_speed: float = 30.0) -> list[Lane]:
    """Every source-to-sink chain of lanes of a highway-env RoadNetwork, as long polylines."""
    lanes = {(f, t, i): lane for f, tos in network.graph.items() for t, ls in tos.items() for i, lane in enumerate(ls)}

    def pts(lane):
        if isinstance(lane, StraightLane):  # two points are exact and keep projections cheap
            return np.array([lane.position(0.0, 0.0), lane.position(lane.length, 0.0)])
        s = np.append(np.arange(0.0, lane.length, step), lane.length)
        return np.array([lane.position(v, 0.0) for v in s])

    ends = {k: (ln.position(0, 0), ln.position(ln.length, 0)) for k, ln in lanes.items()}
    succ = {k: [j for j in lanes if j[0] == k[1] and np.linalg.norm(ends[j][0] - ends[k][1]) < 1.0] for k in lanes}
    out = []
    for path in source_to_sink_paths(succ):
        first = lanes[path[0]]
        points = np.concatenate([pts(lanes[k]) for k in path])
        out.append(Lane(points, float(first.width_at(0)), float(first.speed_limit or default_speed),
                        name="/".join(f"{f}-{t}-{i}" for f, t, i in path)))
    return out


class HighwayEnvScenario(DrivingEnv):
    """Base of the highway-env scenarios: subclasses name the env class and its config."""

    backend = "highway"  # the simulator behind every subclass (sim.backend_of reads it)
    hw_class: type = None
    fast_road = True  # False: highway-env's own Road and RoadNetwork (the speed benchmark's baseline)
    hw_config: dict = {}
    traffic_speed = 25.0  # m/s, the "normal" driver's desired speed before the style factor
    speed_limit: float | None = None  # m/s reported for every lane (None: highway-env's lane limits)

    @property
    def road_speed(self) -> float:
        """The normal driver's desired speed (``traffic_speed``: highway-env's lane limits do not set it)."""
        return float(self.traffic_speed)

    def _hw(self):
        if getattr(self, "hw", None) is None:
            cls = type(f"Neutral{self.hw_class.__name__}", (_NeutralReward, self.hw_class), {})
            config = {
                "action": {"type": "ContinuousAction", "acceleration_range": self.config["accel_range"],
                           "steering_range": self.config["steer_range"]},
                "observation": {"type": "Kinematics"},
                "simulation_frequency": int(round(1 / SIM_DT)), "policy_frequency": int(round(1 / SIM_DT)),
                "other_vehicles_type": "highway_env.vehicle.behavior.IDMVehicle",
                "duration": 10_000, "offscreen_rendering": True,
            }
            config.update(self.hw_config_for(self.config))
            self.hw = cls(config=config)
        return self.hw

    def hw_config_for(self, config: dict) -> dict:
        """The highway-env config of this scenario given our options."""
        return dict(self.hw_config)

    def _start(self, seed: int) -> None:
        hw = self._hw()
        hw.reset(seed=seed)
        if self.fast_road:
            highway_fast_road.install(hw.road)  # the same behaviour, with less Python per step
        self.road = hw.road
        self.ego_vehicle = hw.vehicle
        # not solid: highway-env then neither pushes the ego and its partner apart nor stops them
        # when it predicts a crash, so the boxes really overlap and our test sees it (it flags ``hit``)
        self.ego_vehicle.solid = False
        if self.config["ego_speed"] is not None:
            self.ego_vehicle.speed = float(self.config["ego_speed"])
        self.ego_vehicle.action = {"acceleration": 0.0, "steering": 0.0}
        self._next_id = 0
        self.lanes = network_corridors(self.road.network)
        if self.speed_limit is not None:
            for lane in self.lanes:
                lane.speed_limit = float(self.speed_limit)
        self.route = self._route()
        self._adopt_new_vehicles()

    def _route(self) -> Lane | None:
        """The ego's route corridor (junction scenarios), else None."""
        return None

    def _adopt_new_vehicles(self) -> None:
        """Give every vehicle not seen before an integer id and a style."""
        for v in self.road.vehicles:
            if v is self.ego_vehicle or getattr(v, "pref_id", None) is not None:
                continue
            v.pref_id = self._next_id
            self._next_id += 1
            if hasattr(v, "TIME_WANTED"):
                apply_style(v, self._style_of(v.pref_id), self.traffic_speed)

    def _after_road_step(self) -> None:
        """Scenario hook after each 0.1 s (spawning, clearing)."""

    def _advance(self, accel: float, steer: float) -> None:
        ego = self.ego_vehicle
        accel = max(accel, -ego.speed / SIM_DT)  # no reversing
        ego.act({"acceleration": accel, "steering": steer})
        self.road.act()
        self.road.step(SIM_DT)
        self._after_road_step()
        self._adopt_new_vehicles()

    def _ego(self) -> np.ndarray:
        v = self.ego_vehicle
        return np.array([v.position[0], v.position[1], v.heading, v.speed, v.LENGTH, v.WIDTH])

    def _traffic(self) -> tuple[np.ndarray, np.ndarray]:
        vs = [v for v in self.road.vehicles if v is not self.ego_vehicle]
        if not vs:
            return np.zeros(0, np.int64), np.zeros((0, 6))
        ids = np.array([v.pref_id for v in vs], np.int64)
        states = np.array([[v.position[0], v.position[1], v.heading, v.speed, v.LENGTH, v.WIDTH] for v in vs])
        return ids, states

    def _collision(self, ego, ids, states):
        """Box overlap with a vehicle (its id) or with a road object such as the merge-lane end (-1)."""
        own = super()._collision(ego, ids, states)
        if own is None and self.road.objects:
            boxes = np.array([[o.position[0], o.position[1], o.heading, o.LENGTH, o.WIDTH] for o in self.road.objects])
            if rect_overlap(ego[[0, 1, 2, 4, 5]], boxes).any():
                return -1
        return own

    def _vehicle(self, vid: int):
        return next((v for v in self.road.vehicles if getattr(v, "pref_id", None) == vid), None)

    def _event_start(self, ev) -> None:
        v = self._vehicle(ev.vehicle)
        if v is None or not hasattr(v, "TIME_WANTED"):
            return
        if ev.kind == "brake":  # IDM toward a standstill: it brakes at its limit (ACC_MAX)
            ev.saved = v.target_speed
            v.target_speed = self.event_plan.brake_speed + 0.1
        else:  # into the ego's lane now, whatever MOBIL would say (braking as it moves in if the plan says so)
            ev.saved = (v.enable_lane_change, v.target_speed)
            v.target_lane_index = self.ego_vehicle.lane_index
            v.enable_lane_change = False
            if self.event_plan.cut_in_decel > 0:
                v.target_speed = max(0.1, v.speed - self.event_plan.cut_in_decel * self.event_plan.duration)

    def _event_end(self, ev) -> None:
        v = self._vehicle(ev.vehicle)
        if v is None or ev.saved is None:
            return
        if ev.kind == "brake":
            v.target_speed = ev.saved
        else:
            v.enable_lane_change, v.target_speed = ev.saved

    def _remove(self, vids: list[int]) -> None:
        gone = set(vids)
        self.road.vehicles = [v for v in self.road.vehicles if getattr(v, "pref_id", None) not in gone]

    def reported_collision(self) -> int | None:
        """highway-env's own verdict (its ``hit`` flag, sticky): the nearest vehicle's id, -1 for none; not trusted."""
        if not (getattr(self.ego_vehicle, "hit", False) or getattr(self.ego_vehicle, "crashed", False)):
            return None
        ids, states = self._traffic()
        if not len(ids):
            return -1
        return int(ids[np.argmin(np.linalg.norm(states[:, :2] - self._ego()[:2], axis=1))])

    def close(self):
        if getattr(self, "hw", None) is not None:
            self.hw.close()
            self.hw = None
