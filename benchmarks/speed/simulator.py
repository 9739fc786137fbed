"""Environment steps per second per scenario, with and without building the observation.

``python -m benchmarks.speed sim [--scenarios ...] [--steps N] [--repeats R] [--json FILE]``.
"with observation" is ``env.step`` (simulation + 2 Hz history + lanes + safety info); the
baseline "simulation only" is ``env.unwrapped.simulate`` on the same env in the same run.
Each repeat resets with its own seed, drives a lane-following ego for ``--steps`` steps
(episode ends trigger a reset outside the timed region) and the medians are reported.
``--sublane-baseline`` also times every SUMO scenario with the sublane model off
(``lateral_resolution=0``) in the same run: what seeing the ego's true lateral position costs.
``--road-baseline`` also times every highway-env scenario on the library's own Road and
RoadNetwork in the same run (``fast_road = False``): what :mod:`sim.highway_fast_road` saves.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import sim
from sim.lane_follower import lane_follow_action


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenarios", nargs="+", default=list(sim.SCENARIOS), choices=list(sim.SCENARIOS))
    p.add_argument("--steps", type=int, default=200, help="timed steps per repeat")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--sublane-baseline", action="store_true",
                   help="also time the SUMO scenarios without the sublane model (lateral_resolution=0)")
    p.add_argument("--road-baseline", action="store_true",
                   help="also time the highway-env scenarios on highway-env's own Road and RoadNetwork")


def _timed(env, steps: int, seed: int, observe: bool) -> tuple[float, float]:
    """(steps per second, median number of surrounding vehicles)."""
    obs, _ = env.reset(seed=seed)
    spent, counts = 0.0, []
    for _ in range(steps):
        action = lane_follow_action(obs)
        t0 = time.perf_counter()
        if observe:
            obs, _, terminated, truncated, _ = env.step(action)
        else:
            env.unwrapped.simulate(action)
            terminated = truncated = False
        spent += time.perf_counter() - t0
        counts.append(len(env.unwrapped._traffic()[0]))
        if not observe:  # untimed: keeps the ego's driver informed
            env.unwrapped._record()
            obs = env.unwrapped._observe()[0]
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + 1000)
    return steps / spent, float(np.median(counts))


def _median_rate(env, args, observe: bool) -> tuple[float, float]:
    rates, vehicles = [], []
    for r in range(args.repeats):
        rate, n = _timed(env, args.steps, seed=r, observe=observe)
        rates.append(rate)
        vehicles.append(n)
    return round(statistics.median(rates), 1), statistics.median(vehicles)


def run(args) -> list[dict]:
    rows = []
    for name in args.scenarios:
        if args.sublane_baseline and "lateral_resolution" in sim.env_class(name).defaults():
            off = sim.make(name, seed=0, lateral_resolution=0.0)
            rate_off, _ = _median_rate(off, args, observe=True)
            off.close()
        else:
            rate_off = None
        rate_library = None
        if args.road_baseline and sim.backend_of(name) == "highway":
            library = sim.make(name, seed=0)
            library.unwrapped.fast_road = False
            rate_library, _ = _median_rate(library, args, observe=True)
            library.close()
        env = sim.make(name, seed=0)
        for observe in (False, True):
            rates, vehicles = [], []
            for r in range(args.repeats):
                rate, n = _timed(env, args.steps, seed=r, observe=observe)
                rates.append(rate)
                vehicles.append(n)
            rows.append({"scenario": name, "observation": observe, "steps_per_s": round(statistics.median(rates), 1),
                         "vehicles": statistics.median(vehicles), "repeats": args.repeats, "steps": args.steps})
        env.close()
        base, full = rows[-2]["steps_per_s"], rows[-1]["steps_per_s"]
        rows[-1]["ratio_vs_sim_only"] = round(full / base, 3) if base else None
        if rate_off is not None:
            rows[-1]["steps_per_s_without_sublane"] = rate_off
            rows[-1]["ratio_vs_without_sublane"] = round(full / rate_off, 3)
        if rate_library is not None:
            rows[-1]["steps_per_s_library_road"] = rate_library
            rows[-1]["ratio_vs_library_road"] = round(full / rate_library, 3)
    print("| scenario | observation | steps_per_s | vehicles | ratio vs sim only | without sublane | sublane cost | "
          "library road | speed-up |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")

    def cell(row: dict, key: str) -> str:
        return "" if row.get(key) is None else str(row[key])
    for row in rows:
        print(f"| {row['scenario']} | {'with history' if row['observation'] else 'sim only'} | "
              f"{row['steps_per_s']} | {row['vehicles']:g} | {cell(row, 'ratio_vs_sim_only')} | "
              f"{cell(row, 'steps_per_s_without_sublane')} | {cell(row, 'ratio_vs_without_sublane')} | "
              f"{cell(row, 'steps_per_s_library_road')} | {cell(row, 'ratio_vs_library_road')} |")
    return rows
