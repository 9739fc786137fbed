"""Aggregate episode rows into the benchmark tables and plots.

``results.json`` = ``{"config", "rows", "comparisons", "paired", "by_style"}``; ``rows`` has one
entry per (scenario, mode, K) with the fields of :data:`ROW_FIELDS`, which come from the metric
registry (:mod:`benchmarks.study.aggregate`); ``comparisons`` one per (scenario, K) and pair of
modes in :data:`COMPARISONS` (:func:`compare`: the paired difference with its interval, the exact
McNemar p and the minimum detectable effect); ``paired`` the controlled − random ones under
:data:`PAIRED_FIELDS` names. ``results.csv`` holds ``rows``; ``results.md`` the headline table
(K = the primary K), the table of the registry's other means (:func:`means_table`), the paired
table, the K sweep and the by-driver-style table. Plots (PNG, Agg): ``collision_rate.png``,
``safety_vs_progress.png``, ``collision_vs_k.png``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

from benchmarks.metrics import REGISTRY
from benchmarks.metrics.registry import Mean
from benchmarks.study.aggregate import ROW_FIELDS, cell_row, rate_fields
from benchmarks.study.aggregate import rounded as _num
from benchmarks.study.cells import mode_rank, present_modes, primary_rows
from benchmarks.study.stats import (
    holm,
    mcnemar_detectable,
    mcnemar_exact,
    mcnemar_pairs_needed,
    paired_counts,
    paired_difference_interval,
)
from common import atomic
from common.modes import SAMPLED_MODES, Mode

PAIRED_FIELDS = ["scenario", "k", "pairs", "controlled_collisions", "random_collisions", "controlled_at_fault",
                 "random_at_fault", "controlled_only", "random_only", "controlled_minus_random", "ci_low", "ci_high",
                 "mcnemar_p", "mde"]


def group(rows: Iterable[dict]) -> dict[tuple, list[dict]]:
    """Episode rows by (scenario, mode, K), each list sorted by episode index."""
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        cells[(r["scenario"], r["mode"], int(r["k"]))].append(r)
    return {key: sorted(v, key=lambda r: r["episode"]) for key, v in cells.items()}


def aggregate_rows(cells: dict[tuple, list[dict]], scenario_order: list[str]) -> list[dict]:
    """results rows, ordered scenario (as given), mode (MODE_ORDER), K."""
    def sort_key(key):
        s, m, k = key
        return (scenario_order.index(s) if s in scenario_order else len(scenario_order), s, mode_rank(m), m, k)

    return [cell_row(*key, cells[key]) for key in sorted(cells, key=sort_key)]


# the paired comparisons of every report: (A, B), each at every K both ran; A - B < 0 = A safer
COMPARISONS = ((Mode.CONTROLLED, Mode.RANDOM), (Mode.INFERRED, Mode.RANDOM), (Mode.INFERRED, Mode.CONTROLLED))
EFFECT = 0.3  # the relative reduction of B's at-fault rate the power analysis sizes the study for
POWER, ALPHA = 0.8, 0.05


def compare(scenario: str, k: int, a_rows: list[dict], b_rows: list[dict], a: str, b: str) -> dict:
    """A vs B on the episode indices both finished: at-fault rates, their difference with Newcombe's 95 %
    interval, the exact McNemar p, the discordance, the smallest difference these pairs detect at 80 %
    power (``mde``) and the pairs a 30 % relative reduction of B's rate needs (``pairs_needed``)."""
    rb = {(r["scenario"], r["episode"]): r for r in b_rows if r["status"] == "ok"}
    pairs = [(r, rb[(r["scenario"], r["episode"])]) for r in a_rows
             if r["status"] == "ok" and (r["scenario"], r["episode"]) in rb]
    # the comparison is on at-fault collisions: being rear-ended says nothing about the predictions
    fa = [bool(x.get("at_fault")) for x, _ in pairs]
    fb = [bool(y.get("at_fault")) for _, y in pairs]
    only_a, only_b = paired_counts(fa, fb)
    n = len(pairs)
    both = sum(x and y for x, y in zip(fa, fb))
    lo, hi = paired_difference_interval(only_a, only_b, n, both)
    psi = (only_a + only_b) / n if n else math.nan
    b_rate = sum(fb) / n if n else math.nan
    delta = EFFECT * b_rate
    needed = mcnemar_pairs_needed(psi, delta, POWER, ALPHA) if n and 0 < delta <= psi else None
    return {"scenario": scenario, "k": k, "a": a, "b": b, "pairs": n, "a_at_fault": sum(fa), "b_at_fault": sum(fb),
            "a_collisions": sum(bool(x["collision"]) for x, _ in pairs),
            "b_collisions": sum(bool(y["collision"]) for _, y in pairs),
            "both": both, "only_a": only_a, "only_b": only_b,
            "difference": _num((sum(fa) - sum(fb)) / n) if n else None, "ci_low": _num(lo), "ci_high": _num(hi),
            "mcnemar_p": _num(mcnemar_exact(only_a, only_b)), "discordance": _num(psi),
            "mde": _num(mcnemar_detectable(n, psi, POWER, ALPHA)) if n else None, "pairs_needed": needed}


