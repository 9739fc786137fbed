"""The results row of one (scenario, mode, K), computed from the metric registry's declarations.

:data:`ROW_FIELDS` (= :func:`row_fields` of :data:`benchmarks.metrics.REGISTRY`) is the cell and its
bookkeeping (:data:`CELL_FIELDS`: ``episodes`` finished, ``errors``, ``scenario_errors``,
``discarded_starts``), then the columns of every aggregate of every registered metric in registry
order, then the ``checkpoint``. :func:`cell_row` writes exactly those columns: each aggregate kind of
:mod:`benchmarks.metrics.registry` has its function in :data:`AGGREGATORS` (Wilson intervals,
Student-t intervals and percentiles from :mod:`benchmarks.study.stats`), so a results column cannot
exist without its declaration nor a declaration without its column.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable

from benchmarks.metrics import REGISTRY, Metric, result_columns
from benchmarks.metrics.registry import Aggregate, Mean, Percentiles, Rate, Ratio, Shares, Tally
from benchmarks.study.stats import mean_interval, percentile, wilson_interval

CELL_FIELDS = ["scenario", "mode", "k", "episodes", "errors", "scenario_errors", "discarded_starts"]
TAIL_FIELDS = ["checkpoint"]


def row_fields(registry: Iterable[Metric] = REGISTRY) -> list[str]:
    """The columns of a results row: the cell and its bookkeeping, every metric column, the checkpoint."""
    return [*CELL_FIELDS, *result_columns(registry), *TAIL_FIELDS]


ROW_FIELDS = row_fields()  # the results row of the registry (results.json rows, results.csv)


def rounded(x: float | None, nd: int = 4) -> float | None:
    """Round for JSON; None for NaN / inf (JSON has neither)."""
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), nd)


def _rate(a: Rate, ok: list[dict]) -> dict:
    n, hits = len(ok), sum(1 for r in ok if r.get(a.field))
    out = {a.count: hits} if a.count else {}
    if a.rate:
        out[a.rate] = rounded(hits / n) if n else None
    if a.interval:
        lo, hi = wilson_interval(hits, n)
        out[f"{a.interval}_ci_low"], out[f"{a.interval}_ci_high"] = rounded(lo), rounded(hi)
    return out


def _mean(a: Mean, ok: list[dict]) -> dict:
    m, lo, hi = mean_interval([r.get(a.field) for r in ok])
    name = a.column or a.field
    if not a.interval:
        return {name: rounded(m)}
    return {name: rounded(m), f"{name}_ci_low": rounded(lo), f"{name}_ci_high": rounded(hi)}


def _percentiles(a: Percentiles, ok: list[dict]) -> dict:
    if a.pooled:
        values = [x for r in ok for x in (r.get(a.field) or [])]
    else:
        values = [a.missing if r.get(a.field) is None else r[a.field] for r in ok]
    return {f"{a.field}_{suffix}": rounded(percentile(values, q), a.digits) for suffix, q in a.at}


def _sum(ok: list[dict], name: str) -> float:
    return sum(r.get(name) or 0 for r in ok)


def _ratio(a: Ratio, ok: list[dict]) -> dict:
    per = _sum(ok, a.per)
    return {a.column: rounded(_sum(ok, a.field) / per) if per else None}


def _shares(a: Shares, ok: list[dict]) -> dict:
    per, counts = _sum(ok, a.per), defaultdict(int)
    for r in ok:
        for name, count in (r.get(a.field) or {}).items():
            counts[name] += count
    if a.key is not None:
        return {a.column: rounded(counts.get(a.key, 0) / per) if per and counts else None}
    return {a.column: {c: rounded(n / per) for c, n in sorted(counts.items()) if c not in a.exclude} if per else {}}


def _tally(a: Tally, ok: list[dict]) -> dict:
    counts: dict[str, int] = defaultdict(int)
    for r in ok:
        label = a.label(r)
        if label is not None:
            counts[label] += 1
    return {a.column: dict(sorted(counts.items()))}


AGGREGATORS = {Rate: _rate, Mean: _mean, Percentiles: _percentiles, Ratio: _ratio, Shares: _shares, Tally: _tally}


def aggregate(a: Aggregate, ok: list[dict]) -> dict:
    """The results columns of one registry aggregate over the finished episode rows ``ok``."""
    fn = AGGREGATORS.get(type(a))
    if fn is None:
        raise TypeError(f"benchmarks.study.aggregate: no aggregator for {type(a).__name__} (known: "
                        f"{', '.join(k.__name__ for k in AGGREGATORS)})")
    return fn(a, ok)


# the registry's collision and at-fault rates: the by-driver-style rows hold these
COLLISION_RATES = tuple(a for m in REGISTRY for a in m.aggregates
                        if isinstance(a, Rate) and a.field in ("collision", "at_fault"))


def rate_fields(ok: list[dict]) -> dict:
    """Episodes, collisions and the ego's at-fault collisions, each with its rate and Wilson 95 % interval."""
    out = {"episodes": len(ok)}
    for a in COLLISION_RATES:
        out.update(aggregate(a, ok))
    return out


def cell_row(scenario: str, mode: str, k: int, rows: list[dict],
             registry: Iterable[Metric] = REGISTRY) -> dict:
    """One results row from the episode rows of one (scenario, mode, K): the cell's bookkeeping, then
    the columns of every aggregate of ``registry``, then the checkpoint."""
    ok = [r for r in rows if r["status"] == "ok"]
    out: dict = {"scenario": scenario, "mode": mode, "k": k, "episodes": len(ok), "errors": len(rows) - len(ok),
                 "scenario_errors": sum(1 for r in rows if r["status"] == "scenario_error"),
                 "discarded_starts": sum(len(r.get("discarded_seeds") or []) for r in ok)}
    for metric in registry:
        for a in metric.aggregates:
            out.update(aggregate(a, ok))
    out["checkpoint"] = next((r.get("checkpoint") for r in rows if r.get("checkpoint")), None)
    return out
