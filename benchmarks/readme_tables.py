"""README result tables, generated from committed ``results.json`` files (never typed in by hand).

    python -m benchmarks.readme_tables            # rewrite the generated blocks of README.md
    python -m benchmarks.readme_tables --check    # exit 1 if a block differs from its file

A generated block in the README::

    <!-- results: docs/benchmarks/bench/results.json table=matrix -->
    ... (replaced) ...
    <!-- /results -->

Tables: ``soak`` (a reliability run's totals), ``kills`` (a kill-trial run), ``sublane`` (SUMO
steps/s with and without the sublane model), ``matrix`` (at-fault
collisions per scenario and mode at the run's primary K: n/N, rate, Wilson 95 % interval, all
collisions in parentheses), ``paired`` (controlled vs random at-fault collisions on the same
seeds, exact McNemar), ``calibration`` (the hard scenarios against their bands, CALIBRATION_BANDS),
``coverage`` (an evaluate report's coverage at equal K), ``evaluate`` (accuracy rows of several
reports), ``semantic_dims`` (each semantic dim of several reports), ``style`` (an evaluate
report's inferred-style validation), ``style_traffic`` (``benchmarks.style_traffic``), ``prediction_speed`` (``benchmarks.speed prediction``),
``study`` / ``study_modes`` / ``study_cost`` (a ``prefcvae study``: controlled vs random per K with the paired
difference, McNemar p and MDE; the other modes at the headline K; what a pair index costs), ``rerun`` (``compare_runs --rerun``) and ``loop_speed``
(``benchmarks.speed loop``). A block names one file, or several separated by commas
(the table then gets the list).
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

from benchmarks.cells import present_modes, primary_rows
from benchmarks.report import CAUSE_SHORT, POOLED, fmt_number, rate_text
from common import atomic
from common.modes import Mode

REPO = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- results: (?P<path>\S+) table=(?P<table>\w+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)


def _rate(r: dict) -> str:
    """At-fault collisions ``n/N, rate [Wilson 95 %]`` and, in parentheses, all collisions."""
    text = rate_text(r, "at_fault")
    return text if text == "–" else f"{text} ({r['collisions']})"


def _mode_table(results: dict, extra: tuple[str, object] | None = None) -> str:
    """Scenarios x modes at the run's primary K (:func:`_rate` cells); ``extra`` = (header, fn(by, scenario))
    adds a last column."""
    rows = primary_rows(results)
    modes = present_modes(rows)
    by = {(r["scenario"], r["mode"]): r for r in rows}
    head = modes + ([extra[0]] if extra else [])
    out = ["| scenario | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
    for s in dict.fromkeys(r["scenario"] for r in rows):
        cells = [_rate(by[(s, m)]) if (s, m) in by else "–" for m in modes] + ([extra[1](by, s)] if extra else [])
        out.append(f"| {s} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def matrix(results: dict) -> str:
    return _mode_table(results)


def paired(results: dict) -> str:
    by = {(r["scenario"], r["mode"], r["k"]): r for r in results["rows"]}
    out = ["| scenario | K | pairs | controlled | random | only controlled collided | only random collided | McNemar p |",
           "|---|---:|---:|---|---|---:|---:|---:|"]
    for p in results["paired"]:
        c, r = (by[(p["scenario"], m.value, p["k"])] for m in (Mode.CONTROLLED, Mode.RANDOM))
        out.append(f"| {p['scenario']} | {p['k']} | {p['pairs']} | {_rate(c)} | {_rate(r)} | {p['controlled_only']} | "
                   f"{p['random_only']} | {p['mcnemar_p']:.2f} |")
    return "\n".join(out) + "\n"


# at-fault collision rate a hard scenario must show per mode: (lowest, highest); the sampled modes
# lie between the oracle and the worse of cv and static
CALIBRATION_BANDS = {Mode.STATIC: (0.25, 1.0), Mode.CV: (0.15, 1.0), Mode.ORACLE: (0.0, 0.03)}


def _band_misses(by: dict, scenario: str, ran: set[str]) -> list[str]:
    """What a scenario misses of CALIBRATION_BANDS (point estimates), e.g. ["static 0.18 < 0.25"]; the bands
    of modes the run did not have (``ran``: the modes of all its rows) are not judged."""
    misses = []
    for mode, (lo, hi) in CALIBRATION_BANDS.items():
        if mode.value not in ran:
            continue
        r = by.get((scenario, mode.value))
        if r is None or r["at_fault_rate"] is None:
            misses.append(f"no {mode.value}")
        elif not lo <= r["at_fault_rate"] <= hi:
            misses.append(f"{mode.value} {r['at_fault_rate']:.2f} {'<' if r['at_fault_rate'] < lo else '>'} "
                          f"{lo if r['at_fault_rate'] < lo else hi:.2f}")
    bounds = [by.get((scenario, m.value)) for m in (Mode.ORACLE, Mode.CV, Mode.STATIC)]
    if all(b is not None and b["at_fault_rate"] is not None for b in bounds):
        low, high = bounds[0]["at_fault_rate"], max(bounds[1]["at_fault_rate"], bounds[2]["at_fault_rate"])
        for m in (Mode.CONTROLLED, Mode.RANDOM):
            r = by.get((scenario, m.value))
            if r is not None and r["at_fault_rate"] is not None and not low <= r["at_fault_rate"] <= high:
                misses.append(f"{m.value} {r['at_fault_rate']:.2f} outside [{low:.2f}, {high:.2f}]")
    return misses


def calibration(results: dict) -> str:
    """Per hard scenario: the at-fault rate of each mode and whether CALIBRATION_BANDS are met."""
    bands = ", ".join(f"{m.value} {'≤ ' + format(hi, '.0%') if lo == 0 else '≥ ' + format(lo, '.0%')}"
                      for m, (lo, hi) in CALIBRATION_BANDS.items())

    ran = {r["mode"] for r in results["rows"]}
    unjudged = [m.value for m in CALIBRATION_BANDS if m.value not in ran]
    note = f" (no {', '.join(unjudged)} run)" if unjudged else ""

    def verdict(by: dict, scenario: str) -> str:
        misses = _band_misses(by, scenario, ran)
        return ("met" if not misses else "missed: " + "; ".join(misses)) + note

    return _mode_table(results, (f"bands ({bands})", verdict))


def soak(results: dict) -> str:
    """Totals of a reliability soak: episodes, errors, scenario errors, collisions, unconfirmed simulator claims."""
    rows = results["rows"]
    ok = sum(r["episodes"] for r in rows)
    total = ok + sum(r["errors"] + r.get("scenario_errors", 0) for r in rows)
    out = ["| episodes | scenarios x modes | unhandled errors | scenario errors (starts discarded) | "
           "collisions (box overlap) | episodes with an unconfirmed simulator claim | wall time |",
           "|---:|---:|---:|---:|---:|---:|---:|"]
    out.append(f"| {total} | {len({r['scenario'] for r in rows})} x {len({r['mode'] for r in rows})} | "
               f"{sum(r['errors'] for r in rows)} | {sum(r.get('scenario_errors', 0) for r in rows)} "
               f"({sum(r.get('discarded_starts', 0) for r in rows)}) | {sum(r['collisions'] for r in rows)} | "
               f"{sum(r.get('unconfirmed_collision_claims', 0) for r in rows)} | {results['config']['wall_s']:.0f} s |")
    return "\n".join(out) + "\n"


def kills(result: dict) -> str:
    """A kill-trial run (``benchmarks.kill_trials``): trials, kills mid-run, problems found."""
    resumed = sum(1 for t in result["trials"] if t["killed"] and t.get("left_state"))
    return ("| command | trials | killed mid-run | of which resumed from what they left | "
            "lost, duplicated or different afterwards |\n|---|---:|---:|---:|---:|\n"
            f"| `prefcvae {result['kind']}` | {len(result['trials'])} | {result['killed']} | {resumed} | "
            f"{len(result['problems'])} |\n")


def sublane(rows: list) -> str:
    """``benchmarks.speed sim --sublane-baseline``: SUMO steps/s with and without the sublane model."""
    out = ["| scenario | steps/s, sublane model | steps/s, without | ratio |", "|---|---:|---:|---:|"]
    for r in rows:
        if r.get("steps_per_s_without_sublane") is not None:
            out.append(f"| {r['scenario']} | {r['steps_per_s']} | {r['steps_per_s_without_sublane']} | "
                       f"{r['ratio_vs_without_sublane']:.2f} |")
    return "\n".join(out) + "\n"


def coverage(report: dict) -> str:
    """``prefcvae evaluate``'s coverage at equal K: minADE_K / minFDE_K (m), miss rate, per sampler."""
    cov = report["coverage"]
    ks = list(next(iter(cov.values())))
    out = ["| sampler | " + " | ".join(f"K = {k}" for k in ks) + " |", "|---|" + "---|" * len(ks)]
    for mode, by_k in cov.items():
        out.append(f"| {mode} | " + " | ".join(f"{v['minADE']:.3f} / {v['minFDE']:.3f}, miss {v['miss_rate']:.2f}"
                                            for v in by_k.values()) + " |")
    return "\n".join(out) + "\n"


