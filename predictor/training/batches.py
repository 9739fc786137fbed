"""The batches of training: a split's windows, shuffled batches of similar agent counts, loaders.

:func:`open_dataset` reads a split (InputError without it), :class:`BucketBatchSampler` gives
every DDP rank an equal share of shuffled windows batched by size, :func:`make_loader` and
:func:`to_device` feed them to the model.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from torch.utils.data import DataLoader, Sampler, Subset

from common.errors import InputError
from predictor.config import Config


def to_device(batch: dict, device: str) -> dict:
    """The batch's tensors on ``device`` (the rest as they are)."""
    return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}


def open_dataset(cfg: Config, split: str, limit: int, scenes=None):
    """The split's windows (its first ``limit`` when > 0, of ``scenes`` when given); InputError without the split."""
    from predictor.data import TrajectoryDataset

    d = cfg.data
    root = Path(d.root)
    if not (root / "label" / split).is_dir():
        raise InputError(f"--data {root}: no label/{split} folder")

    def make(names):
        return TrajectoryDataset(root, split, map_patch=d.map_patch, map_extent=d.map_extent,
                                 use_map=d.use_map, max_agents=d.max_agents, scenes=names)

    ds = None
    if limit and scenes is None:  # a few windows: read only the first scenes (~20 windows each)
        from predictor.data import scene_files

        names = [f.stem for f in scene_files(root, split)]
        if limit // 8 + 1 < len(names):
            ds = make(names[: limit // 8 + 1])
            ds = ds if len(ds) >= limit else None
    if ds is None:
        ds = make(scenes)
    if limit and limit < len(ds):
        ds = Subset(ds, range(limit))
    return ds


def window_sizes(ds) -> list[int]:
    """Agents per window of a TrajectoryDataset (or a Subset of one)."""
    if isinstance(ds, Subset):
        inner = window_sizes(ds.dataset)
        return [inner[i] for i in ds.indices]
    cols = getattr(ds, "_cols", None)
    if cols is not None:
        return [len(c) for c in cols]
    return [len(ds[i]["agent_id"]) for i in range(len(ds))]


class BucketBatchSampler(Sampler):
    """Shuffled batches of windows with similar agent counts: padding agents is wasted attention.

    Per epoch: a permutation from (seed, epoch), this rank's equal share of it (DDP needs the
    same number of steps on every rank), sorted by size within chunks of ``chunk`` batches,
    cut into batches, and the batch order shuffled again.
    """

    def __init__(self, sizes: list[int], batch_size: int, seed: int, rank: int = 0, world: int = 1,
                 chunk: int = 50):
        self.sizes = torch.as_tensor(sizes)
        self.batch_size, self.seed, self.rank, self.world, self.chunk = batch_size, seed, rank, world, chunk
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _share(self) -> int:
        return math.ceil(len(self.sizes) / self.world)

    def __len__(self) -> int:
        return math.ceil(self._share() / self.batch_size)

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
        n = len(self.sizes)
        perm = torch.randperm(n, generator=g)
        total = self._share() * self.world
        perm = torch.cat([perm, perm[: total - n]])[self.rank::self.world]  # equal shares
        batches = []
        span = self.chunk * self.batch_size
        for i in range(0, len(perm), span):
            part = perm[i:i + span]
            part = part[torch.argsort(self.sizes[part], stable=True)]
            batches += [part[j:j + self.batch_size].tolist() for j in range(0, len(part), self.batch_size)]
        for k in torch.randperm(len(batches), generator=g).tolist():
            yield batches[k]


def make_loader(ds, batch_size: int, sampler=None) -> DataLoader:
    """A DataLoader over ``ds``: batches from a :class:`BucketBatchSampler`, else in order."""
    from predictor.data import collate_windows

    if isinstance(sampler, BucketBatchSampler):
        return DataLoader(ds, batch_sampler=sampler, num_workers=0, collate_fn=collate_windows)
    return DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=0,
                      collate_fn=collate_windows, drop_last=False)

