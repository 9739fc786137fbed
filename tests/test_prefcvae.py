"""PrefCVAE: the paper's two equations, their gradient sign, and model-agnostic training."""

from __future__ import annotations

import math

import pytest
import torch

from common.errors import InputError
from predictor.config import load_config
from predictor.model import beta
from predictor.model.mlp_cvae import MLPCVAE
from predictor.prefcvae import (
    PrefConfig,
    SemanticDim,
    preference_loss,
    preference_probability,
    preference_term,
    sample_pairs,
)


def synthetic_batch(b: int, n: int, seed: int) -> dict:
    """Straight-line agents whose future speed differs from the past one (the latent must carry it)."""
    g = torch.Generator().manual_seed(seed)
    heading = torch.rand(b, n, generator=g) * 2 * math.pi
    v_past = torch.rand(b, n, generator=g) * 10
    v_fut = (v_past + torch.randn(b, n, generator=g) * 3).clamp_min(0)
    origin = torch.randn(b, n, 2, generator=g) * 20
    d = torch.stack([heading.cos(), heading.sin()], -1)  # [B, N, 2]
    tp = torch.arange(-3, 1).float() * 0.5  # past times
    tf = torch.arange(1, 13).float() * 0.5
    past = origin[:, :, None] + (v_past[..., None, None] * tp[:, None]) * d[:, :, None]
    fut = origin[:, :, None] + (v_fut[..., None, None] * tf[:, None]) * d[:, :, None]
    return {"past": past, "past_mask": torch.ones(b, n, 4, dtype=torch.bool), "fut": fut,
            "fut_mask": torch.ones(b, n, 12, dtype=torch.bool), "heading": heading[..., None].expand(b, n, 4),
            "vel": (v_past[..., None, None] * d[:, :, None]).expand(b, n, 4, 2), "size": torch.ones(b, n, 2),
            "category": torch.zeros(b, n, dtype=torch.long), "agent_mask": torch.ones(b, n, dtype=torch.bool)}


def test_probability_matches_hand_computed_values():
    z0, z1 = torch.tensor(0.2), torch.tensor(0.6)
    # m0 - m1 = 0.1, eta = 10: sigmoid(1) = 0.7310586
    p = preference_probability(z0, z1, torch.tensor(1.1), torch.tensor(1.0), 10.0)
    assert float(p) == pytest.approx((0.4 * 0.7310586 + 0.2) / 0.8, abs=1e-6)  # 0.6155293
    # equal metrics: sigmoid(0) = 0.5 -> P = 0.5 whatever the latents
    assert float(preference_probability(z0, z1, torch.tensor(3.0), torch.tensor(3.0), 10.0)) == pytest.approx(0.5)
    # the bounds: z0/(z0+z1) when m0 << m1, z1/(z0+z1) when m0 >> m1
    assert float(preference_probability(z0, z1, torch.tensor(0.0), torch.tensor(100.0), 10.0)) == pytest.approx(0.25)
    assert float(preference_probability(z0, z1, torch.tensor(100.0), torch.tensor(0.0), 10.0)) == pytest.approx(0.75)


def test_loss_matches_hand_computed_values():
    z0, z1 = torch.tensor(0.2), torch.tensor(0.6)
    p = (0.4 * 0.7310586 + 0.2) / 0.8
    expected = -(p * math.log(0.25) + (1 - p) * math.log(0.75))  # 0.9639...
    got = preference_loss(z0, z1, torch.tensor(1.1), torch.tensor(1.0), 10.0)
    assert float(got) == pytest.approx(expected, abs=1e-6)
    # element-wise on tensors
    zz0 = torch.tensor([0.2, 0.1]); zz1 = torch.tensor([0.6, 0.9])  # noqa: E702
    out = preference_loss(zz0, zz1, torch.tensor([1.1, 5.0]), torch.tensor([1.0, 2.0]), 10.0)
    assert out.shape == (2,)
    assert float(out[0]) == pytest.approx(expected, abs=1e-6)


