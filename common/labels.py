"""Per-scene label files: the AgentFormer-style 18-column text format, read and written.

One row per (frame, agent), space separated (see ``../shared/data/README.md``):

====  =========================================================
col   meaning
====  =========================================================
0     frame index (2 Hz), an integer written as ``12.0`` or ``12``
1     agent index within the scene (integer)
2     class name (``Car``, ``Bus``, ``Truck``, ``Emergency``, ``Construction``...)
3-9   unused, ``-1``
10-12 box size, metres: width, height, length
13    x, metres (world frame)
14    z, metres (height)
15    y, metres (world frame)
16    yaw, radians, counter-clockwise from +x
17    1 if this (agent, frame) is a prediction-challenge target, else 0
====  =========================================================

Validation is strict: a wrong column count, a non-numeric field, a non-integer
frame/agent, a flag other than 0/1 or a duplicate (frame, agent) row raises
:class:`InputError` naming ``file:line``. Rows with a non-finite x, y, yaw or size
(``nan``/``inf``) are, by default, **skipped with one warning per file** naming the
first such line (``nonfinite="error"`` raises instead): a tracker that lost an agent
for a frame is common, and dropping that frame just leaves a hole in the agent's mask.
Blank lines are ignored. :func:`write_label_file` writes rows sorted by (frame, agent),
sizes and positions to the millimetre (3 decimals, as the shared data), yaw at full
precision, atomically.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common import atomic
from common.errors import InputError

N_COLUMNS = 18
COL_FRAME, COL_AGENT, COL_CLASS = 0, 1, 2
COL_WIDTH, COL_HEIGHT, COL_LENGTH = 10, 11, 12
COL_X, COL_Z, COL_Y, COL_YAW, COL_FLAG = 13, 14, 15, 16, 17
_NUMERIC = [c for c in range(N_COLUMNS) if c != COL_CLASS]
_MUST_BE_FINITE = (COL_WIDTH, COL_LENGTH, COL_X, COL_Y, COL_YAW)


class NonFiniteRowWarning(UserWarning):
    """Rows with NaN/inf positions, yaw or size were skipped while reading a label file."""


@dataclass
class LabelTable:
    """The rows of one scene's label file as column arrays (R rows, file order)."""

    frame: np.ndarray      # int64 [R]
    agent: np.ndarray      # int64 [R]
    category: np.ndarray   # str (object) [R], class name as written
    size: np.ndarray       # float64 [R, 3] width, height, length
    xyz: np.ndarray        # float64 [R, 3] x, y, z (note: reordered from the file's x, z, y)
    yaw: np.ndarray        # float64 [R]
    challenge: np.ndarray  # bool [R]
    line: np.ndarray       # int64 [R] 1-based line number in the file (for error messages)

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def xy(self) -> np.ndarray:
        """World positions, float64 [R, 2]."""
        return self.xyz[:, :2]


def _bad(path: Path, line: int, message: str) -> InputError:
    return InputError(f"{path}:{line}: {message}")


def _split_rows(path: Path, text: str) -> tuple[list[list[str]], list[int]]:
    """Split non-blank lines into fields, checking the column count."""
    rows, lines = [], []
    for i, raw in enumerate(text.splitlines(), start=1):
        fields = raw.split()
        if not fields:
            continue
        if len(fields) != N_COLUMNS:
            raise _bad(path, i, f"expected {N_COLUMNS} columns, got {len(fields)}")
        rows.append(fields)
        lines.append(i)
    return rows, lines


def _numeric(path: Path, rows: list[list[str]], lines: list[int]) -> np.ndarray:
    """All numeric columns as float64 [R, 18] (class column = 0); names the first bad field."""
    cells = [[r[c] for c in _NUMERIC] for r in rows]
    try:
        values = np.array(cells, dtype=np.float64).reshape(len(rows), len(_NUMERIC))
    except ValueError:
        for fields, line in zip(cells, lines):  # slow path only to find the culprit
            for c, cell in zip(_NUMERIC, fields):
                try:
                    float(cell)
                except ValueError:
                    raise _bad(path, line, f"column {c}: non-numeric value {cell!r}") from None
        raise
    out = np.zeros((len(rows), N_COLUMNS))
    out[:, _NUMERIC] = values
    return out


