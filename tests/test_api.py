"""The Predictor API: shapes for every mode, controlled ordering, equivariance, NaN frames, baselines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from common.errors import InputError
from predictor import api
from predictor.api import Predictor

MLP_CKPT = Path(api.__file__).resolve().parent / "checkpoints" / "nuscenes-mlp.pt"


def straight_history(speeds, headings, origin=(300.0, -120.0)) -> np.ndarray:
    """[A, 4, 2] agents driving straight at ``speeds`` along ``headings`` (2 Hz, oldest first)."""
    speeds, headings = np.asarray(speeds, float), np.asarray(headings, float)
    t = np.arange(-3, 1) * 0.5
    d = np.stack([np.cos(headings), np.sin(headings)], -1)  # [A, 2]
    return np.asarray(origin) + (speeds[:, None, None] * t[None, :, None]) * d[:, None, :]


def mean_speed(history: np.ndarray, fut: np.ndarray) -> np.ndarray:
    """Average velocity [A, k] of futures [A, k, 12, 2] from the current position."""
    start = np.broadcast_to(history[:, None, -1:, :], (*fut.shape[:2], 1, 2))
    path = np.concatenate([start, fut], axis=2)
    return np.linalg.norm(np.diff(path, axis=2), axis=-1).sum(-1) / 6.0


@pytest.fixture(scope="module")
def mlp() -> Predictor:
    return Predictor.from_checkpoint(MLP_CKPT)


@pytest.fixture(scope="module")
def agentformer() -> Predictor:
    """An untrained small beta-AgentFormer: checks the API's batch against the real model."""
    from predictor.config import load_config
    from predictor.model import build_model

    torch.manual_seed(0)
    cfg = load_config("small")
    model = build_model("beta_agentformer", **{k: v for k, v in cfg.model.items() if k != "arch"}).eval()
    return Predictor(model, {"config": cfg.to_dict()})


def test_default_checkpoint_path():
    assert api.DEFAULT_CHECKPOINT.name == "nuscenes-prefcvae.pt"
    assert api.DEFAULT_CHECKPOINT.parent.name == "checkpoints"


@pytest.mark.parametrize("mode", api.MODES)
@pytest.mark.parametrize("k", [1, 5, 9])
def test_shapes_for_every_mode(mlp, mode, k):
    hist = straight_history([0.0, 5.0, 12.0], [0.0, 1.0, -2.0]).astype(np.float32)
    out = mlp.predict(hist, mode, k, seed=0)
    assert out.shape == (3, k, 12, 2) and out.dtype == np.float64 and np.isfinite(out).all()
    assert mlp.predict(np.zeros((0, 4, 2)), mode, k).shape == (0, k, 12, 2)


@pytest.mark.parametrize("name", ["nuscenes-mlp.pt", "nuscenes-prefcvae.pt", "sim-prefcvae.pt"])
def test_shipped_prefcvae_checkpoints_are_controllable(name):
    """The semantic latent of every shipped PrefCVAE model orders its futures by speed, agent by agent."""
    model = Predictor.from_checkpoint(MLP_CKPT.parent / name)
    hist = straight_history(np.linspace(1, 14, 12), np.linspace(-3, 3, 12))
    vel = mean_speed(hist, model.predict(hist, "controlled", 9))  # [A, 9]
    assert (np.diff(vel.mean(0)) > 0).all()
    assert (np.diff(vel, axis=1) > 0).all(axis=1).mean() >= 0.9
    assert (vel[:, -1] - vel[:, 0]).mean() > 2.0  # m/s: the knob means something


def test_controlled_levels_are_ordered_by_speed(mlp):
    hist = straight_history(np.linspace(1, 14, 12), np.linspace(-3, 3, 12))
    vel = mean_speed(hist, mlp.predict(hist, "controlled", 9))  # [A, 9]
    # per-agent levels: agent 0 gets them reversed, the others the default grid
    levels = np.tile(np.linspace(0.1, 0.9, 9), (12, 1))
    levels[0] = levels[0][::-1]
    vel2 = mean_speed(hist, mlp.predict(hist, "controlled", 9, levels=levels))
    assert vel2[0, 0] > vel2[0, -1] and np.allclose(vel2[1:], vel[1:], atol=1e-4)
    shared = mlp.predict(hist, "controlled", 3, levels=[0.2, 0.5, 0.8])
    assert np.allclose(shared[:, 1], mlp.predict(hist, "controlled", 1)[:, 0], atol=1e-4)  # k = 1 -> 0.5


