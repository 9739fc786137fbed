"""The Beta latent of beta-AgentFormer: concentrations, samples, KL and mode.

alpha, beta = ELU(.) + 2 so both exceed 1: the density is unimodal and its mode
(alpha - 1) / (alpha + beta - 2) lies strictly inside (0, 1). Latents live in [0, 1] and
samples are kept ``EPS`` off both ends.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.special import betaincinv
from torch.nn import functional as F

EPS = 1e-4  # keeps samples off the boundary, where log z and log(1 - z) explode


def concentrations(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Map a network output [..., 2 * nz] to (alpha, beta), each [..., nz], both > 1."""
    a, b = raw.chunk(2, dim=-1)
    return F.elu(a) + 2.0, F.elu(b) + 2.0


def rsample(alpha: torch.Tensor, beta: torch.Tensor, n: int | None = None,
            generator: torch.Generator | None = None) -> torch.Tensor:
    """Reparameterised Beta samples (via two Gamma draws with implicit gradients).

    With ``n`` the samples get a new dim before the last one: [..., n, nz]; else [..., nz].
    A ``generator`` makes sampling reproducible without touching the global RNG state
    (used at evaluation; training uses the global RNG seeded by the run).
    """
    if n is not None:
        alpha = alpha.unsqueeze(-2).expand(*alpha.shape[:-1], n, alpha.shape[-1])
        beta = beta.unsqueeze(-2).expand(*beta.shape[:-1], n, beta.shape[-1])
    if generator is None:
        z = torch.distributions.Beta(alpha, beta).rsample()
    else:  # torch's Beta has no generator argument: draw the Gammas ourselves (no gradient needed)
        ga = torch._standard_gamma(alpha.detach().contiguous(), generator=generator)
        gb = torch._standard_gamma(beta.detach().contiguous(), generator=generator)
        z = ga / (ga + gb)
    return z.clamp(EPS, 1.0 - EPS)


MODE_EPS = 1e-6  # ELU(x) + 2 rounds to exactly 1 in float32 for x < -17: keep the mode defined (0.5)


def mode(alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """Most likely latent, (alpha - 1) / (alpha + beta - 2), for alpha, beta > 1 (-> 0.5 at both = 1)."""
    return (alpha - 1.0 + MODE_EPS) / (alpha + beta - 2.0 + 2.0 * MODE_EPS)


def quantiles(alpha, beta, q) -> np.ndarray:
    """The Betas' quantiles at probabilities ``q`` (numpy, broadcast), kept ``EPS`` off both ends."""
    return np.clip(betaincinv(np.asarray(alpha, np.float64), np.asarray(beta, np.float64), np.asarray(q, np.float64)),
                   EPS, 1.0 - EPS)


def mean(alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    return alpha / (alpha + beta)


def kl(alpha_q: torch.Tensor, beta_q: torch.Tensor, alpha_p: torch.Tensor, beta_p: torch.Tensor) -> torch.Tensor:
    """Closed-form KL( Beta(alpha_q, beta_q) || Beta(alpha_p, beta_p) ), element-wise."""
    lbeta_q = torch.lgamma(alpha_q) + torch.lgamma(beta_q) - torch.lgamma(alpha_q + beta_q)
    lbeta_p = torch.lgamma(alpha_p) + torch.lgamma(beta_p) - torch.lgamma(alpha_p + beta_p)
    dig_sum = torch.digamma(alpha_q + beta_q)
    return (lbeta_p - lbeta_q
            + (alpha_q - alpha_p) * (torch.digamma(alpha_q) - dig_sum)
            + (beta_q - beta_p) * (torch.digamma(beta_q) - dig_sum))


def kl_clipped(alpha_q, beta_q, alpha_p, beta_p, min_clip: float) -> torch.Tensor:
    """KL summed over latent dims, per agent, floored at ``min_clip`` (AgentFormer's free bits).

    Returns [...] (the latent dim reduced). Below the floor the term has no gradient, so the
    posterior is not pushed onto the prior once it is within ``min_clip`` nats.
    """
    return kl(alpha_q, beta_q, alpha_p, beta_p).sum(-1).clamp_min(min_clip)


def log_prob(z: torch.Tensor, alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    return torch.distributions.Beta(alpha, beta).log_prob(z.clamp(EPS, 1.0 - EPS))