def _check_integers(path: Path, values: np.ndarray, lines: np.ndarray) -> None:
    """Frame and agent columns must be finite integers, the flag 0 or 1."""
    for col, name in ((COL_FRAME, "frame"), (COL_AGENT, "agent index")):
        v = values[:, col]
        bad = ~np.isfinite(v) | (v != np.round(v)) | (v < 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise _bad(path, int(lines[i]), f"column {col}: {name} must be a non-negative integer, got {v[i]!r}")
    flag = values[:, COL_FLAG]
    bad = (flag != 0) & (flag != 1)
    if bad.any():
        i = int(np.argmax(bad))
        raise _bad(path, int(lines[i]), f"column {COL_FLAG}: challenge flag must be 0 or 1, got {flag[i]!r}")


def _check_duplicates(path: Path, frame: np.ndarray, agent: np.ndarray, lines: np.ndarray) -> None:
    """No two rows for the same (frame, agent)."""
    key = frame * (int(agent.max(initial=0)) + 1) + agent
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(np.diff(key[order]) == 0)
    if len(dup):
        first, second = sorted((int(lines[order[dup[0]]]), int(lines[order[dup[0] + 1]])))
        raise _bad(path, second, f"duplicate row for frame {int(frame[order[dup[0]]])}, agent "
                   f"{int(agent[order[dup[0]]])} (first at line {first})")


def _drop_nonfinite(path: Path, values: np.ndarray, lines: np.ndarray, nonfinite: str) -> np.ndarray:
    """Boolean keep-mask [R]; warns (or raises) about rows with NaN/inf in the columns that matter."""
    bad = ~np.isfinite(values[:, _MUST_BE_FINITE]).all(axis=1)
    if not bad.any():
        return ~bad
    i = int(np.argmax(bad))
    what = f"non-finite x/y/yaw/size (frame {values[i, COL_FRAME]:g}, agent {values[i, COL_AGENT]:g})"
    if nonfinite == "error":
        raise _bad(path, int(lines[i]), what)
    warnings.warn(f"{path}:{int(lines[i])}: {what}; skipped {int(bad.sum())} such row(s) in this file",
                  NonFiniteRowWarning, stacklevel=3)
    return ~bad


def read_label_file(path: str | os.PathLike, *, nonfinite: str = "skip") -> LabelTable:
    """Read and validate one scene's label file; ``nonfinite`` is ``"skip"`` (warn) or ``"error"``."""
    path = Path(path)
    if nonfinite not in ("skip", "error"):
        raise ValueError(f"nonfinite must be 'skip' or 'error', got {nonfinite!r}")
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read label file ({exc.strerror})") from None
    rows, line_list = _split_rows(path, text)
    lines = np.asarray(line_list, dtype=np.int64)
    values = _numeric(path, rows, line_list)
    _check_integers(path, values, lines)
    keep = _drop_nonfinite(path, values, lines, nonfinite)
    frame = values[:, COL_FRAME].astype(np.int64)
    agent = values[:, COL_AGENT].astype(np.int64)
    _check_duplicates(path, frame, agent, lines)  # duplicates are an error even when one is NaN
    category = np.array([r[COL_CLASS] for r in rows], dtype=object).reshape(-1)
    return LabelTable(
        frame=frame[keep], agent=agent[keep], category=category[keep],
        size=values[keep][:, [COL_WIDTH, COL_HEIGHT, COL_LENGTH]],
        xyz=values[keep][:, [COL_X, COL_Y, COL_Z]],
        yaw=values[keep, COL_YAW], challenge=values[keep, COL_FLAG] == 1, line=lines[keep])


def _format_row(frame: int, agent: int, category: str, size, xyz, yaw: float, flag: bool) -> str:
    width, height, length = size
    x, y, z = xyz
    unused = " ".join(["-1.0"] * 7)
    return (f"{float(frame):.1f} {float(agent):.1f} {category} {unused} {width:.3f} {height:.3f} {length:.3f} "
            f"{x:.3f} {z:.3f} {y:.3f} {yaw!r} {float(bool(flag)):.1f}")


def write_label_file(path: str | os.PathLike, table: LabelTable) -> None:
    """Write a scene's rows in the 18-column format (sorted by frame, then agent), atomically."""
    path = Path(path)
    if any(" " in str(c) or not str(c) for c in table.category):
        raise InputError(f"{path}: class names must be non-empty and contain no spaces")
    order = np.lexsort((table.agent, table.frame))
    lines = [_format_row(int(table.frame[i]), int(table.agent[i]), str(table.category[i]), table.size[i],
                         table.xyz[i], float(table.yaw[i]), bool(table.challenge[i])) for i in order]
    atomic.write_text(path, "".join(line + "\n" for line in lines))


def make_table(frame, agent, category, size, xyz, yaw, challenge) -> LabelTable:
    """Build a :class:`LabelTable` from array-likes (line numbers = row order + 1)."""
    frame = np.asarray(frame, dtype=np.int64)
    return LabelTable(frame=frame, agent=np.asarray(agent, dtype=np.int64),
                      category=np.asarray(category, dtype=object).reshape(-1),
                      size=np.asarray(size, dtype=np.float64).reshape(-1, 3),
                      xyz=np.asarray(xyz, dtype=np.float64).reshape(-1, 3),
                      yaw=np.asarray(yaw, dtype=np.float64), challenge=np.asarray(challenge, dtype=bool),
                      line=np.arange(1, len(frame) + 1))
