"""`prefcvae data stats`: scenes, windows, agents and speed percentiles per split (``predictor.data.stats``)."""

from __future__ import annotations

from pathlib import Path

from common.errors import InputError
from predictor.data.dataset import splits
from predictor.data.stats import format_table, split_stats


def add_arguments(parser) -> None:
    """Options of `prefcvae data stats`."""
    parser.add_argument("--data", required=True, type=Path, help="data root holding label/<split>/ (and map_0.1/)")
    parser.add_argument("--plot", type=Path, default=None, help="write a speed histogram per split to this PNG")


def run(args) -> int:
    """Print the table (and write the plot)."""
    names = splits(args.data)
    if not names:
        raise InputError(f"{Path(args.data) / 'label'}: no split folder with scene files")
    if args.plot is not None and args.plot.suffix.lower() != ".png":
        raise InputError(f"--plot {args.plot}: the plot is a PNG, give a .png file name")
    rows = [split_stats(args.data, s) for s in names]
    print(format_table(rows))
    if args.plot is not None:
        from predictor.figures import plot_speeds  # matplotlib only when asked for

        plot_speeds(rows, args.plot)
        print(f"speed histogram written to {args.plot}")
    return 0
