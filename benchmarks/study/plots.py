"""The benchmark's plots (matplotlib, Agg, PNG) from a results.json object.

* ``collision_rate.png``: at-fault collision rate per mode, one panel per scenario, at the primary K;
  Wilson 95 % bars, a marker on every cell (a zero rate has no bar), n under each, and the
  controlled / inferred vs random comparisons marked ``*`` where McNemar p < 0.05;
* ``safety_vs_progress.png``: at-fault collision rate against mean progress, one panel per scenario;
* ``collision_vs_k.png``: at-fault collision rate against K, controlled and random side by side
  (offset), one panel per scenario that ran more than one K, with the oracle's and cv's rates
  as reference lines; and ``collision_vs_k_<scenario>.png``, the same panel alone, per scenario.

:func:`plot_paired_runs` draws ``compare_runs --paired`` (two runs on the same episodes): at-fault
collision rates with Wilson bars and fallback rates per scenario, side by side.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.study.cells import present_modes, primary_rows  # noqa: E402
from common import atomic  # noqa: E402
from common.modes import Mode  # noqa: E402

MODE_COLOURS = {Mode.CONTROLLED: "tab:blue", Mode.RANDOM: "tab:orange", Mode.INFERRED: "tab:purple",
                Mode.MODE: "tab:green", Mode.CV: "tab:gray", Mode.STATIC: "tab:brown", Mode.ORACLE: "black"}
AGENT_COLOURS = ("tab:pink", "tab:olive", "tab:cyan", "tab:red")  # users' agents, in order met
SIGNIFICANT = 0.05


def _colour(mode: str, rows: list[dict]) -> str:
    if mode in MODE_COLOURS:
        return MODE_COLOURS[Mode(mode)]
    agents = [m for m in present_modes(rows) if m not in MODE_COLOURS]
    return AGENT_COLOURS[agents.index(mode) % len(AGENT_COLOURS)] if mode in agents else "k"


def _err(rows: list[dict]) -> np.ndarray:
    """Asymmetric error bars [2, n] from the Wilson bounds (0 where undefined)."""
    lo = [r["at_fault_rate"] - r["at_fault_ci_low"] if r["at_fault_ci_low"] is not None else 0 for r in rows]
    hi = [r["at_fault_ci_high"] - r["at_fault_rate"] if r["at_fault_ci_high"] is not None else 0 for r in rows]
    return np.clip(np.array([lo, hi], dtype=float).reshape(2, len(rows)), 0, None)


def _save(fig, path: Path) -> Path:
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, dpi=120, bbox_inches="tight"))
    plt.close(fig)
    return path


def _primary(results: dict) -> list[dict]:
    return [r for r in primary_rows(results) if r["at_fault_rate"] is not None]


def _panels(n: int, width: float = 3.4, height: float = 3.2, cols: int = 4):
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False, sharey=True)
    flat = list(axes.flat)
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _legend(fig, handles_from, n_cols: int) -> None:
    """One legend below the panels, where it covers nothing."""
    handles, labels = handles_from.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=n_cols, frameon=False, fontsize=8,
                   bbox_to_anchor=(0.5, -0.02))


def _significant(results: dict, scenario: str, k: int) -> dict[str, float]:
    """mode -> p of its comparison with random at (scenario, K), where p < SIGNIFICANT."""
    return {c["a"]: c["mcnemar_p"] for c in results.get("comparisons", [])
            if c["scenario"] == scenario and c["k"] == k and c["b"] == Mode.RANDOM.value
            and c["mcnemar_p"] is not None and c["mcnemar_p"] < SIGNIFICANT}


def plot_collision_rate(results: dict, path: Path) -> Path:
    rows = _primary(results)
    k0 = results["config"].get("primary_k", 5)
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows)) or ["(no finished episode)"]
    modes = present_modes(rows)
    fig, axes = _panels(len(scenarios), width=max(2.6, 0.45 * len(modes) + 0.8), height=3.0)
    for ax, s in zip(axes, scenarios):
        sel = {r["mode"]: r for r in rows if r["scenario"] == s}
        stars = _significant(results, s, k0)
        for j, m in enumerate(modes):
            r = sel.get(m)
            if r is None:
                continue
            ax.bar(j, r["at_fault_rate"], 0.7, color=_colour(m, rows), label=m)
            ax.errorbar([j], [r["at_fault_rate"]], yerr=_err([r]), color="0.25", capsize=3, lw=1)
            # a zero rate has no bar: the marker shows the cell was run
            ax.plot(j, r["at_fault_rate"], "D", color=_colour(m, rows), ms=4, mec="k", mew=0.5, clip_on=False,
                    zorder=3)
            ax.annotate(f"n={r['episodes']}", (j, 0), xytext=(0, -10), textcoords="offset points", ha="center",
                        fontsize=6, color="0.3", annotation_clip=False)
            if m in stars:
                ax.annotate("*", (j, r["at_fault_ci_high"] or r["at_fault_rate"]), xytext=(0, 2),
                            textcoords="offset points", ha="center", fontsize=12, color="crimson")
        ax.set_title(s, fontsize=9)
        ax.set_xticks([])
        ax.set_ylim(-0.02, 1)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("at-fault collision rate (Wilson 95 %)")
    fig.suptitle(f"At-fault collisions per prediction mode, K = {k0} (* : McNemar p < {SIGNIFICANT} vs random)",
                 fontsize=10)
    if rows:
        _legend(fig, axes[0], len(modes))
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def plot_safety_vs_progress(results: dict, path: Path) -> Path:
    rows = [r for r in _primary(results) if r["progress_m"] is not None]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows)) or ["(no finished episode)"]
    modes = present_modes(rows)
    fig, axes = _panels(len(scenarios), height=3.0)
    for ax, s in zip(axes, scenarios):
        for r in (r for r in rows if r["scenario"] == s):
            ax.errorbar([r["progress_m"]], [r["at_fault_rate"]], yerr=_err([r]), fmt="o", ms=5, capsize=2,
                        color=_colour(r["mode"], rows), label=r["mode"], alpha=0.85)
        ax.set_title(s, fontsize=9)
        ax.set_xlabel("mean progress per episode (m) →", fontsize=8)
        ax.set_ylim(-0.02, 1)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("at-fault collision rate ↓")
    fig.suptitle(f"Safety vs progress per prediction mode, K = {results['config'].get('primary_k', 5)} "
                 "(Wilson 95 % intervals)", fontsize=10)
    if rows:
        _legend(fig, axes[0], len(modes))
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def _k_top(results: dict, scenarios: list[str]) -> float:
    """A y-limit that shows every interval of these scenarios' panels."""
    highs = [r["at_fault_ci_high"] or 0 for r in results["rows"] if r["scenario"] in scenarios]
    return min(1.0, max([0.25] + highs) * 1.05)


