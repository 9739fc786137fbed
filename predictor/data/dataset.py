"""The torch Dataset of prediction windows and the collate that builds a batch.

Folder layout (the shared data's, and what the converter writes)::

    <data_root>/label/<split>/scene-XXXX.txt   one label file per scene (``common/labels.py``)
    <data_root>/map_0.1/scene-XXXX.png          map raster + meta_scene-XXXX.txt (maps.py)

Every scene is parsed once, at construction. With ``use_map=True`` every scene must
have a map (else InputError naming the missing file); its raster is read once, the
patches of all agents at all window frames are computed vectorised and kept as uint8
(3 KB per agent-window at P = 32), and the raster is dropped. ``__getitem__`` then only
slices arrays. Windows are defined in ``windows.py``; the batch layout in ``batch.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset
from tqdm import tqdm

from common.errors import InputError
from common.labels import read_label_file
from predictor.data.batch import TENSOR_KEYS
from predictor.data.maps import (
    DEFAULT_AHEAD,
    DEFAULT_EXTENT,
    DEFAULT_PATCH,
    map_patches,
    map_paths,
    pool_factor,
    read_map,
)
from predictor.data.windows import SceneTracks, build_window, window_agents

LABEL_DIR = "label"
KNOWN_SPLITS = ("train", "val", "test")
_PATCH_CHUNK = 256  # agents per vectorised patch call: bounds the temporary memory


def _label_root(data_root: str | os.PathLike) -> Path:
    root = Path(data_root)
    if not root.is_dir():
        raise InputError(f"{root}: data folder not found")
    if not (root / LABEL_DIR).is_dir():
        raise InputError(f"{root}: no '{LABEL_DIR}/' folder (expected {root}/{LABEL_DIR}/<split>/scene-*.txt)")
    return root / LABEL_DIR


def splits(data_root: str | os.PathLike) -> list[str]:
    """Split folders under ``<data_root>/label`` that hold scene files (train, val, test first)."""
    found = [p.name for p in _label_root(data_root).iterdir() if p.is_dir() and any(p.glob("*.txt"))]
    return sorted(found, key=lambda s: (KNOWN_SPLITS.index(s) if s in KNOWN_SPLITS else len(KNOWN_SPLITS), s))


def scene_files(data_root: str | os.PathLike, split: str, scenes=None) -> list[Path]:
    """Label files of a split, sorted by scene name, optionally restricted to ``scenes``."""
    folder = _label_root(data_root) / split
    if not folder.is_dir():
        raise InputError(f"{folder}: split folder not found (splits present: {', '.join(splits(data_root)) or 'none'})")
    files = sorted(folder.glob("*.txt"))
    if scenes is not None:
        by_name = {f.stem: f for f in files}
        missing = [s for s in scenes if s not in by_name]
        if missing:
            raise InputError(f"{folder}: scene(s) not found: {', '.join(missing[:5])}")
        files = [by_name[s] for s in sorted(set(scenes))]
    if not files:
        raise InputError(f"{folder}: no scene files (*.txt)")
    return files


def load_scene(path: str | os.PathLike) -> SceneTracks:
    """Parse one label file into dense tracks named after the file (``scene-0103``)."""
    path = Path(path)
    return SceneTracks.from_table(path.stem, read_label_file(path))


class TrajectoryDataset(Dataset):
    """Prediction windows of one split; item = one window as numpy arrays (see collate_windows)."""

    def __init__(self, data_root, split: str, *, map_patch: int = DEFAULT_PATCH,
                 map_extent: float = DEFAULT_EXTENT, use_map: bool = True, scenes=None,
                 max_agents: int | None = None, map_ahead: float = DEFAULT_AHEAD):
        self.data_root, self.split = Path(data_root), split
        self.map_patch, self.map_extent, self.map_ahead = map_patch, map_extent, map_ahead
        self.use_map, self.max_agents = use_map, max_agents
        files = scene_files(data_root, split, scenes)
        self.tracks: list[SceneTracks] = []
        self.windows: list[tuple[int, int]] = []       # (scene index, row t into tracks.frames)
        self._cols: list[np.ndarray] = []              # agent columns of each window
        self._patches: list[np.ndarray | None] = []    # per scene uint8 [R, 3, P, P]
        self._patch_row: list[np.ndarray | None] = []  # per scene int64 [T, A] -> row in patches (-1)
        for f in tqdm(files, desc=f"loading {split}", unit="scene", disable=None, leave=False):
            self._add_scene(load_scene(f))

    def _add_scene(self, tracks: SceneTracks) -> None:
        s = len(self.tracks)
        self.tracks.append(tracks)
        needed = np.zeros_like(tracks.present)
        for t in tracks.window_frames():
            cols = window_agents(tracks, int(t), self.max_agents)
            self.windows.append((s, int(t)))
            self._cols.append(cols)
            needed[t, cols] = True
        if not self.use_map:
            self._patches.append(None)
            self._patch_row.append(None)
            return
        t_idx, a_idx = np.nonzero(needed)
        if not len(t_idx):  # no window: only insist that the map exists, skip decoding it
            for path in map_paths(self.data_root, tracks.name):
                if not path.is_file():
                    raise InputError(f"{path}: map file missing for {tracks.name} (use_map=False to train "
                                     "without maps)")
            self._patches.append(np.zeros((0, 3, self.map_patch, self.map_patch), np.uint8))
            self._patch_row.append(np.full(needed.shape, -1, np.int64))
            return
        raster = read_map(self.data_root, tracks.name)  # InputError naming the file when missing
        xy, reach = tracks.xy[t_idx, a_idx], self.map_extent * 1.5
        # only the part any patch can reach: pooling the whole raster is the slow step
        raster = raster.cropped(xy[:, 0].min() - reach, xy[:, 0].max() + reach,
                                xy[:, 1].min() - reach, xy[:, 1].max() + reach)
        raster = raster.pooled(pool_factor(raster, self.map_patch, self.map_extent))
        rows = np.full(needed.shape, -1, np.int64)
        rows[t_idx, a_idx] = np.arange(len(t_idx))
        patches = np.zeros((len(t_idx), 3, self.map_patch, self.map_patch), np.uint8)
        for i in range(0, len(t_idx), _PATCH_CHUNK):
            tt, aa = t_idx[i:i + _PATCH_CHUNK], a_idx[i:i + _PATCH_CHUNK]
            p = map_patches(raster, tracks.xy[tt, aa], tracks.yaw[tt, aa], self.map_patch,
                            self.map_extent, self.map_ahead)
            patches[i:i + len(tt)] = np.round(p * 255)
        self._patches.append(patches)
        self._patch_row.append(rows)

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, index: int) -> dict:
        s, t = self.windows[index]
        tracks, cols = self.tracks[s], self._cols[index]
        window = build_window(tracks, t, cols)
        if self.use_map:
            rows = self._patch_row[s][t, cols]
            window["map"] = self._patches[s][rows].astype(np.float32) / 255.0   # [N, 3, P, P]
        else:
            window["map"] = np.zeros((len(cols), 3, self.map_patch, self.map_patch), np.float32)
        window["has_map"] = self.use_map
        return window

    def window_key(self, index: int) -> tuple[str, int]:
        """(scene name, current frame index) of a window."""
        s, t = self.windows[index]
        return self.tracks[s].name, int(self.tracks[s].frames[t])

    def agent_window_count(self) -> int:
        """Agents summed over all windows (evaluated or not)."""
        return int(sum(len(c) for c in self._cols))


_PAD = {"agent_id": -1}


def collate_windows(windows: list[dict]) -> dict:
    """Stack windows into one batch dict exactly per ``predictor/data/batch.py`` (padding + masks)."""
    if not windows:
        raise ValueError("collate_windows needs at least one window")
    b = len(windows)
    n = max(1, max(len(w["agent_id"]) for w in windows))
    out = {}
    per_agent = [k for k in windows[0] if k not in ("frame", "scene", "has_map")]
    for key in per_agent:
        first = np.asarray(windows[0][key])
        arr = np.full((b, n) + first.shape[1:], _PAD.get(key, 0), dtype=first.dtype)
        for i, w in enumerate(windows):
            arr[i, : len(w[key])] = w[key]
        out[key] = torch.from_numpy(arr)
    out["category"] = out["category"].long()
    out["agent_id"] = out["agent_id"].long()
    agent_mask = np.zeros((b, n), bool)
    for i, w in enumerate(windows):
        agent_mask[i, : len(w["agent_id"])] = True
    out["agent_mask"] = torch.from_numpy(agent_mask)
    out["has_map"] = torch.tensor([bool(w["has_map"]) for w in windows])
    out["frame"] = torch.tensor([int(w["frame"]) for w in windows], dtype=torch.int64)
    out["scene"] = [str(w["scene"]) for w in windows]
    missing = set(TENSOR_KEYS) - set(out)
    assert not missing, f"collate_windows lost keys {missing}"
    return out
