"""Training: config system, a short real run that learns, exact resume, determinism, CLI, DDP."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import pytest
import torch

from common.errors import InputError
from predictor import checkpoint as ckpt
from predictor.config import load_config
from predictor.data import scene_files
from predictor.training import BucketBatchSampler, train


def tiny_config(shared_data, preset: str = "mlp", n_train: int = 3, **train_opts):
    train_scenes = [f.stem for f in scene_files(shared_data, "train")[:n_train]]
    val_scenes = [f.stem for f in scene_files(shared_data, "val")[:2]]
    return load_config(preset, overrides={
        "data": {"root": str(shared_data), "train_scenes": train_scenes, "val_scenes": val_scenes},
        "train": {"threads": 1, "log_every": 2, **train_opts}})


def weights(path):
    return ckpt.read_checkpoint(path)["state_dict"]


@pytest.mark.parametrize("text, message", [
    ("train:\n  epochz: 3\n", r"bad.yaml: unknown key 'train.epochz'"),
    ("model:\n  d_modle: 32\n", r"bad.yaml: unknown key 'model.d_modle' for preset 'small'"),
    ("optim:\n  lr: 1\n", r"bad.yaml: unknown key 'optim'"),
    ("pref:\n  dims: [{dim: 0, metric: jerk}]\n", r"bad.yaml: pref.dims\[0\].metric 'jerk' unknown"),
])
def test_unknown_keys_name_the_key_and_the_file(tmp_path, text, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(InputError, match=message):
        load_config("small", bad)


def test_unknown_preset_is_named():
    with pytest.raises(InputError, match="unknown preset 'huge'"):
        load_config("huge")


def test_file_then_flags_override_the_preset(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("train:\n  lr: 0.01\n  epochs: 3\npref:\n  dims:\n    - {dim: 0, metric: average_velocity}\n"
                 "    - {dim: 1, metric: lateral_displacement}\n")
    cfg = load_config("small", f, {"train": {"epochs": 7, "lr": None}, "pref": {"use_rate": 0.0}})
    assert cfg.train.lr == 0.01 and cfg.train.epochs == 7 and cfg.pref.use_rate == 0.0
    assert [d.metric for d in cfg.pref.dims] == ["average_velocity", "lateral_displacement"]
    assert cfg.model["arch"] == "beta_agentformer" and cfg.model["d_model"] == 64
    with pytest.raises(InputError, match="outside the latent"):
        load_config("small", overrides={"model": {"nz": 1}, "pref": {"dims": [{"dim": 1}]}})


def test_bucket_batches_cover_every_window_once_and_split_across_ranks():
    sizes = [i % 7 + 1 for i in range(101)]
    s = BucketBatchSampler(sizes, 8, seed=0)
    s.set_epoch(3)
    batches = list(s)
    assert sorted(i for b in batches for i in b) == list(range(101)) and len(batches) == len(s)
    assert sum(max(sizes[i] for i in b) - min(sizes[i] for i in b) for b in batches) < len(batches)
    s.set_epoch(4)
    assert list(s) != batches  # a new order each epoch
    ranks = [list(BucketBatchSampler(sizes, 8, 0, rank=r, world=2)) for r in (0, 1)]
    assert len(ranks[0]) == len(ranks[1])
    assert set(i for b in ranks[0] + ranks[1] for i in b) == set(range(101))


@pytest.mark.slow
def test_short_real_training_lowers_the_loss(shared_data, tmp_path):
    """The real beta-AgentFormer (small preset) on three shared scenes: the loss goes down."""
    cfg = tiny_config(shared_data, "small", epochs=3, batch_size=8, keep_last=2)
    metrics = train(cfg, tmp_path / "run")
    run = tmp_path / "run"
    with (run / "log.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["split"] == "train"]
    losses = [float(r["recon"]) + float(r["variety"]) for r in rows]  # the pref term has a floor > 0
    assert len(losses) == 3 and losses[-1] < 0.85 * losses[0], losses
    for term in ("recon", "kl", "variety", "pref", "aligned_average_velocity"):
        assert term in rows[0]
    assert sorted(p.name for p in (run / "ckpt").iterdir()) == ["epoch_002.pt", "epoch_003.pt"]
    assert (run / "config.yaml").is_file() and any((run / "tb").iterdir())
    model, info = ckpt.load_checkpoint(run / "best.pt", arch="beta_agentformer")
    logged = min(float(r["minADE_5"]) for r in csv.DictReader((run / "log.csv").open()) if r["split"] == "val")
    assert "optimizer" not in info and info["metrics"]["minADE_5"] == pytest.approx(logged, abs=1e-5)  # CSV rounding
    assert metrics["n_agents"] > 0 and metrics["minADE_5"] < 20


def test_resume_after_a_kill_equals_the_uninterrupted_run(shared_data, tmp_path):
    cfg = tiny_config(shared_data, epochs=3, batch_size=4)
    train(cfg, tmp_path / "full")

    def kill_in_epoch_3(epoch, step):
        if epoch == 3 and step % 5 == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "killed", on_step=kill_in_epoch_3)
    assert not (tmp_path / "killed" / "ckpt" / "epoch_003.pt").exists()
    train(cfg, tmp_path / "killed", resume=True)
    a, b = weights(tmp_path / "full" / "ckpt" / "epoch_003.pt"), weights(tmp_path / "killed" / "ckpt" / "epoch_003.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    with (tmp_path / "killed" / "log.csv").open() as f:
        epochs = [int(r["epoch"]) for r in csv.DictReader(f) if r["split"] == "train"]
    assert epochs == [1, 2, 3]  # the partial epoch's rows were dropped on resume


def test_same_seed_same_weights_other_seed_other_weights(shared_data, tmp_path):
    cfg = tiny_config(shared_data, n_train=1, epochs=1, batch_size=8)
    train(cfg, tmp_path / "a")
    train(cfg, tmp_path / "b")
    cfg.train.seed = 1
    train(cfg, tmp_path / "c")
    a, b, c = (weights(tmp_path / r / "ckpt" / "epoch_001.pt") for r in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_cli_bad_input_exits_2(tmp_path, capsys):
    from benchmarks.cli import main

    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "r"), "--preset", "huge"]) == 2
    assert "unknown preset 'huge'" in capsys.readouterr().err
    assert main(["train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "r"), "--preset", "mlp"]) == 2
    assert main(["train", "--data", str(tmp_path), "--out", str(tmp_path / "r2"), "--resume"]) == 2


@pytest.mark.slow
def test_two_process_ddp_on_cpu(shared_data, tmp_path):
    """torchrun with 2 gloo processes: each rank trains on half of the windows, rank 0 writes."""
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
           "-m", "predictor.cli.train", "--data", str(shared_data), "--out", str(out), "--preset", "mlp",
           "--epochs", "1", "--batch-size", "4", "--max-windows", "40", "--val-windows", "16", "--threads", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    state = ckpt.read_checkpoint(out / "ckpt" / "epoch_001.pt")
    assert state["global_step"] == 5  # 40 windows / 2 ranks / batch 4
    ckpt.load_checkpoint(out / "best.pt")


def test_init_fine_tunes_from_a_checkpoint(shared_data, tmp_path):
    """--init starts from the checkpoint's weights: with lr = 0 they come out unchanged."""
    first = tmp_path / "first"
    train(tiny_config(shared_data, epochs=1, max_windows=16), first)
    cfg = tiny_config(shared_data, epochs=1, max_windows=16, lr=0.0, seed=5, init=str(first / "best.pt"))
    second = tmp_path / "second"
    train(cfg, second)
    a, b = weights(first / "best.pt"), weights(second / "best.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    fresh = tiny_config(shared_data, epochs=1, max_windows=16, lr=0.0, seed=5)
    train(fresh, tmp_path / "fresh")
    c = weights(tmp_path / "fresh" / "best.pt")
    assert not all(torch.equal(a[k], c[k]) for k in a)  # without --init: other (seed-5) weights
