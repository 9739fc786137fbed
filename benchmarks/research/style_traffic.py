"""How much of a driver's style the traffic lets show: ``python -m benchmarks.research.style_traffic``.

The open-loop style validation (``prefcvae evaluate`` on recorded simulator traffic) asks
whether the inferred level ranks the drivers by their true aggressiveness. No reading of a
velocity latent can rank them better than their own speed does, and in dense traffic the
leaders, not the drivers' desired speeds, set the pace. This benchmark records highway traffic
(``highway`` and ``sumo-highway``, ``prefcvae data``) at several densities and reports, per
cell, three Spearman correlations with the true aggressiveness, each with a bootstrap 95 %
interval over the vehicles:

* ``speed``: each vehicle's mean observed speed, the bound for any velocity reading;
* ``own``: the estimator's default level (the posterior given the vehicle's own past, the one
  the ``inferred`` mode uses);
* ``reference``: the level read against a common past at the road's speed (the recording's
  ``road_speed``: ``StyleEstimator(reading="reference", reference_speed=...)``).

Recordings go to ``--runs`` (resumable: ``prefcvae data`` skips episodes on disk); the table
is written atomically to ``--json`` and its plot to ``--plot`` (by default the committed
``results/predictor/style-by-traffic-density.json`` and ``results/figures/style-by-traffic-density.png``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from common import atomic
from common.cli import command_line
from common.errors import InputError

BACKENDS = {"highway": "highway", "sumo": "sumo-highway"}
DENSITIES = (1.0, 0.5, 0.25)
READINGS = {"speed": 3, "own": 1, "reference": 4}  # column of validate()'s points


def bootstrap_rho(x, y, n_boot: int = 1000, seed: int = 0) -> tuple[float, float, float]:
    """Spearman rho of (x, y) and its percentile bootstrap 95 % interval over the pairs."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    boots = []
    for _ in range(n_boot):
        i = rng.integers(0, len(x), len(x))
        r = spearmanr(x[i], y[i]).statistic
        if np.isfinite(r):
            boots.append(r)
    lo, hi = np.percentile(boots, [2.5, 97.5]) if boots else (np.nan, np.nan)
    return float(spearmanr(x, y).statistic), float(lo), float(hi)


def record(backend: str, density: float, episodes: int, seed: int, out: Path) -> None:
    from sim import record as rec

    args = argparse.Namespace(backend=backend, episodes=episodes, out=out, scenarios=[BACKENDS[backend]],
                              seed=seed, duration=None, radius=100.0, split=(0.0, 1.0, 0.0), mix=None,
                              density=density)
    rec.run(args)


def cell(predictor, backend: str, density: float, root: Path) -> dict:
    from predictor.style import validate

    t0 = time.perf_counter()
    rep = validate(predictor, root, "val", progress=False)
    pts = rep["points"]
    row = {"backend": backend, "density": density, "n_vehicles": len(pts), "n_scenes": rep["n_scenes"],
           "accuracy": rep["accuracy"], "wall_s": round(time.perf_counter() - t0, 1)}
    for name, col in READINGS.items():
        rho, lo, hi = bootstrap_rho([p[0] for p in pts], [p[col] for p in pts])
        row[name] = {"rho": rho, "lo": lo, "hi": hi}
    return row


def plot(rows: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(BACKENDS), figsize=(10, 3.8), sharey=True)
    for ax, backend in zip(axes, BACKENDS):
        mine = sorted((r for r in rows if r["backend"] == backend), key=lambda r: r["density"])
        d = [r["density"] for r in mine]
        for name, style in (("speed", dict(color="k", ls="--")), ("own", dict(color="tab:blue")),
                            ("reference", dict(color="tab:red"))):
            y = np.array([r[name]["rho"] for r in mine])
            err = np.array([[r[name]["rho"] - r[name]["lo"], r[name]["hi"] - r[name]["rho"]] for r in mine]).T
            ax.errorbar(d, y, yerr=err, marker="o", capsize=3, label={"speed": "mean speed (bound)",
                        "own": "level, own past (inferred mode)", "reference": "level, reference past"}[name], **style)
        ax.axhline(0.6, color="grey", lw=0.8, ls=":")
        ax.set_xscale("log", base=2)
        ax.set_xticks(d, [f"{x:g}" for x in d])
        ax.set_xlabel("traffic density (x scenario default)")
        ax.set_title(f"{BACKENDS[backend]}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("Spearman ρ with true aggressiveness")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    atomic.write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.research.style_traffic", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default="predictor/checkpoints/sim-prefcvae.pt")
    p.add_argument("--episodes", type=int, default=30, help="episodes per (backend, density) cell")
    p.add_argument("--densities", default=",".join(f"{d:g}" for d in DENSITIES))
    p.add_argument("--backends", default=",".join(BACKENDS))
    p.add_argument("--seed", type=int, default=700, help="seed of each cell's first episode")
    p.add_argument("--runs", type=Path, default=Path("runs/style-traffic"))
    p.add_argument("--json", type=Path, default=Path("results/predictor/style-by-traffic-density.json"))
    p.add_argument("--plot", type=Path, default=Path("results/figures/style-by-traffic-density.png"))
    args = p.parse_args(argv)
    try:
        densities = [float(x) for x in args.densities.split(",")]
        backends = args.backends.split(",")
        bad = [b for b in backends if b not in BACKENDS]
        if bad:
            raise InputError(f"--backends: unknown {', '.join(bad)} (expected {', '.join(BACKENDS)})")
        if any(not d > 0 for d in densities):
            raise InputError(f"--densities: every density must be > 0, got {args.densities}")
        if args.episodes < 3:
            raise InputError(f"--episodes: at least 3 per cell, got {args.episodes}")
    except ValueError as exc:
        print(f"error: --densities: {exc}", file=sys.stderr)
        return 2
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import torch

    from predictor.api import Predictor

    torch.set_num_threads(1)
    predictor = Predictor.from_checkpoint(args.checkpoint)
    rows = []
    for backend in backends:
        for density in densities:
            root = args.runs / f"{backend}-d{density:g}"
            record(backend, density, args.episodes, args.seed, root)
            rows.append(cell(predictor, backend, density, root))
            r = rows[-1]
            print(f"{backend} density {density:g}: n {r['n_vehicles']}, speed {r['speed']['rho']:.2f}, "
                  f"own {r['own']['rho']:.2f}, reference {r['reference']['rho']:.2f}", flush=True)
    report = {"checkpoint": str(args.checkpoint), "episodes": args.episodes, "seed": args.seed,
              "scenarios": {b: BACKENDS[b] for b in backends}, "rows": rows,
              "command": command_line("python -m benchmarks.research.style_traffic", argv)}
    atomic.write_json(args.json, report, indent=1)
    print(f"wrote {args.json} and {plot(rows, args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
