"""Trajectory data: label files (``common.labels``, re-exported), map rasters, windows, the Dataset, batches.

Also the nuScenes converter (``nuscenes_convert``) and the split statistics (``stats``). Imported
by the rest of ``predictor`` and by ``benchmarks``; it imports only ``common`` and itself.
"""

from common.labels import LabelTable, make_table, read_label_file, write_label_file
from predictor.data.batch import CATEGORIES, FRAME_DT, FUTURE_FRAMES, PAST_FRAMES, TENSOR_KEYS, eval_mask
from predictor.data.dataset import TrajectoryDataset, collate_windows, load_scene, scene_files, splits
from predictor.data.maps import CHANNELS, MAP_DIR, MapRaster, map_patches, read_map, write_map
from predictor.data.windows import SceneTracks, build_window, finite_difference_velocity

__all__ = [
    "CATEGORIES", "CHANNELS", "FRAME_DT", "FUTURE_FRAMES", "MAP_DIR", "PAST_FRAMES", "TENSOR_KEYS",
    "LabelTable", "MapRaster", "SceneTracks", "TrajectoryDataset",
    "build_window", "collate_windows", "eval_mask", "finite_difference_velocity", "load_scene",
    "make_table", "map_patches", "read_label_file", "read_map", "scene_files", "splits",
    "write_label_file", "write_map",
]
