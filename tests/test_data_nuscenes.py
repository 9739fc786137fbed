"""The nuScenes converter on a small synthetic dataroot, loaded by the real nuscenes-devkit."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

from benchmarks.cli import main
from predictor.data import TrajectoryDataset, read_label_file
from predictor.data.nuscenes_convert import quaternion_yaw

N_FRAMES = 20
# real scene names, so the devkit's split functions place them: train[:200] -> val, train[200:] -> train,
# official val -> test
SCENES = {"scene-0001": ("val", "boston-seaport"), "scene-0301": ("train", "singapore-onenorth"),
          "scene-0003": ("test", "boston-seaport")}
CATEGORIES = ["vehicle.car", "vehicle.bus.rigid", "human.pedestrian.adult"]


def _track(kind: str, scene_idx: int, frame: int):
    """World pose of each synthetic agent: (x, y, z, yaw)."""
    base = 100.0 * scene_idx
    if kind == "car":
        return base + 400.0 + 4.0 * frame, 1200.0 + 1.0 * frame, 1.2, math.atan2(1.0, 4.0)
    if kind == "bus":
        return base + 420.0, 1180.0 + 3.0 * frame, 1.5, math.pi / 2
    if kind == "parked":
        return base + 430.0, 1190.0, 1.0, 0.3
    return base + 410.0 + 0.5 * frame, 1210.0, 0.9, 0.0


# kind -> (category, present keyframes, target keyframes, size w l h)
AGENTS = {"car": (0, range(0, 20), [4, 5, 6, 7], [1.9, 4.6, 1.5]),
          "bus": (1, range(5, 20), [6], [2.9, 11.0, 3.2]),
          "parked": (0, range(0, 20), [], [1.8, 4.2, 1.4]),
          "ped": (2, range(0, 20), [3], [0.6, 0.7, 1.8])}


def _write_dataroot(root, version="v1.0-trainval"):
    """All tables NuScenes() loads, 2 Hz keyframes, and maps/prediction/prediction_scenes.json."""
    tables = {name: [] for name in ("category", "attribute", "visibility", "instance", "sensor",
                                    "calibrated_sensor", "ego_pose", "log", "scene", "sample",
                                    "sample_data", "sample_annotation", "map")}
    tables["category"] = [{"token": f"cat{i}", "name": n, "description": n, "index": i}
                          for i, n in enumerate(CATEGORIES)]
    tables["visibility"] = [{"token": "4", "level": "v80-100", "description": "visible"}]
    prediction = {}
    for s, (name, (_, location)) in enumerate(SCENES.items()):
        log = f"log{s}"
        tables["log"].append({"token": log, "logfile": log, "vehicle": "n008", "date_captured": "2018-08-01",
                              "location": location})
        samples = [f"s{s}t{t}" for t in range(N_FRAMES)]
        tables["scene"].append({"token": f"scene{s}", "log_token": log, "nbr_samples": N_FRAMES,
                                "first_sample_token": samples[0], "last_sample_token": samples[-1],
                                "name": name, "description": "synthetic"})
        for t, tok in enumerate(samples):
            tables["sample"].append({"token": tok, "timestamp": 1_533_000_000_000_000 + 500_000 * t,
                                     "prev": samples[t - 1] if t else "", "scene_token": f"scene{s}",
                                     "next": samples[t + 1] if t + 1 < N_FRAMES else ""})
        prediction[name] = []
        for kind, (cat, frames, target_frames, size) in AGENTS.items():
            inst = f"i{s}{kind}"
            anns = [f"a{s}{kind}{t}" for t in frames]
            tables["instance"].append({"token": inst, "category_token": f"cat{cat}", "nbr_annotations": len(anns),
                                       "first_annotation_token": anns[0], "last_annotation_token": anns[-1]})
            for k, (t, tok) in enumerate(zip(frames, anns)):
                x, y, z, yaw = _track(kind, s, t)
                tables["sample_annotation"].append({
                    "token": tok, "sample_token": samples[t], "instance_token": inst, "visibility_token": "4",
                    "attribute_tokens": [], "translation": [x, y, z], "size": size,
                    "rotation": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
                    "prev": anns[k - 1] if k else "", "next": anns[k + 1] if k + 1 < len(anns) else "",
                    "num_lidar_pts": 10, "num_radar_pts": 0})
            prediction[name] += [f"{inst}_{samples[t]}" for t in target_frames]
    (root / "maps" / "prediction").mkdir(parents=True)
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(root / "maps" / "semantic.png")
    tables["map"] = [{"token": "map0", "log_tokens": [f"log{s}" for s in range(len(SCENES))],
                      "category": "semantic_prior", "filename": "maps/semantic.png"}]
    (root / version).mkdir(parents=True)
    for name, rows in tables.items():
        (root / version / f"{name}.json").write_text(json.dumps(rows))
    (root / "maps" / "prediction" / "prediction_scenes.json").write_text(json.dumps(prediction))
    return root


def _expected_rows(scene_idx: int):
    """(frame, kind) -> pose, for the challenge selection: targets + 3 before + 12 after (vehicles only)."""
    keep = {}
    for kind, (cat, frames, target_frames, _) in AGENTS.items():
        if CATEGORIES[cat].startswith("vehicle."):
            for t0 in target_frames:
                for t in range(max(t0 - 3, frames[0]), min(t0 + 12, frames[-1]) + 1):
                    keep[(t, kind)] = _track(kind, scene_idx, t)
    first = min(t for t, _ in keep)
    return {(t - first, kind): pose for (t, kind), pose in keep.items()}, first


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    root = _write_dataroot(tmp_path_factory.mktemp("nuscenes_raw"))
    out = tmp_path_factory.mktemp("converted")
    assert main(["data", "nuscenes", "--dataroot", str(root), "--version", "v1.0-trainval",
                 "--out", str(out), "--no-map"]) == 0
    return root, out


def test_converter_places_scenes_in_splits(converted):
    _, out = converted
    for name, (split, _) in SCENES.items():
        assert [p.stem for p in (out / "label" / split).glob("*.txt")] == [name]
    assert not (out / "map_0.1").exists()


@pytest.mark.parametrize("scene_idx", [0, 1, 2])
def test_converter_output_matches_written_trajectories(converted, scene_idx):
    _, out = converted
    name, (split, _) = list(SCENES.items())[scene_idx]
    table = read_label_file(out / "label" / split / f"{name}.txt")
    expected, first = _expected_rows(scene_idx)
    kinds = {0: "car", 1: "bus"}  # first appearance order: the car from keyframe 1, the bus from 5
    got = {(int(f), kinds[int(a)]): (x, y, z, yaw)
           for f, a, (x, y, z), yaw in zip(table.frame, table.agent, table.xyz, table.yaw)}
    assert first == 1 and set(got) == set(expected)           # no pedestrian, no untargeted parked car
    for key, pose in expected.items():
        np.testing.assert_allclose(got[key], pose, atol=5e-4)  # written to the millimetre
    assert set(table.category) == {"Car", "Bus"}
    bus = table.agent == 1
    np.testing.assert_allclose(table.size[bus][0], [2.9, 3.2, 11.0])  # width, height, length
    flagged = sorted((int(f), kinds[int(a)]) for f, a in zip(table.frame[table.challenge],
                                                             table.agent[table.challenge]))
    assert flagged == [(3, "car"), (4, "car"), (5, "bus"), (5, "car"), (6, "car")]


def test_converted_data_loads_as_windows(converted):
    _, out = converted
    ds = TrajectoryDataset(out, "val", use_map=False)
    # the car has a full 12-frame future from frames 3..6 (its rows run 0..18)
    assert [ds.window_key(i)[1] for i in range(len(ds))] == [3, 4, 5, 6]
    np.testing.assert_allclose(ds[0]["vel"][0, -1], [8.0, 2.0], atol=1e-3)  # 4 m, 1 m per 0.5 s


def test_quaternion_yaw():
    for yaw in (-3.0, -0.5, 0.0, 1.0, 3.1):
        assert quaternion_yaw([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]) == pytest.approx(yaw)


def test_missing_map_expansion_is_an_error(tmp_path, capsys):
    root = _write_dataroot(tmp_path / "raw")
    out = tmp_path / "out"
    code = main(["data", "nuscenes", "--dataroot", str(root), "--version", "v1.0-trainval", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert str(root / "maps" / "expansion" / "boston-seaport.json") in err and "--no-map" in err
    assert not out.exists()  # checked before anything is written


def test_missing_tables_and_split_file(tmp_path, capsys):
    root = _write_dataroot(tmp_path / "raw")
    assert main(["data", "nuscenes", "--dataroot", str(root), "--version", "v1.0-mini", "--out",
                 str(tmp_path / "o"), "--no-map"]) == 2
    assert "v1.0-mini: nuScenes table folder not found" in capsys.readouterr().err
    (root / "maps" / "prediction" / "prediction_scenes.json").unlink()
    assert main(["data", "nuscenes", "--dataroot", str(root), "--version", "v1.0-trainval", "--out",
                 str(tmp_path / "o"), "--no-map"]) == 2
    assert "prediction_scenes.json: prediction split file not found" in capsys.readouterr().err


def _write_map_expansion(root, location):
    """A minimal map-expansion JSON the devkit's NuScenesMap loads: one drivable box, two dividers."""
    nodes = {"n0": (300, 1170), "n1": (800, 1170), "n2": (800, 1250), "n3": (300, 1250),  # drivable box
             "n4": (300, 1160), "n5": (800, 1160),                                      # road divider: y = 1160
             "n6": (450, 1170), "n7": (450, 1250)}                                      # lane divider: x = 450
    empty = ("road_segment", "road_block", "lane", "ped_crossing", "walkway", "stop_line", "carpark_area",
             "traffic_light", "lane_connector")
    layers = {name: [] for name in empty}
    layers.update({
        "version": "1.3", "canvas_edge": [3000.0, 3000.0], "arcline_path_3": {}, "connectivity": {},
        "node": [{"token": k, "x": float(x), "y": float(y)} for k, (x, y) in nodes.items()],
        "polygon": [{"token": "p0", "exterior_node_tokens": ["n0", "n1", "n2", "n3"], "holes": []}],
        "line": [{"token": "l0", "node_tokens": ["n4", "n5"]}, {"token": "l1", "node_tokens": ["n6", "n7"]}],
        "drivable_area": [{"token": "d0", "polygon_tokens": ["p0"]}],
        "road_divider": [{"token": "r0", "line_token": "l0", "road_segment_token": None}],
        "lane_divider": [{"token": "m0", "line_token": "l1", "lane_divider_segments": []}],
    })
    path = root / "maps" / "expansion" / f"{location}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(layers))


