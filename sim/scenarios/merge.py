"""`merge`: highway-env's two-lane highway with an on-ramp merging in, more traffic added."""

from __future__ import annotations

import numpy as np
from highway_env.envs.merge_env import MergeEnv
from highway_env.vehicle.behavior import IDMVehicle

from sim.highway_backend import HighwayEnvScenario


class _DenserMerge(MergeEnv):
    """highway-env's merge with `extra_vehicles` more drivers on the main road and the ramp."""

    @classmethod
    def default_config(cls) -> dict:
        return {**super().default_config(), "extra_vehicles": 6}

    def _make_vehicles(self) -> None:
        super()._make_vehicles()
        road, rng = self.road, self.np_random
        slots = [(("a", "b", int(rng.integers(2))), x) for x in rng.uniform(45.0, 220.0, self.config["extra_vehicles"])]
        slots += [(("j", "k", 0), x) for x in rng.uniform(20.0, 140.0, max(self.config["extra_vehicles"] // 3, 1))]
        for lane_index, x in slots:
            pos = road.network.get_lane(lane_index).position(float(x), 0.0)
            if all(np.linalg.norm(v.position - pos) > 12.0 for v in road.vehicles):
                road.vehicles.append(IDMVehicle(road, pos, speed=float(rng.uniform(20.0, 27.0))))


class Merge(HighwayEnvScenario):
    """Ego on the main road; ramp drivers merge into its right lane; ends at the road's end."""

    name = "merge"
    hw_class = _DenserMerge
    scenario_config = {"duration": 20.0, "ego_speed": 25.0}
    traffic_speed = 25.0
    speed_limit = 30.0  # highway-env leaves its merge lanes at the 20 m/s default

    def hw_config_for(self, config: dict) -> dict:
        return {"extra_vehicles": int(round(6 * config["density"]))}
