"""Studies and their reporting: cells, statistics, results tables, plots, run comparison, protocols.

Imports the engine (:mod:`benchmarks.engine`) and :mod:`benchmarks.metrics`; only the CLIs import it.
"""
