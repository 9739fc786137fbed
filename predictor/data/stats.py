"""Scenes, windows, agents and speed percentiles per split (what `prefcvae data stats` prints).

Speeds are the finite-difference speeds between consecutive 2 Hz frames of each agent
(rows where the agent is present at both frames), in m/s. ``windows`` and
``agent-windows`` follow the window rule of ``windows.py``; ``agents`` counts unique
(scene, agent index) pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from predictor.data.dataset import TrajectoryDataset

PERCENTILES = (10, 50, 90, 99)


@dataclass
class SplitStats:
    """Counts and speeds of one split."""

    split: str
    scenes: int
    windows: int
    agent_windows: int
    agents: int
    speeds: np.ndarray  # float64 [S] m/s

    def percentiles(self) -> list[float]:
        """Speed percentiles (PERCENTILES), m/s; NaN when there are no speeds."""
        if len(self.speeds) == 0:
            return [float("nan")] * len(PERCENTILES)
        return [float(v) for v in np.percentile(self.speeds, PERCENTILES)]


def split_stats(data_root, split: str) -> SplitStats:
    """Statistics of one split (maps are not read)."""
    ds = TrajectoryDataset(data_root, split, use_map=False)
    speeds = [t.speeds() for t in ds.tracks]
    return SplitStats(split, len(ds.tracks), len(ds), ds.agent_window_count(),
                      int(sum(len(t.agents) for t in ds.tracks)),
                      np.concatenate(speeds) if speeds else np.zeros(0))


def format_table(rows: list[SplitStats]) -> str:
    """A fixed-width text table, one line per split."""
    head = ["split", "scenes", "windows", "agent-windows", "agents"] + [f"p{p} m/s" for p in PERCENTILES]
    body = [[r.split, str(r.scenes), str(r.windows), str(r.agent_windows), str(r.agents)]
            + [f"{v:.2f}" for v in r.percentiles()] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    line = lambda cells: "  ".join(c.ljust(w) if i == 0 else c.rjust(w)  # noqa: E731
                                    for i, (c, w) in enumerate(zip(cells, widths)))
    return "\n".join([line(head), line(["-" * w for w in widths])] + [line(b) for b in body])
