"""The recorder writes label files, map rasters and style sidecars that read back."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from benchmarks.cli import main

labels = pytest.importorskip("common.labels")


def _check_root(root, n):
    files = sorted(root.glob("label/*/*.txt"))
    assert len(files) == n and {f.parent.name for f in files} == {"train", "val", "test"}
    for f in files:
        table = labels.read_label_file(f)
        frames = np.unique(table.frame)
        assert frames[0] == 0 and np.all(np.diff(frames) == 1) and len(frames) >= 4
        img = np.array(Image.open(root / "map_0.1" / f"{f.stem}.png"))
        x_min, y_min, ppm = (float(v) for v in (root / "map_0.1" / f"meta_{f.stem}.txt").read_text().split())
        xy = table.xy
        r = np.clip(((xy[:, 0] - x_min) * ppm).astype(int), 0, img.shape[0] - 1)
        c = np.clip(((xy[:, 1] - y_min) * ppm).astype(int), 0, img.shape[1] - 1)
        assert (img[r, c, 2] > 0).mean() > 0.95  # channel 2 = drivable, agents sit on it
        side = json.loads((root / "styles" / f"{f.stem}.json").read_text())
        assert side["split"] == f.parent.name
        flagged = set(table.agent[table.challenge].tolist())
        assert flagged == set(table.agent.tolist()) - {0}  # everyone but the ego is a target
        for agent in flagged:
            a = side["agents"][str(agent)]
            assert 0.0 <= a["aggressiveness"] <= 1.0 and a["label"] in ("conservative", "normal", "aggressive")


def test_record_highway_and_resume(tmp_path, capsys):
    assert main(["data", "highway", "--episodes", "3", "--out", str(tmp_path), "--duration", "4"]) == 0
    _check_root(tmp_path, 3)
    assert main(["data", "highway", "--episodes", "3", "--out", str(tmp_path), "--duration", "4"]) == 0
    assert "3 already present" in capsys.readouterr().out


def test_record_sumo(tmp_path):
    assert main(["data", "sumo", "--episodes", "3", "--out", str(tmp_path), "--duration", "3",
                 "--scenarios", "sumo-highway", "sumo-intersection"]) == 0
    _check_root(tmp_path, 3)


def test_record_bad_scenario_is_exit_2(tmp_path, capsys):
    assert main(["data", "sumo", "--episodes", "1", "--out", str(tmp_path), "--scenarios", "highway"]) == 2
    assert "not a sumo scenario" in capsys.readouterr().err
