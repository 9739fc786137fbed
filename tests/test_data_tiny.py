"""A hand-made tiny scene: windowing, masks, velocities, map files and the agent-frame patch rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from predictor.data import (
    MapRaster,
    TrajectoryDataset,
    collate_windows,
    finite_difference_velocity,
    map_patches,
    read_map,
    write_map,
)
from predictor.data.maps import patch_offsets


def _row(frame, agent, x, y, yaw=0.0, cls="Car", flag=0, size=(2.0, 1.5, 4.5)):
    w, h, ln = size
    return f"{frame}.0 {agent}.0 {cls} -1 -1 -1 -1 -1 -1 -1 {w} {h} {ln} {x} 0.5 {y} {yaw} {flag}.0\n"


def _tiny_scene(root, with_map=True):
    """Agent 0: frames 0-19 at (2, 1) m/s; agent 1: frames 2-10; agent 2: frames 0-15 without frame 5."""
    yaw0 = math.atan2(1, 2)
    rows = [_row(t, 0, 10 + 1.0 * t, 20 + 0.5 * t, yaw0, flag=int(t == 4)) for t in range(20)]
    rows += [_row(t, 1, 30.0, 5.0 + t, math.pi / 2, cls="Bus") for t in range(2, 11)]
    rows += [_row(t, 2, 40.0 - t, 30.0, math.pi, cls="Bicycle") for t in range(16) if t != 5]
    label = root / "label" / "val"
    label.mkdir(parents=True)
    (label / "scene-0001.txt").write_text("".join(rows))
    if with_map:
        layers = np.zeros((3, 60, 60), np.uint8)  # 1 px/m over x, y in [0, 60)
        layers[0] = 255
        write_map(root, "scene-0001", MapRaster(layers, 0.0, 0.0, 1.0))
    return root


def test_tiny_scene_windows_and_masks(tmp_path):
    ds = TrajectoryDataset(_tiny_scene(tmp_path), "val", use_map=False)
    # agent 0 has its full future while t + 12 <= 19; windows start at t = 3; agent 2's gap rules it out
    assert [ds.window_key(i) for i in range(len(ds))] == [("scene-0001", t) for t in range(3, 8)]
    w3 = ds[0]
    assert w3["agent_id"].tolist() == [0, 1, 2]
    assert w3["past_mask"].tolist() == [[1, 1, 1, 1], [0, 0, 1, 1], [1, 1, 1, 1]]
    assert w3["fut_mask"][1].tolist() == [1] * 7 + [0] * 5                # agent 1 leaves after frame 10
    assert w3["fut_mask"][2].tolist() == [1, 0] + [1] * 10                 # the gap at frame 5
    assert w3["fut"][2, 1].tolist() == [0, 0]                              # missing frames are zero
    assert w3["category"].tolist() == [0, 2, 7]                            # Car, Bus, Bicycle
    assert w3["size"][0].tolist() == [4.5, 2.0]                            # (length, width)
    assert w3["past"][0, 3].tolist() == [13.0, 21.5]
    assert w3["fut"][0, 11].tolist() == [25.0, 27.5]
    assert ds[1]["challenge"].tolist() == [True, False, False]             # flag at frame 4 only
    assert ds[2]["agent_id"].tolist() == [0, 1]                            # agent 2 absent at frame 5
    np.testing.assert_allclose(w3["vel"][0], [[2.0, 1.0]] * 4, atol=1e-5)
    np.testing.assert_allclose(w3["vel"][1], [[0, 0], [0, 0], [0, 2.0], [0, 2.0]], atol=1e-5)
    w6 = ds[3]  # agent 2 at t = 6: past frames 3, 4, (5 missing), 6
    assert w6["past_mask"][2].tolist() == [1, 1, 0, 1]
    np.testing.assert_allclose(w6["vel"][2], [[-2, 0], [-2, 0], [0, 0], [0, 0]], atol=1e-5)


def test_max_agents_keeps_evaluated_agents(tmp_path):
    ds = TrajectoryDataset(_tiny_scene(tmp_path), "val", use_map=False, max_agents=1)
    assert all(ds[i]["agent_id"].tolist() == [0] for i in range(len(ds)))


def test_finite_difference_velocity_lone_and_forward():
    past = np.array([[[0, 0], [1, 0], [5, 5], [3, 0]]], float)
    mask = np.array([[True, True, False, False]])
    np.testing.assert_allclose(finite_difference_velocity(past, mask)[0], [[2, 0], [2, 0], [0, 0], [0, 0]])


def test_map_files_round_trip_channel_order(tmp_path):
    layers = np.zeros((3, 4, 5), np.uint8)
    layers[0, 0, 0] = layers[1, 1, 1] = layers[2, 2, 3] = 255
    write_map(tmp_path, "scene-0042", MapRaster(layers, 12.0, -3.0, 3.0))
    png = np.asarray(__import__("PIL.Image").Image.open(tmp_path / "map_0.1" / "scene-0042.png"))
    assert png.shape == (4, 5, 3) and png[0, 0, 2] == 255 and png[2, 3, 0] == 255  # drivable in RGB ch 2
    back = read_map(tmp_path, "scene-0042")
    assert (back.layers == layers).all() and (back.x_min, back.y_min, back.ppm) == (12.0, -3.0, 3.0)


@pytest.mark.parametrize("channel", [0, 2])
def test_bright_pixel_lands_where_expected_in_rotated_patch(channel):
    """Agent at (50, 50) facing +y; a lit raster pixel at patch pixel (10, 20)'s world point."""
    ppm = 32 / 40.0  # one raster pixel per patch pixel: no pooling, exact bilinear hits
    r, q = 10, 20
    forward, left = patch_offsets()[r, q]
    assert (forward, left) == (30 - 10.5 * 1.25, 20 - 20.5 * 1.25)
    x, y = 50 - left, 50 + forward            # yaw = pi/2: forward is +y, left is -x
    i, j = round(x * ppm - 0.5), round(y * ppm - 0.5)
    assert abs((i + 0.5) / ppm - x) < 1e-9 and abs((j + 0.5) / ppm - y) < 1e-9
    layers = np.zeros((3, 100, 100), np.uint8)
    layers[channel, i, j] = 255
    raster = MapRaster(layers, 0.0, 0.0, ppm)
    patch = map_patches(raster, [[50.0, 50.0]], [math.pi / 2])[0]   # [3, 32, 32]
    assert patch[channel, r, q] == pytest.approx(1.0, abs=1e-4)
    assert patch.sum() == pytest.approx(1.0, abs=1e-3)
    assert q > 16  # the point lies east of a north-facing agent: on its right
    # facing +x instead, the point (5.625 m east, 16.875 m north) is 5.625 ahead, 16.875 left
    turned = map_patches(raster, [[50.0, 50.0]], [0.0])[0]
    assert turned[channel, 19, 2] == pytest.approx(1.0, abs=1e-4)
    # facing -y, it is 16.875 m behind: outside the patch (10 m behind the agent)
    assert map_patches(raster, [[50.0, 50.0]], [-math.pi / 2])[0].sum() == pytest.approx(0.0, abs=1e-6)


def test_dataset_patches_match_direct_extraction(tmp_path):
    root = _tiny_scene(tmp_path)
    raster = read_map(root, "scene-0001")
    raster.layers[0, :, 30:] = 0            # drivable only for y < 30 m
    write_map(root, "scene-0001", raster)
    ds = TrajectoryDataset(root, "val")
    w = ds[0]
    direct = map_patches(raster, w["past"][:, 3], w["heading"][:, 3])
    np.testing.assert_allclose(w["map"], direct, atol=1 / 255)
    assert collate_windows([w])["has_map"].tolist() == [True]
    # agent 0 at (13, 21.5) heading ~26.6 deg: the drivable edge at y = 30 lies ahead-left, not behind-right
    assert w["map"][0, 0, 28, 28] == pytest.approx(1.0) and w["map"][0, 0, 0, 0] == pytest.approx(0.0)
