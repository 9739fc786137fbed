"""Top-down rgb_array rendering (PIL), the same for both backends.

The view is world-aligned (+x right, +y up) and centred on the ego; ``span`` metres fit the
image width. ``overlays`` draw extra world-frame polylines (a plan, predicted futures):
a list of ``(points [N, 2], (r, g, b))`` or ``(points, (r, g, b), width_px)``.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from common.geometry import box_corners
from sim.geometry import Lane

ROAD, LINE, OTHER, EGO, GRASS = (90, 90, 90), (235, 235, 235), (60, 110, 220), (220, 50, 50), (40, 110, 50)


def _box(state) -> np.ndarray:
    """Box corners [4, 2] of a vehicle state x, y, yaw, speed, length, width."""
    x, y, yaw, _, length, width = np.asarray(state, np.float64)[:6]
    return box_corners(x, y, yaw, length, width)


def render_topdown(lanes: list[Lane], ego: np.ndarray, others: np.ndarray, size=(600, 300),
                   span: float = 100.0, overlays=()) -> np.ndarray:
    """uint8 [H, W, 3] picture of the lanes, the others (blue) and the ego (red)."""
    w, h = int(size[0]), int(size[1])
    scale = w / span
    centre = np.asarray(ego[:2], np.float64)

    def px(points: np.ndarray) -> list[tuple[float, float]]:
        p = (np.asarray(points, np.float64).reshape(-1, 2) - centre) * scale
        return [(float(u + w / 2), float(h / 2 - v)) for u, v in p]

    img = Image.new("RGB", (w, h), GRASS)
    draw = ImageDraw.Draw(img)
    reach = span  # draw each lane within this distance of its point nearest the ego
    bands = []
    for lane in lanes:
        s, lat, _ = lane.project(centre)
        s_grid = np.arange(max(s - reach, 0.0), min(s + reach, lane.length) + 1e-9, 2.0)
        if abs(lat) < reach and len(s_grid) >= 2:
            bands.append((px(lane.sample(s_grid)), lane.width))
    for pts, width in bands:
        draw.line(pts, fill=ROAD, width=max(int(width * scale), 1))
    for pts, _ in bands:
        draw.line(pts, fill=LINE, width=1)
    for state in others:
        draw.polygon(px(_box(state)), fill=OTHER, outline=(0, 0, 0))
    draw.polygon(px(_box(ego)), fill=EGO, outline=(0, 0, 0))
    for item in overlays:
        points, colour = item[0], item[1]
        width = item[2] if len(item) > 2 else 2
        if len(points) >= 2:
            draw.line(px(points), fill=tuple(int(c) for c in colour), width=int(width))
    return np.asarray(img, dtype=np.uint8)
