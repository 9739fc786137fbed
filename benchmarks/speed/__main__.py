"""Speed benchmarks: ``python -m benchmarks.speed predictor|mpc|sim|data|prediction|loop [--json FILE]``.

Each target lives in its own module (``benchmarks/speed/<target>.py``) with
``add_arguments(parser)`` and ``run(args) -> list[dict]`` (the rows). Every target
measures its baseline in the same run, repeats, and reports medians.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from common import atomic
from common.cli import Parser, run_command

TARGETS = {
    "predictor": "inference latency and training throughput of the predictor",
    "mpc": "MPC solve times per solver, M obstacles x K samples, vs a naive Opti baseline",
    "sim": "environment steps per second per scenario",
    "data": "DataLoader windows per second over a split (vs bare dataset indexing)",
    "prediction": "the closed loop's prediction call with the road map and the style estimator (vs no map)",
    "loop": "closed-loop episodes per second and real-time factor per core, split into sim, predict, plan, other",
}

MODULES = {"sim": "simulator"}  # target -> module, where they differ


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="python -m benchmarks.speed", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="target", required=True)
    argv = list(sys.argv[1:] if argv is None else argv)
    for name, help_ in TARGETS.items():
        p = sub.add_parser(name, help=help_)
        p.add_argument("--json", type=Path, help="write the rows as a JSON list to this file")
        if argv and argv[0] == name:
            importlib.import_module(f"benchmarks.speed.{MODULES.get(name, name)}").add_arguments(p)
    args = parser.parse_args(argv)

    def run(args: argparse.Namespace) -> int:
        rows = importlib.import_module(f"benchmarks.speed.{MODULES.get(args.target, args.target)}").run(args)
        if args.json:
            atomic.write_text(args.json, json.dumps(rows, indent=2))
        return 0
    return run_command(f"python -m benchmarks.speed {args.target}", run, args)


if __name__ == "__main__":
    sys.exit(main())
