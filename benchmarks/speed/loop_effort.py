"""Where the planner's effort goes in the closed loop: ``python -m benchmarks.speed.loop_effort [--out FILE]``.

Drives bench episodes (the shipped agent and defaults, the bench's episode seeds) and counts,
for every ``plan()`` call, the SQP iterations of each solver call (the real-time iteration, its
retry, a solve from scratch), the lanes solved, the wall time of the call and its outcome (an MPC
plan, a ``soft`` one, a fallback). Iterations do not depend on the machine, as wall times do:
they say which calls make the tail. The JSON summary has the iterations per call (median, p90,
p95, p99), the calls with at least 6, 9 and 15 iterations by outcome, and the wall-time
percentiles; ``--planner-option KEY=VALUE`` runs a variant of the planner.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

import sim
from common import atomic
from common.cli import command_line
from common.errors import InputError
from common.modes import Mode

DEFAULT_OUT = Path("runs") / "loop_effort.json"
THRESHOLDS = (6, 9, 15)  # iterations per call


class CountingPlanner:
    """Stands in for an MPCPlanner in the agent: forwards every call, and records its effort (the planner may
    be shared by the episodes of one process: its solver is wrapped once, the log is this call's)."""

    def __init__(self, planner) -> None:
        self.planner, self.cfg = planner, planner.cfg
        self.calls: list[dict] = []
        runner = planner.nlp
        if not hasattr(runner, "effort_log"):
            solve_once = runner.solve_once

            def counted(solver, *args):
                cand = solve_once(solver, *args)
                runner.effort_log.append((solver.name(), int(runner.stats(solver).get("iter_count", 0))))
                return cand

            runner.solve_once = counted

    def reset(self) -> None:
        self.planner.reset()

    def solver_identity(self) -> dict:
        return self.planner.solver_identity()

    def plan(self, ego, reference, obstacles, sanitize: bool = False):
        self.planner.nlp.effort_log = solves = []
        cpu = time.process_time()
        plan = self.planner.plan(ego, reference, obstacles, sanitize)
        cpu_ms = 1e3 * (time.process_time() - cpu)  # the process's CPU time: what a loaded machine does not inflate
        outcome = "fallback" if plan.fallback else ("plan" if plan.status == "ok" else plan.status)
        self.calls.append({"ms": plan.solve_ms, "cpu_ms": cpu_ms, "iterations": sum(i for _, i in solves),
                           "solves": [f"{name}:{i}" for name, i in solves], "outcome": outcome})
        return plan


def drive(scenario: str, mode: str, k: int, episode: int, seed: int, duration: float, options: dict,
          caches) -> list[dict]:
    """One bench episode with its planner's calls counted."""
    from benchmarks.engine.episode import EpisodeSpec, episode_seed
    from benchmarks.engine.runs import resolve_checkpoint
    from benchmarks.speed.mpc_problems import drive_wrapped

    spec = EpisodeSpec(scenario=scenario, mode=mode, k=k, episode=episode, seed=episode_seed(seed, scenario, episode),
                       checkpoint=resolve_checkpoint(scenario, None), sim_options={"duration": duration},
                       planner_options=options)
    return [{"scenario": scenario, "mode": mode, "episode": episode, **c}
            for c in drive_wrapped(spec, caches, CountingPlanner).calls]


def summarize(calls: list[dict]) -> dict:
    """Iterations per call and wall times, pooled, with the calls over each threshold by outcome."""
    if not calls:
        raise InputError("loop_effort: no plan() calls to summarize")
    its = np.array([c["iterations"] for c in calls])
    ms = np.array([c["ms"] for c in calls])
    out = {"calls": len(calls),
           "iterations": {q: float(np.percentile(its, p)) for q, p in (("median", 50), ("p90", 90), ("p95", 95),
                                                                      ("p99", 99))},
           "ms": {q: round(float(np.percentile(ms, p)), 2) for q, p in (("median", 50), ("p95", 95))},
           "outcomes": dict(Counter(c["outcome"] for c in calls))}
    for t in THRESHOLDS:
        over = [c for c in calls if c["iterations"] >= t]
        out[f"at_least_{t}"] = {"share": round(len(over) / len(calls), 4), **Counter(c["outcome"] for c in over)}
    return out


def main(argv: list[str] | None = None) -> int:
    from benchmarks.engine.mpc_agent import AgentCaches
    from benchmarks.engine.runs import parse_planner_flags

    parser = argparse.ArgumentParser(prog="python -m benchmarks.speed.loop_effort", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the JSON to write (default: %(default)s)")
    parser.add_argument("--scenarios", default=",".join(sim.SCENARIOS), help="comma-separated scenarios")
    parser.add_argument("--modes", default=f"{Mode.CONTROLLED.value},{Mode.RANDOM.value}",
                        help="comma-separated prediction modes")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per (scenario, mode)")
    parser.add_argument("--k", type=int, default=5, help="samples per predicted vehicle")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per episode")
    parser.add_argument("--seed", type=int, default=0, help="bench base seed")
    parser.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                        help="a PlannerConfig field for every episode (repeatable)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        scenarios = [s for s in args.scenarios.split(",") if s]
        for s in scenarios:
            sim.env_class(s)
        modes = [Mode(m).value for m in args.modes.split(",") if m]
        if args.episodes < 1:
            raise InputError(f"--episodes: must be >= 1, got {args.episodes}")
        options = parse_planner_flags(args.planner_option)
    except (InputError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    caches, calls = AgentCaches(), []
    cells = [(s, m, e) for s in scenarios for m in modes for e in range(args.episodes)]
    for s, m, e in tqdm(cells, desc="episodes", disable=args.no_progress):
        calls += drive(s, m, args.k, e, args.seed, args.duration, options, caches)
    summary = {"command": command_line("python -m benchmarks.speed.loop_effort", argv),
               "planner_options": options, "all": summarize(calls),
               "by_scenario": {s: summarize([c for c in calls if c["scenario"] == s]) for s in scenarios}}
    atomic.write_json(args.out, summary)
    a = summary["all"]
    print(f"{a['calls']} calls: iterations median {a['iterations']['median']:.0f}, p95 {a['iterations']['p95']:.0f}, "
          f"p99 {a['iterations']['p99']:.0f}; >= 9 iterations on {100 * a['at_least_9']['share']:.1f} % -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