def test_misaligned_pairs_cost_more_and_gradient_pushes_toward_alignment():
    z0, z1 = torch.tensor([0.3]), torch.tensor([0.7])
    aligned = preference_loss(z0, z1, torch.tensor([2.0]), torch.tensor([3.0]), 10.0)
    misaligned = preference_loss(z0, z1, torch.tensor([3.0]), torch.tensor([2.0]), 10.0)
    assert float(misaligned) > float(aligned) + 0.1
    m0 = torch.tensor([2.6], requires_grad=True)
    m1 = torch.tensor([2.5], requires_grad=True)  # slightly misaligned: m0 > m1 with z0 < z1
    preference_loss(z0, z1, m0, m1, 10.0).sum().backward()
    assert float(m0.grad) > 0 and float(m1.grad) < 0  # descent lowers m0 and raises m1


def test_pairs_sorted_on_the_semantic_dim_only():
    z = sample_pairs((64, 8), 3, [SemanticDim(0, "average_velocity"), SemanticDim(2, "lateral_displacement")],
                     (0.05, 0.95), "cpu", torch.Generator().manual_seed(0))
    assert z.shape == (64, 8, 4, 3)
    assert (z[:, :, 0, 0] < z[:, :, 1, 0]).all() and (z[:, :, 2, 2] < z[:, :, 3, 2]).all()
    assert 0.3 < float((z[:, :, 0, 2] < z[:, :, 1, 2]).float().mean()) < 0.7  # other dims unordered
    assert float(z.min()) >= 0.05 and float(z.max()) <= 0.95


def test_shared_rest_pairs_differ_on_their_own_dim_only():
    """``pair_rest: shared``: both samples of a pair carry the same values on every dim but the pair's
    semantic dim (the other knob included), which stays sorted and drawn twice."""
    dims = [SemanticDim(0, "average_velocity"), SemanticDim(2, "lateral_displacement")]
    z = sample_pairs((64, 8), 3, dims, (0.05, 0.95), "cpu", torch.Generator().manual_seed(0), shared_rest=True)
    for p, own in enumerate((0, 2)):
        a, b = z[:, :, 2 * p], z[:, :, 2 * p + 1]
        rest = [d for d in range(3) if d != own]
        assert torch.equal(a[..., rest], b[..., rest])
        assert (a[..., own] < b[..., own]).all()
    assert not torch.equal(z[:, :, 0, 1], z[:, :, 2, 1])  # each pair has its own draw of the rest
    with pytest.raises(InputError, match="pref.pair_rest"):
        load_config("small", overrides={"pref": {"pair_rest": "both"}})


def test_use_rate_zero_contributes_nothing_and_one_uses_every_pair():
    torch.manual_seed(0)
    model = MLPCVAE(nz=2, hidden=32)
    batch = synthetic_batch(4, 3, 0)
    ctx = model.context(batch)
    loss0, _ = preference_term(model, ctx, batch, PrefConfig(use_rate=0.0))
    assert float(loss0.detach()) == 0.0
    loss1, stats = preference_term(model, ctx, batch, PrefConfig(use_rate=1.0, weight=2.0))
    assert float(loss1.detach()) == pytest.approx(2.0 * stats["lpref_average_velocity"], rel=1e-5)


def test_each_semantic_dim_carries_its_own_share_of_lambda():
    torch.manual_seed(0)
    model = MLPCVAE(nz=2, hidden=32)
    batch = synthetic_batch(4, 3, 0)
    ctx = model.context(batch)
    dims = [SemanticDim(0, "average_velocity", 1.0), SemanticDim(1, "lateral_displacement", 4.0)]
    gen = torch.Generator().manual_seed(1)
    loss, stats = preference_term(model, ctx, batch, PrefConfig(use_rate=1.0, weight=2.0, dims=dims), gen)
    expected = 2.0 * (1.0 * stats["lpref_average_velocity_0"] + 4.0 * stats["lpref_lateral_displacement_1"])
    assert float(loss.detach()) == pytest.approx(expected, rel=1e-5)