def _k_panel(ax, results: dict, scenario: str, top: float, counts: bool = True) -> None:
    """Controlled and random against K (offset so neither hides the other), oracle and cv as lines."""
    rows = [r for r in results["rows"] if r["scenario"] == scenario and r["at_fault_rate"] is not None]
    ks = sorted({r["k"] for r in rows if r["mode"] in (Mode.CONTROLLED, Mode.RANDOM)})
    for offset, m in ((-0.12, Mode.CONTROLLED.value), (0.12, Mode.RANDOM.value)):
        sel = sorted((r for r in rows if r["mode"] == m), key=lambda r: r["k"])
        if not sel:
            continue
        x = np.array([ks.index(r["k"]) for r in sel]) + offset
        ax.errorbar(x, [r["at_fault_rate"] for r in sel], yerr=_err(sel), marker="o", ms=5, capsize=3,
                    color=_colour(m, rows), label=m)
    labels = []
    for k in ks:
        c = next((c for c in results.get("comparisons", []) if (c["scenario"], c["k"], c["a"], c["b"])
                  == (scenario, k, Mode.CONTROLLED.value, Mode.RANDOM.value)), None)
        if c is None or c["mcnemar_p"] is None:
            labels.append(f"K={k}")
        else:
            mark = "*" if c["mcnemar_p"] < SIGNIFICANT else ""
            labels.append(f"K={k}\nn={c['pairs']}\np={c['mcnemar_p']:.2f}{mark}")
    for m, style in ((Mode.ORACLE, ":"), (Mode.CV, "--")):
        ref = next((r for r in rows if r["mode"] == m), None)
        if ref is not None:
            ax.axhline(ref["at_fault_rate"], color=_colour(m.value, rows), ls=style, lw=1,
                       label=f"{m.value} ({ref['at_fault_collisions']}/{ref['episodes']})" if counts
                       else f"{m.value}, K = {ref['k']}")
    ax.set_xticks(range(len(ks)), labels, fontsize=7)
    ax.set_xlim(-0.5, len(ks) - 0.5)
    ax.set_ylim(-0.02, top)
    ax.set_title(scenario, fontsize=9)
    ax.grid(axis="y", alpha=0.3)


