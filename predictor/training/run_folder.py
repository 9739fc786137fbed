"""The run folder of a training: its log, its epoch checkpoints, the RNG state that makes resuming exact.

:class:`RunLog` writes ``log.csv`` and TensorBoard; :func:`epoch_checkpoints`,
:func:`prune_checkpoints` and :func:`read_resume_state` manage ``ckpt/epoch_NNN.pt``;
:func:`seed_epoch` and :func:`rng_state` seed and record the global RNG;
:func:`first_missing` and :func:`remove_failed` let a run that fails early leave no folder behind.
"""

from __future__ import annotations

import csv
import shutil
import time
import warnings
from pathlib import Path

import torch

from common import atomic
from common.errors import InputError
from predictor import checkpoint as ckpt


def seed_epoch(seed: int, epoch: int, rank: int) -> None:
    """Global RNG for one epoch: a pure function of (seed, epoch, rank), so resuming is exact."""
    torch.manual_seed(seed * 1_000_003 + epoch * 1_009 + rank)


def rng_state() -> dict:
    """The global RNG state (CPU, and CUDA when present) as stored in epoch checkpoints."""
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


class RunLog:
    """CSV + TensorBoard logging of every loss term (rank 0 only)."""

    FIELDS = ("epoch", "step", "split", "time_s")

    def __init__(self, out: Path, resume_epoch: int, global_step: int):
        self.path = out / "log.csv"
        self.rows: list[dict] = []
        if resume_epoch and self.path.exists():  # drop rows of the partial epoch a kill left behind
            with self.path.open() as f:
                self.rows = [r for r in csv.DictReader(f) if int(r["epoch"]) <= resume_epoch]
        elif self.path.exists():
            self.path.unlink()
        self._write()
        from torch.utils.tensorboard import SummaryWriter

        self.tb = SummaryWriter(str(out / "tb"), purge_step=global_step if resume_epoch else None)

    def add(self, epoch: int, step: int, split: str, values: dict, t0: float) -> None:
        """One row: the numbers of ``values`` (bools and lists skipped), rounded to 5 decimals."""
        row = {"epoch": epoch, "step": step, "split": split, "time_s": round(time.time() - t0, 1)}
        for k, v in values.items():
            if isinstance(v, int | float) and not isinstance(v, bool):
                row[k] = round(float(v), 5)
                self.tb.add_scalar(f"{split}/{k}", float(v), step)
        self.rows.append(row)
        self._write()

    def _write(self) -> None:
        fields = list(self.FIELDS)
        for r in self.rows:
            fields += [k for k in r if k not in fields]

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                w.writerows(self.rows)

        atomic.write_with(self.path, write)

    def close(self) -> None:
        self.tb.close()


def epoch_checkpoints(out: Path) -> list[Path]:
    """The ``ckpt/epoch_NNN.pt`` files of a run folder, oldest first."""
    return sorted((out / "ckpt").glob("epoch_*.pt"))


def prune_checkpoints(out: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` epoch checkpoints (none when keep <= 0)."""
    for old in epoch_checkpoints(out)[:-keep] if keep > 0 else []:
        old.unlink()


def read_resume_state(out: Path) -> dict:
    """The newest intact epoch checkpoint of the run folder (``--resume``).

    A corrupt newest one (a disk error, a copy cut short) is skipped with a warning, and the
    run continues from the one before; InputError when there is none, or none intact.
    """
    found = epoch_checkpoints(out)
    if not found:
        raise InputError(f"--resume: no checkpoint in {out / 'ckpt'}")
    for path in reversed(found):
        try:
            return ckpt.read_checkpoint(path)
        except InputError as exc:
            warnings.warn(f"--resume: skipping {path.name}: {exc}", stacklevel=2)
    raise InputError(f"--resume: no intact checkpoint in {out / 'ckpt'} ({len(found)} corrupt)")


def first_missing(path: Path) -> Path | None:
    """The outermost folder that making ``path`` would create (None when ``path`` exists)."""
    missing = None
    for p in (path, *path.parents):
        if p.exists():
            break
        missing = p
    return missing


def remove_failed(out: Path, created: Path | None) -> None:
    """After a failed run: remove ``created`` (what the run made, ``out`` or a parent of it) unless the
    run left an epoch checkpoint to resume from. A folder that existed before is never touched."""
    if created is not None and created.is_dir() and not epoch_checkpoints(out):
        shutil.rmtree(created, ignore_errors=True)
