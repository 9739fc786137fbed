"""Bad label and map input: one-line InputErrors naming file and line, or a documented skip."""

from __future__ import annotations

import re

import numpy as np
import pytest

from common.errors import InputError
from common.labels import NonFiniteRowWarning
from predictor.data import TrajectoryDataset, make_table, read_label_file, splits, write_label_file

GOOD = "{f}.0 {a}.0 Car -1 -1 -1 -1 -1 -1 -1 2.0 1.5 4.5 {x} 0.5 7.0 0.1 0.0\n"


def _scene(root, rows, name="scene-0001", split="val"):
    folder = root / "label" / split
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.txt"
    path.write_text("".join(rows))
    return path


def _good_rows(n=16):
    return [GOOD.format(f=t, a=0, x=float(t)) for t in range(n)]


def _assert_one_line(exc: pytest.ExceptionInfo, path, line: int | None, pattern: str):
    message = str(exc.value)
    assert "\n" not in message
    where = f"{path}:{line}:" if line is not None else f"{path}"
    assert message.startswith(where), message
    assert re.search(pattern, message), message


@pytest.mark.parametrize("bad, pattern", [
    ("3.0 0.0 Car -1 -1 -1 -1 -1 -1 -1 2.0 1.5 4.5 1.0 0.5 7.0 0.1\n", "expected 18 columns, got 17"),
    ("3.0 0.0 Car -1 -1 -1 -1 -1 -1 -1 2.0 1.5 4.5 1.0 0.5 7.0 0.1 0.0 9\n", "expected 18 columns, got 19"),
    ("3.0 0.0 Car -1 -1 -1 -1 -1 -1 -1 2.0 1.5 4.5 abc 0.5 7.0 0.1 0.0\n", "column 13: non-numeric value 'abc'"),
    ("3.5 0.0 Car -1 -1 -1 -1 -1 -1 -1 2.0 1.5 4.5 1.0 0.5 7.0 0.1 0.0\n", "frame must be a non-negative integer"),
    ("3.0 0.0 Car -1 -1 -1 -1 -1 -1 -1 2.0 1.5 4.5 1.0 0.5 7.0 0.1 2.0\n", "challenge flag must be 0 or 1"),
    ("x y z\n", "expected 18 columns, got 3"),
])
def test_malformed_rows_name_file_and_line(tmp_path, bad, pattern):
    rows = _good_rows()
    rows[3] = bad
    path = _scene(tmp_path, rows)
    with pytest.raises(InputError) as exc:
        read_label_file(path)
    _assert_one_line(exc, path, 4, pattern)
    with pytest.raises(InputError):  # and the dataset does not swallow it
        TrajectoryDataset(tmp_path, "val", use_map=False)


def test_duplicate_frame_agent_rows(tmp_path):
    rows = _good_rows()
    rows.insert(9, GOOD.format(f=2, a=0, x=99.0))
    path = _scene(tmp_path, rows)
    with pytest.raises(InputError) as exc:
        read_label_file(path)
    _assert_one_line(exc, path, 10, r"duplicate row for frame 2, agent 0 \(first at line 3\)")


def test_nan_positions_are_skipped_with_a_warning(tmp_path):
    rows = _good_rows()
    rows[5] = GOOD.format(f=5, a=0, x="nan")
    rows[6] = GOOD.format(f=6, a=0, x="inf")
    rows += [GOOD.format(f=t, a=1, x=float(-t)) for t in range(16)]  # a clean agent keeps the window
    path = _scene(tmp_path, rows)
    with pytest.warns(NonFiniteRowWarning, match=rf"{re.escape(str(path))}:6: non-finite .* skipped 2 such row"):
        table = read_label_file(path)
    assert len(table) == 30 and {5, 6}.isdisjoint(table.frame[table.agent == 0].tolist())
    with pytest.warns(NonFiniteRowWarning):
        ds = TrajectoryDataset(tmp_path, "val", use_map=False)
    w = ds[0]  # frame 3: the skipped frames are holes in the future mask, never NaN values
    assert w["fut_mask"][0, 1:3].tolist() == [False, False] and np.isfinite(w["fut"]).all()


def test_nan_positions_can_be_an_error(tmp_path):
    rows = _good_rows()
    rows[5] = GOOD.format(f=5, a=0, x="nan")
    path = _scene(tmp_path, rows)
    with pytest.raises(InputError) as exc:
        read_label_file(path, nonfinite="error")
    _assert_one_line(exc, path, 6, "non-finite x/y/yaw/size")


def test_missing_map_names_the_file(tmp_path):
    _scene(tmp_path, _good_rows())
    with pytest.raises(InputError) as exc:
        TrajectoryDataset(tmp_path, "val")
    _assert_one_line(exc, tmp_path / "map_0.1" / "scene-0001.png", None, "map file missing for scene-0001")
    assert len(TrajectoryDataset(tmp_path, "val", use_map=False)) == 1
    _scene(tmp_path, _good_rows(5), name="scene-0002", split="short")  # no window, still needs its map
    with pytest.raises(InputError) as exc:
        TrajectoryDataset(tmp_path, "short")
    _assert_one_line(exc, tmp_path / "map_0.1" / "scene-0002.png", None, "map file missing for scene-0002")


def test_malformed_map_meta(tmp_path):
    from PIL import Image
    _scene(tmp_path, _good_rows())
    (tmp_path / "map_0.1").mkdir()
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "map_0.1" / "scene-0001.png")
    meta = tmp_path / "map_0.1" / "meta_scene-0001.txt"
    meta.write_text("1.0\nfoo\n3.0\n")
    with pytest.raises(InputError) as exc:
        TrajectoryDataset(tmp_path, "val")
    _assert_one_line(exc, meta, 2, "y_min is not a number")


def test_missing_and_empty_folders(tmp_path):
    with pytest.raises(InputError, match="data folder not found"):
        splits(tmp_path / "nope")
    with pytest.raises(InputError, match="no 'label/' folder"):
        splits(tmp_path)
    (tmp_path / "label" / "val").mkdir(parents=True)
    assert splits(tmp_path) == []
    with pytest.raises(InputError, match="no scene files"):
        TrajectoryDataset(tmp_path, "val", use_map=False)
    with pytest.raises(InputError, match="split folder not found"):
        TrajectoryDataset(tmp_path, "test", use_map=False)
    _scene(tmp_path, _good_rows())
    with pytest.raises(InputError, match="scene-9999"):
        TrajectoryDataset(tmp_path, "val", use_map=False, scenes=["scene-9999"])


def test_write_then_read_round_trip(tmp_path):
    table = make_table(frame=[1, 0, 0], agent=[3, 3, 1], category=["Car", "Car", "Truck"],
                       size=[[2, 1.5, 4.5]] * 3, xyz=[[1.25, 2.5, 0.1], [1.0, 2.0, 0.1], [-5.125, 3.0, 0.2]],
                       yaw=[0.3, 0.25, -1.0], challenge=[True, False, False])
    path = tmp_path / "label" / "val" / "scene-0007.txt"
    write_label_file(path, table)
    back = read_label_file(path)
    assert back.frame.tolist() == [0, 0, 1] and back.agent.tolist() == [1, 3, 3]  # sorted by frame, agent
    assert back.xy.tolist() == [[-5.125, 3.0], [1.0, 2.0], [1.25, 2.5]]
    assert back.yaw.tolist() == [-1.0, 0.25, 0.3] and back.challenge.tolist() == [False, False, True]
    assert list(back.category) == ["Truck", "Car", "Car"]
    assert not list(path.parent.glob(".*tmp*"))  # atomic write leaves no temporary behind
