"""`prefcvae train` that fails: exit code 2 (130 on Ctrl-C), and no run folder left that it made.

A folder that was there before keeps its contents; a run that wrote an epoch checkpoint keeps
its folder, so that ``--resume`` can continue it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from benchmarks.cli import main
from predictor.data import MAP_DIR
from predictor.training import train

FLAGS = ["--preset", "mlp", "--epochs", "1", "--max-windows", "8", "--val-windows", "8", "--threads", "1"]


@pytest.fixture()
def bad_val_data(shared_data, tmp_path):
    """A data root with the real train split and maps, and a val split whose one scene has a bad row 6."""
    root = tmp_path / "data"
    (root / "label" / "val").mkdir(parents=True)
    (root / "label" / "train").symlink_to(shared_data / "label" / "train")
    (root / MAP_DIR).symlink_to(shared_data / MAP_DIR)
    rows = (shared_data / "label" / "val" / "scene-0001.txt").read_text().splitlines(keepends=True)
    rows[5] = "x y z\n"
    (root / "label" / "val" / "scene-0001.txt").write_text("".join(rows))
    return root


def test_bad_data_leaves_no_new_run_folder(bad_val_data, tmp_path, capsys):
    out = tmp_path / "runs" / "first"
    assert main(["train", "--data", str(bad_val_data), "--out", str(out), *FLAGS]) == 2
    err = capsys.readouterr().err
    assert err.startswith("prefcvae train: error: ") and "scene-0001.txt:6: expected 18 columns" in err
    assert err.count("\n") == 1
    assert not (tmp_path / "runs").exists()  # neither the run folder nor the parent made for it
    assert main(["train", "--data", str(tmp_path / "missing"), "--out", str(out), *FLAGS]) == 2
    assert "--data" in capsys.readouterr().err and not (tmp_path / "runs").exists()


def test_bad_data_keeps_a_folder_that_was_there(bad_val_data, tmp_path):
    old = tmp_path / "mine"
    (old / "notes").mkdir(parents=True)
    (old / "notes" / "a.txt").write_text("keep me\n")
    (old / "config.yaml").write_text("mine: true\n")
    assert main(["train", "--data", str(bad_val_data), "--out", str(old), *FLAGS]) == 2
    assert sorted(str(p.relative_to(old)) for p in old.rglob("*")) == ["config.yaml", "notes", "notes/a.txt"]
    assert (old / "config.yaml").read_text() == "mine: true\n" and (old / "notes" / "a.txt").read_text() == "keep me\n"


def test_ctrl_c_in_the_first_epoch_leaves_no_folder(shared_data, tmp_path):
    """The real command in a subprocess, interrupted once its run folder exists: exit 130, folder gone."""
    out = tmp_path / "runs" / "interrupted"
    cmd = [sys.executable, "-m", "predictor.cli.train", "--data", str(shared_data), "--out", str(out),
           "--preset", "mlp", "--epochs", "1", "--batch-size", "1", "--max-windows", "400", "--val-windows", "8",
           "--threads", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 240
        while not (out / "log.csv").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (out / "log.csv").exists(), "the run never started"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "prefcvae train: interrupted" in err
    assert not (tmp_path / "runs").exists()


def test_a_run_with_an_epoch_checkpoint_keeps_its_folder(shared_data, tmp_path):
    from test_train import tiny_config

    cfg = tiny_config(shared_data, n_train=1, epochs=2, batch_size=8, max_windows=16)

    def fail_in(epoch_to_fail):
        def hook(epoch, step):
            if epoch == epoch_to_fail:
                raise RuntimeError("disk full")
        return hook

    with pytest.raises(RuntimeError, match="disk full"):
        train(cfg, tmp_path / "a" / "run", on_step=fail_in(1))
    assert not (tmp_path / "a").exists()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me\n")
    with pytest.raises(RuntimeError, match="disk full"):
        train(cfg, tmp_path / "mine", on_step=fail_in(1))
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me\n"
    with pytest.raises(RuntimeError, match="disk full"):
        train(cfg, tmp_path / "b", on_step=fail_in(2))
    assert [p.name for p in (tmp_path / "b" / "ckpt").iterdir()] == ["epoch_001.pt"]
    train(cfg, tmp_path / "b", resume=True)
    assert sorted(p.name for p in (tmp_path / "b" / "ckpt").iterdir()) == ["epoch_001.pt", "epoch_002.pt"]
