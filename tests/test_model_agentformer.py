"""beta-AgentFormer: shapes, masking, the Beta latent, determinism, caching, gradients, no-map input."""

from __future__ import annotations

import pytest
import torch

from common.errors import InputError
from predictor.data.batch import CATEGORIES, FUTURE_FRAMES, TENSOR_KEYS
from predictor.model import MODEL_VERSION, beta, build_model
from predictor.model.agentformer import PAPER, SMALL, AgentFormerConfig, BetaAgentFormer
from predictor.testing import example_batch

TINY = dict(SMALL, d_model=32, n_heads=4, d_ff=64, n_layers=2, map_patch=16, map_dim=8, dropout=0.0,
            map_dropout=0.0)
P = 16  # map patch pixels of the synthetic batches


def synthetic_batch(counts=(3, 1, 2), seed=0) -> dict:
    """example_batch plus a partial past for agent 0 of window 0 (as at the start of a scene)."""
    batch = example_batch(counts, seed=seed, patch=P)
    assert set(TENSOR_KEYS) <= set(batch)
    batch["past_mask"][0, 0, 0] = False
    batch["past"][0, 0, 0] = 0.0
    return batch


def make_model(seed=0, **overrides) -> BetaAgentFormer:
    """A small model whose output head is not zero (the trained-from-scratch init is constant velocity)."""
    torch.manual_seed(seed)
    model = build_model("beta_agentformer", **dict(TINY, **overrides))
    torch.nn.init.normal_(model.decoder.head.weight, std=0.2)
    return model.eval()


def run(model, batch, s=3, seed=1):
    """Prior, posterior and the decoded prior samples of one batch."""
    g = torch.Generator().manual_seed(seed)
    ctx = model.context(batch)
    pa, pb = model.prior(ctx)
    qa, qb = model.posterior(ctx, batch["fut"], batch["fut_mask"])
    z = beta.rsample(pa, pb, n=s, generator=g)
    return pa, pb, qa, qb, z, model.decode(ctx, z)


