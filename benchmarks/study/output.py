"""What a finished run writes and prints: results.json/csv/md with the plots, the versions and machine
that made them, and the closing summary (shared by `prefcvae bench` and `prefcvae study`)."""

from __future__ import annotations

import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

from benchmarks.study.report import build_results, summary_table, write_all


def versions() -> dict:
    """Versions of the parts that decide the numbers."""
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for dist in ("prefcvae", "numpy", "torch", "casadi", "highway-env", "gymnasium", "eclipse-sumo", "libsumo"):
        try:
            out[dist] = md.version(dist)
        except md.PackageNotFoundError:
            out[dist] = None
    try:
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                           cwd=Path(__file__).resolve().parents[2], timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out




def machine() -> str:
    return f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} CPUs, {platform.system()}".replace("  ", " ")




def command_line(name: str) -> str:
    """The ``prefcvae NAME ...`` command of this process, for results.json."""
    if len(sys.argv) > 1 and sys.argv[1] == name:
        return f"prefcvae {name} " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    return f"prefcvae {name}"




def write_results(cfg: dict, out: Path, rows: list[dict], extra: dict, command: str = "bench") -> dict:
    """results.json/csv/md and the plots of these episode rows; returns the results object."""
    config = {**cfg, "command": command_line(command), "out": str(out), **extra, "machine": machine(),
              "versions": versions()}
    results = build_results(config, rows, cfg["scenarios"])
    write_all(out, results)
    return results




def finish(name: str, results: dict, rows: list[dict], wall: float, out: Path) -> int:
    """Print the summary table and the counts; exit code 1 when every episode failed."""
    errors = sum(1 for r in rows if r["status"] != "ok")
    print(summary_table(results), file=sys.stderr)
    print(f"prefcvae {name}: {len(rows) - errors} episodes ok, {errors} errors, {wall:.0f} s -> {out}/results.md",
          file=sys.stderr)
    if rows and errors == len(rows):
        first = next(r for r in rows if r["status"] != "ok")
        print(f"prefcvae {name}: every episode failed; the first: {first['key']}: {first['error']}", file=sys.stderr)
        return 1
    return 0


