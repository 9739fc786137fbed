"""What a registered metric declares: the episode-row fields it writes and how each aggregates.

A :class:`Metric` is a function of the recorded trajectory with the ``fields`` of the episode row
it returns and its ``aggregates``: declarations of the columns it adds to the results row of one
(scenario, mode, K). Each aggregate names the ``columns`` it writes and the episode fields it
``reads``; the study's report (:mod:`benchmarks.study.report`) computes them over the cell's
finished episodes (a row without the field counts as None). The kinds:

- :class:`Rate`: episodes whose field is true: their number, their share, a Wilson 95 % interval;
- :class:`Mean`: the mean over the episodes (None and non-finite values left out), with a
  Student-t 95 % interval (``NAME_ci_low``, ``NAME_ci_high``);
- :class:`Percentiles`: percentiles over the episodes (None read as ``missing``), or pooled over
  the lists that every episode holds (``NAME_SUFFIX``);
- :class:`Ratio`: the sum of one field over the sum of another (fallbacks per plan);
- :class:`Shares`: a dict field of counts summed over the episodes, each count as a share of the
  sum of another field (a dict of them, or the one of ``key``);
- :class:`Tally`: episodes per label, the label a function of the episode row (None: not counted).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Rate:
    """Episodes whose ``field`` is true: ``count`` (their number), ``rate`` (their share, None without
    episodes) and the Wilson 95 % interval of the share as ``INTERVAL_ci_low`` / ``INTERVAL_ci_high``."""

    field: str
    rate: str | None = None
    count: str | None = None
    interval: str | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        ci = (f"{self.interval}_ci_low", f"{self.interval}_ci_high") if self.interval else ()
        return tuple(c for c in (self.count, self.rate) if c) + ci

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.field,)


@dataclass(frozen=True)
class Mean:
    """The mean of ``field`` over the episodes as ``column`` (default: the field's name), with its
    Student-t 95 % interval as ``COLUMN_ci_low`` / ``COLUMN_ci_high`` when ``interval``."""

    field: str
    column: str | None = None
    interval: bool = True

    @property
    def columns(self) -> tuple[str, ...]:
        name = self.column or self.field
        return (name, f"{name}_ci_low", f"{name}_ci_high") if self.interval else (name,)

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.field,)


@dataclass(frozen=True)
class Percentiles:
    """Percentiles of ``field`` as ``FIELD_SUFFIX`` for each (suffix, q in 0..100) of ``at``: over the
    episodes (a None read as ``missing``; None: left out), or with ``pooled`` over the concatenated
    lists the episodes hold. Rounded to ``digits``."""

    field: str
    at: tuple[tuple[str, float], ...]
    missing: float | None = None
    pooled: bool = False
    digits: int = 4

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(f"{self.field}_{suffix}" for suffix, _ in self.at)

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.field,)


@dataclass(frozen=True)
class Ratio:
    """``column`` = the sum of ``field`` over the sum of ``per`` (None when that is 0)."""

    field: str
    per: str
    column: str

    @property
    def columns(self) -> tuple[str, ...]:
        return (self.column,)

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.field, self.per)


@dataclass(frozen=True)
class Shares(Ratio):
    """The dict ``field`` (name -> count) summed over the episodes, each count over the sum of ``per``.

    With ``key``: ``column`` is that one share (None when no counts or no ``per``); without: a dict of
    every share but the names in ``exclude``, sorted by name (empty when the sum of ``per`` is 0)."""

    key: str | None = None
    exclude: tuple[str, ...] = ()


@dataclass(frozen=True)
class Tally:
    """``column``: {label: episodes} over the episodes for which ``label(row)`` is not None, sorted by
    label; ``reads`` names the episode fields that ``label`` looks at."""

    column: str
    label: Callable[[dict], str | None]
    reads: tuple[str, ...] = ()

    @property
    def columns(self) -> tuple[str, ...]:
        return (self.column,)


Aggregate = Rate | Mean | Percentiles | Ratio | Shares | Tally


@dataclass(frozen=True)
class Metric:
    """One registered metric: ``fn(log) -> dict`` with exactly the keys ``fields``, and the results
    columns its ``aggregates`` make of them."""

    fn: Callable
    fields: tuple[str, ...]
    aggregates: tuple[Aggregate, ...] = field(default_factory=tuple)

    @property
    def name(self) -> str:
        return self.fn.__name__

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(c for a in self.aggregates for c in a.columns)


def _unique(names: Iterable[str], what: str) -> list[str]:
    out: list[str] = []
    for name in names:
        if name in out:
            raise ValueError(f"metric registry: {what} {name!r} declared twice")
        out.append(name)
    return out


def episode_fields(registry: Iterable[Metric]) -> list[str]:
    """Every episode-row field the metrics of ``registry`` write, in row order (each once)."""
    return _unique((f for m in registry for f in m.fields), "episode field")


def result_columns(registry: Iterable[Metric]) -> list[str]:
    """Every results column the aggregates of ``registry`` write, in order (each once)."""
    return _unique((c for m in registry for c in m.columns), "results column")