@pytest.fixture(scope="module")
def real_batch(shared_data):
    """Eight real val windows of different agent counts (so some agents are padding), with maps."""
    data = pytest.importorskip("predictor.data")
    names = [f.stem for f in data.scene_files(shared_data, "val")[:3]]
    ds = data.TrajectoryDataset(shared_data, "val", scenes=names, map_patch=P)
    idx = sorted(range(len(ds)), key=lambda i: len(ds[i]["agent_id"]))
    pick = [idx[0], idx[len(idx) // 3], idx[len(idx) // 2], idx[-1]] + idx[1:5]
    return data.collate_windows([ds[i] for i in pick])


def test_shapes_on_real_windows(real_batch):
    model = make_model()
    b, n = real_batch["agent_mask"].shape
    assert real_batch["agent_mask"].sum() < b * n, "want padding in this batch"
    with torch.no_grad():
        pa, pb, qa, qb, z, y = run(model, real_batch, s=4)
    for t in (pa, pb, qa, qb):
        assert t.shape == (b, n, model.nz)
    assert z.shape == (b, n, 4, model.nz)
    assert y.shape == (b, n, 4, FUTURE_FRAMES, 2)
    assert torch.isfinite(y).all()
    # world frame: the first predicted step lies near the agent's current position
    now = real_batch["past"][:, :, -1]
    real = real_batch["agent_mask"]
    assert (y[:, :, :, 0] - now[:, :, None]).norm(dim=-1)[real].max() < 30.0


def test_padded_agents_do_not_influence_real_ones():
    model = make_model()
    batch = synthetic_batch((3, 1, 2))
    other = {k: (v.clone() if torch.is_tensor(v) else v) for k, v in batch.items()}
    pad = ~other["agent_mask"]  # window 1 pads agents 1, 2; window 2 pads agent 2
    for key in ("past", "fut", "vel", "map"):
        other[key][pad] = torch.randn_like(other[key][pad]) * 50.0
    other["heading"][pad] = 1.0
    other["size"][pad] = 9.0
    other["category"][pad] = 3
    other["past_mask"][pad] = True  # even a padded agent claiming observed frames must be ignored
    other["fut_mask"][pad] = True
    with torch.no_grad():
        ref, alt = run(model, batch), run(model, other)
    real = batch["agent_mask"]
    for r, a in zip(ref, alt):
        torch.testing.assert_close(r[real], a[real], rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("frame", ["scene", "agent"])
def test_outputs_do_not_depend_on_the_amount_of_padding(frame):
    model = make_model(frame=frame, residual="constant_velocity" if frame == "agent" else "previous")
    batch = synthetic_batch((3, 1, 2))
    alone = {k: (v[1:2, :1] if torch.is_tensor(v) and v.dim() > 1 else v[1:2]) for k, v in batch.items()}
    with torch.no_grad():
        padded, single = run(model, batch, seed=5), run(model, alone, seed=5)
    # same prior / posterior (the sample draws differ with the batch shape, so decode the same z)
    for r, a in zip(padded[:4], single[:4]):
        torch.testing.assert_close(r[1, :1], a[0], rtol=1e-5, atol=1e-5)
    with torch.no_grad():
        z = torch.rand(3, 3, 2, 2)
        y_pad = model.decode(model.context(batch), z)[1, :1]
        y_one = model.decode(model.context(alone), z[1:2, :1])[0]
    torch.testing.assert_close(y_pad, y_one, rtol=1e-5, atol=1e-3)


def test_other_real_agents_do_influence():
    model = make_model()
    batch = synthetic_batch((3, 1, 2))
    other = {k: (v.clone() if torch.is_tensor(v) else v) for k, v in batch.items()}
    other["past"][0, 2] += torch.tensor([6.0, -4.0])  # move agent 2 of window 0
    with torch.no_grad():
        ref, alt = run(model, batch), run(model, other)
    # agent 0 of window 0 attends to agent 2: its prior and decoded futures change
    assert (ref[0][0, 0] - alt[0][0, 0]).abs().max() > 1e-5
    assert (ref[5][0, 0] - alt[5][0, 0]).abs().max() > 1e-4
    # window 1 does not see window 0 at all
    torch.testing.assert_close(ref[5][1], alt[5][1])


def test_concentrations_exceed_one_and_mode_inside():
    model = make_model()
    with torch.no_grad():
        pa, pb, qa, qb, _, _ = run(model, synthetic_batch())
    for t in (pa, pb, qa, qb):
        assert (t > 1.0).all()
    mode = beta.mode(pa, pb)
    assert ((mode > 0) & (mode < 1)).all()
    fixed = make_model(prior="fixed")
    with torch.no_grad():
        fa, fb = fixed.prior(fixed.context(synthetic_batch()))
    assert (fa > 1).all() and (fa - 1 < 1e-2).all()  # near-uniform Beta(1, 1)
    torch.testing.assert_close(beta.mode(fa, fb), torch.full_like(fa, 0.5))


def test_beta_kl_matches_torch():
    g = torch.Generator().manual_seed(0)
    aq, bq, ap, bp = (1.0 + 5.0 * torch.rand(50, generator=g) for _ in range(4))
    expected = torch.distributions.kl_divergence(torch.distributions.Beta(aq, bq), torch.distributions.Beta(ap, bp))
    torch.testing.assert_close(beta.kl(aq, bq, ap, bp), expected, rtol=1e-4, atol=1e-5)
    assert (beta.kl(aq, bq, aq, bq).abs() < 1e-5).all()


def test_deterministic_under_seed():
    batch = synthetic_batch()
    with torch.no_grad():
        a = run(make_model(seed=3), batch)
        b = run(make_model(seed=3), batch)
        c = run(make_model(seed=4), batch)
    for x, y in zip(a, b):
        assert torch.equal(x, y)
    assert not torch.equal(a[5], c[5])


def test_decoding_samples_together_equals_alone():
    model = make_model()
    batch = synthetic_batch()
    with torch.no_grad():
        ctx = model.context(batch)
        z = beta.rsample(*model.prior(ctx), n=4, generator=torch.Generator().manual_seed(0))
        together = model.decode(ctx, z)
        alone = torch.cat([model.decode(ctx, z[:, :, i:i + 1]) for i in range(4)], dim=2)
    torch.testing.assert_close(together, alone, rtol=1e-5, atol=1e-3)
    assert (together[:, :, 0] - together[:, :, 1]).abs().max() > 1e-3  # z matters


VARIANTS = [dict(n_layers=1), dict(n_layers=2),
            dict(n_layers=2, frame="agent", residual="constant_velocity"), dict(frame="agent", residual="previous")]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(str(x) for x in v.values()))
def test_cached_equals_uncached_decoding(variant):
    model = make_model(**variant)
    batch = synthetic_batch((3, 1, 2))
    with torch.no_grad():
        ctx = model.context(batch)
        z = beta.rsample(*model.prior(ctx), n=5, generator=torch.Generator().manual_seed(0))
        fast = model.decode(ctx, z, use_cache=True)  # preallocated cache (no autograd)
        slow = model.decode(ctx, z, use_cache=False)
    grown = model.decode(ctx, z, use_cache=True).detach()  # autograd on: the cache grows by concatenation
    origin = ctx.origin[:, None, None, None]
    torch.testing.assert_close(fast - origin, slow - origin, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(fast - origin, grown - origin, rtol=1e-5, atol=1e-5)
    assert model.cfg.kv_cache  # the default path is the cached one


def test_gradients_reach_every_part():
    model = make_model().train()
    batch = synthetic_batch()
    ctx = model.context(batch)
    pa, pb = model.prior(ctx)
    qa, qb = model.posterior(ctx, batch["fut"], batch["fut_mask"])
    y = model.decode(ctx, beta.rsample(qa, qb, n=1))[:, :, 0]
    mask = batch["agent_mask"]
    loss = ((y - batch["fut"]) ** 2).sum(-1)[mask].mean() + beta.kl(qa, qb, pa, pb).sum(-1)[mask].mean()
    loss.backward()
    parts = {"encoder": model.ctx_layers, "posterior": model.fut_layers, "q_net": model.q_net,
             "prior": model.p_net, "decoder": model.decoder.layers, "map CNN": model.map_enc.conv}
    for name, module in parts.items():
        grads = [p.grad for p in module.parameters()]
        assert all(g is not None for g in grads), name
        assert sum(g.abs().sum() for g in grads) > 0, name


def test_works_without_a_map():
    model = make_model()
    batch = synthetic_batch()
    batch["map"] = torch.zeros_like(batch["map"])
    batch["has_map"] = torch.zeros_like(batch["has_map"])
    with torch.no_grad():
        out = run(model, batch)
        scribbled = dict(batch, map=torch.rand_like(batch["map"]))
        out2 = run(model, scribbled)  # has_map False: the patch content is not looked at
        no_key = {k: v for k, v in batch.items() if k not in ("map", "has_map")}
        out3 = run(model, no_key)
    assert all(torch.isfinite(t).all() for t in out)
    for a, b, c in zip(out, out2, out3):
        assert torch.equal(a, b) and torch.equal(a, c)
    with torch.no_grad():
        with_map = run(model, synthetic_batch())
    assert not torch.equal(with_map[5], out[5])  # ... while a real map does change the prediction
    model_no_map = make_model(use_map=False)
    with torch.no_grad():
        assert torch.isfinite(run(model_no_map, batch)[5]).all()


def test_registry_and_config_errors():
    assert MODEL_VERSION == 1
    model = build_model("beta_agentformer", **SMALL)
    assert model.arch == "beta_agentformer" and model.nz == SMALL["nz"]
    assert BetaAgentFormer(**model.config_dict()).config_dict() == model.config_dict()
    with pytest.raises(InputError, match="unknown architecture"):
        build_model("transformer_xl")
    with pytest.raises(InputError, match="d_modle"):
        build_model("beta_agentformer", d_modle=64)
    with pytest.raises(InputError, match="prior"):
        AgentFormerConfig(prior="gaussian")
    paper = build_model("beta_agentformer", **PAPER)
    assert paper.cfg.d_model == 256 and paper.cfg.n_heads == 8 and paper.cfg.d_ff == 512
    assert paper.cfg.n_layers == 2 and paper.nz == 2
    with pytest.raises(InputError, match="decode"):
        model.decode(model.context(synthetic_batch()), torch.rand(3, 3, 2))


def test_categories_are_all_accepted():
    model = make_model()
    batch = synthetic_batch((2, 2))
    batch["category"] = torch.tensor([[0, len(CATEGORIES) - 1], [4, 8]])
    with torch.no_grad():
        assert torch.isfinite(run(model, batch)[5]).all()


def test_agent_frame_round_trip_and_heading_use():
    from predictor.model.frames import heading_rotation, to_local, to_scene

    h = torch.tensor([0.3, -2.0, 3.1])
    v = torch.randn(3, 2)
    rot = heading_rotation(h)
    torch.testing.assert_close(to_scene(to_local(v, rot), rot), v)
    ahead = to_local(torch.stack([h.cos(), h.sin()], -1) * 5.0, rot)  # 5 m along the heading
    torch.testing.assert_close(ahead, torch.tensor([[5.0, 0.0]] * 3), atol=1e-5, rtol=0)
    model = make_model(frame="agent", residual="constant_velocity")
    batch = synthetic_batch()
    turned = dict(batch, heading=batch["heading"] + 0.5)
    with torch.no_grad():
        assert not torch.allclose(run(model, batch)[5], run(model, turned)[5])


def test_checkpoint_layout_of_the_first_small_model_is_stable():
    """Checkpoints trained with the first SMALL config (no frame/residual keys) must keep loading."""
    first_small = dict(d_model=64, n_heads=4, d_ff=128, n_layers=1, dropout=0.0, nz=2, prior="learned",
                       use_map=True, map_patch=32, map_dim=32, map_dropout=0.3)
    model = build_model("beta_agentformer", **first_small)
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert len(shapes) == 91 and sum(v.numel() for v in model.state_dict().values()) == 217162
    assert shapes["ctx_fc.weight"] == (64, 6 + 12 + 32) and shapes["decoder.dyn_fc.weight"] == (64, 4)
    assert model.cfg.frame == "scene" and model.cfg.residual == "previous"
