"""The Beta latent helpers: mode at the float32 boundary, KL against torch.distributions."""

import torch

from predictor.model import beta


def test_mode_is_defined_where_elu_plus_two_rounds_to_one():
    a, b = beta.concentrations(torch.tensor([[-30.0, -30.0], [0.5, 1.5]]))  # first row: alpha = beta = 1
    m = beta.mode(a, b)
    assert torch.isfinite(m).all() and abs(float(m[0]) - 0.5) < 1e-6
    exact = (a[1] - 1) / (a[1] + b[1] - 2)
    assert torch.allclose(m[1], exact, atol=1e-6)


def test_kl_matches_torch():
    g = torch.Generator().manual_seed(0)
    aq, bq, ap, bp = (1 + 5 * torch.rand(64, generator=g) for _ in range(4))
    ref = torch.distributions.kl_divergence(torch.distributions.Beta(aq, bq), torch.distributions.Beta(ap, bp))
    assert torch.allclose(beta.kl(aq, bq, ap, bp), ref, atol=1e-4)
