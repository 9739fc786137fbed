"""What the road map and the style estimator add to the closed loop's prediction call.

``python -m benchmarks.speed prediction [--scenarios ...] [--k 5] [--frames N] [--repeats R] [--json FILE]``.

Observations are recorded first (a lane-following ego, one every 0.5 s of ``--frames`` frames
per scenario); then, per observation and interleaved so that machine load hits every variant
alike, the agent's call is timed as the bench makes it (the nearest ``--agents`` vehicles,
``Predictor.predict`` in the controlled mode at ``--k``):

* ``no_map_ms`` — the baseline: no map (``has_map`` False), what the loop did before;
* ``map_ms`` — ``sim.observation.observation_map`` (the observed lanes rasterised) plus the call
  with that map; ``raster_ms`` is the rasterisation alone;
* ``with_beliefs_ms`` — the inferred mode's call with the estimator's beliefs, and ``observe_ms`` the
  estimator's update at a 2 Hz frame (one posterior over every vehicle in view seen for 8 s).

Rows: one per scenario, medians over all timed calls, with ``map_over_no_map`` (the ratio of the
medians) and ``load_avg_1m``. Threads: 1 (the bench's workers).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

import sim
from benchmarks.engine import adapters
from common.modes import Mode
from predictor.api import DEFAULT_CHECKPOINT, Predictor
from sim.lane_follower import lane_follow_action
from sim.observation import observation_map

CHECKPOINT = DEFAULT_CHECKPOINT.with_name("sim-prefcvae.pt")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenarios", nargs="+", default=["highway", "merge", "sumo-highway", "sumo-merge"],
                   choices=list(sim.SCENARIOS))
    p.add_argument("--k", type=int, default=5)
    p.add_argument("--agents", type=int, default=8, help="vehicles predicted per call (the bench's M)")
    p.add_argument("--frames", type=int, default=40, help="observations per scenario (one per 0.5 s)")
    p.add_argument("--repeats", type=int, default=3, help="timed passes over the observations")
    p.add_argument("--checkpoint", default=str(CHECKPOINT))


def _observations(scenario: str, frames: int) -> list[dict]:
    env = sim.make(scenario, seed=0, duration=frames * 0.5 + 1.0)
    obs, _ = env.reset()
    out = []
    for step in range(frames * 5):
        if step % 5 == 0:
            out.append({k: np.array(v) for k, v in obs.items()})
        obs, _, terminated, truncated, _ = env.step(lane_follow_action(obs))
        if terminated or truncated:
            break
    env.close()
    return out


def _time_frame(p: Predictor, est, obs: dict, t: float, k: int, agents: int) -> dict[str, float] | None:
    """Milliseconds of each variant of one observation's prediction (None: nobody in view)."""
    nb, seen = adapters.neighbours(obs, agents), adapters.neighbours(obs)
    if not len(nb):
        return None
    kw = {"headings": nb.headings, "sizes": nb.sizes}
    t0 = time.perf_counter()
    p.predict(nb.history, Mode.CONTROLLED, k, **kw)
    t1 = time.perf_counter()
    raster = observation_map(obs)
    t2 = time.perf_counter()
    p.predict(nb.history, Mode.CONTROLLED, k, map=raster, **kw)
    t3 = time.perf_counter()
    est.observe(t, seen.ids, seen.positions, seen.headings, seen.sizes)
    t4 = time.perf_counter()
    p.predict(nb.history, Mode.INFERRED, k, beliefs=est.beliefs(nb.ids), **kw)
    t5 = time.perf_counter()
    out = {"no_map": t1 - t0, "raster": t2 - t1, "map": t3 - t1, "with_beliefs": t5 - t4}
    if est.frame >= 15:  # frames with a whole window: the posterior ran
        out["observe"] = t4 - t3
    return {key: 1e3 * v for key, v in out.items()}


def run(args) -> list[dict]:
    torch.set_num_threads(1)
    p = Predictor.from_checkpoint(args.checkpoint)
    rows = []
    for scenario in args.scenarios:
        frames = _observations(scenario, args.frames)
        est = p.style_estimator()
        times: dict[str, list[float]] = {k: [] for k in ("no_map", "map", "raster", "with_beliefs", "observe")}
        for _ in range(args.repeats):
            est.reset()
            for i, obs in enumerate(frames):
                for key, ms in (_time_frame(p, est, obs, 0.5 * i, args.k, args.agents) or {}).items():
                    times[key].append(ms)
        med = {k: round(statistics.median(v), 2) if v else None for k, v in times.items()}
        row = {"scenario": scenario, "k": args.k, "agents": args.agents, "calls": len(times["no_map"]),
               **{f"{k}_ms": v for k, v in med.items()},
               "map_over_no_map": round(med["map"] / med["no_map"], 2), "load_avg_1m": round(os.getloadavg()[0], 2)}
        rows.append(row)
        print(", ".join(f"{k} {v}" for k, v in row.items()), flush=True)
    return rows
