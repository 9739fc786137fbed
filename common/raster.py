"""Map rasters in memory (:class:`MapRaster`), and lanes drawn as one.

:class:`MapRaster` is the predictor's map (``predictor.data.maps`` reads and writes it as PNG +
meta text, and cuts the agents' patches from it). :func:`lane_layers` draws lanes into its
layers, in one function so that the map a model was fine-tuned on (``prefcvae data highway|sumo``) and
the map it sees in the loop are drawn the same way. Layers, channel-first, in the predictor's
in-memory order (``predictor.data.maps.CHANNELS``): drivable (the lane surfaces), road divider
(empty: the scenarios have no opposing-direction medians), lane divider (each lane's two edges,
one pixel wide). Pixel ``[row, col]`` covers world ``x = x_min + row / ppm``,
``y = y_min + col / ppm`` (x indexes rows, y columns), as in the shared nuScenes rasters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

PPM = 3.0  # pixels per metre of the shared nuScenes rasters
MARGIN = 20.0  # m: lane points this far outside the box are still drawn (a line's width reaches in)


@dataclass
class MapRaster:
    """A scene's map layers, channel-first in CHANNELS order, in [0, 1] (uint8 /255 or float)."""

    layers: np.ndarray  # [3, rows, cols] uint8 (0/255) or float32 in [0, 1]
    x_min: float
    y_min: float
    ppm: float          # pixels per metre

    def scale(self) -> float:
        """Divisor that maps the layer values to [0, 1]."""
        return 255.0 if self.layers.dtype == np.uint8 else 1.0

    def cropped(self, x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> MapRaster:
        """The part of the raster covering world box [x_lo, x_hi] x [y_lo, y_hi] (pixels kept whole)."""
        _, h, w = self.layers.shape
        r0 = int(np.clip(np.floor((x_lo - self.x_min) * self.ppm), 0, h))
        r1 = int(np.clip(np.ceil((x_hi - self.x_min) * self.ppm), r0, h))
        c0 = int(np.clip(np.floor((y_lo - self.y_min) * self.ppm), 0, w))
        c1 = int(np.clip(np.ceil((y_hi - self.y_min) * self.ppm), c0, w))
        return MapRaster(self.layers[:, r0:r1, c0:c1], self.x_min + r0 / self.ppm, self.y_min + c0 / self.ppm,
                         self.ppm)

    def pooled(self, factor: int) -> MapRaster:
        """Box-average over factor x factor pixels (same origin, ppm / factor), float32 in [0, 1]."""
        layers = self.layers.astype(np.float32) / self.scale()
        if factor <= 1:
            return MapRaster(layers, self.x_min, self.y_min, self.ppm)
        c, h, w = layers.shape
        hp, wp = -(-h // factor) * factor, -(-w // factor) * factor
        padded = np.zeros((c, hp, wp), np.float32)
        padded[:, :h, :w] = layers
        out = np.zeros((c, hp // factor, wp // factor), np.float32)
        for i in range(factor):  # strided sums: much faster than a multi-axis mean over a reshape
            for j in range(factor):
                out += padded[:, i::factor, j::factor]
        out /= factor * factor
        return MapRaster(out, self.x_min, self.y_min, self.ppm / factor)


def lane_map(centrelines, widths, lo, hi, ppm: float = PPM) -> MapRaster:
    """A :class:`MapRaster` of the lanes over the world box [lo, hi] (see :func:`lane_layers`)."""
    return MapRaster(lane_layers(centrelines, widths, lo, hi, ppm), float(lo[0]), float(lo[1]), float(ppm))


def lane_layers(centrelines, widths, lo, hi, ppm: float = PPM) -> np.ndarray:
    """uint8 [3, rows, cols] (0/255) of the lanes over the world box [lo, hi] (each [2]: x, y).

    ``centrelines``: one float [P, 2] polyline per lane (world metres, in driving order);
    ``widths``: the lanes' widths (m). Lanes with fewer than two points inside the box (plus
    ``MARGIN``) are skipped.
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    rows, cols = (np.ceil((hi - lo) * ppm).astype(int) + 1).tolist()
    drivable = Image.new("L", (cols, rows), 0)  # PIL size is (width = columns, height = rows)
    divider = Image.new("L", (cols, rows), 0)
    dd, dv = ImageDraw.Draw(drivable), ImageDraw.Draw(divider)

    def uv(points):  # world -> PIL (column, row)
        return [(float((y - lo[1]) * ppm), float((x - lo[0]) * ppm)) for x, y in points]

    for pts, width in zip(centrelines, widths):
        pts = np.asarray(pts, np.float64)
        pts = pts[np.all((pts >= lo - MARGIN) & (pts <= hi + MARGIN), axis=1)]
        if len(pts) < 2:
            continue
        dd.line(uv(pts), fill=255, width=max(int(round(float(width) * ppm)), 1))
        tangent = np.gradient(pts, axis=0)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1) / np.maximum(
            np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
        for side in (-1.0, 1.0):
            dv.line(uv(pts + side * float(width) / 2 * normal), fill=255, width=1)
    return np.stack([np.asarray(drivable), np.zeros((rows, cols), np.uint8), np.asarray(divider)])
