"""`prefcvae bench`: closed-loop safety benchmark, controlled vs random predicted samples.

For every scenario x mode x K the same episode indices (same simulator seeds, so the
comparison is paired) are driven by the MPC planning against the predictor's futures
(see :mod:`benchmarks.engine.episode`). Each finished episode is appended to
``OUT/episodes.jsonl`` at once; ``--resume`` skips those already there. At the end
``OUT/results.{json,csv,md}`` and the plots are written (:mod:`benchmarks.study.report`).

Default checkpoint for every scenario: :data:`benchmarks.engine.runs.SIM_CHECKPOINT`
(``--checkpoint`` overrides all); a missing file falls back to ``nuscenes-prefcvae.pt``,
then to any checkpoint in ``predictor/checkpoints/``, with a warning.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

from benchmarks.engine import runs
from benchmarks.engine.runs import K_SWEEP
from benchmarks.engine.store import open_store
from benchmarks.engine.workers import run_all
from benchmarks.study import output
from common.modes import NAMES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("results/bench"), help="output folder (default results/bench)")
    p.add_argument("--scenarios", default=None, help="comma list (default: sim.DEFAULT_SCENARIOS; the hard ones "
                   "are sim.HARD_SCENARIOS)")
    p.add_argument("--modes", default=None, help=f"comma list of {', '.join(NAMES)} (default all; none with --agent)")
    p.add_argument("--agent", default=None, metavar="MODULE:FACTORY",
                   help="also run your own agent: FACTORY(spec) returns an object with reset(seed, info) and "
                        "act(obs, info) -> action (see benchmarks.engine.agents)")
    p.add_argument("--k", default="5", help="samples per vehicle, comma list allowed (default 5; the first is the headline K)")
    p.add_argument("--k-sweep", action=argparse.BooleanOptionalAction, default=None,
                   help=f"also run controlled/random at K in {K_SWEEP} (default: on in the full run, on "
                        "--sweep-scenarios only)")
    p.add_argument("--sweep-scenarios", default=None, help="scenarios of the K sweep (default: highway in the full run)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per (scenario, mode, K)")
    p.add_argument("--quick", action="store_true", help="a smoke run: 1 short episode per cell (< 3 min)")
    p.add_argument("--duration", type=float, default=None, help="episode length in s (scenario option)")
    p.add_argument("--max-steps", type=int, default=None, help="cap on env steps per episode")
    p.add_argument("--checkpoint", type=Path, default=None, help="predictor checkpoint for every scenario")
    p.add_argument("--predict-every", type=int, default=5, help="env steps between predictions (5 = 2 Hz, 1 = every step)")
    p.add_argument("--plan-every", type=int, default=2, choices=(1, 2), help="env steps between MPC solves (0.1 or 0.2 s)")
    p.add_argument("--predict-agents", type=int, default=8, help="nearest vehicles predicted and constrained (M)")
    p.add_argument("--speed-factor", type=float, default=1.0, help="desired speed = factor x speed limit")
    p.add_argument("--no-map", dest="use_map", action="store_false",
                   help="the learned modes' predictor gets no map (default: the observed lanes, rasterised)")
    p.add_argument("--sim-option", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario option for sim.make (JSON value), e.g. density=1.5 or mix='\"aggressive\"'")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                   help="PlannerConfig field (JSON value), e.g. solver='\"ipopt\"'")
    p.add_argument("--workers", type=int, default=2, help="worker processes (0 = in this process)")
    p.add_argument("--ray-address", default=None, help="run episodes as Ray tasks on this cluster")
    p.add_argument("--episode-timeout", type=float, default=900.0, help="s before a worker is killed")
    p.add_argument("--resume", action="store_true", help="skip episodes already finished in OUT/episodes.jsonl")
    p.add_argument("--seed", type=int, default=0, help="base seed (same command + seed = same numbers)")
    p.add_argument("--record", action="store_true", help="save one GIF per mode (episode 0 of the first scenario)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")




def run(args: argparse.Namespace) -> int:
    cfg = runs.resolve(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    todo = runs.specs(cfg, out)
    hashes = {s.key: runs.spec_hash(s) for s in todo}
    store, done = open_store(out / "episodes.jsonl", hashes, args.resume)
    pending = [s for s in todo if s.key not in done]
    print(f"prefcvae bench: {len(todo)} episodes ({len(done)} already done), "
          f"{len(runs.cells(cfg))} cells, workers={cfg['workers']}", file=sys.stderr)
    if cfg["workers"] <= 0 and not cfg["ray_address"] and os.environ.get("PYTHONHASHSEED") != "0":
        warnings.warn("--workers 0 without PYTHONHASHSEED=0: numbers may differ (slightly) from worker runs",
                      stacklevel=2)
    t0 = time.perf_counter()
    try:
        run_all(pending, store, workers=cfg["workers"], ray_address=cfg["ray_address"],
                timeout_s=args.episode_timeout, progress=not args.no_progress)
    finally:
        store.close()
    wall = time.perf_counter() - t0
    final = {**done, **{r["key"]: r for r in store.rows}}
    rows = [final[s.key] for s in todo if s.key in final]
    results = output.write_results(cfg, out, rows, {"resumed_episodes": len(done), "wall_s": round(wall, 1)})
    return output.finish("bench", results, rows, wall, out)
