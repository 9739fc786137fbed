"""The predictor's command-line modules: thin argparse over the library, one module per command.

Each provides ``add_arguments(parser)`` and ``run(args) -> int``, which ``benchmarks.cli`` (the
`prefcvae` dispatcher) calls: ``train`` (`prefcvae train`, over ``predictor.training``),
``evaluate`` (`prefcvae evaluate`, over ``predictor.evaluate``), ``data_stats`` and
``data_nuscenes`` (`prefcvae data stats|nuscenes`, over ``predictor.data``). ``python -m
predictor.cli.train`` (what torchrun launches) and ``python -m predictor.cli.checkpoint
strip|info`` run without the dispatcher. Only ``benchmarks.cli`` and ``python -m`` import these
modules; the library never does.
"""
