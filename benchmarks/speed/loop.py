"""Closed-loop throughput: episodes per second and the real-time factor per core, where the time goes.

``python -m benchmarks.speed loop [--scenarios ...] [--episodes N] [--duration S] [--mode M] [--k K] [--json FILE]``.

Per scenario, one process (one torch thread, as a bench worker) first drives one untimed
warm-up episode (the predictor's load and the planner's build happen once per worker), then
``--episodes`` timed episodes of the bench's own agent (predictor + MPC, ``--mode`` at ``--k``;
the episodes the bench runs as indices 0..N-1). Each episode's wall time is split into

* ``sim`` — ``env.reset`` / ``env.step`` (the simulator, the observation, the collision check);
* ``predict`` — the agent's prediction calls (``predict_ms``);
* ``plan`` — the rest of the agent's ``act`` (the MPC and its reference);
* ``other`` — the remainder (the env's construction, the metrics).

The baseline, in the same run and on the same seeds: the simulator alone, driven by the lane
follower (``sim_only_rtf``). Rows: medians over the episodes of ``rtf`` (simulated s per wall s
on one core), ``episodes_per_s``, the shares, ``rtf_over_sim_only`` and the target
(15x on SUMO, 8x on highway-env) with ``load_avg_1m`` at the start (a loaded machine reads slower).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

import sim
from benchmarks.engine.episode import EpisodeSpec, drive, episode_seed, run_episode
from benchmarks.engine.mpc_agent import AgentCaches
from common.modes import NAMES, Mode
from common.timegrid import SIM_DT
from sim.lane_follower import lane_follow_action

TARGET_RTF = {"sumo": 15.0, "highway": 8.0}  # per core, by backend


class _LaneFollower:
    def reset(self, seed: int, info: dict) -> None:
        pass

    def act(self, obs: dict, info: dict):
        return lane_follow_action(obs)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenarios", nargs="+", default=["highway", "sumo-highway", "cut-in", "sumo-cut-in"],
                   choices=list(sim.SCENARIOS))
    p.add_argument("--episodes", type=int, default=3, help="timed episodes per scenario (default 3)")
    p.add_argument("--duration", type=float, default=20.0, help="episode length in s (default 20, the study's)")
    p.add_argument("--mode", default=Mode.CONTROLLED.value, choices=list(NAMES))
    p.add_argument("--k", type=int, default=5)


def run(args: argparse.Namespace) -> list[dict]:
    from benchmarks.engine.runs import resolve_checkpoint

    torch.set_num_threads(1)
    load = round(os.getloadavg()[0], 2)
    rows = []
    for name in args.scenarios:
        caches = AgentCaches()
        checkpoint = resolve_checkpoint(name, None) if Mode(args.mode).needs_model else None

        def spec(e: int, name=name, checkpoint=checkpoint) -> dict:
            return EpisodeSpec(scenario=name, mode=args.mode, k=args.k, episode=e, seed=episode_seed(0, name, e),
                               checkpoint=checkpoint, sim_options={"duration": args.duration}).to_dict()

        run_episode(spec(10_000), caches)  # warm-up: the model's load and the planner's build
        eps, base = [], []
        for e in range(args.episodes):
            t0 = time.perf_counter()
            row = run_episode(spec(e), caches)
            wall = time.perf_counter() - t0
            predict = sum(row.get("predict_ms", [])) / 1e3
            eps.append({"wall": wall, "simulated": row["sim_time_s"], "sim": row["sim_s"], "predict": predict,
                        "plan": row["agent_s"] - predict, "other": wall - row["sim_s"] - row["agent_s"]})
            t0 = time.perf_counter()
            log = drive(name, row["seed_used"], {"duration": args.duration}, _LaneFollower(), None, [])
            base.append(log.steps * SIM_DT / (time.perf_counter() - t0))

        def med(key: str, eps=eps) -> float:
            return statistics.median(x[key] for x in eps)

        rtf = statistics.median(x["simulated"] / x["wall"] for x in eps)
        sim_only = statistics.median(base)
        target = TARGET_RTF[sim.backend_of(name)]
        rows.append({"scenario": name, "mode": args.mode, "k": args.k, "episodes": args.episodes,
                     "simulated_s": round(med("simulated"), 1), "wall_s": round(med("wall"), 2),
                     "rtf": round(rtf, 2), "episodes_per_s": round(1 / med("wall"), 3),
                     **{f"{k}_share": round(med(k) / med("wall"), 3) for k in ("sim", "predict", "plan", "other")},
                     "sim_only_rtf": round(sim_only, 1), "rtf_over_sim_only": round(rtf / sim_only, 3),
                     "target_rtf": target, "target_met": rtf >= target, "load_avg_1m": load})
        print(f"{name}: {rtf:.1f}x real time ({rows[-1]['wall_s']} s per {rows[-1]['simulated_s']} s episode), "
              f"sim only {sim_only:.1f}x", flush=True)
    print("| scenario | mode, K | RTF per core | episodes/s | sim | predict | plan | other | sim-only RTF | "
          "ratio | target |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['mode']}, {r['k']} | {r['rtf']:.1f}× | {r['episodes_per_s']:.3f} | "
              f"{r['sim_share']:.0%} | {r['predict_share']:.0%} | {r['plan_share']:.0%} | {r['other_share']:.0%} | "
              f"{r['sim_only_rtf']:.1f}× | {r['rtf_over_sim_only']:.2f} | {r['target_rtf']:g}× "
              f"{'met' if r['target_met'] else 'missed'} |")
    return rows
