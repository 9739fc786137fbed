"""The data layer on the real nuScenes trajectories in ../shared/data/nuscenes_pred."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from predictor.data import CATEGORIES, TENSOR_KEYS, TrajectoryDataset, collate_windows, splits

SCENE = "scene-0234"  # the largest val scene: many agents, gaps and late arrivals


def _raw_rows(path):
    """(frame, agent) -> fields, parsed with plain Python, independent of predictor.data."""
    rows = {}
    for line in path.read_text().splitlines():
        f = line.split()
        if f:
            rows[(int(float(f[0])), int(float(f[1])))] = f
    return rows


def _raw_window_frames(rows):
    """Frames t >= first + 3 where some agent present at t has all of t+1..t+12."""
    frames = sorted({f for f, _ in rows})
    first, last = frames[0], frames[-1]
    out = []
    for t in range(first + 3, last + 1):
        agents = [a for f, a in rows if f == t]
        if any(all((t + k, a) in rows for k in range(1, 13)) for a in agents):
            out.append(t)
    return out


@pytest.fixture(scope="module")
def val(shared_data):
    return TrajectoryDataset(shared_data, "val", use_map=False)


def test_splits_and_scene_count(shared_data, val):
    assert {"train", "val"} <= set(splits(shared_data))
    assert len(val.tracks) == 185
    assert len({t.name for t in val.tracks}) == 185


def test_window_count_matches_raw_count(shared_data, val):
    rows = _raw_rows(shared_data / "label" / "val" / f"{SCENE}.txt")
    expected = _raw_window_frames(rows)
    got = [frame for scene, frame in (val.window_key(i) for i in range(len(val))) if scene == SCENE]
    assert got == expected and len(expected) > 10
    # and each window holds exactly the agents present at its frame
    for i in range(len(val)):
        scene, frame = val.window_key(i)
        if scene == SCENE:
            assert sorted(val[i]["agent_id"].tolist()) == sorted(a for f, a in rows if f == frame)


def test_readme_challenge_figures(val):
    """The shared data's README: windows with an agent flagged at t and present over t-1..t+12, 3,449, and
    agent-windows, 7,825."""
    windows = agent_windows = 0
    for tr in val.tracks:
        previous = np.zeros_like(tr.present)
        previous[1:] = tr.present[:-1]
        target = tr.challenge & tr.full & previous
        target[: 3] = False  # windows start at the 4th frame
        windows += int(target.any(axis=1).sum())
        agent_windows += int(target.sum())
    assert (windows, agent_windows) == (3449, 7825)


def test_known_row_comes_back_exactly(shared_data, val):
    rows = _raw_rows(shared_data / "label" / "val" / f"{SCENE}.txt")
    frame = _raw_window_frames(rows)[5]
    agent = min(a for f, a in rows if f == frame)
    f = rows[(frame, agent)]
    index = [val.window_key(i) for i in range(len(val))].index((SCENE, frame))
    w = val[index]
    n = list(w["agent_id"]).index(agent)
    assert w["past"][n, 3].tolist() == [np.float32(f[13]), np.float32(f[15])]
    assert w["heading"][n, 3] == np.float32(f[16])
    assert w["size"][n].tolist() == [np.float32(f[12]), np.float32(f[10])]  # (length, width)
    assert CATEGORIES[w["category"][n]] == f[2]
    assert bool(w["challenge"][n]) == (float(f[17]) == 1.0)
    if (frame + 1, agent) in rows:
        g = rows[(frame + 1, agent)]
        assert w["fut_mask"][n, 0] and w["fut"][n, 0].tolist() == [np.float32(g[13]), np.float32(g[15])]


def test_real_map_patches_put_agents_on_drivable_area(shared_data):
    ds = TrajectoryDataset(shared_data, "val", scenes=["scene-0002", SCENE])
    batch = collate_windows([ds[i] for i in range(len(ds))])
    patches = batch["map"][batch["agent_mask"]]                  # [M, 3, 32, 32]
    assert batch["has_map"].all()
    centre = patches[:, 0, 23:25, 15:17].mean()                  # the 4 pixels around the agent
    assert centre > 0.95, centre
    assert 0 < patches[:, 1].mean() < patches[:, 0].mean() and 0 < patches[:, 2].mean()
    assert patches.min() >= 0 and patches.max() <= 1


def test_dataloader_batches_follow_the_contract(shared_data):
    ds = TrajectoryDataset(shared_data, "val", scenes=["scene-0002", SCENE], max_agents=6)
    batch = next(iter(DataLoader(ds, batch_size=5, shuffle=False, collate_fn=collate_windows)))
    b, n = batch["past"].shape[:2]
    assert b == 5 and n <= 6
    expected = {"past": (torch.float32, (b, n, 4, 2)), "past_mask": (torch.bool, (b, n, 4)),
                "fut": (torch.float32, (b, n, 12, 2)), "fut_mask": (torch.bool, (b, n, 12)),
                "heading": (torch.float32, (b, n, 4)), "vel": (torch.float32, (b, n, 4, 2)),
                "size": (torch.float32, (b, n, 2)), "category": (torch.int64, (b, n)),
                "challenge": (torch.bool, (b, n)), "agent_mask": (torch.bool, (b, n)),
                "agent_id": (torch.int64, (b, n)), "map": (torch.float32, (b, n, 3, 32, 32)),
                "has_map": (torch.bool, (b,)), "frame": (torch.int64, (b,))}
    assert set(expected) == set(TENSOR_KEYS)
    for key, (dtype, shape) in expected.items():
        assert batch[key].dtype == dtype and tuple(batch[key].shape) == shape, key
    assert len(batch["scene"]) == b
    pad = ~batch["agent_mask"]
    assert (batch["agent_id"][pad] == -1).all() and not batch["past_mask"][pad].any()
    assert (batch["agent_mask"] & batch["fut_mask"].all(-1)).any(dim=1).all()  # each window evaluates someone
