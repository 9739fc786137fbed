"""What the branched design buys: discordant controlled-random pairs, whole episodes against event branches.

    python -m benchmarks.research.discordance --scenario braking --k 3 --episodes 20 --out results/discordance

On one scenario and the same episode seeds it runs (1) whole episodes of ``controlled`` and
``random`` at K, (2) their event branches (:mod:`benchmarks.engine.branches`, the cv reference
driving the prefix), and (3) the same branches again with MKL forced onto another CPU's code path
(``MKL_CBWR=SSE4_2``, set for fresh worker processes), and writes ``discordance.json`` / ``.md`` /
``.png``: the share of pairs whose at-fault outcomes differ in each design, and the share of branch
outcomes that flip between the two code paths (the part of a discordance that is rounding, not the
prediction mode).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from benchmarks.engine.branches import BranchTask
from benchmarks.engine.episode import EpisodeSpec, episode_seed
from benchmarks.engine.runs import resolve_checkpoint
from benchmarks.engine.workers import run_all
from common import atomic
from common.cli import Parser, run_command
from common.modes import Mode

OTHER_PATH = {"MKL_CBWR": "SSE4_2"}
PAIR = (Mode.CONTROLLED, Mode.RANDOM)


def _collect(specs, workers: int, env: dict | None = None) -> list[dict]:
    rows: list[dict] = []
    saved = {k: os.environ.get(k) for k in (env or {})}
    os.environ.update(env or {})
    try:
        run_all(specs, rows.append, workers=workers, progress=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return rows


def _share(pairs: list[tuple[bool, bool]]) -> dict:
    n = len(pairs)
    d = sum(1 for a, b in pairs if a != b)
    return {"pairs": n, "discordant": d, "share": d / n if n else None}


def measure(scenario: str, k: int, episodes: int, seed: int, duration: float, workers: int) -> dict:
    ck = resolve_checkpoint(scenario, None)
    eps = [EpisodeSpec(scenario=scenario, mode=m, k=k, episode=e, seed=episode_seed(seed, scenario, e), checkpoint=ck,
                       sim_options={"duration": duration}) for e in range(episodes) for m in PAIR]
    whole = {(r["mode"], r["episode"]): r for r in _collect(eps, workers) if r["status"] == "ok"}
    arms = [{"name": f"{m}-k{k}", "mode": m, "k": k, "speed_factor": 1.0, "checkpoint": ck} for m in PAIR]
    tasks = [BranchTask(scenario=scenario, episode=e, seed=episode_seed(seed, scenario, e), arms=arms,
                        reference={"name": "reference", "mode": Mode.CV, "k": 1, "speed_factor": 1.0, "checkpoint": None},
                        prefix_s=duration) for e in range(episodes)]
    runs = {"default": _collect(tasks, workers), "other_cpu_path": _collect(tasks, workers, OTHER_PATH)}
    out = {"scenario": scenario, "k": k, "episodes": episodes, "seed": seed, "duration_s": duration,
           "other_cpu_path": OTHER_PATH}
    a, b = PAIR
    out["whole_episodes"] = _share([(whole[(a, e)]["at_fault"], whole[(b, e)]["at_fault"])
                                    for e in range(episodes) if (a, e) in whole and (b, e) in whole])
    branch = {}
    for name, rows in runs.items():
        by = {(r["arm"], r["episode"], r["event"]): r for r in rows if r.get("kind") == "branch" and r["status"] == "ok"}
        keys = sorted({(e, v) for _, e, v in by})
        branch[name] = by
        out[f"branches_{name}"] = _share([(by[(arms[0]["name"], e, v)]["at_fault"], by[(arms[1]["name"], e, v)]["at_fault"])
                                          for e, v in keys if (arms[0]["name"], e, v) in by and (arms[1]["name"], e, v) in by])
    common = sorted(branch["default"].keys() & branch["other_cpu_path"].keys())
    flips = sum(1 for key in common if branch["default"][key]["at_fault"] != branch["other_cpu_path"][key]["at_fault"])
    out["branch_outcomes_flipped"] = {"outcomes": len(common), "flipped": flips,
                                      "share": flips / len(common) if common else None}
    return out


def _markdown(r: dict) -> str:
    def row(name, s):
        return f"| {name} | {s['pairs']} | {s['discordant']} | {s['share']:.3f} |" if s["share"] is not None else \
            f"| {name} | {s['pairs']} | – | – |"
    f = r["branch_outcomes_flipped"]
    return "\n".join([
        f"# Discordant controlled - random pairs on `{r['scenario']}` at K = {r['k']} ({r['episodes']} episode seeds)", "",
        "| design | pairs | discordant | share |", "|---|---|---|---|",
        row(f"whole episodes ({r['duration_s']:g} s)", r["whole_episodes"]),
        row("event branches", r["branches_default"]),
        row("event branches, MKL_CBWR=SSE4_2", r["branches_other_cpu_path"]), "",
        f"Branch outcomes that flip between the two CPU code paths: {f['flipped']} of {f['outcomes']}"
        + (f" ({f['share']:.1%})." if f["share"] is not None else "."), ""])


def _plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["whole episodes", "event branches", "branches,\nMKL_CBWR=SSE4_2"]
    vals = [r["whole_episodes"], r["branches_default"], r["branches_other_cpu_path"]]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    bars = ax.bar(names, [v["share"] or 0.0 for v in vals], color=["tab:gray", "tab:blue", "tab:cyan"])
    for b, v in zip(bars, vals):
        ax.annotate(f"{v['discordant']}/{v['pairs']}", (b.get_x() + b.get_width() / 2, b.get_height()),
                    xytext=(0, 3), textcoords="offset points", ha="center", fontsize=9)
    ax.set_ylabel("share of discordant pairs")
    ax.set_title(f"controlled vs random at K = {r['k']} on {r['scenario']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m benchmarks.research.discordance", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="braking")
    p.add_argument("--k", type=int, default=3)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("runs/discordance"))
    args = p.parse_args(argv)

    def run(args: argparse.Namespace) -> int:
        r = measure(args.scenario, args.k, args.episodes, args.seed, args.duration, args.workers)
        args.out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(args.out / "discordance.json", json.dumps(r, indent=2))
        atomic.write_text(args.out / "discordance.md", _markdown(r))
        _plot(r, args.out / "discordance.png")
        print(_markdown(r), file=sys.stderr)
        return 0
    return run_command("python -m benchmarks.research.discordance", run, args)


if __name__ == "__main__":
    sys.exit(main())
