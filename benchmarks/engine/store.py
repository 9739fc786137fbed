"""``episodes.jsonl``: one JSON row per finished episode, appended (flushed and fsynced) as it ends.

A run killed mid-write leaves a torn last line. :func:`open_store` repairs the file before
anything is appended: on ``--resume`` it keeps every complete row except the error rows of
episodes that this run will retry (so retried failures do not pile up) and rewrites the file
atomically; without ``--resume`` the old file is moved aside to ``episodes.jsonl.prev``.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

from common import atomic


def read_jsonl(path: Path) -> list[dict]:
    """Rows of an episodes.jsonl; an unreadable (torn) line is skipped with a warning."""
    rows = []
    if not path.is_file():
        return rows
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            warnings.warn(f"{path}:{n}: unreadable row skipped (interrupted write)", stacklevel=2)
    return rows


def finished(rows: list[dict], hashes: dict[str, str]) -> dict[str, dict]:
    """The ok rows of this run's episodes (same key and same spec hash), by key."""
    return {r["key"]: r for r in rows if r.get("status") == "ok" and hashes.get(r.get("key")) == r.get("spec_hash")}


def _line(row: dict) -> str:
    return json.dumps(row, allow_nan=False, default=str) + "\n"


class EpisodeStore:
    """Appends each row to episodes.jsonl at once (flushed and fsynced); ``rows`` are this run's new ones."""

    def __init__(self, path: Path, hashes: dict[str, str]) -> None:
        self.path, self.hashes, self.rows = path, hashes, []
        self.fh = open(path, "a")  # noqa: SIM115 - closed in close()

    def __call__(self, row: dict) -> None:
        row["spec_hash"] = self.hashes[row["key"]]
        self.fh.write(_line(row))
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.rows.append(row)

    def close(self) -> None:
        self.fh.close()


def open_store(path: Path, hashes: dict[str, str], resume: bool) -> tuple[EpisodeStore, dict[str, dict]]:
    """(the store to append to, the rows already finished); the file is repaired first (see module doc)."""
    if not resume:
        if path.exists():
            os.replace(path, path.with_name(path.name + ".prev"))  # a fresh run; the old rows are kept aside
        return EpisodeStore(path, hashes), {}
    previous = read_jsonl(path)
    done = finished(previous, hashes)
    # rows that stay: whatever belongs to other runs, and this run's finished rows; not the errors it retries
    kept = [r for r in previous if r.get("key") not in hashes or r.get("key") in done and r is done[r["key"]]]
    if path.exists():
        atomic.write_text(path, "".join(_line(r) for r in kept))
    return EpisodeStore(path, hashes), done
