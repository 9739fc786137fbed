"""Predict K futures of the vehicles around the ego from a shipped checkpoint, and plot them (PNG).

    python examples/predict_futures.py --mode controlled --k 5 --out runs/futures.png

The vehicles' last 1.5 s (4 frames at 2 Hz) come from a simulator run (any source of 2 Hz tracks would do: see
``predictor.api`` for the contract). In the ``controlled`` mode the k futures of a vehicle are
decoded with the semantic latent at levels 0.1 .. 0.9: slow to fast drivers.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import sim  # noqa: E402
from common.modes import NAMES, Mode  # noqa: E402
from predictor.api import Predictor  # noqa: E402
from sim.lane_follower import lane_follow_action  # noqa: E402
from sim.observation import observation_map  # noqa: E402
from sim.wrappers import observed_tracks  # noqa: E402

CHECKPOINTS = Path(__file__).resolve().parents[1] / "predictor" / "checkpoints"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, default=CHECKPOINTS / "sim-prefcvae.pt")
    p.add_argument("--scenario", default="highway", choices=sim.SCENARIOS)
    p.add_argument("--mode", default="controlled", choices=NAMES[:-1])  # oracle needs the simulator itself
    p.add_argument("--k", type=int, default=5, help="futures per vehicle")
    p.add_argument("--steps", type=int, default=30, help="0.1-s steps driven first (>= 15 fill the history)")
    p.add_argument("--vehicles", type=int, default=6, help="the nearest vehicles predicted")
    p.add_argument("--out", type=Path, default=Path("futures.png"))
    args = p.parse_args()

    env = sim.make(args.scenario, seed=0)
    obs, _ = env.reset()
    for _ in range(args.steps):
        obs, *_ = env.step(lane_follow_action(obs))
    env.close()
    ids, history, headings, sizes = (a[: args.vehicles] for a in observed_tracks(obs))  # nearest first

    predictor = Predictor.from_checkpoint(args.checkpoint)
    futures = predictor.predict(history, args.mode, args.k, headings=headings, sizes=sizes, seed=0,
                                map=observation_map(obs))  # [A, k, 12, 2] world positions, 0.5 .. 6 s ahead
    print(f"{args.checkpoint.name}: {args.mode} futures {futures.shape} for vehicles {ids.tolist()}")

    fig, ax = plt.subplots(figsize=(10, 3.5))
    for lane, valid in zip(obs["lanes"], obs["lane_mask"]):
        if valid:
            ax.plot(*lane.T, color="0.75", lw=1, ls="--", zorder=0)  # centrelines
    colours = plt.cm.viridis(np.linspace(0, 1, args.k))  # the k-th future of every vehicle shares a colour
    for track, futs in zip(history, futures):
        ax.plot(*track.T, "k.-", ms=4, lw=1)
        for j, fut in enumerate(futs):
            ax.plot(*np.vstack([track[-1], fut]).T, color=colours[j], lw=1)
    ax.plot(*obs["ego"][:2], "rs", ms=7, label="ego")
    ax.plot([], [], "k.-", label="observed (1.5 s)")
    names = ([f"semantic level {level:.1f}" for level in Mode.CONTROLLED.default_levels(args.k)]
             if args.mode == Mode.CONTROLLED else [f"sample {j + 1}" for j in range(args.k)])
    for colour, name in zip(colours, names):
        ax.plot([], [], color=colour, label=name)
    x0, x1, y0, y1 = ax.axis()
    ax.set_aspect("equal" if (y1 - y0) > 0.3 * (x1 - x0) else "auto")  # a straight road is drawn stretched
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{args.scenario}: {args.k} {args.mode} futures per vehicle, 6 s ({args.checkpoint.name})")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120, bbox_inches="tight")
    print(f"-> {args.out}")


if __name__ == "__main__":
    main()
