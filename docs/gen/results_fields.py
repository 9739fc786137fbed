"""The results-files reference: the fields of ``episodes.jsonl`` rows and of ``results.json``.

Field names come from the code: an episode row's identity (``benchmarks.engine.episode``), every
metric's fields (the registry, :mod:`gen.metrics`), the results row's columns
(``benchmarks.study.report.ROW_FIELDS``), a comparison's fields (``report.compare``) and the
paired table's (``report.PAIRED_FIELDS``). What each means is written here; the build fails when
the code has a results or comparison field these tables do not describe.
"""

from __future__ import annotations

IDENTITY: dict[str, str] = {
    "key": "the episode's identity: scenario, mode, `k` + K and `e` + the episode index, joined by vertical bars; "
           "`--resume` skips finished keys",
    "status": "`ok`, `error` (the episode failed twice; `error`, `traceback` and `attempts` say why) or "
              "`scenario_error`",
    "scenario": "the scenario's name", "mode": "the sampling mode, or `module:factory` of a user's agent",
    "k": "the sample budget K", "episode": "the episode index: the same index is the same traffic in every mode and K",
    "seed": "the simulator seed of that index", "checkpoint": "the predictor checkpoint (`null` for the modes that need none)",
    "agent": "`module:factory` of a user's agent, else `null`",
}
EXTRA: dict[str, str] = {
    "seed_used": "the seed that ran (differs from `seed` after a scenario error)",
    "discarded_seeds": "seeds whose starts were scenario errors and were rerun",
    "wall_s": "wall time of the episode (s)", "sim_s": "of it, seconds in the simulator",
    "agent_s": "of it, seconds in the agent", "spec_hash": "the fingerprint of everything that defines the episode",
    "attempts": "how many tries the episode took",
}

RESULT: dict[str, str] = {
    "scenario": "the scenario", "mode": "the mode (or agent)", "k": "the sample budget K",
    "episodes": "episodes that finished (`status` `ok`)", "errors": "episodes that failed",
    "scenario_errors": "episodes recorded as scenario errors", "discarded_starts": "starts rerun as scenario errors",
    "collisions": "episodes that ended in a collision (any fault)", "collision_rate": "their share",
    "at_fault_collisions": "episodes that ended in a collision caused by the ego", "at_fault_rate": "their share",
    "collision_kinds": "collisions by kind (`front`, `rear (not at fault)`, …)",
    "near_miss_rate": "share of episodes with a near miss (box TTC below 1.5 s)",
    "near_miss_events_mean": "mean number of near-miss events per episode",
    "offroad_rate": "share of episodes that left the road",
    "solve_ms_median": "median planner solve time over every plan of the cell (ms)",
    "solve_ms_p95": "95th percentile of the same (ms)",
    "predict_ms_median": "median prediction time over every prediction of the cell (ms)",
    "predict_ms_p95": "95th percentile of the same (ms)",
    "fallback_rate": "share of plans that were fallbacks", "fallback_causes": "fallbacks by cause, each a share of all plans",
    "soft_rate": "share of plans of status `soft`", "stop_rate": "share of plans of status `stop` (blameless stops)",
    "aggressiveness_met": "mean aggressiveness of the drivers met",
    "collision_partner_styles": "collisions by the partner's style label",
    "unconfirmed_collision_claims": "episodes in which the simulator claimed a collision no box overlap confirmed",
    "checkpoint": "the predictor checkpoint",
}
# results columns aggregated from an episode field: NAME (mean), NAME_ci_low / _ci_high, NAME_p5 / _median
SUFFIXES = (("_ci_low", "lower end of the 95 % interval of the mean of `{}`"),
            ("_ci_high", "upper end of the 95 % interval of the mean of `{}`"),
            ("_p5", "5th percentile over the episodes of `{}`"), ("_median", "median over the episodes of `{}`"))
COLLISION_INTERVALS = {"collision_ci_low": "lower end of the Wilson 95 % interval of `collision_rate`",
                       "collision_ci_high": "upper end of the Wilson 95 % interval of `collision_rate`",
                       "at_fault_ci_low": "lower end of the Wilson 95 % interval of `at_fault_rate`",
                       "at_fault_ci_high": "upper end of the Wilson 95 % interval of `at_fault_rate`"}

COMPARISON: dict[str, str] = {
    "scenario": "the scenario (`all`: pooled over the scenarios, pairs within one scenario)", "k": "K",
    "a": "the first mode", "b": "the second mode", "pairs": "episode indices both finished",
    "a_at_fault": "at-fault collisions of A on those pairs", "b_at_fault": "the same for B",
    "a_collisions": "all collisions of A", "b_collisions": "all collisions of B",
    "both": "pairs in which both collided at fault", "only_a": "pairs in which only A did",
    "only_b": "pairs in which only B did", "difference": "A's at-fault rate minus B's (negative: A safer)",
    "ci_low": "lower end of Newcombe's 95 % interval of the difference", "ci_high": "its upper end",
    "mcnemar_p": "exact McNemar p on the discordant pairs", "discordance": "share of discordant pairs",
    "mde": "the smallest difference these pairs detect at 80 % power (α = 0.05)",
    "pairs_needed": "pairs that a 30 % relative reduction of B's rate would need (80 % power)",
}
PAIRED: dict[str, str] = {
    "controlled_collisions": "all collisions of controlled", "random_collisions": "all collisions of random",
    "controlled_at_fault": "at-fault collisions of controlled", "random_at_fault": "at-fault collisions of random",
    "controlled_only": "pairs in which only controlled collided at fault",
    "random_only": "pairs in which only random did",
    "controlled_minus_random": "controlled's at-fault rate minus random's",
}


