"""Compare two ``prefcvae bench`` runs episode by episode: which outcome fields differ.

    python -m benchmarks.compare_runs results/a results/b

Timings (wall time, solve and predict ms) and provenance fields are ignored; everything an
episode's outcome is made of is compared exactly. Exit code 0 when the runs agree on every
episode both have, 1 otherwise (each difference printed).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from benchmarks.episode_store import read_jsonl

IGNORED = {"wall_s", "solve_ms", "predict_ms", "solve_ms_median", "solve_ms_p95", "predict_ms_median", "spec_hash",
           "checkpoint", "attempts", "traceback"}


def differences(a: list[dict], b: list[dict], ignored: set[str] = IGNORED) -> list[str]:
    """Lines ``key field: a != b`` for every outcome field that differs, and keys only one run has."""
    ra, rb = {r["key"]: r for r in a}, {r["key"]: r for r in b}
    out = [f"{k}: only in the first run" for k in sorted(set(ra) - set(rb))]
    out += [f"{k}: only in the second run" for k in sorted(set(rb) - set(ra))]
    for k in sorted(set(ra) & set(rb)):
        for f in sorted((set(ra[k]) | set(rb[k])) - ignored):
            if f in ra[k] and f in rb[k] and ra[k][f] != rb[k][f]:
                out.append(f"{k} {f}: {ra[k][f]!r} != {rb[k][f]!r}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("first", type=Path, help="a bench output folder (or its episodes.jsonl)")
    p.add_argument("second", type=Path)
    args = p.parse_args(argv)
    rows = [read_jsonl(x / "episodes.jsonl" if x.is_dir() else x) for x in (args.first, args.second)]
    diff = differences(*rows)
    for line in diff:
        print(line)
    common = len({r["key"] for r in rows[0]} & {r["key"] for r in rows[1]})
    print(f"{common} episodes in both runs; {len(diff)} difference(s)")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
