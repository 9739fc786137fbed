"""`intersection`: highway-env's urban 4-way junction at nuScenes-like speeds (<= 10 m/s)."""

from __future__ import annotations

from highway_env.envs.intersection_env import IntersectionEnv

from sim.geometry import Lane
from sim.highway_backend import HighwayEnvScenario


class Intersection(HighwayEnvScenario):
    """Ego crosses straight from the south arm to the north; traffic spawns on every arm."""

    name = "intersection"
    hw_class = IntersectionEnv
    revision = 2  # 2: the traffic keeps highway-env's priority rules (RegulatedRoad) at the junction
    scenario_config = {"duration": 20.0, "ego_speed": 8.0}
    traffic_speed = 8.0

    def hw_config_for(self, config: dict) -> dict:
        return {"destination": "o2", "initial_vehicle_count": int(round(10 * config["density"])),
                "spawn_probability": min(0.06 * config["density"], 1.0)}  # per 0.1 s step

    def _route(self) -> Lane | None:
        # the corridor from the south entry (o0) to the north exit (o2) through the junction
        return next(ln for ln in self.lanes if ln.name.startswith("o0-ir0-0") and ln.name.endswith("-o2-0"))

    def _after_road_step(self) -> None:
        # what IntersectionEnv.step does after each decision (we bypass its step)
        self.hw._clear_vehicles()
        self.hw._spawn_vehicle(spawn_probability=self.hw.config["spawn_probability"])
