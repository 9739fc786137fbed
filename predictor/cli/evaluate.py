"""`prefcvae evaluate`: accuracy and controllability of a checkpoint on one split, as a JSON report.

The report's keys are defined in ``predictor.evaluate``; it is written atomically to ``--out``.
``--plots DIR`` (figures in ``predictor.figures``, their paths under the report's ``plots``)
adds ``traversal_<scene>.png`` per semantic dim (``--scene`` or the first evaluated scene: its
window with the most evaluated agents, drawn on the map raster, with metric- and
ADE/FDE-vs-level panels), ``beta_fits.png`` (the 9 fits over all evaluated agents),
``coverage.png`` (minADE_K and miss rate against K per sampler) and, on data with driver
styles, ``style_calibration.png``.
"""

from __future__ import annotations

from pathlib import Path

from common.errors import InputError
from predictor.checkpoint import load_checkpoint
from predictor.evaluate import (
    data_options,
    evaluate_checkpoint,
    semantic_of,
    semantics_of,
    write_json,
)


def add_arguments(p) -> None:
    """Options of `prefcvae evaluate`."""
    p.add_argument("--checkpoint", required=True, help="checkpoint (.pt) whose prior and decoder are evaluated")
    p.add_argument("--data", required=True, help="data root with label/<split>/ and map_0.1/")
    p.add_argument("--split", default="val", help="split folder under label/ (default: val)")
    p.add_argument("--out", required=True, help="report JSON path")
    p.add_argument("--plots", default=None, help="folder for the traversal and Beta-fit figures")
    p.add_argument("--scene", default=None, help="scene drawn in the traversal figure (default: the first)")
    p.add_argument("--encoder-checkpoint", default=None,
                   help="cross-model test: encode with this checkpoint's posterior")
    p.add_argument("--batch-size", type=int, default=32, help="windows per batch (default: 32)")
    p.add_argument("--seed", type=int, default=0, help="seed of the prior samples (default: 0)")
    p.add_argument("--max-windows", type=int, default=0,
                   help="evaluate at most N windows spread evenly over the split (0 = all)")
    p.add_argument("--no-map", dest="use_map", action="store_false",
                   help="give the model no map (default: the data's rasters, if the checkpoint reads maps)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    """Evaluate, write the report (and figures); prints a one-line summary."""
    if args.batch_size < 1 or args.max_windows < 0:
        raise InputError("--batch-size must be >= 1 and --max-windows >= 0")
    report, res = evaluate_checkpoint(args.checkpoint, args.data, args.split,
                                      encoder_checkpoint=args.encoder_checkpoint, batch_size=args.batch_size,
                                      seed=args.seed, max_windows=args.max_windows, progress=not args.quiet,
                                      use_map=args.use_map)
    if args.plots:
        from predictor.figures import plot_beta_fits, plot_coverage, plot_style_calibration, plot_traversal

        out = Path(args.plots)
        model, info = load_checkpoint(args.checkpoint)
        scene = args.scene or str(res["scene"][0])
        figs = [plot_traversal(model, sd, args.data, args.split, scene, data_options(info), out, seed=args.seed)
                for sd in sorted(semantics_of(info), key=lambda d: d != semantic_of(info))]  # one per semantic dim
        if report["beta_fits"]:
            figs.append(plot_beta_fits(report, res, out))
        figs.append(plot_coverage(report, out))
        if report.get("style"):
            figs.append(plot_style_calibration(report["style"], out))
        report["plots"] = [str(f) for f in figs]
    write_json(args.out, report)
    print(f"{args.out}: minADE_5 {report['minADE_5']:.3f} m, minFDE_5 {report['minFDE_5']:.3f} m, "
          f"vel {report['vel_min']:.2f}..{report['vel_max']:.2f} m/s, monotonic {report['monotonic']}, "
          f"VR agent/window/scene {report['vr_agent']:.4f}/{report['vr_minibatch']:.4f}/{report['vr_scene']:.4f}, "
          f"JSD {report['jsd'] if report['jsd'] is None else round(report['jsd'], 3)}, {report['n_agents']} agents, {report['wall_s']:.0f} s"
          + ("" if report.get("style_spearman") is None else f", style Spearman {report['style_spearman']:.2f}"))
    return 0
