"""`prefcvae data nuscenes`: a raw nuScenes dataroot -> label files (and map rasters) per split.

The conversion and its rules are ``predictor.data.nuscenes_convert``.
"""

from __future__ import annotations

from pathlib import Path

from predictor.data.nuscenes_convert import VERSIONS, convert


def add_arguments(parser) -> None:
    """Options of `prefcvae data nuscenes`."""
    parser.add_argument("--dataroot", required=True, type=Path, help="raw nuScenes folder (holds v1.0-*/, maps/)")
    parser.add_argument("--version", required=True, choices=VERSIONS, help="nuScenes table version")
    parser.add_argument("--out", required=True, type=Path, help="output data root (label/<split>/, map_0.1/)")
    parser.add_argument("--no-map", action="store_true", help="skip map rasters (no map expansion needed)")
    parser.add_argument("--agents", choices=("challenge", "vehicles"), default="challenge",
                        help="rows written: challenge targets with their past/future (default), or all vehicles")


def run(args) -> int:
    """Convert and print one summary line per split."""
    summary = convert(args.dataroot, args.version, args.out, with_map=not args.no_map, agents=args.agents)
    for split, s in summary.items():
        print(f"{split}: {s['scenes']} scenes, {s['rows']} rows, {s['targets']} prediction targets "
              f"-> {Path(args.out) / 'label' / split}")
    if not args.no_map:
        print(f"maps -> {Path(args.out) / 'map_0.1'}")
    return 0
