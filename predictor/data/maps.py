"""Scene map rasters (PNG + meta text) and agent-centred, heading-aligned map patches.

On disk (``<data_root>/map_0.1/``), as AgentFormer's nuScenes preprocessing writes them:

- ``scene-XXXX.png``: 3-channel uint8 raster, 255 = layer present. The array read by
  PIL has shape [rows, cols, 3] with ``row = (x - x_min) * ppm`` and
  ``col = (y - y_min) * ppm`` (x indexes rows, y indexes columns). The file was written
  BGR-style, so the RGB-read channels are (lane divider, road divider, drivable area).
- ``meta_scene-XXXX.txt``: three numbers, one per line: x_min, y_min (world metres of
  the raster's origin) and pixels per metre (3 in the shared data).

In memory a :class:`MapRaster` holds the layers channel-first in :data:`CHANNELS` order
(drivable, road divider, lane divider). :func:`write_map` writes the on-disk convention
back, so a converter or recorder that goes through it matches the shared data.

Patches (:func:`map_patches`): ``[A, 3, P, P]`` float32 in [0, 1]. The agent faces
**up**: row 0 is the far edge ahead of the agent, rows run backwards; column 0 is the
agent's left edge, columns run to its right. A patch covers ``extent`` metres square,
``ahead`` of it in front of the agent (default 30 m ahead, 10 m behind, 20 m either
side). Patch pixel (r, q) samples the agent-frame point
``forward = ahead - (r + 0.5) * res``, ``left = extent / 2 - (q + 0.5) * res`` with
``res = extent / P``, bilinearly (``torch.nn.functional.grid_sample``), from the raster box-averaged to about ``res`` so thin
dividers are not lost between samples. Outside the raster is 0.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from common import atomic
from common.errors import InputError
from common.raster import MapRaster

MAP_DIR = "map_0.1"
CHANNELS = ("drivable", "road_divider", "lane_divider")
FILE_CHANNELS = (2, 1, 0)  # for each of CHANNELS, its channel in the RGB-read PNG array
DEFAULT_PATCH = 32
DEFAULT_EXTENT = 40.0  # m
DEFAULT_AHEAD = 0.75   # fraction of the extent in front of the agent
__all__ = ["MapRaster"]  # defined in common.raster (the simulators draw lanes into one too)


def map_paths(data_root: str | os.PathLike, scene: str) -> tuple[Path, Path]:
    """(png, meta) paths of a scene's map under a data root."""
    folder = Path(data_root) / MAP_DIR
    return folder / f"{scene}.png", folder / f"meta_{scene}.txt"


def has_map(data_root: str | os.PathLike, scene: str) -> bool:
    """Both files of the scene's map exist."""
    png, meta = map_paths(data_root, scene)
    return png.is_file() and meta.is_file()


def _read_meta(path: Path) -> tuple[float, float, float]:
    lines = [(i, s.strip()) for i, s in enumerate(path.read_text().splitlines(), start=1) if s.strip()]
    if len(lines) != 3:
        raise InputError(f"{path}: expected 3 numbers (x_min, y_min, pixels per metre), got {len(lines)} lines")
    values = []
    for (i, s), name in zip(lines, ("x_min", "y_min", "pixels per metre")):
        try:
            v = float(s)
        except ValueError:
            raise InputError(f"{path}:{i}: {name} is not a number: {s!r}") from None
        if not np.isfinite(v) or (name == "pixels per metre" and v <= 0):
            raise InputError(f"{path}:{i}: bad {name}: {s!r}")
        values.append(v)
    return values[0], values[1], values[2]


def read_map(data_root: str | os.PathLike, scene: str) -> MapRaster:
    """Read a scene's map raster; InputError naming the missing or malformed file."""
    png, meta = map_paths(data_root, scene)
    for p in (png, meta):
        if not p.is_file():
            raise InputError(f"{p}: map file missing for {scene} (use_map=False to train without maps)")
    x_min, y_min, ppm = _read_meta(meta)
    try:
        with Image.open(png) as im:
            img = np.asarray(im if im.mode == "RGB" else im.convert("RGB"))
    except OSError as exc:
        raise InputError(f"{png}: cannot read map image ({exc})") from None
    layers = np.ascontiguousarray(img[:, :, list(FILE_CHANNELS)].transpose(2, 0, 1))  # [3, rows, cols]
    return MapRaster(layers, x_min, y_min, ppm)


