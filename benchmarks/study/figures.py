"""The branched study's figures (PNG, Agg), from its results object; every mode named in text, no empty figure.

* ``forest.png``: the paired differences (controlled minus random, and the secondary cells) per
  scenario and pooled, for the primary endpoint and the key secondary one, with 95 % intervals;
* ``at_fault_by_criticality.png``: each arm's at-fault rate per criticality band at the fork;
* ``coverage_vs_safety.png``: each arm's in-loop minADE of the event vehicle against its at-fault rate;
* ``safety_vs_speed.png``: each arm's at-fault rate against its mean speed (random at several speed
  factors traces random's frontier; the oracle is the ideal corner);
* ``progress.png``: each primary difference and its interval as the main run grew, and the interval's
  half-width against the stopping rule's target, with the looks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.modes import Mode

COLORS = {Mode.ORACLE: "tab:green", Mode.RANDOM: "tab:red", Mode.CONTROLLED: "tab:blue", Mode.CV: "tab:gray"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _forest(results: dict, out: Path) -> Path | None:
    plt = _plt()
    scen = results["plan"]["qualified"]
    rows = []  # (label, at-fault (d, lo, hi), TIT (d, lo, hi), pooled?)
    for name, cell in results["paired"].items():
        bin_, tit = cell["at_fault"], cell["tit_s2"]
        by_b = {s["stratum"]: s for s in bin_.get("strata", [])}
        by_t = {s["stratum"]: s for s in tit.get("strata", [])}
        for s in scen:
            b, t = by_b.get(s, {}), by_t.get(s, {})
            rows.append((f"{name}  {s}", (b.get("difference"), b.get("ci_low"), b.get("ci_high")),
                         (t.get("difference"), t.get("ci_low"), t.get("ci_high")), False))
        rows.append((f"{name}  pooled", (bin_["difference"], bin_["ci_low"], bin_["ci_high"]),
                     (tit["difference"], tit["ci_low"], tit["ci_high"]), True))
    rows = [r for r in rows if r[1][0] is not None or r[2][0] is not None]
    if not rows:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(12, 0.32 * len(rows) + 1.6), sharey=True)
    y = np.arange(len(rows))[::-1]
    for ax, idx, title in ((axes[0], 1, "at-fault collision rate, A - B"), (axes[1], 2, "TIT (s^2), A - B")):
        for yi, row in zip(y, rows):
            d, lo, hi = row[idx]
            if d is None:
                continue
            color = "black" if row[3] else "tab:blue"
            ax.errorbar(d, yi, xerr=[[d - (lo if lo is not None else d)], [(hi if hi is not None else d) - d]],
                        fmt="D" if row[3] else "o", color=color, ms=5 if row[3] else 4, capsize=2)
        ax.axvline(0.0, color="grey", lw=0.8)
        ax.set_title(title, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(y)
    axes[0].set_yticklabels([r[0] for r in rows], fontsize=8)
    fig.suptitle(f"Paired differences per branch (A - B), 95 % intervals; n = {results['branches']} branches",
                 fontsize=10)
    fig.tight_layout()
    path = out / "forest.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _criticality(results: dict, out: Path) -> Path | None:
    plt = _plt()
    rows = [r for r in results["by_criticality"] if r["band"] != "unknown"]
    if not rows:
        return None
    bands = sorted({r["band"] for r in rows}, key=lambda b: float(b.split("-")[0].lstrip(">=")))
    # the arms of the primary comparisons and the bounds; the rest are in results.md
    shown = [a for p in results["primary"] for a in (p["a"], p["b"])]
    shown += [a for a, v in results["arms"].items() if v.get("mode") in (Mode.ORACLE, Mode.CV)]
    shown = [a for a in dict.fromkeys(shown) if any(r["arm"] == a for r in rows)]
    fig, ax = plt.subplots(figsize=(9, 4.8))
    width = 0.8 / max(len(shown), 1)
    for j, arm in enumerate(shown):
        pts = {r["band"]: r for r in rows if r["arm"] == arm}
        xs = [i - 0.4 + width * (j + 0.5) for i, b in enumerate(bands) if b in pts]
        rs = [pts[b] for b in bands if b in pts]
        ys = [r["at_fault_rate"] for r in rs]
        err = [[y - r["ci_low"] for y, r in zip(ys, rs)], [r["ci_high"] - y for y, r in zip(ys, rs)]]
        mode = results["arms"][arm].get("mode")
        ax.errorbar(xs, ys, yerr=err, fmt="o", ms=5, capsize=2, label=arm,
                    color=COLORS.get(mode), alpha=1.0 if "k3" in arm or mode in COLORS else 0.75,
                    markerfacecolor="white" if arm.endswith("k5") else None)
    ax.set_xticks(range(len(bands)))
    ax.set_xticklabels([f"{b} m/s^2\n(n {max((r['branches'] for r in rows if r['band'] == b), default=0)} branches)"
                        for b in bands], fontsize=8)
    ax.set_xlabel("criticality at the fork: deceleration needed to stay behind the event's vehicle")
    ax.set_ylabel("at-fault collision rate (95 % Wilson interval)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), title="arm", title_fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = out / "at_fault_by_criticality.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _scatter(results: dict, out: Path, xkey: str, name: str, xlabel: str) -> Path | None:
    plt = _plt()
    pts = []
    for arm, a in results["arms"].items():
        x = a.get(xkey) if xkey != "min_ade" else results["coverage"]["arms"].get(arm, {}).get("mean_min_ade_m")
        if x is not None and a["at_fault_rate"] is not None:
            pts.append((arm, x, a["at_fault_rate"], a["ci_low"], a["ci_high"]))
    if not pts:
        return None
    fig, ax = plt.subplots(figsize=(7.5, 5))
    span = max(p[1] for p in pts) - min(p[1] for p in pts) or 1.0
    seen: dict[tuple, int] = {}
    placed = []
    for arm, x, yv, lo, hi in pts:
        key = (round(x / span, 2), round(yv, 3))
        shift = seen.get(key, 0)
        seen[key] = shift + 1
        xd = x + 0.012 * span * shift  # coinciding points side by side
        color = COLORS.get(results["arms"][arm].get("mode"), "tab:gray")
        ax.errorbar(xd, yv, yerr=[[yv - lo], [hi - yv]], fmt="o", color=color, capsize=2, ms=5)
        placed.append((arm, xd, yv, color))
    _label_points(ax, fig, placed)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("at-fault collision rate (95 % Wilson interval)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / name
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _label_points(ax, fig, points: list[tuple[str, float, float, str]]) -> None:
    """Name every point next to it, each label moved up or down until it overlaps no label placed before."""
    fig.canvas.draw()
    to_px = ax.transData.transform
    boxes: list[tuple[float, float, float, float]] = []
    for name, x, y, color in sorted(points, key=lambda p: (p[1], p[2])):
        px, py = to_px((x, y))
        width, height = 6.2 * len(name) + 6, 12
        for dy in (4, 16, -14, 28, -26, 40, -38, 52, -50, 64):
            box = (px + 5, py + dy, px + 5 + width, py + dy + height)
            if not any(b[0] < box[2] and box[0] < b[2] and b[1] < box[3] and box[1] < b[3] for b in boxes):
                break
        boxes.append(box)
        ax.annotate(name, (x, y), xytext=(5, dy), textcoords="offset points", fontsize=8, color=color,
                    arrowprops={"arrowstyle": "-", "color": color, "lw": 0.5} if abs(dy) > 4 else None)


MIN_PAIRS = 50  # the progress figure starts here: the first few pairs' intervals would set its scale


def _progress(results: dict, out: Path) -> Path | None:
    prog = results.get("progress") or {}
    points = [p for p in prog.get("points") or [] if p["n_pairs"] >= MIN_PAIRS]
    if not points:
        return None
    plt = _plt()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8))
    for k, color in zip(sorted({p["k"] for p in points}), ("tab:blue", "tab:purple", "tab:orange")):
        rows = [p for p in points if p["k"] == k and p["ci_low"] is not None]
        n = np.array([p["n_pairs"] for p in rows])
        d, lo, hi = (np.array([p[f] for p in rows]) for f in ("difference", "ci_low", "ci_high"))
        left.plot(n, d, color=color, label=f"K = {k}")
        left.fill_between(n, lo, hi, color=color, alpha=0.15)
        right.plot(n, (hi - lo) / 2, color=color, label=f"K = {k}")
    left.axhline(0.0, color="grey", lw=0.8)
    left.set(xlabel="paired branches", ylabel="at fault, controlled - random", xlim=(0, None),
             title="the primary difference and its 95 % interval")
    right.axhline(prog["ci_half_width"], color="black", ls="--", lw=0.8, label="the stopping rule's target")
    for j, look in enumerate(prog.get("looks") or []):
        for ax in (left, right):
            ax.axvline(look, color="grey", ls=":", lw=0.8, label="looks" if (j == 0 and ax is right) else None)
    right.set(xlabel="paired branches", ylabel="interval half-width", title="the interval against its target",
              ylim=(0, None), xlim=(0, None))
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "progress.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_all(results: dict, out: Path) -> list[Path]:
    """Write every figure the results can fill; returns their paths (a figure without data is not written)."""
    made = [_forest(results, out), _criticality(results, out),
            _scatter(results, out, "min_ade", "coverage_vs_safety.png",
                     "in-loop minADE of the event's vehicle (m): the K futures the planner used vs its path"),
            _scatter(results, out, "mean_speed_mean", "safety_vs_speed.png", "mean speed in the branch (m/s)"),
            _progress(results, out)]
    return [p for p in made if p is not None]