def _episode_fields() -> set[str]:
    from .metrics import entries

    return {k for _, _, fields in entries() for k in fields}


def _aggregates() -> dict[str, object]:
    """results column -> the registry's aggregate that writes it (empty where metrics declare none)."""
    from benchmarks.metrics import METRICS

    return {c: a for m in METRICS for a in getattr(m, "aggregates", ()) for c in a.columns}


def _from_aggregate(name: str, agg) -> str | None:
    """A column's meaning from its declaration in the metric registry (``benchmarks.metrics.registry``)."""
    kind = type(agg).__name__
    reads = [f"`{r}`" for r in getattr(agg, "reads", ())]
    if name.endswith("_ci_low") or name.endswith("_ci_high"):
        end = "lower" if name.endswith("_ci_low") else "upper"
        base = name.rsplit("_ci_", 1)[0]
        how = "Wilson" if kind == "Rate" else "Student-t"
        target = getattr(agg, "rate", None) or base if kind == "Rate" else base
        return f"{end} end of the {how} 95 % interval of `{target}`"
    if kind == "Rate":
        what = f"episodes whose {reads[0]} is true"
        return what if name == getattr(agg, "count", None) else f"share of {what}"
    if kind == "Mean":
        return f"mean over the episodes of {reads[0]}"
    if kind == "Percentiles":
        q = dict(agg.at)[name[len(agg.field) + 1:]]
        where = "over every value the episodes hold" if agg.pooled else "over the episodes"
        return f"{'median' if q == 50 else f'{q:g}th percentile'} of {reads[0]} {where}"
    if kind == "Ratio":
        return f"sum of {reads[0]} over the sum of {reads[1]}"
    if kind == "Shares":
        key = getattr(agg, "key", None)
        return (f"share of `{key}` in {reads[0]}, of the sum of {reads[1]}" if key
                else f"each count of {reads[0]} as a share of the sum of {reads[1]}")
    if kind == "Tally":
        return "episodes per label" + (f", from {', '.join(reads)}" if reads else "")
    return None


def describe_result(name: str, episode_fields: set[str], aggregates: dict | None = None) -> str | None:
    """What results column ``name`` holds, or None if nothing here describes it."""
    if name in RESULT:
        return RESULT[name]
    if name in COLLISION_INTERVALS:
        return COLLISION_INTERVALS[name]
    if aggregates and name in aggregates:
        text = _from_aggregate(name, aggregates[name])
        if text:
            return text
    for suffix, text in SUFFIXES:
        base = name[: -len(suffix)] if name.endswith(suffix) else None
        if base and base in episode_fields:
            return text.format(base)
    if name in episode_fields:
        return f"mean over the episodes of `{name}`"
    return None


def _table(rows: list[tuple[str, str]]) -> str:
    return "\n".join(["| field | what it holds |", "|---|---|", *(f"| `{n}` | {d} |" for n, d in rows)]) + "\n"


def episode_markdown() -> str:
    """An episodes.jsonl row: its identity and bookkeeping (the metric fields are on the Metrics page)."""
    from benchmarks.engine import episode

    from .metrics import returned_keys

    identity = returned_keys(episode._identity)
    missing = sorted(set(identity) - set(IDENTITY))
    if missing:
        raise ValueError(f"docs/gen/results_fields.py: undocumented episode identity fields {missing}")
    return _table([(k, IDENTITY[k]) for k in identity] + list(EXTRA.items()))


def results_markdown() -> str:
    """The columns of a results row (``results.json`` rows, ``results.csv``)."""
    from benchmarks.study import report

    fields, aggregates = _episode_fields(), _aggregates()
    rows, missing = [], []
    for name in report.ROW_FIELDS:
        text = describe_result(name, fields, aggregates)
        (rows if text else missing).append((name, text))
    if missing:
        raise ValueError(f"docs/gen/results_fields.py: undocumented results columns {[m[0] for m in missing]}")
    return _table(rows)


def comparison_markdown() -> str:
    """The fields of one comparison (``results.json`` ``comparisons``)."""
    from benchmarks.study import report

    from .metrics import returned_keys

    keys = returned_keys(report.compare)
    missing = sorted(set(keys) - set(COMPARISON))
    if missing:
        raise ValueError(f"docs/gen/results_fields.py: undocumented comparison fields {missing}")
    return _table([(k, COMPARISON[k]) for k in keys])


def paired_markdown() -> str:
    """The controlled − random columns of the paired table (``results.json`` ``paired``)."""
    from benchmarks.study import report

    table = {**PAIRED, **{k: v for k, v in COMPARISON.items() if k in ("scenario", "k", "pairs", "ci_low",
                                                                       "ci_high", "mcnemar_p", "mde")}}
    missing = sorted(set(report.PAIRED_FIELDS) - set(table))
    if missing:
        raise ValueError(f"docs/gen/results_fields.py: undocumented paired fields {missing}")
    return _table([(k, table[k]) for k in report.PAIRED_FIELDS])

