"""GifRecorder: an observer of the closed loop that draws each new plan and writes an animated GIF.

Each frame (one per MPC solve) shows the lanes, the surrounding vehicles, the ego (red)
and its plan (the MPC's predicted states), and every vehicle's predicted futures as the
planner received them, coloured by the semantic latent level (controlled mode, viridis);
futures of the other modes are drawn in one colour since they carry no level. It reads
the agent's ``last_frame`` (:class:`benchmarks.mpc_agent.PredictionMPCAgent`); an agent
without one records nothing.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from common import atomic  # noqa: E402
from common.geometry import box_corners  # noqa: E402
from common.modes import Mode  # noqa: E402

VIEW_BEHIND, VIEW_AHEAD, VIEW_SIDE = 30.0, 70.0, 25.0  # m shown around the ego
MODE_COLOUR = {Mode.RANDOM: "tab:orange", Mode.MODE: "tab:green", Mode.CV: "tab:gray", Mode.STATIC: "tab:brown",
               Mode.ORACLE: "black"}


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
        self._last: dict | None = None
        self.fig, self.ax = plt.subplots(figsize=(8, 3.6), dpi=80)
        self.cmap = plt.get_cmap("viridis")
        sm = plt.cm.ScalarMappable(cmap=self.cmap, norm=plt.Normalize(0, 1))
        self.fig.colorbar(sm, ax=self.ax, fraction=0.03, pad=0.01, label="semantic latent level")

    def __call__(self, step: int, obs: dict, info: dict, action, agent) -> None:
        """Observer hook: draw the agent's latest plan when it made a new one this step."""
        frame = getattr(agent, "last_frame", None)
        if frame is not None and frame is not self._last:
            self._last = frame
            self.add(frame)

    def add(self, frame: dict) -> None:
        """Draw one frame: obs, plan, tracks [A, K, 12, 2], levels [K] or [K, 2] | None, mode, time."""
        obs, ax = frame["obs"], self.ax
        ax.clear()
        ex, ey, eyaw, ev, elen, ewid = (float(v) for v in np.asarray(obs["ego"]))
        for lane, w, ok in zip(obs["lanes"], obs["lane_widths"], obs["lane_mask"]):
            if ok:
                ax.plot(lane[:, 0], lane[:, 1], ls=(0, (4, 4)), color="0.75", lw=0.8)
                for edge in _lane_edges(np.asarray(lane, dtype=float), float(w)):
                    ax.plot(edge[:, 0], edge[:, 1], color="0.55", lw=0.6)
        tracks, levels = frame["tracks"], frame["levels"]
        if levels is not None:  # two semantic dims [K, 2]: coloured by the first (velocity)
            levels = np.asarray(levels).reshape(len(levels), -1)[:, 0]
        for veh in tracks:  # [K, 12, 2]
            for j, tr in enumerate(veh):
                colour = self.cmap(levels[j]) if levels is not None else MODE_COLOUR.get(frame["mode"], "k")
                ax.plot(tr[:, 0], tr[:, 1], color=colour, lw=1.0, alpha=0.8)
        ids, mask = np.asarray(obs["others_id"]), np.asarray(obs["others_mask"])
        for i in np.flatnonzero((ids >= 0) & (mask[:, -1] > 0)):
            x, y = obs["others_hist"][i, -1]
            ln, wd = obs["others_size"][i]
            ax.add_patch(Polygon(box_corners(x, y, obs["others_heading"][i, -1], ln, wd), closed=True, fc="0.35", ec="k", lw=0.5))
        states = np.asarray(frame["plan"].states)
        ax.plot(states[:, 0], states[:, 1], color="tab:red", lw=1.8, label="ego plan")
        ax.add_patch(Polygon(box_corners(ex, ey, eyaw, elen, ewid), closed=True, fc="tab:red", ec="k", lw=0.6))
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
        images = [Image.fromarray(f).convert("P", palette=Image.ADAPTIVE) for f in self.frames]
        atomic.write_with(self.path, lambda tmp: images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 * self.frame_dt), loop=0))
        return self.path


