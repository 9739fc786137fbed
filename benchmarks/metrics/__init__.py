"""Metrics as small functions of the recorded trajectory, in one registry.

Every function in :data:`METRICS` takes one :class:`~benchmarks.engine.rollout.EpisodeLog` and
returns a dict of row fields; :func:`episode_metrics` merges them in order. :data:`REGISTRY` holds
each one as a :class:`~benchmarks.metrics.registry.Metric`: the function, the episode-row fields
it returns and the aggregates (:mod:`benchmarks.metrics.registry`: rates with Wilson intervals,
means with intervals, percentiles, ratios, shares, tallies) that make the columns of a results
row; :data:`EPISODE_FIELDS` and :data:`RESULT_COLUMNS` list them. The study's report computes
those aggregates and writes exactly those columns, so a new metric is one function and its entry
in the registry. The surrogate safety measures (:mod:`benchmarks.metrics.ssm`) are functions of
the boxes' tracks.

Imports ``common``, numpy and ``planner.types`` (the planner's own plan statuses) only, and is
imported by the engine and the study.
"""

from benchmarks.metrics.episode import METRICS, REGISTRY, episode_metrics
from benchmarks.metrics.registry import Metric, episode_fields, result_columns

EPISODE_FIELDS = episode_fields(REGISTRY)  # every metric field of an episode row, in row order
RESULT_COLUMNS = result_columns(REGISTRY)  # every metric column of a results row, in order

__all__ = ["EPISODE_FIELDS", "METRICS", "REGISTRY", "RESULT_COLUMNS", "Metric", "episode_fields",
           "episode_metrics", "result_columns"]