def swept_scenarios(results: dict) -> list[str]:
    """The scenarios whose controlled and random cells ran at more than one K."""
    ks: dict[str, set] = {}
    for r in results["rows"]:
        if r["mode"] in (Mode.CONTROLLED, Mode.RANDOM) and r["at_fault_rate"] is not None:
            ks.setdefault(r["scenario"], set()).add(r["k"])
    return [s for s, v in ks.items() if len(v) > 1]


def plot_collision_vs_k(results: dict, path: Path) -> list[Path]:
    """collision_vs_k.png (every swept scenario) and one collision_vs_k_<scenario>.png each."""
    scenarios = swept_scenarios(results)
    fig, axes = _panels(max(len(scenarios), 1), height=3.5)
    if not scenarios:
        axes[0].text(0.5, 0.5, "no scenario ran more than one K", ha="center", va="center",
                     transform=axes[0].transAxes)
        axes[0].set_axis_off()
    for ax, s in zip(axes, scenarios):
        _k_panel(ax, results, s, _k_top(results, scenarios), counts=False)
    axes[0].set_ylabel("at-fault collision rate (Wilson 95 %)")
    fig.suptitle(f"At-fault collision rate vs samples per vehicle K (* : McNemar p < {SIGNIFICANT})", fontsize=10)
    if scenarios:
        _legend(fig, axes[0], 4)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    paths = [_save(fig, path)]
    for s in scenarios:
        fig, ax = plt.subplots(figsize=(4.4, 3.6))
        _k_panel(ax, results, s, _k_top(results, [s]))
        ax.set_ylabel("at-fault collision rate (Wilson 95 %)")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
        paths.append(_save(fig, path.with_name(f"{path.stem}_{s}.png")))
    return paths


def plot_all(out: Path, results: dict) -> list[Path]:
    """Every plot into ``out``."""
    return [plot_collision_rate(results, out / "collision_rate.png"),
            plot_safety_vs_progress(results, out / "safety_vs_progress.png"),
            *plot_collision_vs_k(results, out / "collision_vs_k.png")]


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
        pos = x + (i - 0.5) * 0.38
        ax1.bar(pos, rate, 0.38, yerr=err, capsize=2, color=colour, label=labels[i])
        ax1.plot(pos, rate, "o", ms=3, color=colour)  # a zero rate is a dot, not a bare error bar
        for p, r, hi in zip(pos, rows, ci[:, 1]):  # the count above its interval
            ax1.annotate(str(r[f"{tag}_at_fault"]), (p, hi), xytext=(0, 2), textcoords="offset points",
                         ha="center", fontsize=6, color=colour)
        ax2.bar(x + (i - 0.5) * 0.38, [100 * (r[f"{tag}_fallback_rate"] or 0) for r in rows], 0.38, color=colour,
                label=labels[i])
    for ax, title in ((ax1, "at-fault collision rate (95 % CI)"), (ax2, "fallbacks, % of plans")):
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    fig.suptitle(f"same {result['total']['pairs']} episodes, paired", fontsize=10)
    return _save(fig, path)
