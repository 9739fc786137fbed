"""Which results rows and modes a table or a plot shows, in which order (report, plots, the docs' tables)."""

from __future__ import annotations

from common.modes import NAMES, SAMPLED_MODES

MODE_ORDER = list(NAMES)  # then any users' agents, by name


def mode_rank(mode: str) -> int:
    """Position of a mode in MODE_ORDER (users' agents after every named mode)."""
    return MODE_ORDER.index(mode) if mode in MODE_ORDER else len(MODE_ORDER)


def present_modes(rows: list[dict]) -> list[str]:
    """The modes of these rows in MODE_ORDER, then users' agents by name."""
    return sorted({r["mode"] for r in rows}, key=lambda m: (mode_rank(m), m))


def primary_rows(results: dict) -> list[dict]:
    """The results rows at the run's headline K (the K-independent modes ran only there)."""
    k0 = results["config"].get("primary_k", 5)
    return [r for r in results["rows"] if r["k"] == k0 or r["mode"] not in SAMPLED_MODES]
