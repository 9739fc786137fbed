"""`prefcvae study`: the closed-loop study, powered for its question and run in resumable chunks.

The design, per scenario (default: every hard scenario and one default highway scenario per
backend, :data:`STUDY_SCENARIOS`), paired by seed (episode index ``e`` is the same traffic
in every cell):

* ``controlled`` and ``random`` at K in {1, 3, 5, 9};
* ``inferred``, ``mode``, ``cv``, ``static`` and ``oracle`` once, at the headline K = 5.

Before it runs, the study sizes itself: from the episodes already in ``OUT`` (a previous
run) or else from a pilot chunk of ``--pilot`` pairs, it takes each scenario's
controlled − random discordance and random at-fault rate at K = 5 and prints how many
pairs detect a 30 % relative reduction at 80 % power and α = 0.05 (Connor's formula,
:func:`benchmarks.study.stats.mcnemar_pairs_needed`). It then runs the largest of those, at most
``--max-pairs``, or exactly ``--pairs N``.

Episodes run in chunks of ``--chunk`` pair indices, every cell of a chunk before the next, so
that a stopped study is balanced; each finished episode is in ``OUT/episodes.jsonl`` at once,
and the study always resumes from it (a killed study loses only the episodes in flight).
After every chunk ``OUT/results.{json,csv,md}`` and the plots are rewritten, as bench writes
them; ``--budget-min`` stops starting chunks after that many minutes (run it again to go on).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

from benchmarks.engine import runs as closed_loop
from benchmarks.engine.store import open_store
from benchmarks.engine.workers import run_all
from benchmarks.study.report import ALPHA, EFFECT, POWER, compare, group
from common.errors import InputError
from common.modes import NAMES, Mode

STUDY_SCENARIOS = ("cut-in", "braking", "merge-dense", "sumo-cut-in", "sumo-braking", "highway", "sumo-highway")
PRIMARY_K = 5
DURATION_S = 20.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("results/study"), help="output folder (default results/study); "
                   "the study resumes from OUT/episodes.jsonl")
    p.add_argument("--scenarios", default=",".join(STUDY_SCENARIOS), help="comma list (default: %(default)s)")
    p.add_argument("--modes", default=",".join(NAMES), help="comma list (default: every mode; controlled and "
                   "random are swept over K)")
    p.add_argument("--pairs", type=int, default=None, help="pairs per cell (default: what the power analysis asks)")
    p.add_argument("--pilot", type=int, default=10, help="pairs of the pilot chunk that sizes the study (default 10)")
    p.add_argument("--max-pairs", type=int, default=400, help="cap on the pairs the power analysis asks (default 400)")
    p.add_argument("--chunk", type=int, default=5, help="pair indices per chunk (default 5)")
    p.add_argument("--budget-min", type=float, default=None, help="start no chunk after this many minutes")
    p.add_argument("--duration", type=float, default=DURATION_S, help=f"episode length in s (default {DURATION_S:g})")
    p.add_argument("--checkpoint", type=Path, default=None, help="predictor checkpoint (default: as bench)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (0 = in this process)")
    p.add_argument("--ray-address", default=None, help="run episodes as Ray tasks on this cluster (e.g. auto)")
    p.add_argument("--seed", type=int, default=0, help="base seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def bench_config(args: argparse.Namespace, episodes: int) -> dict:
    """The study's cells as a bench configuration (validated by :func:`closed_loop.resolve`)."""
    bench = argparse.ArgumentParser()
    closed_loop.add_arguments(bench)
    ns = bench.parse_args([])
    scenarios = closed_loop.split_list(args.scenarios, "--scenarios")
    ns.__dict__.update(scenarios=args.scenarios, modes=args.modes, k=str(PRIMARY_K), k_sweep=True,
                       sweep_scenarios=",".join(scenarios), episodes=episodes, duration=args.duration,
                       checkpoint=args.checkpoint, workers=args.workers, ray_address=args.ray_address,
                       seed=args.seed)
    cfg = closed_loop.resolve(ns)
    cfg["sweep_modes"] = [Mode.CONTROLLED.value, Mode.RANDOM.value]
    return cfg