def _causes(causes: dict) -> str:
    return ", ".join(f"{CAUSE_SHORT.get(c, c)} {100 * v:.1f} %" for c, v in causes.items() if v) or "–"


def mpc_recorded(rows: list) -> str:
    """``benchmarks.speed mpc``'s recorded table: every variant on the closed loop's own problems."""
    out = ["| planner | K | scenarios | plans | median ms | p95 ms | cold start ms | fallbacks | by cause | soft plans "
           "| naive Opti median ms |", "|---|---:|---|---:|---:|---:|---:|---:|---|---:|---:|"]
    for r in rows:
        if r.get("table") == "recorded":
            naive = "" if r["baseline_median_ms"] is None else f"{r['baseline_median_ms']:.0f}"
            out.append(f"| {r['variant']} | {r['K']} | {r['group']} | {r['plans']} | {r['median_ms']:.1f} | "
                       f"{r['p95_ms']:.1f} | {r['cold_median_ms']:.1f} | {100 * r['fallback_rate']:.1f} % | "
                       f"{_causes(r['fallback_causes'])} | {100 * r['soft_rate']:.1f} % | {naive} |")
    return "\n".join(out) + "\n"


def _outcome_cells(r: dict) -> str:
    """The cells ``fallbacks | by cause | soft plans | stops |`` of a row with plan rates (stops 0 in files from
    before the planner had them)."""
    return (f"{100 * r['fallback_rate']:.1f} % | {_causes(r['fallback_causes'])} | {100 * r['soft_rate']:.1f} % | "
            f"{100 * r.get('stop_rate', 0.0):.1f} % |")