POOLED = "all"  # the scenario name of the comparisons pooled over every scenario (pairs stay within one)


def comparison_rows(cells: dict[tuple, list[dict]]) -> list[dict]:
    """:func:`compare` for every pair of COMPARISONS at every (scenario, K) where both modes ran, and, when
    several scenarios did, pooled over them (scenario ``"all"``)."""
    out = []
    for (s, m, k), a_rows in cells.items():
        for a, b in COMPARISONS:
            if m == a and (s, b.value, k) in cells:
                out.append(compare(s, k, a_rows, cells[(s, b.value, k)], a.value, b.value))
    pooled: dict[tuple, list] = defaultdict(list)
    for r in out:
        pooled[(r["a"], r["b"], r["k"])].append(r["scenario"])
    for (a, b, k), scenarios in pooled.items():
        if len(scenarios) > 1:
            out.append(compare(POOLED, k, [x for s in scenarios for x in cells[(s, a, k)]],
                               [x for s in scenarios for x in cells[(s, b, k)]], a, b))
    order = {(a.value, b.value): i for i, (a, b) in enumerate(COMPARISONS)}
    out = sorted(out, key=lambda r: (r["scenario"] == POOLED, r["scenario"], order[(r["a"], r["b"])], r["k"]))
    # the run's comparisons are one family: with dozens of them, a few p < 0.05 come by chance
    for r, adjusted in zip(out, holm([r["mcnemar_p"] if r["pairs"] else None for r in out])):
        r["p_holm"] = _num(adjusted)
    return out


def paired_rows(comparisons: list[dict]) -> list[dict]:
    """The per-scenario controlled - random comparisons under their PAIRED_FIELDS names (results.json ``paired``)."""
    out = []
    for c in comparisons:
        if (c["a"], c["b"]) != (Mode.CONTROLLED.value, Mode.RANDOM.value) or c["scenario"] == POOLED:
            continue
        out.append({"scenario": c["scenario"], "k": c["k"], "pairs": c["pairs"],
                    "controlled_collisions": c["a_collisions"], "random_collisions": c["b_collisions"],
                    "controlled_at_fault": c["a_at_fault"], "random_at_fault": c["b_at_fault"],
                    "controlled_only": c["only_a"], "random_only": c["only_b"],
                    "controlled_minus_random": c["difference"], "ci_low": c["ci_low"], "ci_high": c["ci_high"],
                    "mcnemar_p": c["mcnemar_p"], "mde": c["mde"]})
    return out


