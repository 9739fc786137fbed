"""Compare two ``prefcvae bench`` runs episode by episode: which outcome fields differ.

    python -m benchmarks.study.compare results/a results/b [--paired FILE]
    python -m benchmarks.study.compare results/a,results/a-seed1 results/b,results/b-seed1 --paired FILE

Each side is a bench output folder (or its episodes.jsonl), or several, comma-separated, whose
episodes are pooled: runs of one command with other ``--seed``s, each episode then keyed by its
episode seed as well (the runs share their keys).

``--paired FILE`` also writes the paired comparison of two agents or planners on the same
episodes (JSON, atomically; and the same as a PNG beside it): per scenario (and K, when the runs
hold several), per group (the default and the hard scenarios) and in all, at-fault
collisions of each run with Wilson 95 % intervals, the discordant pairs with an exact McNemar p,
the fallback rates, and the median and p95 of every plan's solve time, pooled.

Timings (wall time, solve and predict ms) and provenance fields are ignored; everything an
episode's outcome is made of is compared exactly. Then, for every paired comparison both runs
hold (controlled − random, ...), each run's difference, interval and McNemar p on the episodes
both finished, and whether they reach the same conclusion at α = 0.05. Exit code 0 when the runs agree on every
episode both have, 1 otherwise (each difference printed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import sim
from benchmarks.engine.store import read_jsonl
from benchmarks.study.stats import mcnemar_exact, wilson_interval
from common import atomic

IGNORED = {"wall_s", "sim_s", "agent_s", "solve_ms", "predict_ms", "solve_ms_median", "solve_ms_p95", "predict_ms_median", "spec_hash",
           "checkpoint", "attempts", "traceback", "predict_s", "plan_s", "cpu_s"}  # the last three: a branch row's


def _same(x, y, rel: float) -> bool:
    if isinstance(x, float) and isinstance(y, float):
        return abs(x - y) <= rel * max(abs(x), 1.0)
    return x == y


def differences(a: list[dict], b: list[dict], ignored: set[str] = IGNORED, only: list[str] | None = None,
                rel: float = 0.0) -> list[str]:
    """Lines ``key field: a != b`` for every outcome field that differs (``only``: just these fields; floats
    within ``rel`` relative tolerance agree), and keys only one run has."""
    ra, rb = {r["key"]: r for r in a}, {r["key"]: r for r in b}
    out = [f"{k}: only in the first run" for k in sorted(set(ra) - set(rb))]
    out += [f"{k}: only in the second run" for k in sorted(set(rb) - set(ra))]
    for k in sorted(set(ra) & set(rb)):
        fields = only if only is not None else sorted((set(ra[k]) | set(rb[k])) - ignored)
        for f in fields:
            if f in ra[k] and f in rb[k] and not _same(ra[k][f], rb[k][f], rel):
                out.append(f"{k} {f}: {ra[k][f]!r} != {rb[k][f]!r}")
    return out


def paired(a: list[dict], b: list[dict]) -> dict:
    """At-fault collisions and fallback rates of the episodes both runs finished, per scenario and in all."""
    ra = {r["key"]: r for r in a if r.get("status") == "ok"}
    rb = {r["key"]: r for r in b if r.get("status") == "ok"}
    keys = sorted(set(ra) & set(rb))
    several_k = len({ra[k]["k"] for k in keys}) > 1
    groups: dict[str, list[str]] = {}
    for k in keys:  # per scenario, and per K when the runs hold several
        name = ra[k]["scenario"] + (f", K = {ra[k]['k']}" if several_k else "")
        groups.setdefault(name, []).append(k)

    def row(name: str, ks: list[str]) -> dict:
        fa = [bool(ra[k].get("at_fault")) for k in ks]
        fb = [bool(rb[k].get("at_fault")) for k in ks]
        only_a = sum(x and not y for x, y in zip(fa, fb))
        only_b = sum(y and not x for x, y in zip(fa, fb))
        out = {"scenario": name, "pairs": len(ks), "mcnemar_p": round(mcnemar_exact(only_a, only_b), 4),
               "only_first": only_a, "only_second": only_b}
        for tag, rs, f in (("first", ra, fa), ("second", rb, fb)):
            lo, hi = wilson_interval(sum(f), len(ks))
            plans = sum(rs[k]["plans"] for k in ks)
            ms = [t for k in ks for t in rs[k].get("solve_ms") or []]  # every plan's solve time, pooled
            out.update({f"{tag}_at_fault": sum(f), f"{tag}_ci": [round(lo, 4), round(hi, 4)],
                        f"{tag}_fallback_rate": round(sum(rs[k]["fallbacks"] for k in ks) / plans, 4) if plans else None,
                        f"{tag}_solve_ms_median": round(float(np.median(ms)), 2) if ms else None,
                        f"{tag}_solve_ms_p95": round(float(np.percentile(ms, 95)), 2) if ms else None})
        return out

    by_kind = {kind: [k for k in keys if (ra[k]["scenario"] in sim.HARD_SCENARIOS) == (kind == "hard")]
               for kind in ("default", "hard")}
    return {"rows": [row(s, ks) for s, ks in sorted(groups.items())],
            "groups": [row(f"{kind} scenarios", ks) for kind, ks in by_kind.items() if ks], "total": row("all", keys)}


def conclusions(a: list[dict], b: list[dict]) -> list[dict]:
    """The paired comparisons (report.COMPARISONS) of each run on the episodes both finished, side by side:
    a rerun that flips single episodes should not flip a conclusion at the 95 % level."""
    from benchmarks.study.report import comparison_rows, group

    keys = {r["key"] for r in a if r.get("status") == "ok"} & {r["key"] for r in b if r.get("status") == "ok"}
    first, second = (comparison_rows(group(r for r in rows if r["key"] in keys)) for rows in (a, b))
    out = []
    for x, y in zip(first, second):
        sig = [c["mcnemar_p"] is not None and c["mcnemar_p"] < 0.05 for c in (x, y)]
        out.append({"scenario": x["scenario"], "k": x["k"], "comparison": f"{x['a']} - {x['b']}", "pairs": x["pairs"],
                    "first": [x["difference"], x["ci_low"], x["ci_high"], x["mcnemar_p"]],
                    "second": [y["difference"], y["ci_low"], y["ci_high"], y["mcnemar_p"]],
                    "same_conclusion": sig[0] == sig[1]})
    return out


def rerun_check(a: list[dict], b: list[dict], names: tuple[str, str] = ("first", "second"),
                found: list[dict] | None = None) -> dict:
    """How much a rerun changed: episodes with any outcome difference, at-fault flips, and conclusions
    (``found``: :func:`conclusions` of the same runs, when already computed)."""
    ra = {r["key"]: r for r in a if r.get("status") == "ok"}
    rb = {r["key"]: r for r in b if r.get("status") == "ok"}
    keys = sorted(set(ra) & set(rb))
    changed = {line.split(" ", 1)[0] for line in differences([ra[k] for k in keys], [rb[k] for k in keys])}
    flips = [k for k in keys if bool(ra[k].get("at_fault")) != bool(rb[k].get("at_fault"))]
    found = conclusions(a, b) if found is None else found
    return {"first": names[0], "second": names[1], "episodes": len(keys), "episodes_changed": len(changed),
            "at_fault_flipped": len(flips), "flipped": flips, "comparisons": found,
            "conclusions_changed": sum(not c["same_conclusion"] for c in found)}


def load_side(spec: str) -> list[dict]:
    """The episodes of one side of the comparison (see the module docstring)."""
    runs = [read_jsonl(x / "episodes.jsonl" if x.is_dir() else x) for x in map(Path, spec.split(","))]
    if len(runs) == 1:
        return runs[0]
    return [{**r, "key": f"{r['key']}|seed{r['seed']}"} for run in runs for r in run]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("first", help="a bench output folder (or its episodes.jsonl), or several comma-separated")
    p.add_argument("second")
    p.add_argument("--paired", type=Path, help="write the paired at-fault / fallback comparison here (JSON)")
    p.add_argument("--rerun", type=Path, help="write the rerun check here (JSON): episodes compared, episodes whose "
                   "outcome differs, at-fault outcomes flipped, and every comparison's conclusion in both runs")
    p.add_argument("--fields", default=None, help="compare only these fields (comma list), e.g. across versions whose "
                   "rows carry different metrics")
    p.add_argument("--rel-tol", type=float, default=0.0, help="floats within this relative tolerance agree (default 0)")
    args = p.parse_args(argv)
    rows = [load_side(x) for x in (args.first, args.second)]
    if args.paired:
        from benchmarks.study.plots import plot_paired_runs

        result = {"first": args.first, "second": args.second, **paired(*rows)}
        atomic.write_json(args.paired, result, indent=2)
        plot_paired_runs(result, args.paired.with_suffix(".png"),
                         tuple(Path(x.split(",")[0]).name for x in (args.first, args.second)))
    diff = differences(*rows, only=args.fields.split(",") if args.fields else None, rel=args.rel_tol)
    for line in diff:
        print(line)
    found = conclusions(*rows)
    for c in found:
        d1, d2 = c["first"], c["second"]
        print(f"{c['scenario']} K={c['k']} {c['comparison']} ({c['pairs']} pairs): {d1[0]:+.3f} [{d1[1]:+.2f}, {d1[2]:+.2f}] "
              f"p {d1[3]:.2f} vs {d2[0]:+.3f} [{d2[1]:+.2f}, {d2[2]:+.2f}] p {d2[3]:.2f}: "
              + ("same conclusion" if c["same_conclusion"] else "CONCLUSION DIFFERS"))
    common = len({r["key"] for r in rows[0]} & {r["key"] for r in rows[1]})
    print(f"{common} episodes in both runs; {len(diff)} difference(s)")
    if args.rerun:
        atomic.write_json(args.rerun, rerun_check(*rows, names=(args.first, args.second), found=found),
                          indent=2)
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
