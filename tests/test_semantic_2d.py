"""Two semantic knobs: the controlled plane layout, per-dim levels, and per-dim evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import InputError
from common.modes import LEVEL_RANGE, Mode, plane_levels
from predictor.api import Predictor
from predictor.model import build_model


def test_plane_layout_is_a_grid_at_squares_and_a_plus_otherwise():
    g = np.array([0.1, 0.5, 0.9])
    np.testing.assert_allclose(plane_levels(9), [[a, b] for a in g for b in g])
    np.testing.assert_allclose(plane_levels(4), [[0.1, 0.1], [0.1, 0.9], [0.9, 0.1], [0.9, 0.9]])
    np.testing.assert_allclose(plane_levels(5), [[0.5, 0.5], [0.1, 0.5], [0.9, 0.5], [0.5, 0.1], [0.5, 0.9]])
    np.testing.assert_allclose(plane_levels(1), [[0.5, 0.5]])
    np.testing.assert_allclose(plane_levels(2), [[0.1, 0.5], [0.9, 0.5]])
    for k in range(1, 17):
        lv = plane_levels(k)
        assert lv.shape == (k, 2) and len({tuple(p) for p in lv.round(9)}) == k  # k distinct points
        assert lv.min() >= LEVEL_RANGE[0] - 1e-12 and lv.max() <= LEVEL_RANGE[1] + 1e-12
    np.testing.assert_array_equal(Mode.CONTROLLED.default_levels(5, 2), plane_levels(5))
    np.testing.assert_allclose(Mode.CONTROLLED.default_levels(3), [0.1, 0.5, 0.9])
    with pytest.raises(InputError, match="1 or 2 semantic dims"):
        Mode.CONTROLLED.default_levels(3, 3)


@pytest.fixture(scope="module")
def two_dim():
    """A small beta-AgentFormer with random weights whose config names two semantic dims."""
    import torch

    from predictor.model.agentformer import SMALL

    torch.manual_seed(0)
    model = build_model("beta_agentformer", **SMALL).eval()
    with torch.no_grad():  # a fresh decoder predicts constant velocity whatever z is: perturb it
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    info = {"config": {"pref": {"dims": [{"dim": 0, "metric": "average_velocity"},
                                         {"dim": 1, "metric": "lateral_displacement"}]}}}
    return Predictor(model, info)


def _hist(n=2):
    t = np.arange(-3, 1)[:, None] * [10.0, 0.0]
    return np.stack([t + [100.0 * a, 4.0 * a] for a in range(n)])  # 100 m apart: a window each


def test_a_two_dim_predictor_takes_one_level_per_dim(two_dim):
    assert two_dim.semantic_dims == [0, 1]
    h = _hist()
    default = two_dim.predict(h, Mode.CONTROLLED, 5)
    np.testing.assert_array_equal(default, two_dim.predict(h, Mode.CONTROLLED, 5, levels=plane_levels(5)))
    per_agent = np.stack([plane_levels(5), plane_levels(5)[::-1]])
    out = two_dim.predict(h, Mode.CONTROLLED, 5, levels=per_agent)
    np.testing.assert_allclose(out[1], default[1][::-1], atol=1e-5)  # agent 1 got the reversed layout
    # moving only dim 1 changes the futures: the second knob reaches the decoder
    a = two_dim.predict(h, Mode.CONTROLLED, 1, levels=[[0.5, 0.1]])
    b = two_dim.predict(h, Mode.CONTROLLED, 1, levels=[[0.5, 0.9]])
    assert np.abs(a - b).max() > 1e-4
    for bad, message in (([0.1, 0.5, 0.9], r"\[3, 2\] or \[2, 3, 2\]"), (np.full((3, 2), 1.5), r"\[0, 1\]"),
                         (np.zeros((2, 3, 3)), "one level per dim")):
        with pytest.raises(InputError, match=message):
            two_dim.predict(h, Mode.CONTROLLED, 3, levels=bad)


def test_evaluate_reports_every_semantic_dim(shared_data, tmp_path):
    import json
    from pathlib import Path

    from benchmarks.cli import main as cli

    cfg = Path(__file__).resolve().parents[1] / "predictor" / "configs" / "pref-2d.yaml"
    run = tmp_path / "run"
    assert cli(["train", "--data", str(shared_data), "--out", str(run), "--preset", "mlp", "--config", str(cfg),
                "--epochs", "1", "--max-windows", "64", "--val-windows", "8", "--threads", "1", "--seed", "0"]) == 0
    out = tmp_path / "r.json"
    assert cli(["evaluate", "--checkpoint", str(run / "ckpt" / "epoch_001.pt"), "--data", str(shared_data),
                "--split", "val", "--out", str(out), "--max-windows", "24", "--quiet"]) == 0
    rep = json.loads(out.read_text())
    dims = rep["per_dim"]
    assert list(dims) == ["0:average_velocity", "1:lateral_displacement"]
    assert dims["0:average_velocity"]["metric_min"] == rep["vel_min"]  # the headline keys are dim 0's
    for d in dims.values():
        assert d["metric_min"] <= d["metric_max"] and 0.0 <= d["vr_agent"] <= 1.0 and len(d["per_level"]["z"]) == 9
    assert list(rep["coverage"]["controlled"]) == ["1", "3", "5", "9"]


@pytest.mark.parametrize("name", ["nuscenes-prefcvae-2d.pt", "sim-prefcvae-2d.pt"])
def test_shipped_two_knob_checkpoints_order_both_metrics(name):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "predictor" / "checkpoints" / name
    p = Predictor.from_checkpoint(path)
    assert p.semantic_dims == [0, 1]
    speeds = np.linspace(2.0, 14.0, 8) * (3.0 if name.startswith("sim") else 1.0)
    t = np.arange(-3, 1) * 0.5
    hist = np.stack([np.stack([100.0 * a + v * t, np.zeros(4)], -1) for a, v in enumerate(speeds)])  # along +x
    g = np.linspace(0.1, 0.9, 9)
    fast = p.predict(hist, Mode.CONTROLLED, 9, levels=np.stack([g, np.full(9, 0.5)], -1))
    left = p.predict(hist, Mode.CONTROLLED, 9, levels=np.stack([np.full(9, 0.5), g], -1))
    speed = np.linalg.norm(np.diff(np.concatenate([np.repeat(hist[:, None, -1:], 9, 1), fast], 2), axis=2),
                           axis=-1).mean(-1) / 0.5  # [A, 9]
    lateral = left[:, :, -1, 1] - hist[:, None, -1, 1]  # [A, 9], left of +x is +y
    for metric in (speed, lateral):
        assert (np.diff(metric.mean(0)) > 0).all()
        assert (np.diff(metric, axis=1) > 0).all(axis=1).mean() >= 0.75
