"""Valid starts: at t = 0 nobody overlaps the ego, sits inside its safe gap, or closes on it in under 2 s.

After the warm-up, :func:`unsafe_at_start` names every vehicle that

* overlaps the ego's box (anywhere), or
* shares the ego's lateral corridor (half the widths plus ``CORRIDOR_MARGIN``), ahead or behind, with
  a gap (bumper to bumper) below the time headway of its driver's style at the faster of the two
  speeds plus the style's minimum gap, or a time to collision with the ego below ``MIN_TTC``.

The env removes them (``DrivingEnv._remove``): the ego starts in a real gap. What is left to
chance is the traffic's own behaviour afterwards.
"""

from __future__ import annotations

import numpy as np

from common.geometry import rect_overlap
from sim.geometry import relative_to_ego
from sim.styles import driver_params

MIN_TTC = 2.0  # s
CORRIDOR_MARGIN = 0.5  # m added to half the two widths


def unsafe_at_start(ego: np.ndarray, ids: np.ndarray, states: np.ndarray, styles: dict[int, float]) -> list[int]:
    """Ids of the vehicles that make the start unsafe (see the module docstring).

    ``ego`` [6] and ``states`` [N, 6] = x, y, yaw, speed, length, width; ``styles``: id -> aggressiveness.
    """
    if len(ids) == 0:
        return []
    overlap = rect_overlap(ego[[0, 1, 2, 4, 5]], states[:, [0, 1, 2, 4, 5]])
    _, _, v_lon, corridor, gap, closing = relative_to_ego(ego, states, CORRIDOR_MARGIN)
    out = []
    for i, vid in enumerate(ids.tolist()):
        if overlap[i]:
            out.append(vid)
            continue
        if not corridor[i]:
            continue
        p = driver_params(styles.get(vid, 0.5))
        safe_gap = p.time_headway * max(ego[3], v_lon[i], 0.0) + p.min_gap
        ttc = gap[i] / closing[i] if closing[i] > 1e-6 else np.inf
        if gap[i] < safe_gap or ttc < MIN_TTC:
            out.append(vid)
    return out
