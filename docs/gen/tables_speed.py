"""Tables of the speed benchmarks (``python -m benchmarks.speed ...``): the planner on recorded problems,
the predictor, a prediction call, the simulators and the closed loop."""

from __future__ import annotations

import re
import statistics

from .tables_closed_loop import _causes, _outcome_cells

# a variant's label names its options; "planner of REV" rows (``--baseline-rev``: the planner of another git
# revision) are left out of the pages
_BASELINE = re.compile(r"^planner of \S+$")
_REVISION_TAG = re.compile(r"\s*\(revision \d+\)$")


def _variant(name: str) -> str | None:
    """A recorded row's variant label as the pages show it; None for a ``--baseline-rev`` row."""
    return None if _BASELINE.match(name) else _REVISION_TAG.sub("", name)


def _against_baseline(rows: list, baseline: str, columns: tuple[str, str, str]) -> str:
    """``benchmarks.speed sim``'s rows that timed ``baseline`` in the same run: steps/s, the baseline's, ratio."""
    out = [f"| scenario | {' | '.join(columns)} |", "|---|---:|---:|---:|"]
    for r in rows:
        if r.get(f"steps_per_s_{baseline}") is not None:
            out.append(f"| {r['scenario']} | {r['steps_per_s']} | {r[f'steps_per_s_{baseline}']} | "
                       f"{r[f'ratio_vs_{baseline}']:.2f} |")
    return "\n".join(out) + "\n"


def sublane(rows: list) -> str:
    """``benchmarks.speed sim --sublane-baseline``: SUMO steps/s with and without the sublane model."""
    return _against_baseline(rows, "without_sublane", ("steps/s, sublane model", "steps/s, without", "ratio"))


def fast_road(rows: list) -> str:
    """``benchmarks.speed sim --road-baseline``: highway-env steps/s with the observation on
    sim.highway_fast_road's road and on the library's own, in the same run."""
    return _against_baseline(rows, "library_road", ("steps/s, fast road", "steps/s, highway-env's road", "speed-up"))


