"""The benchmark's three plots (matplotlib, Agg, PNG) from a results.json object.

* ``collision_rate.png``: at-fault collision rate per scenario and mode at the primary K, Wilson 95 % bars;
* ``safety_vs_progress.png``: at-fault collision rate against mean progress, one marker per mode and scenario;
* ``collision_vs_k.png``: at-fault collision rate against K for controlled and random, one panel per scenario.

:func:`plot_paired_runs` draws ``compare_runs --paired`` (two runs on the same episodes): at-fault
collision rates with Wilson bars and fallback rates per scenario, side by side.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.cells import present_modes, primary_rows  # noqa: E402
from common import atomic  # noqa: E402
from common.modes import SAMPLED_MODES, Mode  # noqa: E402

MODE_COLOURS = {Mode.CONTROLLED: "tab:blue", Mode.RANDOM: "tab:orange", Mode.MODE: "tab:green", Mode.CV: "tab:gray",
                Mode.STATIC: "tab:brown", Mode.ORACLE: "black"}
AGENT_COLOURS = ("tab:purple", "tab:pink", "tab:olive", "tab:cyan", "tab:red")  # users' agents, in order met


def _colour(mode: str, rows: list[dict]) -> str:
    if mode in MODE_COLOURS:
        return MODE_COLOURS[Mode(mode)]
    agents = [m for m in present_modes(rows) if m not in MODE_COLOURS]
    return AGENT_COLOURS[agents.index(mode) % len(AGENT_COLOURS)] if mode in agents else "k"
SCENARIO_MARKERS = "osD^v<>pPX*"


def _err(rows: list[dict]) -> np.ndarray:
    """Asymmetric error bars [2, n] from the Wilson bounds (0 where undefined)."""
    lo = [r["at_fault_rate"] - r["at_fault_ci_low"] if r["at_fault_ci_low"] is not None else 0 for r in rows]
    hi = [r["at_fault_ci_high"] - r["at_fault_rate"] if r["at_fault_ci_high"] is not None else 0 for r in rows]
    return np.array([lo, hi])


def _save(fig, path: Path) -> Path:
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120, bbox_inches="tight"))
    plt.close(fig)
    return path


def _primary(results: dict) -> list[dict]:
    return [r for r in primary_rows(results) if r["at_fault_rate"] is not None]


def plot_collision_rate(results: dict, path: Path) -> Path:
    rows = _primary(results)
    scenarios = list(dict.fromkeys(r["scenario"] for r in results["rows"]))
    modes = present_modes(rows)
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(scenarios)), 4))
    width = 0.8 / max(len(modes), 1)
    for j, m in enumerate(modes):
        sel = [r for r in rows if r["mode"] == m]
        x = [scenarios.index(r["scenario"]) + (j - (len(modes) - 1) / 2) * width for r in sel]
        ax.bar(x, [r["at_fault_rate"] for r in sel], width, yerr=_err(sel), capsize=3, ecolor="0.4",
               color=_colour(m, rows), label=m)
        # a zero rate has no bar: a marker on the axis shows the cell was run (n below it)
        ax.scatter(x, [r["at_fault_rate"] for r in sel], color=_colour(m, rows), marker="D", s=18, zorder=3,
                   clip_on=False)
        for xi, r in zip(x, sel):
            ax.annotate(f"{r['episodes']}", (xi, 0), xytext=(0, -9), textcoords="offset points", ha="center",
                        fontsize=6, color="0.3")
    ax.set_xticks(range(len(scenarios)), scenarios, rotation=20)
    ax.tick_params(axis="x", pad=10)
    ax.set_ylabel("at-fault collision rate (Wilson 95 %; n under each bar)")
    ax.set_ylim(0, 1.15)
    ax.set_title(f"At-fault collision rate per scenario and prediction mode (K = {results['config'].get('primary_k', 5)})")
    if modes:  # a run of error rows only has nothing to plot (the figure still says so)
        ax.legend(ncol=len(modes), fontsize=8, loc="upper center", frameon=False)
    return _save(fig, path)


def plot_safety_vs_progress(results: dict, path: Path) -> Path:
    rows = [r for r in _primary(results) if r["progress_m"] is not None]
    scenarios = list(dict.fromkeys(r["scenario"] for r in results["rows"]))
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for r in rows:
        mk = SCENARIO_MARKERS[scenarios.index(r["scenario"]) % len(SCENARIO_MARKERS)]
        ax.errorbar(r["progress_m"], r["at_fault_rate"], yerr=_err([r]), fmt=mk, capsize=2,
                    color=_colour(r["mode"], rows))
    for m in present_modes(rows):
        ax.plot([], [], "s", color=_colour(m, rows), label=m)
    for i, s in enumerate(scenarios):
        ax.plot([], [], SCENARIO_MARKERS[i % len(SCENARIO_MARKERS)], color="k", mfc="none", label=s)
    ax.set_xlabel("mean progress per episode (m)  → better")
    ax.set_ylabel("at-fault collision rate  ↓ better")
    ax.set_title("Safety vs progress per prediction mode")
    if rows:
        ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


def plot_collision_vs_k(results: dict, path: Path) -> Path:
    rows = [r for r in results["rows"] if r["mode"] in SAMPLED_MODES and r["at_fault_rate"] is not None]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows)) or ["(none)"]
    fig, axes = plt.subplots(1, len(scenarios), figsize=(3.2 * len(scenarios), 3.2), squeeze=False, sharey=True)
    for ax, s in zip(axes[0], scenarios):
        for m in (Mode.CONTROLLED.value, Mode.RANDOM.value):
            sel = sorted((r for r in rows if r["scenario"] == s and r["mode"] == m), key=lambda r: r["k"])
            if sel:
                ax.errorbar([r["k"] for r in sel], [r["at_fault_rate"] for r in sel], yerr=_err(sel), marker="o",
                            capsize=3, color=_colour(m, rows), label=m)
        ax.set_title(s, fontsize=9)
        ax.set_xlabel("K (samples per vehicle)")
        ax.set_ylim(0, 1)
    axes[0][0].set_ylabel("at-fault collision rate")
    if rows:
        axes[0][0].legend(fontsize=8)
    fig.suptitle("At-fault collision rate vs sample budget K")
    return _save(fig, path)


def plot_all(out: Path, results: dict) -> list[Path]:
    """All three plots into ``out``."""
    return [plot_collision_rate(results, out / "collision_rate.png"),
            plot_safety_vs_progress(results, out / "safety_vs_progress.png"),
            plot_collision_vs_k(results, out / "collision_vs_k.png")]


def plot_paired_runs(result: dict, path: Path, labels: tuple[str, str] = ("first", "second")) -> Path:
    """Two panels per scenario and in all: at-fault rate (Wilson 95 % bars) and fallback rate, both runs."""
    rows = result["rows"] + [result["total"]]
    names = [r["scenario"] for r in rows]
    x = np.arange(len(rows))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
    for i, (tag, colour) in enumerate((("first", "tab:gray"), ("second", "tab:blue"))):
        rate = np.array([r[f"{tag}_at_fault"] / max(r["pairs"], 1) for r in rows])
        ci = np.array([r[f"{tag}_ci"] for r in rows], dtype=float)
        err = np.vstack([np.clip(rate - ci[:, 0], 0, None), np.clip(ci[:, 1] - rate, 0, None)])
        ax1.bar(x + (i - 0.5) * 0.38, rate, 0.38, yerr=err, capsize=2, color=colour, label=labels[i])
        ax2.bar(x + (i - 0.5) * 0.38, [100 * (r[f"{tag}_fallback_rate"] or 0) for r in rows], 0.38, color=colour,
                label=labels[i])
    for ax, title in ((ax1, "at-fault collision rate (95 % CI)"), (ax2, "fallbacks, % of plans")):
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    fig.suptitle(f"same {result['total']['pairs']} episodes, paired", fontsize=10)
    return _save(fig, path)
