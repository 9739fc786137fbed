"""`prefcvae study`: run a committed study protocol's event-branched design to its stopping rule.

    prefcvae study --protocol benchmarks/protocols/primary.toml --out results/study-primary

The protocol (:mod:`benchmarks.study.protocol`) fixes the arms, hypotheses, endpoints, scenarios
and the stopping rule before anything runs; a pilot qualifies the scenarios and sizes the main
run; the main run goes in chunks, and after each one ``OUT/results.{json,md}`` and the figures are
rewritten (:mod:`benchmarks.study.runner`). Stopped at any point, the same command resumes it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

PRIMARY = Path(__file__).resolve().parent / "protocols" / "primary.toml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--protocol", type=Path, default=PRIMARY, help="study protocol (TOML; default: the primary "
                   "study, benchmarks/protocols/primary.toml)")
    p.add_argument("--out", type=Path, default=Path("runs/study"), help="output folder (default runs/study); the "
                   "study resumes from OUT/branches.jsonl")
    p.add_argument("--max-branches", type=int, default=None, metavar="N",
                   help="a smoke run: a one-seed pilot, then stop once the main run has N branches")
    p.add_argument("--pilot-only", action="store_true", help="stop once the pilot has fixed OUT/plan.json")
    p.add_argument("--report-only", action="store_true", help="run nothing: rewrite OUT's results, tables and "
                   "figures from its store")
    p.add_argument("--budget-min", type=float, default=None, help="start no chunk after this many minutes")
    p.add_argument("--workers", type=int, default=2, help="worker processes (0 = in this process)")
    p.add_argument("--ray-address", default=None, help="run episode seeds as Ray tasks on this cluster (e.g. auto)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from benchmarks.study import protocol, runner
    from common.errors import InputError

    for flag, v in (("--max-branches", args.max_branches), ("--budget-min", args.budget_min)):
        if v is not None and v <= 0:
            raise InputError(f"{flag}: must be > 0, got {v}")
    if args.workers < 0:
        raise InputError(f"--workers: must be >= 0 (0 = in this process), got {args.workers}")
    proto = protocol.load(args.protocol)
    runner.run(proto, args.out, workers=args.workers, ray_address=args.ray_address, max_branches=args.max_branches,
               budget_min=args.budget_min, pilot_only=args.pilot_only, report_only=args.report_only,
               progress=not args.no_progress)
    return 0