def power_rows(rows: list[dict], scenarios: list[str], pairs_seen: int) -> list[dict]:
    """controlled − random at the headline K per scenario, over the first ``pairs_seen`` pairs."""
    cells = group(r for r in rows if r["episode"] < pairs_seen)
    out = []
    for s in scenarios:
        a, b = ((s, m.value, PRIMARY_K) for m in (Mode.CONTROLLED, Mode.RANDOM))
        if a in cells and b in cells:
            out.append(compare(s, PRIMARY_K, cells[a], cells[b], Mode.CONTROLLED.value, Mode.RANDOM.value))
    return out


def pilot_pairs(rows: list[dict], scenarios: list[str]) -> int:
    """Leading pair indices that every scenario's controlled and random cells at the headline K finished."""
    have = {(r["scenario"], r["mode"], int(r["k"]), r["episode"]) for r in rows if r["status"] == "ok"}
    n = 0
    while all((s, m.value, PRIMARY_K, n) in have for s in scenarios for m in (Mode.CONTROLLED, Mode.RANDOM)):
        n += 1
    return n


def seen_all(rows: dict, every: list) -> int:
    """Leading pair indices whose every cell has finished."""
    missing = [s.episode for s in every if s.key not in rows]
    return min(missing, default=max((s.episode + 1 for s in every), default=0))


def power_text(power: list[dict], max_pairs: int) -> str:
    lines = [f"power analysis: pairs for a {EFFECT:.0%} relative reduction of random's at-fault rate at K = "
             f"{PRIMARY_K}, {POWER:.0%} power, alpha {ALPHA:g} (Connor 1987)",
             f"  {'scenario':<14} {'pilot':>5} {'random rate':>11} {'discordance':>11} {'pairs needed':>12}"]
    for c in power:
        rate = c["b_at_fault"] / c["pairs"] if c["pairs"] else math.nan
        needed = c["pairs_needed"] or "- (no random at-fault collision)" if c["pairs"] else "-"
        lines.append(f"  {c['scenario']:<14} {c['pairs']:>5} {rate:>11.3f} {c['discordance'] or 0:>11.3f} "
                     f"{needed!s:>12}" + (f" (capped at {max_pairs})" if isinstance(needed, int)
                                           and needed > max_pairs else ""))
    return "\n".join(lines)


def target_pairs(power: list[dict], max_pairs: int, floor: int) -> int:
    needed = [c["pairs_needed"] for c in power if c["pairs_needed"]]
    return min(max_pairs, max(needed + [floor]))


def cost(rows: list[dict]) -> dict:
    """What one pair index costs (every cell once), in core-seconds, from the episodes' own wall times
    (each worker holds one core), and the pairs per hour that follow on 2 and on 32 cores."""
    cells = group(r for r in rows if r["status"] == "ok" and r.get("wall_s") is not None)
    per_cell = {f"{s}|{m}|k{k}": statistics.fmean(r["wall_s"] for r in v) for (s, m, k), v in cells.items()}
    per_pair = sum(per_cell.values())
    return {"episodes_timed": sum(len(v) for v in cells.values()), "cells": len(per_cell),
            "core_s_per_pair": round(per_pair, 1),
            "core_s_per_episode": round(per_pair / len(per_cell), 2) if per_cell else None,
            "pairs_per_hour": {str(c): int(3600 * c / per_pair) if per_pair else None for c in (2, 32)}}


def _check(args: argparse.Namespace) -> None:
    for flag, v in (("--pilot", args.pilot), ("--max-pairs", args.max_pairs), ("--chunk", args.chunk)):
        if v < 1:
            raise InputError(f"{flag}: must be >= 1, got {v}")
    if args.pairs is not None and args.pairs < 1:
        raise InputError(f"--pairs: must be >= 1, got {args.pairs}")
    if args.budget_min is not None and args.budget_min <= 0:
        raise InputError(f"--budget-min: must be > 0, got {args.budget_min}")