def style_rows(cells: dict[tuple, list[dict]]) -> list[dict]:
    """Collision rate by the dominant driver style met, per (scenario, mode, K) and pooled ("all")."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for (s, m, k), rows in cells.items():
        for r in rows:
            if r["status"] == "ok":
                style = r.get("dominant_style", "none")
                groups[(s, m, k, style)].append(r)
                groups[("all", m, k, style)].append(r)
    out = []
    for (s, m, k, style), rows in sorted(groups.items(), key=lambda kv: (kv[0][0] != "all", kv[0][0],
                                                                          mode_rank(kv[0][1]), kv[0][2], kv[0][3])):
        row = {"scenario": s, "mode": m, "k": k, "dominant_style": style}
        row.update(rate_fields(rows))
        out.append(row)
    return out


def fmt_number(x, nd=2) -> str:
    """x to nd decimals, "–" for None (a missing figure)."""
    return "–" if x is None else f"{x:.{nd}f}"


CAUSE_SHORT = {"solver_failed": "solve", "slack_violation": "slack", "time_budget": "time",
               "infeasible_start": "start"}


def fallback_text(r: dict) -> str:
    """The fallback rate, then its causes (a share of all plans each), e.g. ``0.020 (solve 0.015, start 0.005)``."""
    if r.get("fallback_rate") is None:
        return "–"
    causes = [f"{CAUSE_SHORT.get(c, c)} {v:.3f}" for c, v in (r.get("fallback_causes") or {}).items() if v]
    return f"{r['fallback_rate']:.3f}" + (f" ({', '.join(causes)})" if causes else "")


def rate_text(r: dict, what: str = "collision") -> str:
    """``n/N, rate [low, high]`` of all collisions (``what="collision"``) or the at-fault ones (``"at_fault"``)."""
    if r[f"{what}_rate"] is None:
        return "–"
    n = r["collisions" if what == "collision" else "at_fault_collisions"]
    return f"{n}/{r['episodes']}, {r[f'{what}_rate']:.2f} [{r[f'{what}_ci_low']:.2f}, {r[f'{what}_ci_high']:.2f}]"


def markdown(results: dict) -> str:
    """results.md: headline table at the primary K, paired test, K sweep, driver styles."""
    cfg, rows = results["config"], results["rows"]
    k0 = cfg.get("primary_k", 5)
    buf = io.StringIO()
    buf.write(f"# Closed-loop benchmark\n\n`{cfg.get('command', 'prefcvae bench')}`  \n")
    buf.write(f"seed {cfg.get('seed')}, {cfg.get('episodes')} episode(s) per cell, "
              f"wall time {fmt_number(cfg.get('wall_s'), 0)} s, machine: {cfg.get('machine', '?')}\n\n")
    buf.write(f"## Collision rate per scenario and mode (K = {k0}, Wilson 95 % interval)\n\n")
    buf.write("| scenario | mode | K | episodes | errors | at-fault collisions [95 % CI] | all collisions [95 % CI] | "
              "near-miss | off-road | speed m/s | progress m | min TTC p5 s | jerk m/s³ | solve ms med/p95 | fallback (causes) | "
              "predict ms |\n")
    buf.write("|" + "---|" * 16 + "\n")
    for r in primary_rows(results):
        buf.write(f"| {r['scenario']} | {r['mode']} | {r['k']} | {r['episodes']} | {r['errors']} | "
                  f"{rate_text(r, 'at_fault')} | {rate_text(r)} | "
                  f"{fmt_number(r['near_miss_rate'])} | {fmt_number(r['offroad_rate'])} | {fmt_number(r['mean_speed'], 1)} | "
                  f"{fmt_number(r['progress_m'], 0)} | {fmt_number(r['min_ttc_s_p5'])} | {fmt_number(r['jerk_rms'], 1)} | "
                  f"{fmt_number(r['solve_ms_median'], 1)}/{fmt_number(r['solve_ms_p95'], 1)} | {fallback_text(r)} | "
                  f"{fmt_number(r['predict_ms_median'], 1)} |\n")
    buf.write(means_table(primary_rows(results), k0))
    if results.get("comparisons"):
        buf.write("\n## Paired comparisons, at-fault collisions (same seeds)\n\n" + COMPARISON_NOTE + "\n\n")
        buf.write(comparison_table(results["comparisons"]))
    ks = sorted({r["k"] for r in rows if r["mode"] in SAMPLED_MODES})
    if len(ks) > 1:
        buf.write("\n## K sweep (at-fault collisions [95 % CI])\n\n| scenario | mode | " +
                  " | ".join(f"K={k}" for k in ks) + " |\n|" + "---|" * (2 + len(ks)) + "\n")
        by = {(r["scenario"], r["mode"], r["k"]): r for r in rows}
        for s in dict.fromkeys(r["scenario"] for r in rows):
            for m in (Mode.CONTROLLED.value, Mode.RANDOM.value):
                cells = [rate_text(by[(s, m, k)], "at_fault") if (s, m, k) in by else "–" for k in ks]
                if any(c != "–" for c in cells):
                    buf.write(f"| {s} | {m} | " + " | ".join(cells) + " |\n")
    pooled = [r for r in results["by_style"] if r["scenario"] == "all"
              and (r["k"] == k0 or r["mode"] not in SAMPLED_MODES)]
    if pooled:
        buf.write(f"\n## By driver style met (K = {k0}, all scenarios pooled; the style the ego spent most "
                  "vehicle-steps within 30 m of)\n\n| mode | K | dominant style | episodes | at-fault collisions [95 % CI] "
                  "| all collisions |\n|---|---|---|---|---|---|\n")
        for r in pooled:
            buf.write(f"| {r['mode']} | {r['k']} | {r['dominant_style']} | {r['episodes']} | {rate_text(r, 'at_fault')} | "
                      f"{rate_text(r)} |\n")
    return buf.getvalue()


HEADLINE_MEANS = ("mean_speed", "progress_m", "jerk_rms")  # means that the headline table shows already


def registry_means() -> list[str]:
    """The registry's means with an interval that the headline table does not show, in registry order."""
    return [a.column or a.field for m in REGISTRY for a in m.aggregates
            if isinstance(a, Mean) and a.interval and (a.column or a.field) not in HEADLINE_MEANS]


def mean_text(r: dict, name: str) -> str:
    """``mean [low, high]`` of one results column (``–`` without a mean; the interval left out without one)."""
    if r.get(name) is None:
        return "–"
    lo, hi = r.get(f"{name}_ci_low"), r.get(f"{name}_ci_high")
    return fmt_number(r[name]) + ("" if lo is None or hi is None else f" [{fmt_number(lo)}, {fmt_number(hi)}]")


