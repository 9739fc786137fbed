"""Tables of closed-loop runs: ``prefcvae bench`` and ``prefcvae study`` results, run comparisons, reliability.

Each function takes a committed results file's JSON and returns a Markdown table (``docs.gen.tables``
puts it into the page's generated block).
"""

from __future__ import annotations

from benchmarks.study.cells import present_modes, primary_rows
from benchmarks.study.report import CAUSE_SHORT, POOLED, fmt_number, rate_text
from common.modes import Mode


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
    out = ["| scenario | K | pairs | controlled | random | only controlled collided | only random collided "
           "| McNemar p |",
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



def _causes(causes: dict) -> str:
    return ", ".join(f"{CAUSE_SHORT.get(c, c)} {100 * v:.1f} %" for c, v in causes.items() if v) or "–"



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
                            f" {r[f'{t}_solve_ms_median']:.1f} / {r[f'{t}_solve_ms_p95']:.1f} |"
                            for t in ("first", "second"))
        out.append(line)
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