def run(args: argparse.Namespace) -> int:
    _check(args)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cfg = bench_config(args, args.pairs or args.max_pairs)
    every = closed_loop.specs(cfg, out)  # episode-major: pair index 0 of every cell, then 1, ...
    hashes = {s.key: closed_loop.spec_hash(s) for s in every}
    store, done = open_store(out / "episodes.jsonl", hashes, resume=True)
    rows = dict(done)
    n_cells = len(closed_loop.cells(cfg))

    def run_until(pairs: int) -> None:
        pending = [s for s in every if s.episode < pairs and s.key not in rows]
        if pending:
            run_all(pending, store, workers=cfg["workers"], ray_address=cfg["ray_address"],
                    timeout_s=900.0, progress=not args.no_progress)
            rows.update({r["key"]: r for r in store.rows})

    def finished(pairs: int) -> list[dict]:
        return [rows[s.key] for s in every if s.episode < pairs and s.key in rows]

    def write(pairs: int, study: dict) -> dict:
        sel = finished(pairs)
        study = {**study, "cost": cost(sel)}
        return closed_loop.write_results({**cfg, "episodes": pairs, "study": study}, out, sel,
                                         {"resumed_episodes": len(done), "wall_s": round(time.perf_counter() - t0, 1)},
                                         command="study")

    print(f"prefcvae study: {n_cells} cells x up to {cfg['episodes']} pairs; {len(done)} episodes already in {out}",
          file=sys.stderr)
    try:
        if args.pairs is None:
            seen = pilot_pairs(list(rows.values()), cfg["scenarios"])
            if seen < args.pilot:
                print(f"prefcvae study: pilot chunk, {args.pilot} pairs ({args.pilot * n_cells} episodes)",
                      file=sys.stderr)
                run_until(args.pilot)
                seen = args.pilot
            power = power_rows(list(rows.values()), cfg["scenarios"], seen)
            target = target_pairs(power, args.max_pairs, seen)
            sized = "power analysis"
        else:
            power = power_rows(list(rows.values()), cfg["scenarios"], args.pairs)
            target, sized = args.pairs, "--pairs"
        print(power_text(power, args.max_pairs), file=sys.stderr)
        if sized == "power analysis" and not any(c["pairs_needed"] for c in power):
            print("prefcvae study: no random at-fault collision yet, so nothing to size the study by; "
                  "pass --pairs N", file=sys.stderr)
        per_pair = cost(list(rows.values()))["core_s_per_pair"]
        left_s = (target - seen_all(rows, every)) * per_pair / max(cfg["workers"], 1)
        eta = (f", about {left_s / 3600:.1f} h" if left_s >= 3600 else f", about {left_s / 60:.0f} min") + \
            f" with {max(cfg['workers'], 1)} worker{'s' if cfg['workers'] > 1 else ''} at {per_pair:.0f} core-s " \
            "per pair index" if per_pair else ""
        print(f"prefcvae study: {target} pairs per cell ({sized}), {target * n_cells} episodes{eta}", file=sys.stderr)
        study = {"target_pairs": target, "sized_by": sized, "chunk": args.chunk, "pilot": args.pilot,
                 "effect": EFFECT, "power": POWER, "alpha": ALPHA, "power_analysis": power}
        reached = 0
        for end in range(min(args.chunk, target), target + args.chunk, args.chunk):
            end = min(end, target)
            if args.budget_min is not None and time.perf_counter() - t0 > 60 * args.budget_min:
                print(f"prefcvae study: --budget-min {args.budget_min:g} spent after {reached} pairs; run the same "
                      "command again to go on", file=sys.stderr)
                break
            run_until(end)
            reached = end
            results = write(reached, {**study, "pairs_run": reached})
            if end == target:
                break
    finally:
        store.close()
    if not reached:
        return 0
    return closed_loop.finish("study", results, finished(reached), time.perf_counter() - t0, out)
