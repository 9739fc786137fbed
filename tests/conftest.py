"""Shared fixtures: the real nuScenes trajectories in ../shared/data/nuscenes_pred."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("PREFCVAE_DATA", REPO.parent / "shared" / "data" / "nuscenes_pred"))

# the suite builds many small planners: compiling each (planner.compiled) would cost a minute apiece;
# tests/test_planner_compiled.py turns it back on for its own small planner
os.environ.setdefault("PREFCVAE_JIT", "0")
torch.set_num_threads(1)  # tests share 2 cores; keeps timings and results stable


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Root of the shared nuScenes label folders; skips (with the reason) when absent."""
    if not (SHARED_DATA / "label").is_dir():
        pytest.skip(f"shared nuScenes data not found at {SHARED_DATA} (set PREFCVAE_DATA)")
    return SHARED_DATA
