"""`sumo-merge`: SUMO, a two-lane motorway with an on-ramp and a 250 m acceleration lane."""

from __future__ import annotations

from sim.sumo_backend import SumoScenario


class SumoMerge(SumoScenario):
    """The ego drives the main road's right lane past the ramp, where ramp drivers merge in."""

    name = "sumo-merge"
    network = "merge"
    ego_route_edges = ("up", "acc", "down")
    ego_start_lane = 0
    ego_start_pos = 350.0
    prerun = 30.0
    scenario_config = {"duration": 30.0, "ego_speed": 25.0}

    def flows(self, density: float) -> list[tuple[str, str, float]]:
        return [("up", "down", 2400.0 * density), ("ramp", "down", 900.0 * density)]