def write_map(data_root: str | os.PathLike, scene: str, raster: MapRaster) -> None:
    """Write a raster in the on-disk convention (PNG + meta), atomically."""
    png, meta = map_paths(data_root, scene)
    layers = np.clip(raster.layers.astype(np.float32) / raster.scale(), 0, 1)
    img = np.zeros(layers.shape[1:] + (3,), np.uint8)
    for c, file_c in enumerate(FILE_CHANNELS):
        img[:, :, file_c] = np.round(layers[c] * 255).astype(np.uint8)
    atomic.write_with(png, lambda tmp: Image.fromarray(img, "RGB").save(tmp, format="PNG"))
    atomic.write_text(meta, f"{raster.x_min:.2f}\n{raster.y_min:.2f}\n{raster.ppm:.2f}\n")


def patch_offsets(size: int = DEFAULT_PATCH, extent: float = DEFAULT_EXTENT,
                  ahead: float = DEFAULT_AHEAD) -> np.ndarray:
    """Agent-frame (forward, left) of every patch pixel centre, float64 [P, P, 2]."""
    res = extent / size
    centres = (np.arange(size) + 0.5) * res
    forward = ahead * extent - centres            # row r
    left = extent / 2 - centres                   # column q
    f, lft = np.meshgrid(forward, left, indexing="ij")
    return np.stack([f, lft], axis=-1)


def pool_factor(raster: MapRaster, size: int = DEFAULT_PATCH, extent: float = DEFAULT_EXTENT) -> int:
    """Box-filter factor that brings the raster close to the patch resolution (never coarser)."""
    return max(1, int(np.floor(extent / size * raster.ppm + 1e-6)))


def _bilinear(layers: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Sample [C, H, W] at fractional pixel coords u (rows), v (cols) [A, P, P]; 0 outside. -> [A, C, P, P]."""
    c, h, w = layers.shape
    a, p, q = u.shape
    # grid_sample with align_corners=False puts pixel i's centre at (i + 0.5) / size * 2 - 1
    grid = np.stack([(v + 0.5) / w * 2 - 1, (u + 0.5) / h * 2 - 1], axis=-1).astype(np.float32)
    out = F.grid_sample(torch.from_numpy(layers)[None], torch.from_numpy(grid).reshape(1, a * p, q, 2),
                        mode="bilinear", padding_mode="zeros", align_corners=False)  # [1, C, A*P, P]
    return out[0].reshape(c, a, p, q).permute(1, 0, 2, 3).numpy()


def map_patches(raster: MapRaster, centers: np.ndarray, yaws: np.ndarray, size: int = DEFAULT_PATCH,
                extent: float = DEFAULT_EXTENT, ahead: float = DEFAULT_AHEAD) -> np.ndarray:
    """Agent-centred, heading-aligned patches: centers [A, 2] world, yaws [A] -> float32 [A, 3, P, P].

    Pass a raster already :meth:`MapRaster.pooled` by :func:`pool_factor` when calling
    this repeatedly for one scene; an unpooled raster is sampled as it is.
    """
    centers = np.asarray(centers, np.float64).reshape(-1, 2)
    yaws = np.asarray(yaws, np.float64).reshape(-1)
    off = patch_offsets(size, extent, ahead)                       # [P, P, 2]
    cos, sin = np.cos(yaws)[:, None, None], np.sin(yaws)[:, None, None]
    x = centers[:, 0, None, None] + cos * off[..., 0] - sin * off[..., 1]   # [A, P, P]
    y = centers[:, 1, None, None] + sin * off[..., 0] + cos * off[..., 1]
    u = (x - raster.x_min) * raster.ppm - 0.5  # pixel i covers [i, i+1) / ppm; its centre is i + 0.5
    v = (y - raster.y_min) * raster.ppm - 0.5
    layers = np.ascontiguousarray(raster.layers, dtype=np.float32) / np.float32(raster.scale())
    return np.ascontiguousarray(_bilinear(layers, u, v), dtype=np.float32)  # [A, 3, P, P]