def mpc_recorded(rows: list) -> str:
    """``benchmarks.speed mpc``'s recorded table: every variant on the closed loop's own problems."""
    out = ["| planner | K | scenarios | plans | median ms | p95 ms | cold start ms | fallbacks | by cause | soft plans "
           "| naive Opti median ms |", "|---|---:|---|---:|---:|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        if r.get("table") == "recorded" and _variant(r["variant"]) is not None:
            naive = "" if r["baseline_median_ms"] is None else f"{r['baseline_median_ms']:.0f}"
            out.append(f"| {_variant(r['variant'])} | {r['K']} | {r['group']} | {r['plans']} | {r['median_ms']:.1f} | "
                       f"{r['p95_ms']:.1f} | {r['cold_median_ms']:.1f} | {100 * r['fallback_rate']:.1f} % | "
                       f"{_causes(r['fallback_causes'])} | {100 * r['soft_rate']:.1f} % | {naive} |")
    return "\n".join(out) + "\n"


def mpc_options(runs: list) -> str:
    """Several runs of ``benchmarks.speed mpc --tables recorded``: every variant but the uncompiled and the
    exact-Hessian one (and the ``--baseline-rev`` planners), all recorded scenarios, medians over the runs (each
    run's figure in brackets); the SQP iterations per plan (the same in every run) where the runs count them."""
    if runs and isinstance(runs[0], dict):  # one run's file
        runs = [runs]
    iterations = any("iterations_mean" in r for run in runs for r in run)
    out = ["| planner | K | plans | median ms | p95 ms | fallbacks | by cause | soft plans | stops |"
           + (" SQP iterations, mean / p95 |" if iterations else ""),
           "|---|---:|---:|---|---|---:|---|---:|---:|" + ("---:|" if iterations else "")]

    def all_scenarios(run: list) -> dict:
        return {(r["variant"], r["K"]): r for r in run if r.get("table") == "recorded" and r["group"] == "all"}

    per_run = [all_scenarios(run) for run in runs]
    keys = [key for key in per_run[0] if key[0] not in ("planner, uncompiled", "planner, exact Hessian")
            and _variant(key[0]) is not None]
    for variant, k in keys:
        rs = [rows[variant, k] for rows in per_run]

        def each(key: str, rs=rs) -> str:
            vals = [r[key] for r in rs]
            return f"{statistics.median(vals):.1f} ({', '.join(f'{v:.1f}' for v in vals)})"

        first = rs[0]
        out.append(f"| {_variant(variant)} | {k} | {first['plans']} | {each('median_ms')} | {each('p95_ms')} | "
                   f"{_outcome_cells(first)}" + (f" {_iteration_cell(first)} |" if iterations else ""))
    return "\n".join(out) + "\n"


def _iteration_cell(row: dict) -> str:
    return "–" if "iterations_mean" not in row else f"{row['iterations_mean']:.2f} / {row['iterations_p95']:.0f}"


def mpc_scenes(rows: list) -> str:
    """``benchmarks.speed mpc``'s random-scene table: per solver and M x K, against the naive baseline."""
    out = ["| solver | M × K | median ms | p95 ms | cold start ms | naive baseline median ms | speed-up | "
           "fallbacks / plans |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r.get("table", "scenes") == "scenes":
            base = "–" if r["baseline_median_ms"] is None else f"{r['baseline_median_ms']:.0f}"
            speedup = "–" if r["speedup"] is None else f"{r['speedup']:.0f}×"
            out.append(f"| {r['solver']} | {r['M']} × {r['K']} | {r['median_ms']:.2f} | {r['p95_ms']:.2f} | "
                       f"{r['cold_median_ms']:.2f} | {base} | {speedup} | {r['failures']} / {r['plans']} |")
    return "\n".join(out) + "\n"



def prediction_speed(rows: list) -> str:
    """``benchmarks.speed prediction``: the prediction call without and with the map and beliefs."""
    out = ["| scenario | calls | no map ms | with map ms | ratio | drawing the lanes ms | inferred call ms | "
           "estimator frame ms |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['scenario']} | {r['calls']} | {r['no_map_ms']:.2f} | {r['map_ms']:.2f} | "
                   f"{r['map_over_no_map']:.2f} | {r['raster_ms']:.2f} | {r['with_beliefs_ms']:.2f} | "
                   f"{r['observe_ms']:.2f} |")
    return "\n".join(out) + "\n"



def loop_speed(rows: list) -> str:
    """``benchmarks.speed loop``: real-time factor per core and where the time goes."""
    out = ["| scenario | mode, K | real-time factor per core | episodes/s | sim | predict | plan | other | "
           "simulator alone | loop / simulator alone | target |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        out.append(f"| {r['scenario']} | {r['mode']}, {r['k']} | {r['rtf']:.1f}× | {r['episodes_per_s']:.3f} | "
                   f"{r['sim_share']:.0%} | {r['predict_share']:.0%} | {r['plan_share']:.0%} | "
                   f"{r['other_share']:.0%} | "
                   f"{r['sim_only_rtf']:.1f}× | {r['rtf_over_sim_only']:.2f} | {r['target_rtf']:g}× "
                   f"{'met' if r['target_met'] else 'missed'} |")
    return "\n".join(out) + "\n"



def predictor_speed(rows: list) -> str:
    """``benchmarks.speed predictor``: one prediction call (context, prior, K decoded samples) per agent count
    and K, against the same decoder without its key/value cache, and a training step."""
    out = ["| agents | K | median ms | p95 ms | uncached decoder median ms | speed-up |",
           "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r.get("what") == "inference":
            out.append(f"| {r['agents']} | {r['k']} | {r['median_ms']:.1f} | {r['p95_ms']:.1f} | "
                       f"{r['baseline_median_ms']:.1f} | {r['speedup']:.1f}× |")
    return "\n".join(out) + "\n"


def sim_speed(rows: list) -> str:
    """``benchmarks.speed sim``: environment steps per second, the simulator alone and with the observation."""
    by = {(r["scenario"], r["observation"]): r for r in rows}
    out = ["| scenario | steps/s, simulator alone | steps/s, with the observation | vehicles |", "|---|---:|---:|---:|"]
    for s in dict.fromkeys(r["scenario"] for r in rows):
        alone, full = by.get((s, False)), by.get((s, True))
        cells = ["–" if r is None else f"{r['steps_per_s']:.1f}" for r in (alone, full)]
        out.append(f"| {s} | {cells[0]} | {cells[1]} | {(full or alone)['vehicles']:g} |")
    return "\n".join(out) + "\n"