def bench_planner(results: dict) -> str:
    """A ``prefcvae bench`` run's planner columns per scenario and mode at its primary K: the solve times of all
    the row's plans (median / p95), the fallbacks by cause, soft plans and stops."""
    out = ["| scenario | mode | K | episodes | solve ms median / p95 | fallbacks | by cause | soft plans | stops |",
           "|---|---|---:|---:|---:|---:|---|---:|---:|"]
    for r in primary_rows(results):
        solve = f"{fmt_number(r['solve_ms_median'], 1)} / {fmt_number(r['solve_ms_p95'], 1)}"
        out.append(f"| {r['scenario']} | {r['mode']} | {r['k']} | {r['episodes']} | {solve} | {_outcome_cells(r)}")
    return "\n".join(out) + "\n"


def mpc_options(runs: list) -> str:
    """Several runs of ``benchmarks.speed mpc --tables recorded``: every variant but the uncompiled and the
    exact-Hessian one, all recorded scenarios, medians over the runs (each run's figure in brackets); the SQP
    iterations per plan (the same in every run) where the runs count them."""
    if runs and isinstance(runs[0], dict):  # one run's file
        runs = [runs]
    iterations = any("iterations_mean" in r for run in runs for r in run)
    out = ["| planner | K | plans | median ms | p95 ms | fallbacks | by cause | soft plans | stops |"
           + (" SQP iterations, mean / p95 |" if iterations else ""),
           "|---|---:|---:|---|---|---:|---|---:|---:|" + ("---:|" if iterations else "")]
    def all_scenarios(run: list) -> dict:
        return {(r["variant"], r["K"]): r for r in run if r.get("table") == "recorded" and r["group"] == "all"}

    per_run = [all_scenarios(run) for run in runs]
    keys = [key for key in per_run[0] if key[0] not in ("planner, uncompiled", "planner, exact Hessian")]
    for variant, k in keys:
        rs = [rows[variant, k] for rows in per_run]

        def each(key: str, rs=rs) -> str:
            vals = [r[key] for r in rs]
            return f"{statistics.median(vals):.1f} ({', '.join(f'{v:.1f}' for v in vals)})"

        first = rs[0]
        out.append(f"| {variant} | {k} | {first['plans']} | {each('median_ms')} | {each('p95_ms')} | "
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


def planner_ab(result: dict) -> str:
    """``compare_runs --paired``: at-fault collisions, fallbacks and (where the file has them) the pooled solve
    times of two runs on the same episodes, per scenario, per group and in all."""
    timed = result["total"].get("first_solve_ms_p95") is not None
    out = ["| scenario | pairs | at fault, first [95 % CI] | at fault, second [95 % CI] | only first / only second "
           "(McNemar p) | fallbacks, first | fallbacks, second |" + (" solve ms median / p95, first | second |"
                                                                    if timed else ""),
           "|---|---:|---|---|---|---:|---:|" + ("---:|---:|" if timed else "")]
    for r in result["rows"] + result.get("groups", []) + [result["total"]]:
        name = "**all**" if r is result["total"] else r["scenario"]
        cells = [f"{r[f'{t}_at_fault']}/{r['pairs']} [{r[f'{t}_ci'][0]:.2f}, {r[f'{t}_ci'][1]:.2f}]"
                 for t in ("first", "second")]
        line = (f"| {name} | {r['pairs']} | {cells[0]} | {cells[1]} | {r['only_first']} / {r['only_second']} "
                f"({r['mcnemar_p']:.2f}) | {100 * r['first_fallback_rate']:.1f} % | "
                f"{100 * r['second_fallback_rate']:.1f} % |")
        if timed:
            line += "".join(" – |" if r[f"{t}_solve_ms_p95"] is None else
                            f" {r[f'{t}_solve_ms_median']:.1f} / {r[f'{t}_solve_ms_p95']:.1f} |" for t in ("first", "second"))
        out.append(line)
    return "\n".join(out) + "\n"


def loop_effort(runs: list) -> str:
    """``benchmarks.loop_effort`` summaries (one file per planner variant): SQP iterations per plan() call in the
    closed loop, the share of calls with at least 6, 9 and 15, and what the slow ones ended as."""
    out = ["| planner options | calls | iterations median / p90 / p95 / p99 | calls ≥ 6 / ≥ 9 / ≥ 15 iterations | "
           "of the ≥ 9: plan / soft / fallback | fallbacks |", "|---|---:|---|---|---|---:|"]
    for run in runs if isinstance(runs, list) else [runs]:
        a = run["all"]
        it = a["iterations"]
        nine = a["at_least_9"]
        options = ", ".join(f"`{k} = {v}`" for k, v in run["planner_options"].items()) or "defaults"
        out.append(f"| {options} | {a['calls']} | {it['median']:.0f} / {it['p90']:.0f} / {it['p95']:.0f} / "
                   f"{it['p99']:.0f} | " + " / ".join(f"{100 * a[f'at_least_{t}']['share']:.1f} %" for t in (6, 9, 15))
                   + f" | {nine.get('plan', 0)} / {nine.get('soft', 0)} / {nine.get('fallback', 0)} | "
                   f"{100 * a['outcomes'].get('fallback', 0) / a['calls']:.1f} % |")
    return "\n".join(out) + "\n"


def _ckpt(report: dict) -> str:
    """A shipped checkpoint by its name, any other by its path."""
    path = Path(report["checkpoint"])
    return f"`{path.name if path.parent.name == 'checkpoints' else path}`"


def evaluate(reports: list) -> str:
    """One row per ``prefcvae evaluate`` report: accuracy, with or without the map."""
    out = ["| checkpoint | data | split | map | agents | minADE_5 / minFDE_5 (m) |", "|---|---|---|---|---:|---|"]
    for r in reports if isinstance(reports, list) else [reports]:
        out.append(f"| {_ckpt(r)} | `{r['data']}` | {r['split']} | {'yes' if r.get('use_map', True) else 'no'} | "
                   f"{r['n_agents']} | {r['minADE_5']:.3f} / {r['minFDE_5']:.3f} |")
    return "\n".join(out) + "\n"


def semantic_dims(reports: list) -> str:
    """Per semantic dim of each report: the traversal's range, monotonicity and violation rates (a model
    with several knobs named with its preference pairs' ``pair_rest``; reports from before it: independent)."""
    out = ["| checkpoint | minADE_5 / minFDE_5 (m) | dim | metric | traversal (mean per-agent min → max) | "
           "monotonic | VR agent / window / scene |", "|---|---|---|---|---|---|---|"]
    for r in reports if isinstance(reports, list) else [reports]:
        dims = r.get("per_dim") or {"0": {"dim": r["semantic_dim"], "metric": r["semantic_metric"],
                                          "metric_min": r["vel_min"], "metric_max": r["vel_max"],
                                          "monotonic": r["monotonic"], "vr_agent": r["vr_agent"],
                                          "vr_minibatch": r["vr_minibatch"], "vr_scene": r["vr_scene"]}}
        name = _ckpt(r)
        if len(dims) > 1:
            name += f" ({r['train_config']['pref'].get('pair_rest', 'independent')} pairs)"
        for d in dims.values():
            unit = "m/s" if d["metric"] == "average_velocity" else "m"
            out.append(f"| {name} | {r['minADE_5']:.3f} / {r['minFDE_5']:.3f} | {d['dim']} | {d['metric']} | "
                       f"{d['metric_min']:.2f} → {d['metric_max']:.2f} {unit} "
                       f"(range {d['metric_max'] - d['metric_min']:.2f}) | {'yes' if d['monotonic'] else 'no'} | "
                       f"{d['vr_agent']:.4f} / {d['vr_minibatch']:.4f} / {d['vr_scene']:.3f} |")
    return "\n".join(out) + "\n"


def style(report: dict) -> str:
    """An evaluate report's ``style`` block: does the inferred level recover the true style?"""
    st = report["style"]
    n = {b: sum(1 for p in st["points"] if p[2] == b) for b in ("highway", "sumo")}
    ref = st.get("reference_spearman") or {"all": None, "by_backend": {}}

    def rho(x):
        return "–" if x is None else f"{x:.2f}"

    acc = st["accuracy"]
    out = ["| backend | vehicles | Spearman ρ, inferred level (own past) vs true style | the same, reference past | "
           "Spearman ρ, mean observed speed vs true style |", "|---|---:|---:|---:|---:|"]
    for b, name in (("highway", "highway-env"), ("sumo", "SUMO")):
        out.append(f"| {name} | {n[b]} | {rho(st['by_backend'][b])} | {rho(ref['by_backend'].get(b))} | "
                   f"{rho(st['speed_spearman'][b])} |")
    out.append(f"| **all** | {st['n_vehicles']} | {rho(st['style_spearman'])} | {rho(ref['all'])} | |")
    out += ["", f"Futures at the inferred level against the prior mode ({st['n_windows']} windows of vehicles with a "
            "belief, K = 1): minADE_1 / minFDE_1 " + ", ".join(
                f"`{m}` {acc[m]['minADE_1']:.3f} / {acc[m]['minFDE_1']:.3f} m" for m in acc) + "."]
    return "\n".join(out) + "\n"


def style_traffic(report: dict) -> str:
    """``benchmarks.style_traffic``: the three rank correlations with the true style per backend and density."""
    def cell(c):
        return f"{c['rho']:.2f} [{c['lo']:.2f}, {c['hi']:.2f}]"

    out = ["| scenario | density | vehicles | mean speed (the bound) | level, own past (`inferred` mode) | "
           "level, reference past |", "|---|---:|---:|---|---|---|"]
    for r in report["rows"]:
        out.append(f"| {report['scenarios'][r['backend']]} | {r['density']:g} | {r['n_vehicles']} | {cell(r['speed'])} | "
                   f"{cell(r['own'])} | {cell(r['reference'])} |")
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


def _short(r: dict | None) -> str:
    """``n/N [low, high]`` of a row's at-fault collisions."""
    if r is None or r["at_fault_rate"] is None:
        return "–"
    return f"{r['at_fault_collisions']}/{r['episodes']} [{r['at_fault_ci_low']:.2f}, {r['at_fault_ci_high']:.2f}]"


def _difference(c: dict | None) -> str:
    if c is None or c["difference"] is None:
        return "– | – | – | –"
    mde = "–" if c["mde"] is None else f"{c['mde']:.2f}"
    holm = "–" if c.get("p_holm") is None else f"{c['p_holm']:.2f}"
    return f"{c['difference']:+.3f} [{c['ci_low']:+.2f}, {c['ci_high']:+.2f}] | {c['mcnemar_p']:.2f} | {holm} | {mde}"


def study(results: dict) -> str:
    """A study's headline: at-fault collisions vs K, controlled vs random, per scenario, with the oracle bound,
    the paired difference (Newcombe 95 %), the exact McNemar p and the minimum detectable difference."""
    by = {(r["scenario"], r["mode"], r["k"]): r for r in results["rows"]}
    comp = {(c["scenario"], c["a"], c["b"], c["k"]): c for c in results["comparisons"]}
    k0 = results["config"].get("primary_k", 5)
    ks = sorted({r["k"] for r in results["rows"] if r["mode"] == Mode.CONTROLLED})
    out = ["| scenario | oracle bound | K | controlled | random | controlled − random [95 % CI] | McNemar p | Holm p | "
           "MDE |", "|---|---|---:|---|---|---|---:|---:|---:|"]
    pooled = [POOLED] if any(c["scenario"] == POOLED for c in results["comparisons"]) else []
    for s in list(dict.fromkeys(r["scenario"] for r in results["rows"])) + pooled:
        oracle = _short(by.get((s, Mode.ORACLE.value, k0))) if s != POOLED else "–"
        for i, k in enumerate(ks):
            c, r = by.get((s, Mode.CONTROLLED.value, k)), by.get((s, Mode.RANDOM.value, k))
            d = comp.get((s, Mode.CONTROLLED.value, Mode.RANDOM.value, k))
            if s == POOLED:  # the pooled rates come from the comparison itself
                c = r = None
                sides = (f"{d['a_at_fault']}/{d['pairs']}", f"{d['b_at_fault']}/{d['pairs']}") if d else ("–", "–")
            else:
                sides = (_short(c), _short(r))
            name = "**all, pooled**" if s == POOLED else s
            out.append(f"| {name if i == 0 else ''} | {oracle if i == 0 else ''} | {k} | {sides[0]} | {sides[1]} | "
                       + _difference(d) + " |")
    return "\n".join(out) + "\n"


def study_modes(results: dict) -> str:
    """A study's other modes at the headline K, and the inferred − random comparison."""
    by = {(r["scenario"], r["mode"]): r for r in primary_rows(results)}
    comp = {(c["scenario"], c["a"], c["b"], c["k"]): c for c in results["comparisons"]}
    k0 = results["config"].get("primary_k", 5)
    modes = [Mode.INFERRED, Mode.MODE, Mode.CV, Mode.STATIC, Mode.ORACLE]
    out = ["| scenario | " + " | ".join(m.value for m in modes) + " | inferred − random [95 % CI] | McNemar p | "
           "Holm p | MDE |", "|---|" + "---|" * len(modes) + "---|---:|---:|---:|"]
    for s in dict.fromkeys(r["scenario"] for r in results["rows"]):
        cells = [_short(by.get((s, m.value))) for m in modes]
        out.append(f"| {s} | " + " | ".join(cells) + " | "
                   + _difference(comp.get((s, Mode.INFERRED.value, Mode.RANDOM.value, k0))) + " |")
    d = comp.get((POOLED, Mode.INFERRED.value, Mode.RANDOM.value, k0))
    if d:
        out.append("| **all, pooled** | " + " | ".join("" for _ in modes) + " | " + _difference(d) + " |")
    return "\n".join(out) + "\n"


def study_cost(results: dict) -> str:
    """What a study's pair index costs, and the pairs per hour on 2 and 32 cores."""
    c = results["config"]["study"]["cost"]
    return ("| cells per pair index | episodes timed | core-s per pair index | core-s per episode | "
            "pairs per hour, 2 cores | pairs per hour, 32 cores |\n|---:|---:|---:|---:|---:|---:|\n"
            f"| {c['cells']} | {c['episodes_timed']} | {c['core_s_per_pair']:.0f} | {c['core_s_per_episode']:.1f} | "
            f"{c['pairs_per_hour']['2']} | {c['pairs_per_hour']['32']} |\n")


def rerun(result: dict) -> str:
    """``compare_runs --rerun``: what a perturbed rerun changed, episodes and conclusions."""
    out = ["| episodes in both runs | episodes with any outcome changed | at-fault outcomes flipped | "
           "comparisons | conclusions changed (p < 0.05 in one run only) |", "|---:|---:|---:|---:|---:|",
           f"| {result['episodes']} | {result['episodes_changed']} | {result['at_fault_flipped']} | "
           f"{len(result['comparisons'])} | {result['conclusions_changed']} |"]
    return "\n".join(out) + "\n"


def loop_speed(rows: list) -> str:
    """``benchmarks.speed loop``: real-time factor per core and where the time goes."""
    out = ["| scenario | mode, K | real-time factor per core | episodes/s | sim | predict | plan | other | "
           "simulator alone | loop / simulator alone | target |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        out.append(f"| {r['scenario']} | {r['mode']}, {r['k']} | {r['rtf']:.1f}× | {r['episodes_per_s']:.3f} | "
                   f"{r['sim_share']:.0%} | {r['predict_share']:.0%} | {r['plan_share']:.0%} | {r['other_share']:.0%} | "
                   f"{r['sim_only_rtf']:.1f}× | {r['rtf_over_sim_only']:.2f} | {r['target_rtf']:g}× "
                   f"{'met' if r['target_met'] else 'missed'} |")
    return "\n".join(out) + "\n"


TABLES = {"rerun": rerun, "study": study, "study_modes": study_modes, "study_cost": study_cost, "loop_speed": loop_speed, "evaluate": evaluate, "prediction_speed": prediction_speed, "semantic_dims": semantic_dims, "style": style, "style_traffic": style_traffic, "planner_ab": planner_ab, "coverage": coverage, "matrix": matrix, "paired": paired, "calibration": calibration, "mpc_options": mpc_options, "bench_planner": bench_planner, "soak": soak, "kills": kills,
          "sublane": sublane, "mpc_recorded": mpc_recorded, "mpc_scenes": mpc_scenes, "loop_effort": loop_effort}


def render(text: str, root: Path = REPO) -> str:
    """``text`` with every generated block rebuilt from its results file."""
    def block(m: re.Match) -> str:
        paths = m["path"].split(",")  # several files: the table gets the list
        results = [json.loads((root / p).read_text()) for p in paths]
        results = results[0] if len(paths) == 1 else results
        return m.group(1) + TABLES[m["table"]](results) + m.group(5)

    return BLOCK.sub(block, text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--readme", type=Path, default=REPO / "README.md")
    p.add_argument("--check", action="store_true", help="only compare; exit 1 when a block is stale")
    args = p.parse_args(argv)
    text = args.readme.read_text()
    new = render(text, args.readme.parent)
    n = len(BLOCK.findall(text))
    if args.check:
        print(f"{args.readme}: {n} generated block(s), {'up to date' if new == text else 'STALE'}")
        return 0 if new == text else 1
    if new != text:
        atomic.write_text(args.readme, new)
    print(f"{args.readme}: {n} generated block(s) rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
