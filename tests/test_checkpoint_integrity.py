"""A checkpoint that is not what was saved never loads silently: checksum, NaN weights, bad model_cfg, resume."""

from __future__ import annotations

import shutil

import pytest
import torch

from benchmarks.cli import main
from common.errors import InputError
from predictor import checkpoint as ckpt
from predictor.training import train

SHIPPED = ckpt.Path(__file__).resolve().parents[1] / "predictor" / "checkpoints" / "sim-mlp.pt"


def _flip_inside_a_weight(src, dst):
    state = torch.load(src, weights_only=True)
    name, tensor = max(state["state_dict"].items(), key=lambda kv: kv[1].numel())
    raw = tensor.contiguous().view(torch.uint8).numpy().tobytes()
    data = bytearray(src.read_bytes())
    at = data.find(raw[:256])
    assert at > 0, "the tensor's bytes are stored uncompressed in the zip"
    for i in range(at + 512, at + 528):  # 16 bytes well inside the tensor
        data[i] ^= 0xFF
    dst.write_bytes(bytes(data))
    return name


def test_shipped_checkpoints_carry_a_valid_checksum():
    for path in SHIPPED.parent.glob("*.pt"):
        state = ckpt.read_checkpoint(path)
        assert state["weights_sha256"] == ckpt.weights_checksum(state["state_dict"])


def test_flipped_bytes_in_a_weight_are_refused(tmp_path, capsys):
    bad = tmp_path / "flipped.pt"
    _flip_inside_a_weight(SHIPPED, bad)
    with pytest.raises(InputError, match="do not match their checksum"):
        ckpt.load_checkpoint(bad)
    assert main(["evaluate", "--checkpoint", str(bad), "--data", "/nonexistent", "--out", str(tmp_path / "r.json")]) == 2
    assert "checksum" in capsys.readouterr().err


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused(tmp_path, value):
    state = torch.load(SHIPPED, weights_only=True)
    name = next(iter(state["state_dict"]))
    state["state_dict"][name].view(-1)[3] = value
    body = {k: v for k, v in state.items() if k not in ("format", "format_version", "weights_sha256")}
    ckpt.save_checkpoint(tmp_path / "nan.pt", **body)  # a valid checksum over bad weights
    with pytest.raises(InputError, match=f"'{name}' holds NaN or inf"):
        ckpt.load_checkpoint(tmp_path / "nan.pt")


def test_a_bad_model_cfg_is_one_line(tmp_path):
    state = torch.load(SHIPPED, weights_only=True)
    key = next(k for k, v in state["model_cfg"].items() if isinstance(v, int) and not isinstance(v, bool))
    state["model_cfg"][key] = -5
    body = {k: v for k, v in state.items() if k not in ("format", "format_version", "weights_sha256")}
    ckpt.save_checkpoint(tmp_path / "cfg.pt", **body)
    with pytest.raises(InputError, match="cannot build architecture") as err:
        ckpt.load_checkpoint(tmp_path / "cfg.pt")
    assert "\n" not in str(err.value)


def test_resume_skips_a_corrupt_newest_checkpoint(shared_data, tmp_path):
    from test_train import tiny_config, weights

    cfg = tiny_config(shared_data, n_train=1, epochs=2, batch_size=8, max_windows=16)
    train(cfg, tmp_path / "full")
    run = tmp_path / "run"
    shutil.copytree(tmp_path / "full", run)
    newest = sorted((run / "ckpt").glob("epoch_*.pt"))[-1]
    newest.write_bytes(newest.read_bytes()[:1000])  # cut short
    with pytest.warns(UserWarning, match=f"skipping {newest.name}"):
        train(cfg, run, resume=True)
    for a, b in zip(weights(tmp_path / "full" / "best.pt").values(), weights(run / "best.pt").values()):
        assert torch.equal(a, b)  # epoch 2 redone from epoch 1 gives the same weights


def test_a_foreign_file_is_refused_with_a_message_cut_at_a_word(tmp_path):
    bad = tmp_path / "notes.pt"
    bad.write_text("these are my notes, not a checkpoint " * 20)
    with pytest.raises(InputError, match="not a readable checkpoint") as err:
        ckpt.load_checkpoint(bad)
    # said whole, in one line: what the file is not, and how it starts
    assert str(err.value).endswith("(not a file torch.save wrote: it starts with b'thes')")
    # a torch zip that is cut short: torch's reason, cut at a word boundary
    torch_zip = tmp_path / "cut.pt"
    torch_zip.write_bytes(b"PK\x03\x04" + b"these are my notes, not a checkpoint " * 20)
    with pytest.raises(InputError, match="not a readable checkpoint") as err:
        ckpt.load_checkpoint(torch_zip)
    detail = str(err.value).split("torch: ", 1)[1]
    assert detail.endswith(")") and "\n" not in detail
    words = detail.rstrip(")").removesuffix(" ...").split()
    assert all(w.isascii() for w in words) and len(detail) < 160