def test_a_semantic_dim_can_have_its_own_oracle_sharpness(tmp_path):
    """SemanticDim.eta replaces PrefConfig.eta for that dim only (a metric in other units needs another one)."""
    from predictor.config import load_config
    from predictor.prefcvae import preference_loss

    torch.manual_seed(0)
    model = MLPCVAE(nz=2, hidden=32)
    batch = synthetic_batch(4, 3, 0)
    ctx = model.context(batch)
    terms = {}
    for eta in (None, 10.0, 50.0):
        dims = [SemanticDim(0, "average_velocity"), SemanticDim(1, "lateral_displacement", 1.0, eta)]
        _, terms[eta] = preference_term(model, ctx, batch, PrefConfig(use_rate=1.0, eta=10.0, dims=dims),
                                        torch.Generator().manual_seed(1))
    assert terms[None] == terms[10.0]  # None: the shared eta
    assert terms[50.0]["lpref_average_velocity_0"] == terms[None]["lpref_average_velocity_0"]
    assert terms[50.0]["lpref_lateral_displacement_1"] != terms[None]["lpref_lateral_displacement_1"]
    z0, z1, m0, m1 = torch.tensor(0.3), torch.tensor(0.6), torch.tensor(1.0), torch.tensor(1.08)
    assert preference_loss(z0, z1, m0, m1, 50.0) < preference_loss(z0, z1, m0, m1, 10.0)  # aligned: sharper = lower
    cfg = tmp_path / "eta.yaml"
    cfg.write_text("pref:\n  dims:\n    - {dim: 0, metric: average_velocity}\n"
                   "    - {dim: 1, metric: lateral_displacement, eta: 50}\n")
    assert [d.eta for d in load_config("small", cfg).pref.dims] == [None, 50.0]


def test_a_bad_semantic_dim_weight_is_a_one_line_error(tmp_path):
    from common.errors import InputError
    from predictor.config import load_config

    bad = tmp_path / "bad.yaml"
    bad.write_text("pref:\n  dims:\n    - {dim: 0, metric: average_velocity, weight: -1}\n")
    with pytest.raises(InputError, match=r"pref.dims\[0\].weight must be a positive number"):
        load_config("small", bad)
    bad.write_text("pref:\n  dims:\n    - {dim: 0, metric: average_velocity, eta: 0}\n")
    with pytest.raises(InputError, match=r"pref.dims\[0\].eta must be a positive number"):
        load_config("small", bad)


def _traversal_velocities(model, batch):
    ctx = model.context(batch)
    a, b = model.prior(ctx)
    levels = torch.linspace(0.1, 0.9, 9)
    z = beta.mode(a, b).unsqueeze(2).repeat(1, 1, 9, 1)
    z[..., 0] = levels
    pred = model.decode(ctx, z)  # [B, N, 9, 12, 2]
    start = batch["past"][:, :, None, -1:, :].expand(*pred.shape[:3], 1, 2)
    path = torch.cat([start, pred], dim=-2)
    return (path[..., 1:, :] - path[..., :-1, :]).norm(dim=-1).sum(-1) / 6.0  # [B, N, 9]


def _train_mlp(use_rate: float, steps: int = 300):
    """Recon + KL (+ the preference term): a CVAE unrelated to beta-AgentFormer."""
    torch.manual_seed(0)
    model = MLPCVAE(nz=2, hidden=64)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    cfg = PrefConfig(use_rate=use_rate, weight=16.0)
    for step in range(steps):
        batch = synthetic_batch(16, 4, step)
        ctx = model.context(batch)
        a_p, b_p = model.prior(ctx)
        a_q, b_q = model.posterior(ctx, batch["fut"], batch["fut_mask"])
        z = beta.rsample(a_q, b_q).unsqueeze(2)
        recon = ((model.decode(ctx, z)[:, :, 0] - batch["fut"]) ** 2).sum((-1, -2)).mean()
        loss = recon + beta.kl_clipped(a_q, b_q, a_p, b_p, 2.0).mean()
        if use_rate > 0:
            loss = loss + preference_term(model, ctx, batch, cfg)[0]
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model


def test_a_tiny_mlp_cvae_becomes_monotonic_in_the_semantic_latent():
    batch = synthetic_batch(32, 4, 10_000)
    model = _train_mlp(1.0)
    with torch.no_grad():
        vel_pref = _traversal_velocities(model, batch)
    viol_pref = float((vel_pref.diff(dim=-1) < 0).any(-1).float().mean())
    spread = float((vel_pref[..., -1] - vel_pref[..., 0]).mean())
    assert viol_pref <= 0.05, viol_pref
    assert spread > 2.0, spread  # the knob moves the speed by metres per second