def test_converter_rasterises_maps_with_the_devkit(tmp_path):
    from predictor.data import read_map

    root = _write_dataroot(tmp_path / "raw")
    for location in {loc for _, loc in SCENES.values()}:
        _write_map_expansion(root, location)
    out = tmp_path / "out"
    assert main(["data", "nuscenes", "--dataroot", str(root), "--version", "v1.0-trainval",
                 "--out", str(out)]) == 0
    raster = read_map(out, "scene-0001")
    table = read_label_file(out / "label" / "val" / "scene-0001.txt")
    assert raster.ppm == 3.0 and raster.x_min == round(table.xy[:, 0].min() - 75)

    def pixel(x, y):
        return int((x - raster.x_min) * 3), int((y - raster.y_min) * 3)

    drivable, road_div, lane_div = raster.layers
    rows, cols = zip(*(pixel(x, y) for x, y in table.xy))
    assert (drivable[list(rows), list(cols)] == 255).all()        # every vehicle is on the drivable box
    assert drivable[pixel(440, 1150)] == 0 and drivable[pixel(440, 1200)] == 255
    r, c = pixel(440, 1160)                                        # y = const line -> one column band
    assert road_div[r, c - 1:c + 2].max() == 255 and road_div[:, c - 1:c + 2].any(axis=1).mean() > 0.9
    r, c = pixel(450, 1200)                                        # x = const line -> one row band
    assert lane_div[r - 1:r + 2, c].max() == 255 and lane_div[r - 1:r + 2, :].any(axis=0).sum() > 150
    ds = TrajectoryDataset(out, "val")                             # and the patches see it
    assert ds[0]["map"][:, 0, 23:25, 15:17].min() == pytest.approx(1.0)


def test_converter_all_vehicles_mode(tmp_path):
    root = _write_dataroot(tmp_path / "raw")
    out = tmp_path / "out"
    assert main(["data", "nuscenes", "--dataroot", str(root), "--version", "v1.0-trainval", "--out", str(out),
                 "--no-map", "--agents", "vehicles"]) == 0
    table = read_label_file(out / "label" / "val" / "scene-0001.txt")
    per_agent = {int(a): int((table.agent == a).sum()) for a in np.unique(table.agent)}
    assert table.frame.min() == 0 and sorted(per_agent.values()) == [15, 20, 20]  # bus, car, parked car
    assert int(table.challenge.sum()) == 5 and set(table.category) == {"Car", "Bus"}  # still no pedestrian