def means_table(rows: list[dict], k0: int) -> str:
    """results.md's table of every other registered mean (surrogate safety, comfort, cost, coverage)."""
    names = registry_means()
    if not rows or not names:
        return ""
    lines = [f"\n## Surrogate safety, comfort and cost (K = {k0}, mean over the episodes [95 % CI])\n",
             "| scenario | mode | K | " + " | ".join(f"`{n}`" for n in names) + " |", "|" + "---|" * (3 + len(names))]
    lines += [f"| {r['scenario']} | {r['mode']} | {r['k']} | " + " | ".join(mean_text(r, n) for n in names) + " |"
              for r in rows]
    return "\n".join(lines) + "\n"


COMPARISON_NOTE = ("A − B < 0: A collides less. Interval: Newcombe's 95 % score interval of the paired difference; "
                   "p: exact McNemar; Holm p: adjusted for every comparison of the run (one family); MDE: the smallest difference these pairs detect at 80 % power (α = 0.05), so a "
                   "tie reads as 'no difference larger than MDE'; needed: the pairs that a 30 % relative reduction "
                   "of B's rate needs, at the discordance seen.")


def comparison_text(c: dict) -> str:
    """``-0.033 [-0.10, 0.03], p 0.50`` of one comparison row."""
    if c["difference"] is None:
        return "–"
    return f"{c['difference']:+.3f} [{c['ci_low']:+.2f}, {c['ci_high']:+.2f}], p {c['mcnemar_p']:.2f}"


def comparison_table(comparisons: list[dict]) -> str:
    """The markdown table of comparison rows (results.md, study.md)."""
    lines = ["| scenario | A − B | K | pairs | A at fault | B at fault | only A | only B | A − B [95 % CI] | "
             "McNemar p | Holm p | MDE | needed |", "|" + "---|" * 13]
    for c in comparisons:
        lines.append(f"| {c['scenario']} | {c['a']} − {c['b']} | {c['k']} | {c['pairs']} | {c['a_at_fault']} | "
                     f"{c['b_at_fault']} | {c['only_a']} | {c['only_b']} | "
                     + ("–" if c["difference"] is None else f"{c['difference']:+.3f} [{c['ci_low']:+.2f}, "
                        f"{c['ci_high']:+.2f}]")
                     + f" | {fmt_number(c['mcnemar_p'], 3)} | {fmt_number(c.get('p_holm'), 3)} | {fmt_number(c['mde'], 3)} | "
                       f"{c['pairs_needed'] or '–'} |")
    return "\n".join(lines) + "\n"


def summary_table(results: dict) -> str:
    """A short plain-text table for the end of a run: at-fault collisions per scenario and mode (primary K)."""
    k0 = results["config"].get("primary_k", 5)
    rows = primary_rows(results)
    modes = present_modes(rows)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    by = {(r["scenario"], r["mode"]): r for r in rows}
    width = max([len(s) for s in scenarios] + [8])

    def cell(r):
        return "-" if r is None or r["at_fault_rate"] is None else f"{r['at_fault_collisions']}/{r['episodes']}"

    lines = [f"at-fault collisions at K = {k0} (n/N)", " " * width + "".join(f"  {m:>12}" for m in modes)]
    for s in scenarios:
        lines.append(f"{s:<{width}}" + "".join(f"  {cell(by.get((s, m))):>12}" for m in modes))
    comparisons = [c for c in results.get("comparisons", []) if c["k"] == k0 and c["pairs"]]
    if comparisons:
        lines.append(f"paired at K = {k0}: A - B at fault [95 % CI], exact McNemar p, MDE at 80 % power")
        for c in comparisons:
            lines.append(f"{c['scenario']:<{width}}  {c['a'] + ' - ' + c['b']:<24} {comparison_text(c)}, "
                         f"MDE {fmt_number(c['mde'], 2)} (n {c['pairs']})")
    return "\n".join(lines)


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=ROW_FIELDS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: json.dumps(v) if isinstance(v, dict) else ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def build_results(config: dict, episode_rows: list[dict], scenario_order: list[str]) -> dict:
    """The results.json object from the episode rows of this run."""
    cells = group(episode_rows)
    comparisons = comparison_rows(cells)
    return {"config": config, "rows": aggregate_rows(cells, scenario_order), "comparisons": comparisons,
            "paired": paired_rows(comparisons), "by_style": style_rows(cells)}


def write_all(out: Path, results: dict) -> list[Path]:
    """Write results.json/csv/md and the plots into ``out``; returns the paths written."""
    from benchmarks.study.plots import plot_all

    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "results.json", json.dumps(results, indent=2, allow_nan=False))
    atomic.write_text(out / "results.csv", csv_text(results["rows"]))
    atomic.write_text(out / "results.md", markdown(results))
    return [out / "results.json", out / "results.csv", out / "results.md"] + plot_all(out, results)
