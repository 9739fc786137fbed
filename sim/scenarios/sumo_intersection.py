"""`sumo-intersection`: SUMO, an urban four-arm priority junction at 50 km/h."""

from __future__ import annotations

from sim.sumo_backend import SumoScenario

ARMS = ("s", "w", "n", "e")


class SumoIntersection(SumoScenario):
    """The ego goes straight south -> north on the major road; traffic turns every way."""

    name = "sumo-intersection"
    network = "intersection"
    ego_route_edges = ("s_in", "n_out")
    ego_start_lane = 0
    ego_start_pos = 50.0
    route_lane = "s_in_0/n_out_0"
    prerun = 20.0
    scenario_config = {"duration": 25.0, "ego_speed": 9.0}

    def flows(self, density: float) -> list[tuple[str, str, float]]:
        major = {"s", "n"}
        out = []
        for a in ARMS:
            for b in ARMS:
                if a != b:
                    per_hour = (220.0 if {a, b} == major else 70.0) * density
                    out.append((f"{a}_in", f"{b}_out", per_hour))
        return out
