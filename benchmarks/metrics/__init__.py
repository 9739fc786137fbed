"""Metrics as small functions of the recorded trajectory, in one registry.

Every function in :data:`METRICS` takes one :class:`~benchmarks.engine.rollout.EpisodeLog` and
returns a dict of row fields; :func:`episode_metrics` merges them in order. The surrogate safety
measures (:mod:`benchmarks.metrics.ssm`) are functions of the boxes' tracks. Imports ``common``
and numpy only, and is imported by the engine and the study.
"""

from benchmarks.metrics.episode import METRICS, episode_metrics

__all__ = ["METRICS", "episode_metrics"]
