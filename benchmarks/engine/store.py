"""``episodes.jsonl``: one JSON row per finished episode, appended (flushed and fsynced) as it ends.

A run killed mid-write leaves a torn last line. :func:`open_store` repairs the file before
anything is appended: on ``--resume`` it keeps every complete row except the error rows of
episodes that this run will retry (so retried failures do not pile up) and rewrites the file
atomically; without ``--resume`` the old file is moved aside to ``episodes.jsonl.prev``.
"""

from __future__ import annotations

import gzip
import json
import os
import warnings
from pathlib import Path

from common import atomic
from common.errors import InputError


def read_jsonl(path: Path) -> list[dict]:
    """Rows of an episodes.jsonl (or of its gzip-compressed copy, ``*.jsonl.gz``); an unreadable (torn) line
    is skipped with a warning."""
    rows = []
    if not path.is_file():
        return rows
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            warnings.warn(f"{path}:{n}: unreadable row skipped (interrupted write)", stacklevel=2)
    return rows


def task_of(row: dict) -> str | None:
    """The task a row belongs to: its own key for an episode, its ``task`` for an event branch."""
    return row.get("task", row.get("key"))


def finished(rows: list[dict], hashes: dict[str, str]) -> dict[str, dict]:
    """The ok rows of this run's tasks (same task key and same spec hash), by key; a branch row counts only
    once its task's own row (written last) is there, so a task cut short is run again whole."""
    ok = {r["key"]: r for r in rows if r.get("status") == "ok" and hashes.get(task_of(r)) == r.get("spec_hash")}
    return {k: r for k, r in ok.items() if task_of(r) in ok}


def _line(row: dict) -> str:
    return json.dumps(row, allow_nan=False, default=str) + "\n"


class EpisodeStore:
    """Appends each row to episodes.jsonl at once (flushed and fsynced); ``rows`` are this run's new ones."""

    def __init__(self, path: Path, hashes: dict[str, str]) -> None:
        self.path, self.hashes, self.rows = path, hashes, []
        self.fh = open(path, "a")  # noqa: SIM115 - closed in close()

    def __call__(self, row: dict) -> None:
        row["spec_hash"] = self.hashes[task_of(row)]
        self.fh.write(_line(row))
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.rows.append(row)

    def close(self) -> None:
        self.fh.close()


def _solver_text(s: dict) -> str:
    return f"{s.get('solver')} with {s.get('qpsol') or 'its own QP'}, {'compiled' if s.get('compiled') else 'uncompiled'}"


def check_solvers(rows: list[dict], solvers: dict, path: Path) -> None:
    """InputError (one line) if a row of this run's tasks ran with another solver than this run would use:
    ``solvers`` maps a task key to its identity, or to {arm: identity} for a branch task."""
    for n, r in enumerate(rows, 1):
        want = solvers.get(task_of(r))
        if isinstance(want, dict) and "arm" in r and r.get("arm") in want:
            want = want[r["arm"]]
        if want is not None and r.get("solver") is not None and r["solver"] != want:
            raise InputError(f"{path}: row {n} ({r['key']}) ran {_solver_text(r['solver'])}, this run would use "
                             f"{_solver_text(want)}: resume where the same solver serves, or use another --out")


def open_store(path: Path, hashes: dict[str, str], resume: bool,
               solvers: dict | None = None) -> tuple[EpisodeStore, dict[str, dict]]:
    """(the store to append to, the rows already finished); the file is repaired first (see module doc).
    With ``solvers`` (task key -> solver identity) a resume refuses rows that another solver produced."""
    if not resume:
        if path.exists():
            os.replace(path, path.with_name(path.name + ".prev"))  # a fresh run; the old rows are kept aside
        return EpisodeStore(path, hashes), {}
    previous = read_jsonl(path)
    if solvers:
        check_solvers(previous, solvers, path)
    done = finished(previous, hashes)
    # rows that stay: whatever belongs to other runs, and this run's finished rows; not the errors it retries
    kept = [r for r in previous if task_of(r) not in hashes or r.get("key") in done and r is done[r["key"]]]
    if path.exists():
        atomic.write_text(path, "".join(_line(r) for r in kept))
    return EpisodeStore(path, hashes), done
