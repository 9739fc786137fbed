"""Checkpoints: round trip, atomic writes, strip, and the clear errors for bad files."""

from __future__ import annotations

import pytest
import torch

from common.errors import InputError
from predictor import checkpoint as ckpt
from predictor.cli.checkpoint import main as checkpoint_cli
from predictor.config import load_config
from predictor.model.mlp_cvae import MLPCVAE


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(0)
    cfg = load_config("mlp").to_dict()
    model = MLPCVAE(**{k: v for k, v in cfg["model"].items() if k != "arch"})
    opt = torch.optim.Adam(model.parameters())
    path = tmp_path / "run" / "epoch_001.pt"
    ckpt.save_checkpoint(path, **ckpt.model_state(model, cfg, epoch=1, metrics={"minADE_5": 2.5},
                                                  optimizer=opt.state_dict()))
    return path, model


def test_round_trip_rebuilds_the_same_model(saved):
    path, model = saved
    loaded, info = ckpt.load_checkpoint(path)
    assert isinstance(loaded, MLPCVAE) and not loaded.training
    for (k, v), (k2, v2) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    assert info["epoch"] == 1 and info["metrics"]["minADE_5"] == 2.5
    assert info["config"]["pref"]["use_rate"] == 0.25
    assert [p.name for p in path.parent.iterdir()] == ["epoch_001.pt"]  # no temp file left behind


def test_strip_drops_training_state_and_still_loads(saved, tmp_path):
    path, _ = saved
    out = tmp_path / "small.pt"
    assert checkpoint_cli(["strip", str(path), str(out)]) == 0
    state = ckpt.read_checkpoint(out)
    assert "optimizer" not in state and state["metrics"]["minADE_5"] == 2.5
    assert out.stat().st_size < path.stat().st_size
    ckpt.load_checkpoint(out)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="nope.pt: checkpoint not found"):
        ckpt.load_checkpoint(tmp_path / "nope.pt")


def test_corrupted_file(saved, tmp_path):
    path, _ = saved
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(path.read_bytes()[:200])
    with pytest.raises(InputError, match="truncated.pt: not a readable checkpoint"):
        ckpt.load_checkpoint(bad)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(InputError, match="junk.pt: not a readable checkpoint"):
        ckpt.load_checkpoint(junk)


def test_foreign_checkpoint(tmp_path):
    foreign = tmp_path / "foreign.pt"
    torch.save({"model": {"w": torch.zeros(2)}}, foreign)
    with pytest.raises(InputError, match="foreign.pt: not a prefcvae checkpoint"):
        ckpt.load_checkpoint(foreign)
    plain = tmp_path / "weights.pt"
    torch.save(torch.zeros(3), plain)
    with pytest.raises(InputError, match="not a prefcvae checkpoint"):
        ckpt.load_checkpoint(plain)


def test_pickled_objects_are_refused(tmp_path):
    evil = tmp_path / "object.pt"
    torch.save({"format": ckpt.FORMAT, "obj": MLPCVAE()}, evil)  # a whole module needs full unpickling
    with pytest.raises(InputError, match="object.pt: not a readable checkpoint"):
        ckpt.load_checkpoint(evil)


def test_other_architecture_and_version(saved, tmp_path):
    path, _ = saved
    with pytest.raises(InputError, match="architecture 'mlp_cvae', expected 'beta_agentformer'"):
        ckpt.load_checkpoint(path, arch="beta_agentformer")
    state = ckpt.read_checkpoint(path)
    state.pop("format"), state.pop("format_version")
    old = tmp_path / "old.pt"
    ckpt.save_checkpoint(old, **{**state, "model_version": 999})
    with pytest.raises(InputError, match="old.pt: made for mlp_cvae model version 999"):
        ckpt.load_checkpoint(old)
    alien = tmp_path / "alien.pt"
    ckpt.save_checkpoint(alien, **{**state, "arch": "transformer_xl"})
    with pytest.raises(InputError, match="alien.pt: .*transformer_xl"):
        ckpt.load_checkpoint(alien)


def test_weights_that_do_not_fit(saved, tmp_path):
    path, _ = saved
    state = ckpt.read_checkpoint(path)
    state.pop("format"), state.pop("format_version")
    wrong = tmp_path / "wrong.pt"
    ckpt.save_checkpoint(wrong, **{**state, "model_cfg": {**state["model_cfg"], "hidden": 64}})
    with pytest.raises(InputError, match="wrong.pt: weights do not fit the mlp_cvae model"):
        ckpt.load_checkpoint(wrong)
