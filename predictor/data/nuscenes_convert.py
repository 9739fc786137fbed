"""A raw nuScenes dataroot -> label files (and map rasters) per split (`prefcvae data nuscenes`).

Uses nuscenes-devkit 1.2.0 throughout: ``NuScenes`` for the tables and
``get_prediction_challenge_split`` for the prediction-challenge targets, which decide
both which scenes go to which split and the flag column (17):

===============  ===========================================  ==================
out split        devkit prediction split                      nuScenes scenes
===============  ===========================================  ==================
train            ``train``      (v1.0-mini: ``mini_train``)   train[200:]
val              ``train_val``  (v1.0-mini: ``mini_val``)     train[:200]
test             ``val``        (v1.0-trainval only)          official val
===============  ===========================================  ==================

A scene is written when it holds at least one target. Rows are 2 Hz keyframes (the
nuScenes samples); frame 0 is the scene's first keyframe holding a written row. Agents
(``--agents``): ``challenge`` (default, as the shared data) keeps every target
annotation plus the 3 annotations before and the 12 after it of the same instance;
``vehicles`` keeps every ``vehicle.*`` annotation. Classes are mapped from the
``vehicle.*`` categories (:data:`VEHICLE_CLASSES`); other categories are never written.
Box size goes out as (width, height, length), position as x, z, y, yaw from the
annotation's quaternion.

Maps: with the devkit's map expansion (``<dataroot>/maps/expansion/<location>.json``)
each scene gets a raster at 3 px/m spanning its rows' x/y range plus 75 m, with
drivable = drivable_area | road_segment | lane, and the road / lane dividers, written
through ``maps.write_map`` (the shared data's PNG + meta convention). ``--no-map``
skips maps; without it a missing expansion file is an InputError naming the path,
raised before anything is written.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from common.errors import InputError
from common.labels import make_table, write_label_file
from predictor.data.maps import MapRaster, write_map

VERSIONS = ("v1.0-trainval", "v1.0-mini")
SPLIT_KEYS = {"v1.0-trainval": {"train": "train", "val": "train_val", "test": "val"},
              "v1.0-mini": {"train": "mini_train", "val": "mini_val"}}
VEHICLE_CLASSES = (("vehicle.car", "Car"), ("vehicle.bus", "Bus"), ("vehicle.truck", "Truck"),
                   ("vehicle.emergency", "Emergency"), ("vehicle.construction", "Construction"),
                   ("vehicle.trailer", "Trailer"), ("vehicle.motorcycle", "Motorcycle"),
                   ("vehicle.bicycle", "Bicycle"))
PAST_LINKS, FUTURE_LINKS = 3, 12   # annotations kept around each target (4 past incl. current, 12 future)
MAP_PPM, MAP_MARGIN = 3.0, 75.0     # pixels per metre, metres around the scene's rows
DRIVABLE_LAYERS = ("drivable_area", "road_segment", "lane")
PREDICTION_JSON = Path("maps") / "prediction" / "prediction_scenes.json"


def vehicle_class(category: str) -> str | None:
    """Class name for a nuScenes category, None when it is not a vehicle we write."""
    for prefix, name in VEHICLE_CLASSES:
        if category == prefix or category.startswith(prefix + "."):
            return name
    return None


def quaternion_yaw(q) -> float:
    """Yaw (rad, CCW from +x) of a nuScenes rotation quaternion [w, x, y, z]."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _load_nuscenes(dataroot: Path, version: str):
    """The devkit's NuScenes, with its own failures turned into one-line InputErrors."""
    from nuscenes.nuscenes import NuScenes

    if not (dataroot / version).is_dir():
        raise InputError(f"{dataroot / version}: nuScenes table folder not found (--version {version})")
    if not (dataroot / PREDICTION_JSON).is_file():
        raise InputError(f"{dataroot / PREDICTION_JSON}: prediction split file not found "
                         "(part of the nuScenes map expansion / prediction download)")
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # the devkit prints table stats
            return NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    except (OSError, KeyError, AssertionError, ValueError) as exc:
        raise InputError(f"{dataroot / version}: nuScenes tables could not be loaded ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from None


def split_targets(nusc, dataroot: Path, version: str) -> dict[str, dict[str, set[tuple[str, str]]]]:
    """out split -> scene name -> {(instance token, sample token)} prediction targets."""
    from nuscenes.eval.prediction.splits import get_prediction_challenge_split

    out = {}
    for split, key in SPLIT_KEYS[version].items():
        by_scene: dict[str, set] = defaultdict(set)
        for token in get_prediction_challenge_split(key, dataroot=str(dataroot)):
            parts = token.split("_")
            if len(parts) != 2:
                raise InputError(f"{dataroot / PREDICTION_JSON}: bad target {token!r} (expected "
                                 "<instance token>_<sample token>)")
            instance, sample = parts
            try:
                scene = nusc.get("scene", nusc.get("sample", sample)["scene_token"])["name"]
            except KeyError:
                raise InputError(f"{dataroot / PREDICTION_JSON}: target {token} names a sample missing from "
                                 f"{version}") from None
            by_scene[scene].add((instance, sample))
        out[split] = dict(sorted(by_scene.items()))
    return out


def _annotation_of(nusc, instance: str, sample: str) -> dict:
    for ann_token in nusc.get("sample", sample)["anns"]:
        ann = nusc.get("sample_annotation", ann_token)
        if ann["instance_token"] == instance:
            return ann
    raise InputError(f"prediction target {instance}_{sample}: no such annotation in the tables")


def _linked(nusc, ann: dict, direction: str, count: int) -> list[dict]:
    """Up to ``count`` annotations of the same instance following prev/next links."""
    out = []
    while len(out) < count and ann[direction]:
        ann = nusc.get("sample_annotation", ann[direction])
        out.append(ann)
    return out


def kept_annotations(nusc, scene: dict, targets: set, agents: str) -> list[dict]:
    """Annotation records written for one scene (vehicles only)."""
    if agents == "vehicles":
        kept, token = {}, scene["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            for ann_token in sample["anns"]:
                kept[ann_token] = nusc.get("sample_annotation", ann_token)
            token = sample["next"]
    else:
        kept = {}
        for instance, sample in targets:
            ann = _annotation_of(nusc, instance, sample)
            for a in [ann] + _linked(nusc, ann, "prev", PAST_LINKS) + _linked(nusc, ann, "next", FUTURE_LINKS):
                kept[a["token"]] = a
    return [a for a in kept.values() if vehicle_class(a["category_name"]) is not None]


def scene_table(nusc, scene: dict, targets: set, agents: str):
    """A scene's rows as a LabelTable (frames from its first keyframe with a row)."""
    anns = kept_annotations(nusc, scene, targets, agents)
    order, token = {}, scene["first_sample_token"]
    while token:  # keyframe index of every sample in the scene, in time order
        order[token] = len(order)
        token = nusc.get("sample", token)["next"]
    anns.sort(key=lambda a: (order[a["sample_token"]], a["instance_token"]))
    first = min((order[a["sample_token"]] for a in anns), default=0)
    agent_ids: dict[str, int] = {}
    for a in anns:
        agent_ids.setdefault(a["instance_token"], len(agent_ids))
    return make_table(
        frame=[order[a["sample_token"]] - first for a in anns],
        agent=[agent_ids[a["instance_token"]] for a in anns],
        category=[vehicle_class(a["category_name"]) for a in anns],
        size=[(a["size"][0], a["size"][2], a["size"][1]) for a in anns],  # nuScenes w, l, h -> w, h, l
        xyz=[a["translation"] for a in anns],
        yaw=[quaternion_yaw(a["rotation"]) for a in anns],
        challenge=[(a["instance_token"], a["sample_token"]) in targets for a in anns])


def required_map_files(nusc, dataroot: Path, scene_names) -> dict[str, Path]:
    """Location -> expansion JSON path for the scenes' logs; InputError naming the first missing one."""
    by_name = {s["name"]: s for s in nusc.scene}
    files = {}
    for name in scene_names:
        location = nusc.get("log", by_name[name]["log_token"])["location"]
        files[location] = dataroot / "maps" / "expansion" / f"{location}.json"
    for location, path in sorted(files.items()):
        if not path.is_file():
            raise InputError(f"{path}: nuScenes map expansion missing for {location} "
                             "(install the map expansion, or pass --no-map)")
    return files


def rasterize_scene_map(nusc_map, xy: np.ndarray) -> MapRaster:
    """Map raster around positions xy [R, 2]: 3 px/m, origin on whole metres, x along rows."""
    x_min, x_max = np.round(xy[:, 0].min() - MAP_MARGIN), np.round(xy[:, 0].max() + MAP_MARGIN)
    y_min, y_max = np.round(xy[:, 1].min() - MAP_MARGIN), np.round(xy[:, 1].max() + MAP_MARGIN)
    x_size, y_size = x_max - x_min, y_max - y_min
    box = (x_min + x_size / 2, y_min + y_size / 2, y_size, x_size)  # devkit: centre x, y, height (y), width (x)
    canvas = (int(round(MAP_PPM * y_size)), int(round(MAP_PPM * x_size)))
    layers = list(DRIVABLE_LAYERS) + ["road_divider", "lane_divider"]
    mask = nusc_map.get_map_mask(box, 0.0, layers, canvas)             # [5, rows = y, cols = x]
    mask = np.swapaxes(mask, 1, 2) > 0                                  # [5, x, y]
    out = np.stack([mask[:3].any(axis=0), mask[3], mask[4]]).astype(np.uint8) * 255
    return MapRaster(out, float(x_min), float(y_min), MAP_PPM)


def convert(dataroot, version: str, out, *, with_map: bool = True, agents: str = "challenge") -> dict:
    """Convert; returns {split: {"scenes": n, "rows": n, "targets": n}}."""
    dataroot, out = Path(dataroot), Path(out)
    if version not in VERSIONS:
        raise InputError(f"--version {version}: expected one of {', '.join(VERSIONS)}")
    if not dataroot.is_dir():
        raise InputError(f"{dataroot}: nuScenes dataroot not found")
    nusc = _load_nuscenes(dataroot, version)
    targets = split_targets(nusc, dataroot, version)
    all_scenes = [name for per in targets.values() for name in per]
    if with_map:
        required_map_files(nusc, dataroot, all_scenes)
    by_name = {s["name"]: s for s in nusc.scene}
    maps: dict[str, object] = {}
    summary = {}
    for split, scenes in targets.items():
        rows = flagged = 0
        for name in tqdm(scenes, desc=f"nuScenes {split}", unit="scene", disable=None, leave=False):
            scene = by_name[name]
            table = scene_table(nusc, scene, scenes[name], agents)
            write_label_file(out / "label" / split / f"{name}.txt", table)
            rows, flagged = rows + len(table), flagged + int(table.challenge.sum())
            if with_map and len(table):
                location = nusc.get("log", scene["log_token"])["location"]
                if location not in maps:
                    from nuscenes.map_expansion.map_api import NuScenesMap

                    maps[location] = NuScenesMap(dataroot=str(dataroot), map_name=location)
                write_map(out, name, rasterize_scene_map(maps[location], table.xy))
        summary[split] = {"scenes": len(scenes), "rows": rows, "targets": flagged}
    return summary
