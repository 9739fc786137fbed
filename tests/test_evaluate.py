"""`prefcvae evaluate` end to end on a tiny MLP trained on the shared nuScenes data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmarks.cli import main as cli
from predictor import evaluate as ev
from predictor import metrics
from predictor.data import TrajectoryDataset, collate_windows, eval_mask
from predictor.model.interface import TrajectoryCVAE

REPORT_KEYS = ("minADE_5", "minFDE_5", "vel_min", "vel_max", "monotonic", "vr_agent", "vr_minibatch", "vr_scene",
               "jsd", "loglik_mode", "mode_dev", "n_scenes", "n_windows", "n_agents", "per_level", "beta_fits",
               "checkpoint", "split", "semantic_dim", "semantic_metric")
MAX_WINDOWS = 48


@pytest.fixture(scope="module")
def tiny_run(shared_data, tmp_path_factory) -> Path:
    """A 2-epoch MLP run (real training on 128 train windows); its epoch checkpoints differ."""
    out = tmp_path_factory.mktemp("run")
    rc = cli(["train", "--data", str(shared_data), "--out", str(out), "--preset", "mlp", "--epochs", "2",
              "--max-windows", "128", "--val-windows", "16", "--threads", "1", "--seed", "0"])
    assert rc == 0
    return out


def _evaluate(shared_data, ckpt, out: Path, *extra) -> tuple[int, dict]:
    rc = cli(["evaluate", "--checkpoint", str(ckpt), "--data", str(shared_data), "--split", "val",
              "--out", str(out), "--max-windows", str(MAX_WINDOWS), "--quiet", *extra])
    return rc, (json.loads(out.read_text()) if rc == 0 else {})


def test_evaluate_writes_every_key_and_figures(shared_data, tiny_run, tmp_path):
    rc, rep = _evaluate(shared_data, tiny_run / "ckpt" / "epoch_002.pt", tmp_path / "r.json",
                        "--plots", str(tmp_path / "plots"), "--scene", "scene-0006")
    assert rc == 0
    for key in REPORT_KEYS:
        assert key in rep, key
    for key in ("vr_agent", "vr_minibatch", "vr_scene"):
        assert 0.0 <= rep[key] <= 1.0
    assert 0.0 <= rep["jsd"] <= np.log(2) and 0.0 <= rep["mode_dev"] <= 1.0
    assert rep["vel_min"] <= rep["vel_max"] and rep["minADE_5"] <= rep["minFDE_5"] * 2
    assert len(rep["per_level"]["ade"]) == len(rep["per_level"]["mean_velocity"]) == len(rep["beta_fits"]) == 9
    assert rep["vr_agent"] == pytest.approx(rep["violating_agents"] / rep["n_agents"])
    assert rep["vr_minibatch"] == pytest.approx(rep["violating_windows"] / rep["n_windows"])
    assert rep["monotonic"] == bool(np.all(np.diff(rep["per_level"]["mean_velocity"]) > 0))
    assert rep["semantic_metric"] == "average_velocity" and rep["semantic_dim"] == 0
    cov = rep["coverage"]
    assert list(cov) == ["controlled", "random", "inferred", "mode", "cv", "static"] and all(list(c) == ["1", "3", "5", "9"]
                                                                                 for c in cov.values())
    rnd = [cov["random"][k]["minADE"] for k in ("1", "3", "5", "9")]
    assert all(b <= a for a, b in zip(rnd, rnd[1:]))  # nested prior draws: more samples never cover worse
    assert cov["mode"]["1"] == cov["mode"]["9"] and cov["cv"]["1"] == cov["cv"]["9"]
    assert all(0.0 <= c[k]["miss_rate"] <= 1.0 and c[k]["minADE"] <= c[k]["minFDE"] * 2 for c in cov.values() for k in c)
    for name in ("traversal_scene-0006.png", "beta_fits.png", "coverage.png"):
        png = tmp_path / "plots" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_counts_match_the_dataset(shared_data, tiny_run, tmp_path):
    rc, rep = _evaluate(shared_data, tiny_run / "ckpt" / "epoch_002.pt", tmp_path / "r.json")
    assert rc == 0
    ds = TrajectoryDataset(shared_data, "val", use_map=False)
    idx = ev.window_subset(len(ds), MAX_WINDOWS)
    masks = [eval_mask(collate_windows([ds[i]]))[0] for i in idx]
    assert rep["n_agents"] == sum(int(m.sum()) for m in masks)
    assert rep["n_windows"] == sum(int(m.any()) for m in masks)
    assert rep["n_scenes"] == len({ds.window_key(i)[0] for i, m in zip(idx, masks) if m.any()})


def test_same_seed_same_report_and_cross_encoder(shared_data, tiny_run, tmp_path):
    ckpt2, ckpt1 = tiny_run / "ckpt" / "epoch_002.pt", tiny_run / "ckpt" / "epoch_001.pt"
    _, a = _evaluate(shared_data, ckpt2, tmp_path / "a.json")
    _, b = _evaluate(shared_data, ckpt2, tmp_path / "b.json", "--encoder-checkpoint", str(ckpt2))
    _, c = _evaluate(shared_data, ckpt2, tmp_path / "c.json", "--encoder-checkpoint", str(ckpt1))
    # the encoder of a separately loaded copy of the same weights changes nothing
    for key in ("minADE_5", "vr_agent", "jsd", "loglik_mode", "mode_dev"):
        assert a[key] == b[key], key
    # another model's encoder: same decoder (same accuracy and traversal), other encoder metrics
    assert c["encoder_checkpoint"] == str(ckpt1)
    assert (c["minADE_5"], c["vel_min"], c["vr_agent"]) == (a["minADE_5"], a["vel_min"], a["vr_agent"])
    assert c["beta_fits"] != a["beta_fits"]


def _one_line_exit_2(capsys, argv) -> str:
    rc = cli(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "error" in err
    return err


def test_missing_and_corrupt_checkpoint_exit_2(shared_data, tmp_path, capsys):
    base = ["evaluate", "--data", str(shared_data), "--out", str(tmp_path / "r.json")]
    err = _one_line_exit_2(capsys, [*base, "--checkpoint", str(tmp_path / "nope.pt")])
    assert "nope.pt" in err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage" * 100)
    assert "bad.pt" in _one_line_exit_2(capsys, [*base, "--checkpoint", str(bad)])
    assert not (tmp_path / "r.json").exists()


def test_split_without_windows_or_folder_exit_2(shared_data, tiny_run, tmp_path, capsys):
    root = tmp_path / "data"
    (root / "label" / "short").mkdir(parents=True)
    # two frames of one car: far too short for a 4 + 12 frame window
    rows = [f"{f} 1 Car -1 -1 -1 -1 -1 -1 -1 1.8 1.5 4.5 {f * 2.0} 0.0 0.0 0.0 1" for f in (0, 1)]
    (root / "label" / "short" / "scene-9999.txt").write_text("\n".join(rows) + "\n")
    base = ["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", str(root), "--out", str(tmp_path / "r.json")]
    assert "no prediction windows" in _one_line_exit_2(capsys, [*base, "--split", "short"])
    assert "split folder not found" in _one_line_exit_2(capsys, [*base, "--split", "test"])


def test_unknown_plot_scene_exit_2(shared_data, tiny_run, tmp_path, capsys):
    err = _one_line_exit_2(capsys, ["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", str(shared_data),
                                    "--out", str(tmp_path / "r.json"), "--max-windows", "8", "--quiet",
                                    "--plots", str(tmp_path / "p"), "--scene", "scene-nope"])
    assert "scene-nope" in err


class ConstantSpeedCVAE(TrajectoryCVAE):
    """A hand-built CVAE with a known answer: z_0 sets the speed, straight ahead along the heading."""

    arch = "constant_speed"

    def __init__(self, nz: int = 2, v0: float = 2.0, dv: float = 10.0):
        super().__init__()
        self.nz, self.v0, self.dv = nz, v0, dv

    def context(self, batch):
        return {"origin": batch["past"][..., -1, :], "heading": batch["heading"][..., -1]}

    def prior(self, ctx):
        ones = torch.ones(*ctx["heading"].shape, self.nz)
        return 2 * ones, 2 * ones

    def decode(self, ctx, z):
        v = self.v0 + self.dv * z[..., 0]  # [B, N, S]
        t = torch.arange(1, 13) * 0.5  # [12]
        direction = torch.stack([torch.cos(ctx["heading"]), torch.sin(ctx["heading"])], -1)  # [B, N, 2]
        return ctx["origin"][:, :, None, None] + (v[..., None, None] * t[:, None]) * direction[:, :, None, None]

    def posterior(self, ctx, fut, fut_mask):
        step = torch.diff(torch.cat([ctx["origin"][:, :, None], fut], 2), dim=2).norm(dim=-1).mean(-1)  # [B, N]
        z = ((step / 0.5 - self.v0) / self.dv).clamp(0.01, 0.99)[..., None].expand(*step.shape, self.nz)
        return 1 + 2000 * z, 1 + 2000 * (1 - z)  # a sharp Beta with its mode at z


@pytest.fixture(scope="module")
def few_batches(shared_data):
    ds = TrajectoryDataset(shared_data, "val", use_map=False, scenes=["scene-0001", "scene-0002", "scene-0006"])
    return [collate_windows([ds[i] for i in range(j, min(j + 8, len(ds)))]) for j in range(0, len(ds), 8)]


def test_coverage_against_a_hand_case():
    from common.modes import Mode
    from predictor.api import baseline_futures
    from predictor.coverage import best_of, summarize_coverage
    from predictor.inputs import fill_missing

    # one agent moving +1 m per 0.5 s frame along x, observed at frames 1..3 (frame 0 missing)
    past = np.array([[[0.0, 0.0], [-2.0, 0.0], [-1.0, 0.0], [0.0, 0.0]]])
    mask = np.array([[False, True, True, True]])
    filled = fill_missing(past, mask)
    t = np.arange(1, 13, dtype=float)
    np.testing.assert_allclose(baseline_futures(filled, mask, Mode.CV, 1)[0, 0, :, 0], t)
    assert np.all(baseline_futures(filled, mask, Mode.STATIC, 1) == 0)
    gt = np.stack([np.arange(1, 13, dtype=float), np.zeros(12)], -1)  # the truth: constant velocity
    pred = np.stack([gt + [0.0, 3.0], gt + [0.0, 1.0]])[None]  # two futures, 3 m and 1 m to the side
    ade, fde = best_of(pred, gt[None])
    assert ade[0] == pytest.approx(1.0) and fde[0] == pytest.approx(1.0)
    res = {"cov_ade/random/1": np.array([3.0, 1.0]), "cov_fde/random/1": np.array([3.0, 1.0]),
           "cov_ade/random/3": np.array([1.0, 1.0]), "cov_fde/random/3": np.array([1.5, 0.5])}
    assert summarize_coverage(res) == {"random": {"1": {"minADE": 2.0, "minFDE": 2.0, "miss_rate": 0.5},
                                                  "3": {"minADE": 1.0, "minFDE": 1.0, "miss_rate": 0.0}}}


def test_known_answer_model(few_batches):
    model = ConstantSpeedCVAE()
    res = ev.run_batches(model, model, few_batches, ev.Semantic(), progress=False)
    rep = ev.summarize(res)
    # speed 2 + 10 z exactly: the traversal spans 3 .. 11 m/s for every agent, without a violation
    assert rep["vel_min"] == pytest.approx(3.0, abs=1e-3) and rep["vel_max"] == pytest.approx(11.0, abs=1e-3)
    assert rep["monotonic"] and rep["vr_agent"] == rep["vr_minibatch"] == rep["vr_scene"] == 0.0
    np.testing.assert_allclose(rep["per_level"]["mean_velocity"], 2 + 10 * metrics.TRAVERSAL_LEVELS, atol=1e-3)
    # the posterior recovers each level: near-zero mode deviation, nearly disjoint fits
    assert rep["mode_dev"] < 0.005 and rep["jsd"] > 0.6
    scenes = {s for b in few_batches for s, m in zip(b["scene"], eval_mask(b)) if m.any()}
    assert rep["n_scenes"] == len(scenes) >= 2
    assert rep["n_agents"] == int(sum(eval_mask(b).sum() for b in few_batches))


def test_reversed_model_violates_everywhere(few_batches):
    model = ConstantSpeedCVAE(v0=12.0, dv=-10.0)  # speed falls as z rises
    rep = ev.summarize(ev.run_batches(model, model, few_batches, ev.Semantic(), progress=False))
    assert rep["vr_agent"] == rep["vr_minibatch"] == rep["vr_scene"] == 1.0 and not rep["monotonic"]


def test_summary_with_one_agent_has_no_encoder_fit():
    res = {"min_ade": np.ones(1), "min_fde": np.ones(1), "ade": np.ones((1, 9)), "fde": np.ones((1, 9)),
           "metric": np.arange(9.0)[None], "gt_metric": np.ones(1), "z_hat": np.full((1, 9), 0.5),
           "window": np.zeros(1, int), "scene": np.array(["s"], dtype=object),
           "window_scene": np.array(["s"], dtype=object), "window_frame": np.zeros(1, int)}
    rep = ev.summarize(res)
    assert rep["jsd"] is None and rep["beta_fits"] == [] and rep["vr_agent"] == 0.0
