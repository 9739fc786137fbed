"""`highway`: highway-env's 4-lane straight highway in dense traffic."""

from __future__ import annotations

from highway_env.envs.highway_env import HighwayEnv

from sim.highway_backend import HighwayEnvScenario


class Highway(HighwayEnvScenario):
    """Four lanes, 24 IDM drivers of mixed styles around the ego, 40 s."""

    name = "highway"
    hw_class = HighwayEnv
    scenario_config = {"duration": 40.0, "ego_speed": 25.0}
    traffic_speed = 25.0
    cull_behind = 100.0  # m

    def hw_config_for(self, config: dict) -> dict:
        return {"lanes_count": 4, "vehicles_count": int(round(24 * config["density"])),
                "vehicles_density": 2.0 * config["density"], "ego_spacing": 1.5}

    def _after_road_step(self) -> None:
        # drivers left far behind cannot interact with the ego again; dropping them keeps
        # highway-env's all-pairs neighbour search cheap
        ego_x = self.ego_vehicle.position[0]
        self.road.vehicles = [v for v in self.road.vehicles if v.position[0] > ego_x - self.cull_behind]
