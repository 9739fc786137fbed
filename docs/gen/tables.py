"""Results tables in the README and the documentation, generated from committed results files (never typed).

    python -m docs.gen.tables            # rewrite the generated blocks of every page
    python -m docs.gen.tables --check    # exit 1 if a block differs from its files

A generated block names its file(s) and a table::

    <!-- results: results/calibration/results.json table=calibration -->
    ... (replaced) ...
    <!-- /results -->

The pages are ``README.md``, ``docs/results/index.md`` and ``results/MANIFEST.md`` (``PAGES``). A block names
one file (JSON, or CSV as a list of rows), or several separated by commas (the table then gets the list).
Paths are relative to the repository. A missing file is an error, except for ``answer``, which says which
command makes its file. A speed table ends with the CPU it was measured on, from the file's entry in
``results/MANIFEST.json``.
The tables live in ``tables_closed_loop`` (bench and study runs, run comparisons, reliability),
``tables_speed`` (speed benchmarks), ``tables_predictor`` (evaluate reports) and ``tables_answer`` (the
primary study's answer, the manifest).
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path

from common import atomic
from common.errors import InputError

from . import tables_answer as answer
from . import tables_closed_loop as closed_loop
from . import tables_predictor as predictor
from . import tables_speed as speed

REPO = Path(__file__).resolve().parents[2]
PAGES = ("README.md", "docs/results/index.md", "results/MANIFEST.md")
MANIFEST = "results/MANIFEST.json"
BLOCK = re.compile(r"(<!-- results: (?P<path>\S+) table=(?P<table>\w+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)

TABLES = {
    "answer": answer.answer,
    **{name: getattr(closed_loop, name) for name in (
        "matrix", "paired", "calibration", "soak", "kills", "bench_planner", "planner_ab", "study", "study_modes",
        "study_cost", "rerun")},
    **{name: getattr(speed, name) for name in (
        "mpc_options", "mpc_recorded", "mpc_scenes", "predictor_speed", "prediction_speed", "loop_speed",
        "sim_speed", "sublane", "fast_road")},
    **{name: getattr(predictor, name) for name in ("coverage", "evaluate", "semantic_dims", "style",
                                                     "style_traffic", "use_rate")},
}
MANIFEST_TABLES = {"manifest": answer.manifest_table, "files": answer.files_table}  # they also get results/
OPTIONAL = {"answer"}  # tables whose file may not exist yet
TIMED = {"mpc_options", "mpc_recorded", "mpc_scenes", "predictor_speed", "prediction_speed", "loop_speed",
         "sim_speed", "sublane", "fast_road"}


def _entry(manifest: dict, path: str) -> dict | None:
    """The manifest entry that covers ``path`` (relative to the repository), or None."""
    rel = path.removeprefix("results/")
    for e in manifest.get("entries", []):
        if rel == e["path"] or (e["path"].endswith("/") and rel.startswith(e["path"])):
            return e
    return None


def _load(root: Path, path: str, table: str, where: str):
    file = root / path
    if not file.is_file():
        if table in OPTIONAL:
            return None
        raise InputError(f"{where}: block table={table} names {path}, which does not exist")
    if file.suffix == ".csv":
        with file.open(newline="") as f:
            return list(csv.DictReader(f))
    try:
        return json.loads(file.read_text())
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: not JSON ({e.msg}, line {e.lineno})") from None


def render(text: str, root: Path = REPO, where: str = "page") -> str:
    """``text`` with every generated block rebuilt from its results file(s)."""
    manifest_file = root / MANIFEST
    manifest = json.loads(manifest_file.read_text()) if manifest_file.is_file() else {"entries": []}

    def block(m: re.Match) -> str:
        table, paths = m["table"], m["path"].split(",")
        if table in MANIFEST_TABLES:
            body = MANIFEST_TABLES[table](_load(root, paths[0], table, where), (root / paths[0]).parent)
        elif table in TABLES:
            data = [_load(root, p, table, where) for p in paths]
            body = TABLES[table](data[0] if len(paths) == 1 else data)
            hardware = {(_entry(manifest, p) or {}).get("hardware") for p in paths} - {None}
            if table in TIMED and hardware:
                body += f"\nMeasured on {'; '.join(sorted(hardware))}.\n"
        else:
            known = ", ".join(sorted(TABLES) + sorted(MANIFEST_TABLES))
            raise InputError(f"{where}: unknown table={table} (known: {known})")
        return m.group(1) + body + m.group(5)

    return BLOCK.sub(block, text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pages", nargs="*", type=Path, help=f"pages to rebuild (default: {', '.join(PAGES)})")
    p.add_argument("--check", action="store_true", help="only compare; exit 1 when a block is stale")
    args = p.parse_args(argv)
    stale = 0
    for page in args.pages or [REPO / name for name in PAGES]:
        text = page.read_text()
        try:
            new = render(text, REPO, str(page))
        except InputError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        n = len(BLOCK.findall(text))
        if args.check:
            stale += new != text
            print(f"{page}: {n} generated block(s), {'up to date' if new == text else 'STALE'}")
        elif new != text:
            atomic.write_text(page, new)
            print(f"{page}: {n} generated block(s) rewritten")
        else:
            print(f"{page}: {n} generated block(s) up to date")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
