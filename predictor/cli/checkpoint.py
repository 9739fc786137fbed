"""``python -m predictor.cli.checkpoint strip IN OUT | info FILE``: ship or inspect a checkpoint.

``strip`` keeps only what inference needs (a few MB, ``predictor.checkpoint.strip``); ``info``
prints the architecture, epoch, size and metrics.
"""

from __future__ import annotations

import sys
from pathlib import Path

from common.cli import module_main
from predictor.checkpoint import read_checkpoint, strip

PROG = "python -m predictor.cli.checkpoint"


def describe(path: str | Path) -> str:
    """Architecture, model version, epoch, size and the stored metrics of a checkpoint, one per line."""
    state = read_checkpoint(path)
    lines = [f"{path}: arch={state['arch']} version={state['model_version']} epoch={state.get('epoch')} "
             f"size={Path(path).stat().st_size / 1e6:.2f} MB"]
    lines += [f"  {k}: {v}" for k, v in (state.get("metrics") or {}).items()]
    return "\n".join(lines)


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("strip", help="copy a checkpoint without training state")
    p.add_argument("src")
    p.add_argument("dst")
    p = sub.add_parser("info", help="print arch, epoch, metrics")
    p.add_argument("path")


def run(args) -> int:
    if args.cmd == "strip":
        strip(args.src, args.dst)
        print(describe(args.dst))
    else:
        print(describe(args.path))
    return 0


def main(argv: list[str] | None = None) -> int:
    return module_main(PROG, add_arguments, run, __doc__.splitlines()[0], argv)


if __name__ == "__main__":
    sys.exit(main())
