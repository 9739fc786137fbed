"""`sumo-highway`: SUMO, a straight three-lane 2.5 km motorway at 120 km/h."""

from __future__ import annotations

from sim.sumo_backend import SumoScenario


class SumoHighway(SumoScenario):
    """Three lanes, ~5400 veh/h at density 1; the ego enters at ~400 m after a 30 s pre-run."""

    name = "sumo-highway"
    network = "highway"
    ego_route_edges = ("main",)
    ego_start_lane = 1
    ego_start_pos = 400.0
    prerun = 30.0
    scenario_config = {"duration": 40.0, "ego_speed": 25.0}

    def flows(self, density: float) -> list[tuple[str, str, float]]:
        return [("main", "main", 5400.0 * density)]
