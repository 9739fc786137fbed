"""GifRecorder: an observer of the closed loop that draws each new plan and writes an animated GIF.

Each frame (one per MPC solve) shows, in metres, the road around the ego (the y-range
follows the lanes in view), the surrounding vehicles (grey), the ego (black) and its plan (dashed)
(the MPC's predicted states), and every vehicle's predicted futures as the planner received
them. In the modes with latent levels (controlled, inferred) each level has its own colour,
from slow (dark blue) to fast (dark red), with a dot every 2 s so that levels along the
same lane stay apart; the futures of the other modes are one colour. A legend names
every element. It reads the agent's ``last_frame``
(:class:`benchmarks.engine.mpc_agent.PredictionMPCAgent`); an agent without one records nothing.
:meth:`GifRecorder.save_frame` writes one frame as a PNG (a still for a page).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Polygon  # noqa: E402

from common import atomic  # noqa: E402
from common.geometry import box_corners  # noqa: E402
from common.modes import Mode  # noqa: E402

VIEW_BEHIND, VIEW_AHEAD, VIEW_SIDE = 20.0, 100.0, 25.0  # m shown around the ego (VIEW_SIDE: no lane in view)
ROAD_MARGIN = 3.0  # m shown beyond the outermost lane edge
LEVEL_CMAP = "turbo"  # latent levels by rank: low (slow) dark blue -> high (fast) dark red
LEVEL_SPAN = (0.08, 0.92)  # the part of LEVEL_CMAP used (its ends are the darkest, its middle still strong)
EGO_COLOUR = "black"
DOT_EVERY = 4  # a dot every 4 future steps (2 s): levels that share a lane part where their dots do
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
        self.fig, self.ax = plt.subplots(figsize=(10, 3.0), dpi=110)
        self.cmap = plt.get_cmap(LEVEL_CMAP)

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
        handles = []
        if levels is not None:  # two semantic dims [K, 2]: coloured by the first (velocity)
            levels = np.asarray(levels).reshape(len(levels), -1)[:, 0]
            # by rank, so that K levels get K distinct colours however close their values are
            rank = np.argsort(np.argsort(levels))
            lo, hi = LEVEL_SPAN
            colours = [self.cmap(lo + (hi - lo) * r / max(len(levels) - 1, 1)) for r in rank]
            for j in np.argsort(levels):
                handles.append(Line2D([], [], color=colours[j], lw=1.5, marker="o", ms=3,
                                      label=f"future, z = {levels[j]:.2f}"))
        else:
            colours = [MODE_COLOUR.get(frame["mode"], "tab:blue")] * (len(tracks[0]) if len(tracks) else 0)
            handles.append(Line2D([], [], color=colours[0] if colours else "tab:blue", lw=1.5, marker="o", ms=3,
                                  label=f"predicted futures ({frame['mode']})"))
        for veh in tracks:  # [K, 12, 2]
            for j, tr in enumerate(veh):
                ax.plot(tr[:, 0], tr[:, 1], color=colours[j], lw=1.2, alpha=0.9)
                ax.plot(tr[DOT_EVERY - 1::DOT_EVERY, 0], tr[DOT_EVERY - 1::DOT_EVERY, 1], "o", color=colours[j], ms=3)
        ids, mask = np.asarray(obs["others_id"]), np.asarray(obs["others_mask"])
        for i in np.flatnonzero((ids >= 0) & (mask[:, -1] > 0)):
            x, y = obs["others_hist"][i, -1]
            ln, wd = obs["others_size"][i]
            ax.add_patch(Polygon(box_corners(x, y, obs["others_heading"][i, -1], ln, wd), closed=True, fc="0.45",
                                 ec="k", lw=0.5))
        states = np.asarray(frame["plan"].states)
        ax.plot(states[:, 0], states[:, 1], color=EGO_COLOUR, lw=2.2, ls="--")
        ax.add_patch(Polygon(box_corners(ex, ey, eyaw, elen, ewid), closed=True, fc=EGO_COLOUR, ec="k", lw=0.6))
        handles = [Patch(fc=EGO_COLOUR, ec="k", label="ego"),
                   Line2D([], [], color=EGO_COLOUR, lw=2, ls="--", label="ego plan (MPC)"),
                   Patch(fc="0.45", ec="k", label="other vehicles")] + handles
        c, s = np.cos(eyaw), np.sin(eyaw)
        cx, cy = ex + c * (VIEW_AHEAD - VIEW_BEHIND) / 2, ey + s * (VIEW_AHEAD - VIEW_BEHIND) / 2
        half = (VIEW_AHEAD + VIEW_BEHIND) / 2
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(*self._y_range(obs, cx - half, cx + half, cy))
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.set_title(f"{self.title}   t = {frame['time']:.1f} s   ego v = {ev:.1f} m/s   "
                     f"(futures: 6 s, a dot every 2 s)", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        self.fig.tight_layout()
        self.fig.canvas.draw()
        self.frames.append(np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy())

    @staticmethod
    def _y_range(obs: dict, x_lo: float, x_hi: float, cy: float) -> tuple[float, float]:
        """The lateral extent of the lanes in the x-window, plus ROAD_MARGIN (±VIEW_SIDE with none)."""
        ys = []
        for lane, w, ok in zip(obs["lanes"], obs["lane_widths"], obs["lane_mask"]):
            if not ok:
                continue
            for edge in _lane_edges(np.asarray(lane, dtype=float), float(w)):
                inside = (edge[:, 0] >= x_lo) & (edge[:, 0] <= x_hi)
                ys.extend(edge[inside, 1].tolist())
        if not ys:
            return cy - VIEW_SIDE, cy + VIEW_SIDE
        return min(ys) - ROAD_MARGIN, max(ys) + ROAD_MARGIN

    def save_frame(self, index: int, path: str | Path) -> Path:
        """Write frame ``index`` (negative: from the end) as a PNG, atomically."""
        from PIL import Image

        image = Image.fromarray(self.frames[index])
        atomic.write_with(Path(path), lambda tmp: image.save(tmp, format="PNG"))
        return Path(path)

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