@pytest.mark.parametrize("mode", ["controlled", "random", "mode", "cv", "static"])
def test_translation_equivariance(mlp, agentformer, mode):
    hist = straight_history([3.0, 8.0, 0.0, 11.0], [0.3, 2.0, 0.0, -1.2])
    shift = np.array([153.25, -87.5])
    for p, tol in ((mlp, 1e-3), (agentformer, 1e-2)):
        a = p.predict(hist, mode, 5, seed=3)
        b = p.predict(hist + shift, mode, 5, seed=3)
        assert np.allclose(b - shift, a, atol=tol), (mode, np.abs(b - shift - a).max())


def test_rotation_equivariance_with_headings_from_the_history(mlp):
    hist = straight_history([4.0, 9.0], [0.2, 1.7], origin=(0.0, 0.0))
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])  # +90 degrees about the origin
    a = mlp.predict(hist, "controlled", 5)
    b = mlp.predict(hist @ rot.T, "controlled", 5)
    assert np.allclose(b, a @ rot.T, atol=1e-3)


def test_nan_frames_are_masked(mlp, agentformer):
    hist = straight_history([6.0, 6.0, 6.0, 6.0], [0.0, 0.0, 1.0, 1.0])
    hist[1, :2] = np.nan  # two missing old frames
    hist[2, 3] = np.nan  # the current frame missing: extrapolated from the others
    hist[3] = np.nan  # never observed
    for p in (mlp, agentformer):
        for mode in api.MODES:
            out = p.predict(hist, mode, 4, seed=0)
            assert np.isfinite(out[:3]).all(), mode
            assert np.isnan(out[3]).all(), mode
    cv = mlp.predict(hist, "cv", 1)
    assert np.allclose(cv[1, 0, 0], hist[1, 3] + [3.0, 0.0], atol=1e-4)  # 6 m/s along x, 0.5 s on
    assert np.allclose(cv[2, 0, -1] - cv[2, 0, 0], 11 * 3.0 * np.array([np.cos(1.0), np.sin(1.0)]), atol=1e-3)


def test_random_mode_is_seeded(mlp):
    hist = straight_history([5.0, 10.0], [0.0, 0.5])
    a, b = mlp.predict(hist, "random", 5, seed=7), mlp.predict(hist, "random", 5, seed=7)
    assert np.array_equal(a, b)
    assert not np.allclose(a, mlp.predict(hist, "random", 5, seed=8))
    assert np.allclose(mlp.predict(hist, "mode", 3)[:, 0], mlp.predict(hist, "mode", 3)[:, 2])


def test_baseline_predictor():
    p = Predictor.baseline()
    hist = straight_history([10.0], [0.0], origin=(1.0, 2.0))
    cv = p.predict(hist, "cv", 2)
    assert np.allclose(cv[0, 0, :, 0], 1.0 + 5.0 * np.arange(1, 13)) and np.allclose(cv[0, :, :, 1], 2.0)
    assert np.allclose(p.predict(hist, "static", 3), np.array([1.0, 2.0]))
    for mode in ("controlled", "random", "mode"):
        with pytest.raises(InputError, match="needs a checkpoint"):
            p.predict(hist, mode, 5)


def test_bad_input(mlp):
    hist = straight_history([5.0], [0.0])
    with pytest.raises(InputError, match=r"^predict: unknown mode 'fast' \(choose from controlled, random, "):
        mlp.predict(hist, "fast", 5)
    with pytest.raises(InputError, match="is the simulator's own future"):
        mlp.predict(hist, "oracle", 1)
    with pytest.raises(InputError, match="history must be"):
        mlp.predict(np.zeros((2, 3, 2)), "mode", 5)
    with pytest.raises(InputError, match="k: must be"):
        mlp.predict(hist, "mode", 0)
    with pytest.raises(InputError, match="levels must be"):
        mlp.predict(hist, "controlled", 5, levels=[0.1, 0.2])
    with pytest.raises(InputError, match="sizes must be"):
        mlp.predict(hist, "controlled", 5, sizes=np.ones((1, 3)))
    with pytest.raises(InputError, match="headings must be"):
        mlp.predict(hist, "controlled", 5, headings=np.ones((2,)))
