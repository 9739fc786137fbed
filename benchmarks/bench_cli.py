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
from benchmarks.engine.agents import save_tracebacks
from benchmarks.engine.mpc_agent import planner_options
from benchmarks.engine.runs import K_SWEEP
from benchmarks.engine.store import open_store
from benchmarks.engine.workers import run_all
from benchmarks.study import output
from benchmarks.study.report import POOLED
from common.modes import NAMES, Mode


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("runs/bench"), help="output folder (default runs/bench)")
    p.add_argument("--scenarios", default=None, help="comma list (default: the preset's; sim.SCENARIOS lists them, "
                   "sim.HARD_SCENARIOS the hard ones)")
    p.add_argument("--modes", default=None, help=f"comma list of {', '.join(NAMES)} (default: the preset's; none with --agent)")
    p.add_argument("--agent", default=None, metavar="MODULE:FACTORY",
                   help="also run your own agent: FACTORY(spec) returns an object with reset(seed, info) and "
                        "act(obs, info) -> action (see benchmarks.engine.agents)")
    p.add_argument("--k", default="5", help="samples per vehicle, comma list allowed (default 5; the first is the headline K)")
    p.add_argument("--k-sweep", action=argparse.BooleanOptionalAction, default=None,
                   help=f"also run controlled/random at K in {K_SWEEP} (default: on in --preset full, on "
                        "--sweep-scenarios only)")
    p.add_argument("--sweep-scenarios", default=None, help="scenarios of the K sweep (default: highway in --preset full)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per (scenario, mode, K) (default: the preset's)")
    p.add_argument("--preset", choices=tuple(runs.PRESETS), default=runs.DEFAULT_PRESET,
                   help="what the run holds unless other flags say otherwise: hard (default, ~3 min on 2 cores): "
                        "controlled vs random on cut-in and braking, 18 paired 10-s episodes each; full (~8 min): "
                        "every mode on the six default scenarios, 4 episodes, a K sweep on highway; quick (~1 min): "
                        "one 3-s episode per cell of full")
    p.add_argument("--quick", action="store_true", help="the same as --preset quick")
    p.add_argument("--duration", type=float, default=None, help="episode length in s (scenario option; default: "
                   "the preset's)")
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
    store, done = open_store(out / "episodes.jsonl", hashes, args.resume,
                             solvers={s.key: runs.spec_solver(s) for s in todo if s.agent is None})
    pending = [s for s in todo if s.key not in done]
    print(f"prefcvae bench: {len(todo)} episodes ({len(done)} already done), "
          f"{len(runs.cells(cfg))} cells, workers={cfg['workers']}", file=sys.stderr)
    if cfg["workers"] <= 0 and not cfg["ray_address"] and os.environ.get("PYTHONHASHSEED") != "0":
        warnings.warn("--workers 0 without PYTHONHASHSEED=0: numbers may differ (slightly) from worker runs",
                      stacklevel=2)
    t0 = time.perf_counter()
    print("prefcvae bench: preparing the planners (the first run on a machine compiles their C code once)",
          file=sys.stderr)
    spent = runs.compile_planners([planner_options(s) for s in pending if s.agent is None])
    if spent:
        print(f"prefcvae bench: compiled the planner's C code in {spent:.0f} s (cached for the next runs)", file=sys.stderr)
    try:
        run_all(pending, store, workers=cfg["workers"], ray_address=cfg["ray_address"],
                timeout_s=args.episode_timeout, progress=not args.no_progress)
    finally:
        store.close()
    wall = time.perf_counter() - t0
    final = {**done, **{r["key"]: r for r in store.rows}}
    rows = [final[s.key] for s in todo if s.key in final]
    results = output.write_results(cfg, out, rows, {"resumed_episodes": len(done), "wall_s": round(wall, 1)})
    code = output.finish("bench", results, rows, wall, out)
    saved = save_tracebacks(rows, out)
    if saved:
        print(f"prefcvae bench: {len(saved)} failed episode(s); their tracebacks are in {saved[0].parent}/ "
              f"(the first: {saved[0]})", file=sys.stderr)
    print(conclusion(results), file=sys.stderr)
    return code


STUDY_RESULTS = "results/study-primary/"  # the committed study that answers the main question


def conclusion(results: dict) -> str:
    """One line: what this run says about controlled vs random samples (pooled over its scenarios)."""
    k0 = results["config"].get("primary_k")
    rows = [c for c in results.get("comparisons", []) if (c["a"], c["b"]) == (Mode.CONTROLLED.value, Mode.RANDOM.value)
            and c["k"] == k0 and c["pairs"] and c["difference"] is not None]
    pooled = next((c for c in rows if c["scenario"] == POOLED), rows[0] if len(rows) == 1 else None)
    if pooled is None:
        return f"conclusion: this run has no controlled - random pairs; {STUDY_RESULTS} answers the main question"
    where = ", ".join(c["scenario"] for c in rows if c["scenario"] != POOLED)
    d, p, n = pooled["difference"], pooled["mcnemar_p"], pooled["pairs"]
    stats = f"{d:+.3f} [{pooled['ci_low']:+.2f}, {pooled['ci_high']:+.2f}], McNemar p {p:.2f}, {n} pairs at K = {k0}"
    if p < 0.05:
        return (f"conclusion: planning against controlled samples gave {'fewer' if d < 0 else 'more'} at-fault "
                f"collisions than random on {where} ({stats})")
    return (f"conclusion: no difference between controlled and random samples on {where} at this size ({stats}); "
            f"{STUDY_RESULTS} answers the question with more pairs")
