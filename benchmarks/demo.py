"""`prefcvae demo --scenario S --mode M --out FILE.gif`: one closed-loop episode as a GIF.

Each frame (one per MPC solve) shows the lanes, the surrounding vehicles, the ego (red)
and its plan (the MPC's predicted states), and every vehicle's predicted futures as the
planner received them, coloured by the semantic latent level (controlled mode:
levels linspace(0.1, 0.9, K), viridis); random/mode/cv/static futures are drawn in one
colour since they carry no level. :class:`GifRecorder` is also what ``prefcvae bench
--record`` uses.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from benchmarks.episode import MODES, SIM_DT, EpisodeSpec  # noqa: E402
from common.errors import InputError  # noqa: E402

VIEW_BEHIND, VIEW_AHEAD, VIEW_SIDE = 30.0, 70.0, 25.0  # m shown around the ego
MODE_COLOUR = {"random": "tab:orange", "mode": "tab:green", "cv": "tab:gray", "static": "tab:brown"}


def _box(x: float, y: float, yaw: float, length: float, width: float) -> np.ndarray:
    """Corners [4, 2] of a vehicle rectangle."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[length / 2, width / 2], [-length / 2, width / 2], [-length / 2, -width / 2],
                      [length / 2, -width / 2]])
    return np.array([x, y]) + local @ np.array([[c, s], [-s, c]])


def _lane_edges(centre: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right edges [P, 2] of a centreline [P, 2]."""
    d = np.gradient(centre, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], -1) / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
    return centre + n * width / 2, centre - n * width / 2


class GifRecorder:
    """Collects frames from the episode loop's frame sink and writes an animated GIF."""

    def __init__(self, path: str | Path, title: str = "", frame_dt: float = 0.2) -> None:
        self.path, self.title, self.frame_dt = Path(path), title, frame_dt
        self.frames: list = []
        self.fig, self.ax = plt.subplots(figsize=(8, 3.6), dpi=80)
        self.cmap = plt.get_cmap("viridis")
        sm = plt.cm.ScalarMappable(cmap=self.cmap, norm=plt.Normalize(0, 1))
        self.fig.colorbar(sm, ax=self.ax, fraction=0.03, pad=0.01, label="semantic latent level")

    def add(self, frame: dict) -> None:
        """Draw one frame: obs, plan, tracks [A, K, 12, 2], levels [K] | None, mode, time."""
        obs, ax = frame["obs"], self.ax
        ax.clear()
        ex, ey, eyaw, ev, elen, ewid = (float(v) for v in np.asarray(obs["ego"]))
        for lane, w, ok in zip(obs["lanes"], obs["lane_widths"], obs["lane_mask"]):
            if ok:
                ax.plot(lane[:, 0], lane[:, 1], ls=(0, (4, 4)), color="0.75", lw=0.8)
                for edge in _lane_edges(np.asarray(lane, dtype=float), float(w)):
                    ax.plot(edge[:, 0], edge[:, 1], color="0.55", lw=0.6)
        tracks, levels = frame["tracks"], frame["levels"]
        for veh in tracks:  # [K, 12, 2]
            for j, tr in enumerate(veh):
                colour = self.cmap(levels[j]) if levels is not None else MODE_COLOUR.get(frame["mode"], "k")
                ax.plot(tr[:, 0], tr[:, 1], color=colour, lw=1.0, alpha=0.8)
        ids, mask = np.asarray(obs["others_id"]), np.asarray(obs["others_mask"])
        for i in np.flatnonzero((ids >= 0) & (mask[:, -1] > 0)):
            x, y = obs["others_hist"][i, -1]
            ln, wd = obs["others_size"][i]
            ax.add_patch(Polygon(_box(x, y, obs["others_heading"][i, -1], ln, wd), closed=True, fc="0.35", ec="k", lw=0.5))
        states = np.asarray(frame["plan"].states)
        ax.plot(states[:, 0], states[:, 1], color="tab:red", lw=1.8, label="ego plan")
        ax.add_patch(Polygon(_box(ex, ey, eyaw, elen, ewid), closed=True, fc="tab:red", ec="k", lw=0.6))
        c, s = np.cos(eyaw), np.sin(eyaw)
        cx, cy = ex + c * (VIEW_AHEAD - VIEW_BEHIND) / 2, ey + s * (VIEW_AHEAD - VIEW_BEHIND) / 2
        half = (VIEW_AHEAD + VIEW_BEHIND) / 2
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - VIEW_SIDE, cy + VIEW_SIDE)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"{self.title}   t = {frame['time']:.1f} s   v = {ev:.1f} m/s", fontsize=9)
        ax.tick_params(labelsize=7)
        self.fig.canvas.draw()
        self.frames.append(np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy())

    def close(self) -> Path:
        """Write the GIF atomically; returns its path."""
        from PIL import Image

        plt.close(self.fig)
        if not self.frames:
            raise RuntimeError("no frames recorded")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        images = [Image.fromarray(f).convert("P", palette=Image.ADAPTIVE) for f in self.frames]
        tmp = self.path.with_name(self.path.name + ".tmp")
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 * self.frame_dt), loop=0)
        os.replace(tmp, self.path)
        return self.path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="a name from sim.SCENARIOS")
    p.add_argument("--mode", required=True, help=f"one of {', '.join(MODES)}")
    p.add_argument("--out", type=Path, required=True, help="GIF file to write")
    p.add_argument("--k", type=int, default=5, help="samples per vehicle")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", type=Path, default=None, help="predictor checkpoint (default per scenario)")
    p.add_argument("--max-steps", type=int, default=150, help="env steps (0.1 s each)")
    p.add_argument("--predict-every", type=int, default=5, help="env steps between predictions")
    p.add_argument("--plan-every", type=int, default=2, choices=(1, 2), help="env steps between MPC solves")


def run(args: argparse.Namespace) -> int:
    import sim
    from benchmarks.closed_loop import resolve_checkpoint
    from benchmarks.episode import episode_seed, run_episode

    if args.scenario not in sim.SCENARIOS:
        raise InputError(f"--scenario: unknown scenario {args.scenario!r} (choose from {', '.join(sim.SCENARIOS)})")
    if args.mode not in MODES:
        raise InputError(f"--mode: unknown mode {args.mode!r} (choose from {', '.join(MODES)})")
    if args.k < 1 or args.max_steps < 1:
        raise InputError("--k and --max-steps must be >= 1")
    learned = args.mode in ("controlled", "random", "mode")
    spec = EpisodeSpec(scenario=args.scenario, mode=args.mode, k=args.k, episode=0,
                       seed=episode_seed(args.seed, args.scenario, 0),
                       checkpoint=resolve_checkpoint(args.scenario, args.checkpoint) if learned else None,
                       max_steps=args.max_steps, predict_every=args.predict_every, plan_every=args.plan_every)
    rec = GifRecorder(args.out, title=f"{args.scenario} · {args.mode} · K={args.k}", frame_dt=args.plan_every * SIM_DT)
    row = run_episode(spec.to_dict(), frame_sink=rec.add)
    path = rec.close()
    print(f"prefcvae demo: {path} ({len(rec.frames)} frames); collision={row['collision']} "
          f"progress={row['progress_m']:.0f} m mean speed={row['mean_speed']:.1f} m/s", file=sys.stderr)
    return 0
