"""sim.highway_fast_road: the fast Road and RoadNetwork drive exactly as highway-env's own, step by step, and
each shortcut (the collision cull, the closest-lane search, the neighbour search) agrees with the library's
answer on cases built to sit at its edges (real highway-env)."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.utils import are_polygons_intersecting

import sim
from sim import highway_fast_road
from sim.highway_fast_road import FastRegulatedRoad, FastRoad, FastRoadNetwork, separated
from sim.lane_follower import lane_follow_action


def _drive(name: str, seed: int, fast: bool, steps: int) -> tuple[list, type]:
    env = sim.make(name, seed=seed)
    env.unwrapped.fast_road = fast
    obs, _ = env.reset(seed=seed)
    road = env.unwrapped.road
    kinds = (type(road), type(road.network))
    out = []
    for k in range(steps):  # a lane follower with a pulsing throttle, so the traffic has to react
        accel, steer = lane_follow_action(obs)
        obs, _, terminated, truncated, info = env.step(np.array([accel + 1.5 * np.sin(k / 6), steer], np.float32))
        ids, states = env.unwrapped._traffic()
        out.append((ids.tolist(), states.tolist(), env.unwrapped._ego().tolist(),
                    [(v.crashed, v.lane_index) for v in road.vehicles], info.get("collision")))
        if terminated or truncated:
            break
    env.close()
    return out, kinds


@pytest.mark.parametrize("name,fast_kinds", [("braking", (FastRoad, FastRoadNetwork)),
                                             ("cut-in", (FastRoad, FastRoadNetwork)),
                                             ("merge", (FastRoad, FastRoadNetwork)),
                                             ("intersection", (FastRegulatedRoad, FastRoadNetwork))])
def test_the_fast_road_drives_exactly_as_highway_envs_own(name, fast_kinds):
    library, kinds = _drive(name, 0, fast=False, steps=120)
    fast, installed = _drive(name, 0, fast=True, steps=120)
    assert installed == fast_kinds and not issubclass(kinds[0], FastRoad)  # each run had the road it names
    assert len(fast) == len(library) > 20
    for step, (a, b) in enumerate(zip(library, fast)):
        assert a == b, f"{name}: the first difference at step {step}"  # every float, lane and crash flag


def _box(rng, near: np.ndarray | None = None):
    pos = rng.uniform(-20, 20, 2) if near is None else near + rng.normal(0, 3.0, 2)
    return pos, rng.uniform(-np.pi, np.pi) if rng.random() < 0.3 else rng.normal(0, 0.2), \
        rng.uniform(3.5, 6.0), rng.uniform(1.6, 2.2), rng.uniform(0, 35)


def _polygon(pos, heading, length, width):
    c, s = np.cos(heading), np.sin(heading)
    corners = np.array([[-length / 2, -width / 2], [-length / 2, width / 2], [length / 2, width / 2],
                        [length / 2, -width / 2]]) @ np.array([[c, s], [-s, c]]) + pos
    return np.vstack([corners, corners[:1]])


def test_the_cull_skips_only_pairs_highway_env_finds_neither_touching_nor_about_to():
    rng = np.random.default_rng(0)
    dt, boxes = 0.1, []
    for _ in range(3000):  # pairs near one another: touching, about to, or just clear
        a = _box(rng)
        boxes += [a, _box(rng, near=a[0])]
    pos = np.array([b[0] for b in boxes])
    heading = np.array([b[1] for b in boxes])
    half = np.array([[b[2] / 2, b[3] / 2] for b in boxes])
    move = np.array([b[4] * dt * np.array([np.cos(b[1]), np.sin(b[1])]) for b in boxes])
    i = np.arange(0, len(boxes), 2)
    skip = separated(pos, heading, half, move, i, i + 1)
    verdicts = []
    for k, (a, b) in enumerate(zip(i, i + 1)):
        touching, about_to, _ = are_polygons_intersecting(
            _polygon(pos[a], heading[a], 2 * half[a, 0], 2 * half[a, 1]),
            _polygon(pos[b], heading[b], 2 * half[b, 0], 2 * half[b, 1]), move[a], move[b])
        verdicts.append(bool(touching or about_to))
        assert not (skip[k] and verdicts[-1]), f"pair {k}: culled, but highway-env finds it touching or about to"
    verdicts = np.array(verdicts)
    assert verdicts.sum() > 300 and (~verdicts).sum() > 300  # both kinds of pair are there
    assert skip[~verdicts].mean() > 0.8  # and the cull removes most of the clear ones


def test_the_closest_lane_is_highway_envs_choice_also_on_the_boundaries():
    env = sim.make("braking", seed=0)
    env.reset(seed=0)
    network = env.unwrapped.road.network
    assert type(network) is FastRoadNetwork
    lanes = [lane for tos in network.graph.values() for ls in tos.values() for lane in ls]
    rng = np.random.default_rng(1)
    points = []
    for lane in lanes:
        for s in rng.uniform(-50, lane.length + 50, 60):
            points += [(lane.position(s, rng.uniform(-6, 6)), rng.normal(0, 0.3)),
                       (lane.position(s, lane.width / 2), lane.heading)]  # on the line between two lanes: a tie
    for position, heading in points:
        assert network.get_closest_lane_index(position, heading) == \
            RoadNetwork.get_closest_lane_index(network, position, heading)
    env.close()


def test_neighbours_are_highway_envs_also_between_equal_positions():
    env = sim.make("braking", seed=0)
    env.reset(seed=0)
    road = env.unwrapped.road
    assert isinstance(road, FastRoad)
    twin, other = road.vehicles[1], road.vehicles[2]
    twin.position = other.position.copy()  # two at exactly the same spot: the original's tie rules decide
    objects = road.vehicles + road.objects
    road._cache = (objects, np.array([o.position for o in objects]).reshape(-1, 2),
                   np.ones(len(objects), bool), {})
    lanes = {v.lane_index for v in road.vehicles}
    checked = 0
    for vehicle in road.vehicles:
        for lane in lanes:
            fast = road.neighbour_vehicles(vehicle, lane)
            assert fast == Road.neighbour_vehicles(road, vehicle, lane)
            checked += fast != (None, None)
    road._cache = None
    assert checked > len(road.vehicles)
    env.close()


def test_a_road_of_another_class_keeps_its_own():
    class OwnRoad(Road):
        pass

    road = OwnRoad(network=RoadNetwork.straight_road_network(3))
    highway_fast_road.install(road)
    assert type(road) is OwnRoad and type(road.network) is FastRoadNetwork


def test_the_speed_benchmark_times_the_librarys_road_in_the_same_run(tmp_path):
    import json

    from benchmarks.speed import __main__ as speed
    from docs.gen.tables_speed import fast_road

    out = tmp_path / "road.json"
    assert speed.main(["sim", "--scenarios", "cut-in", "--steps", "5", "--repeats", "1", "--road-baseline",
                       "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    timed = [r for r in rows if r.get("steps_per_s_library_road")]
    assert len(timed) == 1 and timed[0]["observation"] and timed[0]["ratio_vs_library_road"] > 0
    assert fast_road(rows).splitlines()[2].startswith("| cut-in | ")
