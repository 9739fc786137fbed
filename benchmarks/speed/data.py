"""Data-loading throughput: windows/s of a DataLoader over a split.

``python -m benchmarks.speed data [--data DIR] [--split train] [--batch 32] [--workers 0]``
prints one JSON row: construction time (parse + map patches), and the median over
``--repeats`` epochs of windows/s for the DataLoader with ``collate_windows`` next to
the baseline measured in the same run, bare ``dataset[i]`` without collating.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from predictor.data.dataset import TrajectoryDataset, collate_windows

DEFAULT_DATA = Path(os.environ.get("PREFCVAE_DATA", Path(__file__).resolve().parents[2] / "shared" / "data" / "nuscenes_pred"))


def loader_throughput(data_root, split: str = "train", *, batch_size: int = 32, num_workers: int = 0,
                      repeats: int = 3, use_map: bool = True) -> dict:
    """One result row (windows/s medians over ``repeats`` shuffled epochs)."""
    start = time.perf_counter()
    ds = TrajectoryDataset(data_root, split, use_map=use_map)
    build_s = time.perf_counter() - start
    loader = DataLoader(ds, batch_size=batch_size, shuffle=True, num_workers=num_workers,
                        collate_fn=collate_windows)
    loader_rates, item_rates = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        n = sum(len(batch["scene"]) for batch in loader)
        loader_rates.append(n / (time.perf_counter() - start))
        start = time.perf_counter()
        for i in range(len(ds)):
            ds[i]
        item_rates.append(len(ds) / (time.perf_counter() - start))
    return {"target": "data_loader", "split": split, "windows": len(ds), "agent_windows": ds.agent_window_count(),
            "batch_size": batch_size, "num_workers": num_workers, "use_map": use_map, "repeats": repeats,
            "build_s": round(build_s, 2),
            "loader_windows_per_s_median": round(statistics.median(loader_rates), 1),
            "getitem_windows_per_s_median": round(statistics.median(item_rates), 1)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default=str(DEFAULT_DATA), help="data root with label/<split>/")
    p.add_argument("--split", default="train")
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--no-map", action="store_true")


def run(args) -> list[dict]:
    torch.set_num_threads(1)
    row = loader_throughput(args.data, args.split, batch_size=args.batch, num_workers=args.workers,
                            repeats=args.repeats, use_map=not args.no_map)
    print(json.dumps(row))
    return [row]
