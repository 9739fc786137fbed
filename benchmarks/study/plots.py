"""The benchmark's plots (matplotlib, Agg, PNG) from a results.json object.

Every mode is named in text (on the axis or next to its point), not by colour alone, and a
user's agent is named by its ``module:factory`` with no K (it has none).

* ``collision_rate.png``: at-fault collision rate per mode, one panel per scenario, the sampled
  modes at the primary K; the modes named on the x axis, Wilson 95 % bars, a marker on every cell
  (a zero rate has no bar), its count (at fault / episodes) above each, and the controlled /
  inferred vs random comparisons marked ``*`` where McNemar p < 0.05;
* ``safety_vs_progress.png``: at-fault collision rate against mean progress, one panel per scenario,
  each point labelled with its mode; points that coincide are set side by side;
* ``collision_vs_k.png``, only when some scenario ran controlled and random at more than one K:
  their at-fault rate against K (offset so neither hides the other, each line named at its end),
  one panel per such scenario, with the K-free modes' rates (oracle, cv) as named reference lines.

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
from matplotlib.text import Text  # noqa: E402

from benchmarks.study.cells import present_modes, primary_rows  # noqa: E402
from common import atomic  # noqa: E402
from common.modes import SAMPLED_MODES, Mode  # noqa: E402

MODE_COLOURS = {Mode.CONTROLLED: "tab:blue", Mode.RANDOM: "tab:orange", Mode.INFERRED: "tab:purple",
                Mode.MODE: "tab:green", Mode.CV: "tab:gray", Mode.STATIC: "tab:brown", Mode.ORACLE: "black"}
AGENT_COLOURS = ("tab:pink", "tab:olive", "tab:cyan", "tab:red")  # users' agents, in order met
SIGNIFICANT = 0.05
DODGE = 0.02  # share of a panel's x range: points closer than this (and 0.02 in rate) are set side by side


def _colour(mode: str, rows: list[dict]) -> str:
    if mode in MODE_COLOURS:
        return MODE_COLOURS[Mode(mode)]
    agents = [m for m in present_modes(rows) if m not in MODE_COLOURS]
    return AGENT_COLOURS[agents.index(mode) % len(AGENT_COLOURS)] if mode in agents else "k"


def _k_note(rows: list[dict], k0: int) -> str:
    """`` (sampled modes at K = 5)`` when a sampled mode is shown: no other mode (nor a user's agent) has a K."""
    return f" (sampled modes at K = {k0})" if any(r["mode"] in SAMPLED_MODES for r in rows) else ""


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


def _top(rows: list[dict]) -> float:
    """A y-limit that shows every interval of these rows (at least 0.25)."""
    return min(1.0, max([0.25] + [r["at_fault_ci_high"] or 0 for r in rows]) * 1.08)


def _panels(n: int, width: float = 3.4, height: float = 3.2, cols: int = 4):
    cols = max(1, min(cols, n))
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False, sharey=True)
    flat = list(axes.flat)
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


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
    fig, axes = _panels(len(scenarios), width=max(2.8, 0.5 * len(modes) + 1.0), height=3.4)
    top = _top(rows)
    for ax, s in zip(axes, scenarios):
        sel = {r["mode"]: r for r in rows if r["scenario"] == s}
        stars = _significant(results, s, k0)
        shown = [m for m in modes if m in sel]
        for j, m in enumerate(shown):
            r = sel[m]
            ax.bar(j, r["at_fault_rate"], 0.7, color=_colour(m, rows))
            ax.errorbar([j], [r["at_fault_rate"]], yerr=_err([r]), color="0.25", capsize=3, lw=1)
            # a zero rate has no bar: the marker shows the cell was run
            ax.plot(j, r["at_fault_rate"], "D", color=_colour(m, rows), ms=4, mec="k", mew=0.5, clip_on=False,
                    zorder=3)
            ax.annotate(f"{r['at_fault_collisions']}/{r['episodes']}" + ("*" if m in stars else ""),
                        (j, r["at_fault_ci_high"] or r["at_fault_rate"]), xytext=(0, 2), textcoords="offset points",
                        ha="center", va="bottom", fontsize=6.5, color="crimson" if m in stars else "0.25")
        ax.set_xticks(range(len(shown)), shown, rotation=45, ha="right", fontsize=7.5, rotation_mode="anchor")
        ax.set_xlim(-0.6, max(len(shown), 1) - 0.4)
        ax.set_title(s, fontsize=9)
        ax.set_ylim(-0.02, top)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("at-fault collision rate (Wilson 95 %)")
    fig.suptitle(f"At-fault collisions per mode{_k_note(rows, k0)}; above each: at fault / episodes "
                 f"(* : McNemar p < {SIGNIFICANT} vs random)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def _dodge(xs: list[float], ys: list[float], span: float) -> list[float]:
    """x positions where points that (nearly) coincide are spread side by side, ``DODGE x span`` apart."""
    step, groups = DODGE * span, []
    for i in sorted(range(len(xs)), key=lambda i: (xs[i], ys[i])):
        near = next((g for g in groups if any(abs(xs[i] - xs[j]) < step and abs(ys[i] - ys[j]) < 0.02
                                              for j in g)), None)
        if near is None:
            groups.append([i])
        else:
            near.append(i)
    out = list(xs)
    for g in groups:
        centre = float(np.mean([xs[i] for i in g]))
        for n, i in enumerate(g):
            out[i] = centre + (n - (len(g) - 1) / 2) * step
    return out


def _label_points(ax, points: list[tuple[float, float, str, str]]) -> None:
    """Name each point next to it: on its right (its left near the right edge), else on the other side, else
    higher up on a leader line: the first place inside the panel that overlaps no label placed before."""
    renderer = ax.figure.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    lo, hi = ax.get_xlim()
    placed = []
    for x, y, text, colour in sorted(points, key=lambda p: (p[1], p[0])):
        sides = (-1, 1) if x > lo + 0.6 * (hi - lo) else (1, -1)
        tries = [(side, level) for level in range(10) for side in sides]
        for n, (side, level) in enumerate(tries):
            ann = ax.annotate(text, (x, y), xytext=(4 * side, 5 + 9 * level), textcoords="offset points",
                              ha="left" if side > 0 else "right", va="bottom", fontsize=6.5, color=colour,
                              arrowprops=dict(arrowstyle="-", color=colour, lw=0.5, alpha=0.7) if level else None)
            ann.update_positions(renderer)
            box = Text.get_window_extent(ann, renderer)  # the text alone, not its leader line
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and box.y1 <= frame.y1
            if (inside and not any(box.overlaps(b) for b in placed)) or n == len(tries) - 1:
                break
            ann.remove()
        placed.append(box)


def plot_safety_vs_progress(results: dict, path: Path) -> Path:
    rows = [r for r in _primary(results) if r["progress_m"] is not None]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows)) or ["(no finished episode)"]
    fig, axes = _panels(len(scenarios), width=3.8, height=3.4)
    top = _top(rows)
    for ax, s in zip(axes, scenarios):
        sel = [r for r in rows if r["scenario"] == s]
        xs = [r["progress_m"] for r in sel]
        ys = [r["at_fault_rate"] for r in sel]
        span = max(max(xs, default=1.0) - min(xs, default=0.0), 1.0)
        ax.set_xlim(min(xs, default=0.0) - 0.12 * span, max(xs, default=1.0) + 0.12 * span)
        ax.set_ylim(-0.02, top)
        for r, x in zip(sel, _dodge(xs, ys, span)):
            ax.errorbar([x], [r["at_fault_rate"]], yerr=_err([r]), fmt="o", ms=5, capsize=2,
                        color=_colour(r["mode"], rows), alpha=0.85)
        ax.set_title(s, fontsize=9)
        ax.set_xlabel("mean progress per episode (m) →", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("at-fault collision rate ↓")
    fig.suptitle(f"Safety vs progress per mode{_k_note(rows, results['config'].get('primary_k', 5))} "
                 "(Wilson 95 % intervals; points that coincide are set side by side)", fontsize=10)
    fig.tight_layout()
    for ax, s in zip(axes, scenarios):  # labels last: they are placed in the final layout
        sel = [r for r in rows if r["scenario"] == s]
        xs, ys = [r["progress_m"] for r in sel], [r["at_fault_rate"] for r in sel]
        span = max(max(xs, default=1.0) - min(xs, default=0.0), 1.0)
        _label_points(ax, [(x, r["at_fault_rate"], r["mode"], _colour(r["mode"], rows))
                           for r, x in zip(sel, _dodge(xs, ys, span))])
    return _save(fig, path)


def _k_panel(ax, results: dict, scenario: str, top: float) -> None:
    """Controlled and random against K (offset so neither hides the other), oracle and cv as lines."""
    rows = [r for r in results["rows"] if r["scenario"] == scenario and r["at_fault_rate"] is not None]
    ks = sorted({r["k"] for r in rows if r["mode"] in (Mode.CONTROLLED, Mode.RANDOM)})
    ends = []
    for offset, m in ((-0.12, Mode.CONTROLLED.value), (0.12, Mode.RANDOM.value)):
        sel = sorted((r for r in rows if r["mode"] == m), key=lambda r: r["k"])
        if not sel:
            continue
        x = np.array([ks.index(r["k"]) for r in sel]) + offset
        ax.errorbar(x, [r["at_fault_rate"] for r in sel], yerr=_err(sel), marker="o", ms=5, capsize=3,
                    color=_colour(m, rows))
        # each line named at its end; where both end at the same rate, one name above the other
        level = sum(abs(sel[-1]["at_fault_rate"] - y) < 0.02 for y in ends)
        ends.append(sel[-1]["at_fault_rate"])
        ax.annotate(m, (x[-1], sel[-1]["at_fault_rate"]), xytext=(5, 3 + 9 * level), textcoords="offset points",
                    fontsize=7, color=_colour(m, rows))
    labels = []
    for k in ks:
        c = next((c for c in results.get("comparisons", []) if (c["scenario"], c["k"], c["a"], c["b"])
                  == (scenario, k, Mode.CONTROLLED.value, Mode.RANDOM.value)), None)
        if c is None or c["mcnemar_p"] is None:
            labels.append(f"K={k}")
        else:
            mark = "*" if c["mcnemar_p"] < SIGNIFICANT else ""
            labels.append(f"K={k}\nn={c['pairs']}\np={c['mcnemar_p']:.2f}{mark}")
    refs = []
    for m, style in ((Mode.ORACLE, ":"), (Mode.CV, "--")):
        ref = next((r for r in rows if r["mode"] == m), None)
        if ref is not None:
            ax.axhline(ref["at_fault_rate"], color=_colour(m.value, rows), ls=style, lw=1)
            level = sum(abs(ref["at_fault_rate"] - y) < 0.02 for y in refs)  # names of lines that coincide stack
            refs.append(ref["at_fault_rate"])
            ax.annotate(f"{m.value} {ref['at_fault_collisions']}/{ref['episodes']}", (0, ref["at_fault_rate"]),
                        xycoords=("axes fraction", "data"), xytext=(3, 2 + 8 * level), textcoords="offset points",
                        fontsize=6.5, color=_colour(m.value, rows))
    ax.set_xticks(range(len(ks)), labels, fontsize=7)
    ax.set_xlim(-0.5, len(ks) - 0.2)  # room for the line names at the right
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
    """collision_vs_k.png, one panel per swept scenario; nothing (and no file) when no scenario was swept."""
    scenarios = swept_scenarios(results)
    path.unlink(missing_ok=True)  # a figure left from an earlier run into the same folder would mislead
    if not scenarios:
        return []
    fig, axes = _panels(len(scenarios), width=3.8, height=3.6)
    top = _top([r for r in results["rows"] if r["scenario"] in scenarios and r["at_fault_rate"] is not None])
    for ax, s in zip(axes, scenarios):
        _k_panel(ax, results, s, top)
    axes[0].set_ylabel("at-fault collision rate (Wilson 95 %)")
    fig.suptitle(f"At-fault collision rate vs samples per vehicle K\nflat lines: the modes without K "
                 f"(* : McNemar p < {SIGNIFICANT}, controlled vs random)", fontsize=9)
    fig.tight_layout()
    return [_save(fig, path)]


def plot_all(out: Path, results: dict) -> list[Path]:
    """Every plot into ``out`` (collision_vs_k.png only where a K sweep ran)."""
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
