"""The top floor: the closed loop and what is measured with it.

Subpackages: :mod:`benchmarks.engine` (the closed loop: agents, episodes, branches, workers, the
store), :mod:`benchmarks.metrics` (metric functions of the recorded trajectory, one registry),
:mod:`benchmarks.study` (protocols, cells, statistics, reports, plots, run comparison),
:mod:`benchmarks.speed` (speed benchmarks) and :mod:`benchmarks.research` (one-off scripts).
The top level holds only the command-line entry points (``cli``, ``bench_cli``, ``study_cli``,
``demo_cli``). It may import every other package of the project; none imports it.
"""
