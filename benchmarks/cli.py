"""The `prefcvae` command line.

Subcommands are dispatched lazily to the module that owns them, so that
`prefcvae data stats` never imports the simulators and `prefcvae --help` is fast.
Each owner module provides ``add_arguments(parser)`` and ``run(args) -> int``.
Bad input anywhere (an :class:`InputError`) is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from common.cli import Parser, run_command

# name -> (owner module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("predictor.cli.train", "train a beta-AgentFormer (optionally with the PrefCVAE loss)"),
    "evaluate": ("predictor.cli.evaluate", "accuracy and controllability metrics of a checkpoint"),
    "bench": ("benchmarks.bench_cli", "closed-loop safety benchmark: controlled vs random predictions"),
    "study": ("benchmarks.study_cli", "run a study protocol: event branches, paired arms, a pre-registered stopping rule"),
    "demo": ("benchmarks.demo_cli", "record one closed-loop episode as a GIF"),
}
DATA_COMMANDS: dict[str, tuple[str, str]] = {
    "stats": ("predictor.cli.data_stats", "scenes, windows, agents and speed percentiles per split"),
    "nuscenes": ("predictor.cli.data_nuscenes", "convert a raw nuScenes dataroot to the label format"),
    "highway": ("sim.record", "record highway-env traffic in the label format"),
    "sumo": ("sim.record", "record SUMO traffic in the label format"),
}


def _build(argv: list[str]) -> argparse.ArgumentParser:
    parser = Parser(prog="prefcvae", description=__doc__.splitlines()[0] + " Controllable trajectory "
                     "prediction (beta-AgentFormer + PrefCVAE), CasADi MPC, highway-env and SUMO.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    wanted = argv[0] if argv else None

    data = sub.add_parser("data", help="trajectory data: statistics, nuScenes conversion, simulator recording")
    data_sub = data.add_subparsers(dest="data_command", metavar="DATA_COMMAND", parser_class=Parser)
    data_sub.required = True
    data_wanted = argv[1] if wanted == "data" and len(argv) > 1 else None
    for name, (module, help_) in DATA_COMMANDS.items():
        p = data_sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(module=module, backend=name)
        if name == data_wanted:
            importlib.import_module(module).add_arguments(p)

    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(module=module)
        if name == wanted:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _build(argv)
    args = parser.parse_args(argv)
    return run_command(f"prefcvae {args.command}", importlib.import_module(args.module).run, args)


if __name__ == "__main__":
    sys.exit(main())
