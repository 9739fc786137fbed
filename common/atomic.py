"""Crash-safe writes: a temp file next to the target, then ``os.replace`` (a reader sees old or new, never half)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temp path beside ``path`` to write to; on success it replaces ``path`` (parents made).

    The temp name keeps the target's suffix (``.x.tmp123.png``) so that writers choosing a
    format by extension still work; on an exception the temp file is removed and ``path`` is
    left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json(path: str | os.PathLike, obj, **dumps_kwargs) -> None:
    """Write ``obj`` as JSON (``json.dumps(obj, **dumps_kwargs)`` plus a newline) atomically."""
    write_text(path, json.dumps(obj, **dumps_kwargs) + "\n")


def write_with(path: str | os.PathLike, writer: Callable[[Path], object]) -> None:
    """Call ``writer(tmp_path)`` (e.g. ``torch.save``, ``Image.save``) and move the result into place."""
    with atomic_path(path) as tmp:
        writer(tmp)
